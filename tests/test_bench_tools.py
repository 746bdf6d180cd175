"""The benchmarks' own arithmetic: what they report must be right before it is compared."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tools"))


def test_command_latencies_survive_drops_among_identical_commands():
    from bench_executor import match_latencies

    rng = np.random.default_rng(21)
    period, n = 0.01, 400
    t = np.arange(n) * period
    roll = np.where(np.arange(n) < 200, 0.0, np.round(rng.normal(0, 2, n), 3))  # idle first: every command alike
    thrust = np.where(np.arange(n) < 200, 0, 30000 + np.arange(n))
    sent = [(float(a), float(b), int(c)) for a, b, c in zip(t, roll, thrust)]
    delay = 0.002 + rng.exponential(0.0005, n)
    dropped = set(rng.choice(n, 25, replace=False).tolist())
    decoded = [(t[k] + delay[k], roll[k], int(thrust[k])) for k in range(n) if k not in dropped]
    measured = match_latencies(sent, decoded)
    kept = np.array([delay[k] for k in range(n) if k not in dropped])
    assert len(measured) == n - len(dropped)
    assert np.allclose(measured, kept)  # a forward scan gave the duplicates after a drop 10 ms too much


def test_bench_fleet_runs_in_a_tiny_configuration():
    import json
    import subprocess

    root = Path(__file__).resolve().parents[1]
    done = subprocess.run([sys.executable, str(root / "tools" / "bench_fleet.py"), "--vehicles", "1", "2",
                           "--tiles", "1", "--repeats", "1", "--fly", "2", "--fly-seconds", "2", "--mixed", "--workers", "2",
                           "--realtime", "2", "--realtime-seconds", "2", "--json"],
                          capture_output=True, text=True, cwd=root)
    assert done.returncode == 0, done.stderr
    result = json.loads(done.stdout)
    one, two = result["planning"]
    assert one["ratio_to_one_vehicle"] == 1.0 and one["fleet_s"] == 0.0 and "mixed_fleet_s" not in one
    assert two["ratio_to_one_vehicle"] > 1.0 and two["makespan_s"] > 0
    assert two["mixed_ratio"] == two["mixed_fleet_s"] / two["fleet_s"] and two["mixed_makespan_s"] > 0
    assert two["workers"] == 2 and two["parallel_speedup"] == two["fleet_s"] / two["fleet_parallel_s"]
    (realtime,) = result["realtime"]  # flightops fly over cflib: each vehicle's loop on the wall clock
    assert realtime["vehicles"] == 2 and len(realtime["loop_rate_hz"]) == 2 and min(realtime["cycles"]) > 100
    assert all(r > 0 for r in realtime["loop_rate_hz"]) and realtime["fly_cores"] > 0
    (flying,) = result["flying"]
    # each executor's loop runs from arming (1 s of preflight on the fleet clock) past the 2 s, then lands
    assert flying["vehicles"] == 2 and flying["vehicle_cycles"] > 2 * 100 * (2.0 - 1.01)
    assert flying["host_ms_per_vehicle_cycle"] == 1e3 * flying["wall_s"] / flying["vehicle_cycles"]
    assert flying["loop_rate_hz"] == [100.0, 100.0] or all(abs(r - 100.0) < 0.5 for r in flying["loop_rate_hz"])


def test_bench_physics_runs_in_a_tiny_configuration(tmp_path):
    """Ours only (the peers are the bench extra's), a short tour in paper_sil's scene: the rates are steps over
    seconds, the ratios are rates over rates, and the closed loop counts the lead-in's steps."""
    import json
    import subprocess

    from flightops.setpoints import write_setpoints
    from flightops.sim.trajectories import waypoint_tour

    root = Path(__file__).resolve().parents[1]
    tour = waypoint_tour(np.array([[-4.0, -4.0, 1.0], [-3.0, -4.0, 1.5]]), max_speed=1.0, max_acceleration=1.0,
                         hold=0.2, vehicle="paper", mission="paper_sil")
    path = tmp_path / "tour.setpoints.csv"
    write_setpoints(path, tour)
    done = subprocess.run([sys.executable, str(root / "tools" / "bench_physics.py"), "--batch", "4", "--seconds", "0.1",
                           "--repeats", "2", "--chunks", "1,5", "--no-rotorpy", "--no-crazyflow", "--setpoints",
                           str(path), "--json"], capture_output=True, text=True, cwd=root)
    assert done.returncode == 0, done.stderr
    result = json.loads(done.stdout)
    table = result["table"]
    assert set(table) == {"ours_t1_c1", "ours_t1_c5", "ours_t2_c1", "ours_t2_c5"} and len(result["loads"]) == 2
    assert result["ours_batch"] == max(table.values()) and result["steps_per_timing"] == 50
    assert result["ours_us_per_vehicle_step_1_thread"] == 1e6 / max(table["ours_t1_c1"], table["ours_t1_c5"])
    assert result["ratio_ours_to_rotorpy"] is None and result["rotorpy_batch"] is None
    assert result["closed_loop_vehicle_steps"] == 4 * round((5.0 + tour.duration) * 500.0)
    for threads in (1, 2):
        rate = result[f"closed_loop_t{threads}"]
        assert rate == result["closed_loop_vehicle_steps"] / result[f"closed_loop_t{threads}_wall_s"]
        assert 0.0 < result[f"closed_loop_t{threads}_compiled_share"] < 1.0
    assert result["closed_loop_batch"] == max(result["closed_loop_t1"], result["closed_loop_t2"])
