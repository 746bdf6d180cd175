"""Flying a Crazyflie fleet over cflib and checking what it did: shared by the imitation's and the firmware's tests
(and :class:`FleetTruth` and the fleets' xdist group by the PX4 fleet's, ``test_fleet_px4.py``).

The flights are the real chain: ``python -m flightops fly NAME.fleet.json --link crazyflie:udp://...`` in a
subprocess (stock cflib, one link and one executor thread per vehicle, in real time) against a fleet of
simulated vehicles in the test's process (:class:`~flightops.sim.crazyflie.fleet_server.SimulatedCrazyflieFleet`
or :class:`~flightops.sim.crazyflie_firmware.fleet.FirmwareCrazyflieFleet`: one physics world), whose TRUE
positions :class:`FleetTruth` samples after the world's steps.
"""

from __future__ import annotations

import json
import math
import signal
import subprocess
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from crazyflie_flights import QUIET_FLIGHT, REPO, _environment, fly_command, run_fly

#: the real-time fleet flights (Crazyflie imitation and firmware, PX4) share one group: never two beside each other
REALTIME_FLEET = pytest.mark.xdist_group("realtime_fleet")

#: m the true separation flown may fall below the planned bound: two vehicles' tracking error over a
#: real-time link on a loaded machine (each tracks the lab mission within ~0.03 m quiet, 0.06 m loaded)
SEPARATION_TOLERANCE = 0.08
#: m from home (horizontally) a landed vehicle's TRUE position may be: its estimate says within 0.01 m, but the
#: truth was seen 0.101 m off once (vehicle 3, whose home is 0.05 m inside the workspace's edge), so 0.15 m
AT_HOME = 0.15
#: s by which the vehicles' setpoints may begin further apart, or closer, than the plan's start offsets say: each
#: vehicle arms in its turn on the fleet clock, then its arming and take-off take about the same time as the others'
START_TOLERANCE = 0.25
#: s of world time between two samples of the true positions (at the lab mission's 0.8 m/s two vehicles
#: close at most 16 mm between samples)
TRUTH_PERIOD = 0.01


class FleetTruth:
    """The fleet's TRUE positions (its world's physics cores') every :data:`TRUTH_PERIOD` s of world time,
    pairwise separation by the plan's rule (horizontal, while within ``vertical`` m vertically; where and when:
    ``min_at``) and the least 3D distance; ``latest`` the last sample; ``up_callbacks`` run once when a vehicle
    first climbs above a height (to arm a fault on it)."""

    def __init__(self, fleet, vertical: float):
        self.vertical = vertical
        self.min_horizontal = math.inf
        self.min_at: tuple[float, int, int] | None = None  # (world time s, vehicle a, vehicle b), 1-based
        self.min_distance = math.inf  # m, 3D, vertically apart or not
        self.latest: list[np.ndarray] = []
        self.max_heights = [0.0] * len(fleet.vehicles)
        self._lock = threading.Lock()
        self.up_callbacks: dict[int, tuple[float, object]] = {}  # vehicle -> (height, callback), run once
        self._next = 0.0
        fleet.add_observer(self._observe)

    def _observe(self, t, fleet) -> None:
        if t < self._next:
            return
        self._next = t + TRUTH_PERIOD
        positions = [np.array(core.state.position, dtype=float) for core in fleet.world.physics]
        self.latest = positions
        for k, p in enumerate(positions):
            self.max_heights[k] = max(self.max_heights[k], float(p[2]))
            armed = self.up_callbacks.get(k)
            if armed is not None and p[2] > armed[0]:
                del self.up_callbacks[k]
                armed[1]()
        for a in range(len(positions)):
            for b in range(a + 1, len(positions)):
                d = positions[a] - positions[b]
                self.min_distance = min(self.min_distance, float(np.linalg.norm(d)))
                if abs(d[2]) < self.vertical:
                    horizontal = float(math.hypot(d[0], d[1]))
                    if horizontal < self.min_horizontal:
                        self.min_horizontal, self.min_at = horizontal, (t, a + 1, b + 1)


def manifest_homes(manifest: Path) -> list[tuple[float, float]]:
    return [tuple(v["home"][:2]) for v in json.loads(manifest.read_text())["vehicles"]]


def fleet_link(fleet) -> str:
    """The ``--link`` of a fleet served on loopback: ``crazyflie:udp://127.0.0.1:P1,udp://...``."""
    ports = [int(u.rsplit(":", 1)[1]) for u in fleet.uris]
    return "crazyflie:" + ",".join(f"udp://127.0.0.1:{p}" for p in ports)


def fly_fleet(planned: Path, fleet, tmp_path: Path, *options, timeout: float = 110.0):
    return run_fly(fly_command(planned, fleet_link(fleet), tmp_path / "logs", *QUIET_FLIGHT, *options), timeout=timeout)


def assert_the_starts_kept_the_offsets(manifest: dict, report: dict) -> list[float]:
    """Every vehicle's setpoints began its plan's start offset after vehicle 1's, within :data:`START_TOLERANCE`
    (the plan's deconfliction holds only on that clock); the differences measured (s, flown less planned)."""
    starts = [v["mission_starts_s"][0] for v in report["vehicles"]]
    planned = [float(v.get("start_offset_s") or 0.0) for v in manifest["vehicles"]]
    errors = [round((s - starts[0]) - (p - planned[0]), 3) for s, p in zip(starts, planned)]
    assert all(abs(e) <= START_TOLERANCE for e in errors), (errors, starts, planned)
    return errors


def assert_the_fleet_flew_the_mission(planned: Path, result, finals, truth: FleetTruth, target_within: float = 0.15,
                                      flew_above: float = 0.6) -> None:
    """Every vehicle completed, covered the targets between them (each passed within ``target_within`` m), flew
    its route (above ``flew_above`` m: the lab's take-off height is 0.4 m), landed at home; the separation flown
    (true) kept the planned bound within :data:`SEPARATION_TOLERANCE`; the fleet log is whole. ``finals``: the
    true positions at the end."""
    manifest = json.loads(planned.read_text())
    homes = manifest_homes(planned)
    report = result.report
    assert report["outcome"] == "completed" and report["link"] == "crazyflie"
    for v, final, home in zip(report["vehicles"], finals, homes):
        assert v["outcome"] == "completed"
        off = math.hypot(final[0] - home[0], final[1] - home[1])
        assert off < AT_HOME and final[2] < 0.03, (v["index"], off, final)
        assert v["loop"][0]["cycles"] > 1000
    assert all(t["closest_m"] <= target_within for t in report["targets"]), report["targets"]
    assert min(truth.max_heights) > flew_above  # every one flew its route (above its take-off height)
    bound = manifest["separation_m"]
    assert truth.min_horizontal >= bound - SEPARATION_TOLERANCE, (truth.min_horizontal, bound)
    print("true landing offsets from home " + ", ".join(f"{math.hypot(f[0] - h[0], f[1] - h[1]):.3f} m"
                                                       for f, h in zip(finals, homes)))
    print(f"separation flown (true) {truth.min_horizontal:.3f} m, planned bound {bound:.3f} m; loops "
          + "; ".join(f"{v['loop'][0]['achieved_rate_hz']:.1f} Hz p99 {v['loop'][0]['jitter_p99_s'] * 1e3:.1f} ms "
                      f"late {v['loop'][0]['late_cycles']}" for v in report["vehicles"]))
    print(f"setpoints began, flown less planned offsets: {assert_the_starts_kept_the_offsets(manifest, report)} s")
    log_dir = Path(report["log_dir"])
    kinds = [json.loads(line)["kind"] for line in (log_dir / "fleet.jsonl").read_text().splitlines()]
    assert kinds[0] == "manifest" and kinds[-1] == "end" and kinds.count("landed") == len(homes)


def assert_one_stop_held_the_others(result, stopped: int, count: int) -> None:
    """Vehicle ``stopped`` (1-based) stopped on its own failsafe, every other one held after it, the fleet did
    not complete. A vehicle may hold more than once (it holds again when another stops later)."""
    report = result.report
    assert report is not None, result.stderr[-3000:]
    stop = next(e for e in report["events"] if e["kind"] == "stop")
    assert stop["vehicle"] == stopped, report["events"]
    holds = [e for e in report["events"] if e["kind"] == "hold"]
    others = sorted(set(range(1, count + 1)) - {stopped})
    assert sorted({e["vehicle"] for e in holds}) == others and all(e["t"] >= stop["t"] for e in holds), holds
    assert result.returncode != 0 and report["vehicles"][stopped - 1]["outcome"] != "completed"


def assert_the_px4_fleet_flew_the_mission(manifest: Path, kind: str, result, finals, truth: FleetTruth,
                                          body_radius: float, separation_tolerance: float, at_home: float) -> dict:
    """A PX4 fleet's flight over ``kind`` (``px4``: MAVSDK, ``mavlink``: pymavlink) completed: every vehicle
    landed within ``at_home`` m of its home (``finals``: each one's TRUE state at the end), each plan anchored at
    its vehicle's GPS origin, every target passed, the TRUE separation flown within ``separation_tolerance`` of
    the planned bound, never touching; the fleet log and one MCAP log per vehicle. The figures measured."""
    document = json.loads(manifest.read_text())
    homes = manifest_homes(manifest)
    report = result.report
    assert report["outcome"] == "completed" and report["link"] == kind
    offsets = []
    for v, final, home in zip(report["vehicles"], finals, homes):
        assert v["outcome"] == "completed"
        offsets.append(math.hypot(final.position[0] - home[0], final.position[1] - home[1]))
        assert offsets[-1] < at_home and final.position[2] < 0.05 and not final.crashed, (v["index"], final.position)
        assert v["loop"][0]["cycles"] > 1000
        anchor = v["flights"][0]["link"]["extra"]
        assert anchor["anchor"] == "start" and anchor["anchor_geo_disagreement_m"] < 0.3  # its GPS origin agreed
    assert all(t["closest_m"] <= 0.5 for t in report["targets"])  # every target passed (arrival distance 0.3-0.6 m)
    assert min(truth.max_heights) > 1.5  # each flew its route (above the take-off height)
    bound = document["separation_m"]
    starts = assert_the_starts_kept_the_offsets(document, report)
    assert truth.min_horizontal >= bound - separation_tolerance, (truth.min_horizontal, truth.min_at, bound, starts)
    kinds = [json.loads(line)["kind"] for line in (Path(report["log_dir"]) / "fleet.jsonl").read_text().splitlines()]
    assert kinds[0] == "manifest" and kinds[-1] == "end" and kinds.count("landed") == len(homes)
    assert sorted(p.parent.name for p in Path(report["log_dir"]).glob("v*/*.mcap")) == [f"v{k + 1}"
                                                                                         for k in range(len(homes))]
    assert truth.min_distance > 2 * body_radius  # never touched (the world would have crashed both)
    return {"separation_true_m": round(truth.min_horizontal, 3), "at": truth.min_at, "bound_m": round(bound, 3),
            "distance_3d_true_m": round(truth.min_distance, 3),
            "planned_closest_m": round(document["closest_approach"]["horizontal_m"], 3),
            "estimated_m": round(report["separation"]["flown_min_horizontal_m"], 3),
            "landed_from_home_m": [round(d, 3) for d in offsets], "start_errors_s": starts,
            "loops": [(round(v["loop"][0]["achieved_rate_hz"], 1), round(v["loop"][0]["jitter_p99_s"] * 1e3, 1),
                       v["loop"][0]["late_cycles"]) for v in report["vehicles"]],
            "wall_s": round(result.elapsed, 1)}


#: s after a fleet hold over which the held vehicle's TRUE position must stay within HELD_DRIFT m of where it was: it
#: brakes from up to 2.4 m/s towards its held setpoint and overshoots it (0.5 m measured at 1 m/s, docs/fleet.md)
#: before it comes back, where its plan would have carried it on at its speed
HELD_FOR, HELD_DRIFT = 2.5, 1.0


def _fleet_events(log_root: Path) -> list[dict]:
    logs = sorted(log_root.glob("*/fleet.jsonl"))
    if not logs:
        return []
    return [json.loads(line) for line in logs[-1].read_text().splitlines() if line.strip()]


def assert_a_cut_holds_the_other_and_ctrl_c_lands_both(lab: Path, fleet, tmp_path: Path, fly_options, final_states,
                                                      cut_when: tuple[float, float] = (2.35, 1.5)):
    """A PX4 fleet of two flying the x500 lab (``fleet``, started): vehicle 1's link is cut for 3 s while it dwells at
    its second target (test_fleet_px4.py says why then): it stops on its own failsafe, vehicle 2 holds where it is
    (its TRUE position stays within HELD_DRIFT m for HELD_FOR s, where its plan moves it on), then Ctrl-C lands both.
    ``final_states()``: every vehicle's TRUE state, after the flight; ``cut_when``: (m, s) the cut comes this long
    after vehicle 1 first climbs this high (its executor stops it on ``link_lost`` 1.5-2.6 s into the cut)."""
    from flightops.setpoints import read_setpoints

    truth = FleetTruth(fleet, 0.5)
    # the imitation's vehicle 1 passes 2.35 m ~4.3 s into its mission, on its way to the target it dwells at from 5 s
    # to 7 s
    truth.up_callbacks[0] = (cut_when[0], lambda: threading.Timer(cut_when[1], fleet.vehicles[0].cut_link,
                                                                  (3.0,)).start())
    command = fly_command(lab, fleet.link_spec("px4"), tmp_path / "logs", *fly_options)
    process = subprocess.Popen(command, cwd=REPO, env=_environment(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 120.0
        hold = None
        while hold is None and process.poll() is None and time.monotonic() < deadline:
            hold = next((e for e in _fleet_events(tmp_path / "logs") if e["kind"] == "hold" and e["vehicle"] == 2),
                        None)
            time.sleep(0.05)
        assert hold is not None, f"no fleet hold (exit {process.poll()})"
        held_at, drift = np.array(truth.latest[1]), 0.0
        end = time.monotonic() + HELD_FOR
        while time.monotonic() < end:
            drift = max(drift, float(np.linalg.norm(np.array(truth.latest[1]) - held_at)))
            time.sleep(0.02)
        process.send_signal(signal.SIGINT)
        stdout, stderr = process.communicate(timeout=90.0)
    finally:
        if process.poll() is None:
            process.kill()
            process.communicate()
    finals = final_states()
    collisions = list(fleet.world.collisions)
    events = _fleet_events(tmp_path / "logs")
    stop = next(e for e in events if e["kind"] == "stop")
    assert stop["vehicle"] == 1 and hold["t"] >= stop["t"]
    assert process.returncode == 5, stderr[-3000:]  # landed early
    report = json.loads(stdout.strip().splitlines()[-1])
    assert [v["outcome"] for v in report["vehicles"]] == ["landed_early", "landed_early"]
    # how far vehicle 2's plan would have taken it meanwhile: the bound tells a hold from flying on
    plan = read_setpoints(lab.parent / json.loads(lab.read_text())["vehicles"][1]["sorties"][0]["setpoints"])
    at = hold["t"] - report["vehicles"][1]["mission_starts_s"][0]
    window = plan.position[(plan.t >= at) & (plan.t <= at + HELD_FOR)]
    planned = float(np.max(np.linalg.norm(window - window[0], axis=1)))
    assert planned > 1.5 * HELD_DRIFT and drift < HELD_DRIFT, (drift, planned, at, stop, hold, report["vehicles"][0]["stopped"])
    assert not collisions
    for final in finals:
        assert final.position[2] < 0.05 and not final.crashed
    print(f"vehicle 1 stopped at {stop['t']:.2f} s, vehicle 2 held at {hold['t']:.2f} s ({at:.2f} s into its "
          f"mission): it moved {drift:.3f} m in {HELD_FOR:g} s where its plan moves {planned:.2f} m")
    return {"stopped_s": stop["t"], "held_s": hold["t"], "drift_m": round(drift, 3), "planned_m": round(planned, 2)}


