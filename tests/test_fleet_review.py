"""Reviewing a fleet flight (issue 13): one recording of every vehicle, fleet metrics checked against numpy."""

import json
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import yaml

from flightops.fly.fleet import FleetFlight, FleetOptions, read_fleet_manifest
from flightops.flightlog.reader import read_log

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def flown(tmp_path_factory):
    out = tmp_path_factory.mktemp("fleetreview")
    spec = yaml.safe_load((ROOT / "missions" / "crazyflie_lab.yaml").read_text())
    spec["vehicles"] = 2
    (out / "lab2.yaml").write_text(yaml.safe_dump(spec))
    done = subprocess.run([sys.executable, "-m", "flightops", "plan", str(out / "lab2.yaml"), "-o", str(out)],
                          capture_output=True, text=True, cwd=out)
    assert done.returncode == 0, done.stderr
    manifest = read_fleet_manifest(out / "crazyflie_lab.fleet.json")
    report = FleetFlight(manifest, FleetOptions(log_dir=str(out / "logs"), seed=3)).run()
    assert report.as_dict()["outcome"] == "completed"
    return out, report, spec


@pytest.fixture(scope="module")
def reviewed(flown):
    out, report, spec = flown
    folder = Path(report.as_dict()["log_dir"])
    done = subprocess.run([sys.executable, "-m", "flightops", "review", str(folder), "--json",
                           "-o", str(out / "fleet.rrd")], capture_output=True, text=True, cwd=out)
    assert done.returncode == 0, done.stderr
    return folder, json.loads(done.stdout), out / "fleet.rrd"


def test_the_recording_holds_every_vehicle_in_one_scene_with_the_fleet_events(reviewed):
    import rerun as rr

    folder, result, rrd = reviewed
    temporal, static = {}, set()
    for chunk in rr.chunk.RrdReader(str(rrd)).stream():
        if chunk.is_static:
            static.add(chunk.entity_path)
        else:
            temporal[chunk.entity_path] = temporal.get(chunk.entity_path, 0) + chunk.num_rows
    for k in (1, 2):
        n = len(read_log(next((folder / f"v{k}").glob("*.mcap"))).state)
        assert temporal.get(f"/flights/v{k}/vehicle") == n
        assert f"/world/vehicles/v{k}/planned" in static and f"/world/vehicles/v{k}/home" in static
        assert f"/flights/v{k}/path" in static
    assert "/world/targets" in static and "/world/workspace" in static  # the fleet's plan, found beside the manifest
    events = [r for r in (folder / "fleet.jsonl").read_text().splitlines()[1:]]
    assert temporal.get("/events/fleet") == len(events)
    assert temporal.get("/plots/separation/1-2", 0) > 1000
    assert (folder / "fleet-separation.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def _dwell_reached(t, p, target, distance, dwell):
    inside = np.linalg.norm(p - target, axis=1) <= distance
    edges = np.diff(np.concatenate([[0], inside.astype(int), [0]]))
    return any(t[b - 1] - t[a] >= dwell - 0.02 for a, b in zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)))


def test_the_fleet_metrics_agree_with_numpy_on_the_vehicles_logs(flown, reviewed):
    out, report, spec = flown
    folder, result, _ = reviewed
    fleet = result["fleet"]
    logs = [read_log(next((folder / f"v{k}").glob("*.mcap"))) for k in (1, 2)]
    # makespan: first take-off to the last logged state
    takeoff = min(float(log.mode.t[list(log.mode.mode).index("TAKEOFF")]) for log in logs)
    assert fleet["makespan_s"] == pytest.approx(max(float(log.state.t[-1]) for log in logs) - takeoff, abs=1e-9)
    # separation: horizontal while within the vertical separation, on a common 10 ms grid
    manifest = json.loads((out / "crazyflie_lab.fleet.json").read_text())
    grid = np.arange(min(log.state.t[0] for log in logs), max(log.state.t[-1] for log in logs), 0.01)
    a, b = ([np.interp(grid, log.state.t, log.state.position[:, i]) for i in range(3)] for log in logs)
    vertical_close = np.abs(a[2] - b[2]) < manifest["vertical_separation_m"]
    horizontal = np.hypot(a[0] - b[0], a[1] - b[1])
    assert fleet["separation"]["min_horizontal_m"] == pytest.approx(horizontal[vertical_close].min(), abs=0.005)
    assert fleet["separation"]["planned_bound_m"] == manifest["separation_m"]
    assert fleet["separation"]["min_horizontal_m"] >= manifest["separation_m"] - 0.08
    assert fleet["separation"]["near_misses"] == []
    # ... and beside the simulator's own measure from the true positions (estimates differ by a few mm)
    assert fleet["separation"]["min_horizontal_m"] == pytest.approx(
        report.as_dict()["separation"]["flown_min_horizontal_m"], abs=0.02)
    # coverage: a target is reached when some vehicle stays within the arrival distance for the dwell
    targets = np.array(json.loads((out / "crazyflie_lab.plan.json").read_text())["targets"])[:, :3]
    reached = [k for k, target in enumerate(targets)
               if any(_dwell_reached(log.state.t, log.state.position, target, spec["arrival"]["distance"],
                                     spec["arrival"]["dwell"]) for log in logs)]
    assert fleet["coverage"]["reached_indices"] == reached and fleet["coverage"]["targets"] == len(targets)
    assert fleet["coverage"]["fraction"] == pytest.approx(len(reached) / len(targets))
    per_vehicle = [f["targets"]["reached"] for f in fleet["flights"]]
    assert max(per_vehicle) < len(reached)  # neither vehicle reaches all: the fleet's coverage is a union
    assert all("rms_error_m" in f and "ise_m2s" in f for f in fleet["flights"])  # the single review's metrics


class _State(SimpleNamespace):
    def __len__(self):
        return len(self.t)


def _fake(t, position):
    """What the fleet metrics read of an analysed flight: its states and modes."""
    log = SimpleNamespace(state=_State(t=t, position=position),
                          mode=SimpleNamespace(t=np.array([0.0]), mode=np.array(["TAKEOFF"])))
    return SimpleNamespace(log=log, metrics={})


def test_a_pair_closer_than_the_bound_is_a_near_miss_with_its_time_and_pair():
    from flightops.review.fleet import fleet_metrics

    t = np.arange(0.0, 10.0, 0.01)
    one = np.column_stack([np.zeros_like(t), np.zeros_like(t), np.ones_like(t)])
    # the second crosses 0.2 m from the first at t = 5 s, at the same height: closer than 0.5 m for |x| < 0.458
    two = np.column_stack([t - 5.0, np.full_like(t, 0.2), np.ones_like(t)])
    three = np.column_stack([t - 5.0, np.full_like(t, 0.2), np.full_like(t, 2.0)])  # 1 m above: no conflict
    metrics, _, _, _ = fleet_metrics([_fake(t, one), _fake(t, two), _fake(t, three)], [1, 2, 3],
                                  {"separation_m": 0.5, "vertical_separation_m": 0.5})
    misses = metrics["separation"]["near_misses"]
    assert [m["vehicles"] for m in misses] == [[1, 2]]
    expected = np.sqrt(0.5 ** 2 - 0.2 ** 2)
    assert misses[0]["start_s"] == pytest.approx(5.0 - expected, abs=0.011)
    assert misses[0]["end_s"] == pytest.approx(5.0 + expected, abs=0.011)
    assert misses[0]["min_horizontal_m"] == pytest.approx(0.2, abs=1e-6) and misses[0]["at_s"] == pytest.approx(5.0)
    pairs = {tuple(p["vehicles"]): p for p in metrics["separation"]["pairs"]}
    assert pairs[(1, 3)]["horizontal_m"] is None  # always vertically apart
    assert metrics["separation"]["min_horizontal_m"] == pytest.approx(0.2)
    assert metrics["makespan_s"] == pytest.approx(t[-1])


def test_a_vehicle_without_states_is_left_out_and_the_pairs_keep_the_vehicles_indices():
    from flightops.review.fleet import fleet_metrics

    t = np.arange(0.0, 4.0, 0.01)
    near = np.column_stack([np.zeros_like(t), np.zeros_like(t), np.ones_like(t)])
    far = near + [0.3, 0.0, 0.0]
    empty = _fake(np.zeros(0), np.zeros((0, 3)))
    metrics, _, positions, labels = fleet_metrics([_fake(t, near), empty, _fake(t, far)], [1, 2, 3],
                                                  {"separation_m": 0.5, "vertical_separation_m": 0.5})
    assert labels == (1, 3) and positions.shape[0] == 2 and metrics["vehicles"] == 3
    assert [p["vehicles"] for p in metrics["separation"]["pairs"]] == [[1, 3]]
    assert [m["vehicles"] for m in metrics["separation"]["near_misses"]] == [[1, 3]]
