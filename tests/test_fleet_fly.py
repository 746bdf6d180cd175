"""Flying a fleet manifest in the in-process simulator (issue 13): one clock, the fleet failsafe, logs, separation."""

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

from fleet_plans import plan_lab_fleet
from flightops.fly import fleet as fleet_module
from flightops.fly.fleet import FleetFlight, FleetOptions, read_fleet_manifest
from flightops.fly.fleet_log import read_fleet_log
from flightops.fly.lockstep import Lockstep
from flightops.sim.faults import FaultPlan, Push

ROOT = Path(__file__).resolve().parent.parent
#: m the separation flown may fall below the plan's bound: the vehicles' tracking error (the simulated
#: Crazyflies track the lab mission within 0.03 m; two of them, and some room)
TRACKING_TOLERANCE = 0.08
ARRIVAL = 0.1  # the lab mission's arrival.distance


@pytest.fixture(scope="module")
def planned(tmp_path_factory):
    return plan_lab_fleet(tmp_path_factory.mktemp("fleet"))


def _with_offset(manifest_path: Path, tmp_path: Path, vehicle: int, offset: float) -> Path:
    document = json.loads(manifest_path.read_text())
    document["vehicles"][vehicle - 1]["start_offset_s"] = offset
    for entry in document["vehicles"]:
        for sortie in entry["sorties"]:
            sortie["setpoints"] = str(manifest_path.parent / sortie["setpoints"])
    path = tmp_path / "crazyflie_lab.fleet.json"
    path.write_text(json.dumps(document))
    return path


def _events(report, kind):
    return [e for e in report.as_dict()["events"] if e["kind"] == kind]


def test_lockstep_runs_participants_in_time_order_at_their_rates():
    import threading

    lockstep, seen = Lockstep(), []

    def participant(pid, period, until):
        lockstep.wait_turn(pid)
        t = lockstep.now
        while t < until:
            seen.append((round(t, 6), pid))
            t += period
            lockstep.sleep_until(pid, t)
        lockstep.leave(pid)

    threads = [threading.Thread(target=participant, args=(0, 0.1, 0.5)),
               threading.Thread(target=participant, args=(1, 0.25, 0.5))]
    lockstep.join(0, 0.0)
    lockstep.join(1, 0.0)
    for thread in threads:
        thread.start()
    lockstep.start()
    for thread in threads:
        thread.join(10)
    assert seen == sorted(seen)  # one clock: never a step back in time, ties by id
    assert [t for t, p in seen if p == 0] == pytest.approx([0.0, 0.1, 0.2, 0.3, 0.4])
    assert [t for t, p in seen if p == 1] == pytest.approx([0.0, 0.25])


@pytest.fixture(scope="module")
def nominal(planned, tmp_path_factory):
    logs = tmp_path_factory.mktemp("logs")
    return FleetFlight(read_fleet_manifest(planned), FleetOptions(log_dir=str(logs), seed=0)).run()


def test_a_three_vehicle_fleet_flies_to_the_end_and_every_vehicle_lands_at_home(nominal):
    d = nominal.as_dict()
    assert d["outcome"] == "completed" and d["exit_code"] == 0
    for v in d["vehicles"]:
        assert v["outcome"] == "completed", v
        assert v["home_distance_m"] < 0.1 and v["final_position"][2] < 0.05
        assert v["final_armed"] is False  # the simulated vehicle's own word
    # one clock: the vehicles without an offset begin their setpoints together
    starts = [v["mission_starts_s"][0] for v in d["vehicles"]]
    assert max(starts) - min(starts) < 0.02


def test_every_target_is_reached_and_the_separation_flown_keeps_the_planned_bound(nominal):
    d = nominal.as_dict()
    assert len(d["targets"]) == 6
    assert all(t["closest_m"] <= ARRIVAL for t in d["targets"]), d["targets"]
    separation = d["separation"]
    assert separation["flown_min_horizontal_m"] >= separation["planned_bound_m"] - TRACKING_TOLERANCE
    # the plan's closest approach (1-2, 0.57 m) is flown within the tracking tolerance of where it was planned
    assert separation["flown_min_horizontal_m"] == pytest.approx(separation["planned_closest_horizontal_m"],
                                                                 abs=TRACKING_TOLERANCE)
    assert len(separation["pairs"]) == 3


def test_each_vehicle_has_its_own_mcap_log_and_the_fleet_log_holds_the_manifest_and_events(nominal):
    from flightops.flightlog.reader import read_log

    d = nominal.as_dict()
    logs = [v["logs"][0] for v in d["vehicles"]]
    assert len(set(logs)) == 3
    for path in logs:
        log = read_log(path)
        assert len(log.state.t) > 1000 and log.mission["name"] == "crazyflie_lab"
    records = read_fleet_log(Path(d["log_dir"]) / "fleet.jsonl")
    assert records[0]["kind"] == "manifest" and records[0]["document"]["format"] == "flightops-fleet-manifest/1"
    kinds = [r["kind"] for r in records]
    assert kinds.count("start") == 4 and kinds.count("landed") == 3 and kinds.count("separation") == 3
    assert kinds[-1] == "end" and "hold" not in kinds


def test_a_failure_on_one_vehicle_holds_the_others_then_they_continue_when_it_is_down_out_of_the_way(
        planned, tmp_path):
    faults = {2: FaultPlan(pushes=(Push((0.15, 0.0, 0.0), 8.0, 1.0),))}  # blown off its route: tracking error
    report = FleetFlight(read_fleet_manifest(planned), FleetOptions(log_dir=str(tmp_path), faults=faults)).run()
    d = report.as_dict()
    stop = _events(report, "stop")
    assert [e["vehicle"] for e in stop] == [2] and "tracking_error" in stop[0]["failsafes"]
    holds = _events(report, "hold")
    assert sorted(e["vehicle"] for e in holds) == [1, 3] and all(e["t"] == stop[0]["t"] for e in holds)
    down = _events(report, "down")
    assert down and down[0]["out_of_the_way"] is True
    resumes = _events(report, "resume")
    assert sorted(e["vehicle"] for e in resumes) == [1, 3] and resumes[0]["t"] == down[0]["t"]
    outcomes = {v["index"]: v["outcome"] for v in d["vehicles"]}
    assert outcomes == {1: "completed", 2: "landed_early", 3: "completed"}
    assert d["exit_code"] == 5 and d["fleet_holds_s"] > 1.0
    for v in d["vehicles"]:
        if v["index"] != 2:
            assert v["home_distance_m"] < 0.1
            phases = [p["phase"] for p in v["flights"][0]["phases"]]
            assert phases.count("HOLD") == 1 and phases.count("MISSION") == 2  # held, then went on
    kinds = [r["kind"] for r in read_fleet_log(Path(d["log_dir"]) / "fleet.jsonl")]
    assert kinds.index("stop") < kinds.index("hold") < kinds.index("resume")


def test_a_conflict_not_cleared_in_time_lands_the_others_where_they_hold(planned, tmp_path, monkeypatch):
    monkeypatch.setattr(fleet_module, "FLEET_HOLD_LIMIT", 1.0)  # less than the stopped vehicle takes to land
    faults = {2: FaultPlan(pushes=(Push((0.15, 0.0, 0.0), 8.0, 1.0),))}
    report = FleetFlight(read_fleet_manifest(planned), FleetOptions(log_dir=None, faults=faults)).run()
    d = report.as_dict()
    lands = {e["vehicle"]: e for e in _events(report, "land")}
    assert {1, 3} <= set(lands) and not _events(report, "resume")
    hold_t = _events(report, "hold")[0]["t"]
    landing_all = _events(report, "landing_all")[0]
    assert 1.0 < landing_all["t"] - hold_t < 1.1  # the hold limit
    # the landing plan is made once the holds are still: their braking ramp and LANDING_SETTLE after the hold
    flight = report.flight
    plan = _events(report, "landing_plan")[0]
    still = hold_t + flight._braking() + fleet_module.LANDING_SETTLE
    assert plan["ok"] and max(still, landing_all["t"]) - 1e-6 <= plan["t"] < max(still, landing_all["t"]) + 0.05
    assert all(lands[k]["t"] >= plan["t"] for k in (1, 3))
    for v in d["vehicles"]:
        assert v["outcome"] == "landed_early" and v["final_position"][2] < 0.05
        assert v["final_armed"] is False  # the simulated vehicle's own word


def test_offsets_are_honoured_and_an_interrupt_lands_every_vehicle(planned, tmp_path):
    path = _with_offset(planned, tmp_path, vehicle=3, offset=5.0)
    manifest = read_fleet_manifest(path)

    def interrupt(t, flight):
        if t >= 11.0 and not flight._interrupted():
            flight.request_stop()  # the Ctrl-C handler's call

    report = FleetFlight(manifest, FleetOptions(log_dir=None, on_sample=interrupt)).run()
    d = report.as_dict()
    by = {v["index"]: v for v in d["vehicles"]}
    # the offset holds vehicle 3's take-off: its setpoints begin 5 s after the others'
    assert by[3]["mission_starts_s"][0] - by[1]["mission_starts_s"][0] == pytest.approx(5.0, abs=0.02)
    takeoff = {k: next(p["t"] for p in by[k]["flights"][0]["phases"] if p["phase"] == "TAKEOFF")
               + by[k]["flight_starts_s"][0] for k in by}
    assert takeoff[3] - takeoff[1] == pytest.approx(5.0, abs=0.02)
    for v in d["vehicles"]:
        flight = v["flights"][0]
        assert any(f["failsafe"] == "interrupt" for f in flight["failsafes"])
        assert v["outcome"] == "landed_early" and v["final_position"][2] < 0.05
        assert v["final_armed"] is False and flight["mission_time_flown_s"] < flight["mission_duration_s"]


def _fly_cli(args, cwd):
    return subprocess.run([sys.executable, "-m", "flightops", "fly", *args], capture_output=True, text=True, cwd=cwd)


def test_bad_fleet_input_is_named_and_exits_2_with_nothing_flown(planned, tmp_path):
    logs = tmp_path / "logs"
    missing = _fly_cli([str(tmp_path / "none.fleet.json"), "--log", str(logs)], tmp_path)
    assert missing.returncode == 2 and "none.fleet.json" in missing.stderr and "no such file" in missing.stderr
    broken = tmp_path / "broken.fleet.json"
    broken.write_text("{not json")
    malformed = _fly_cli([str(broken), "--log", str(logs)], tmp_path)
    assert malformed.returncode == 2 and "broken.fleet.json" in malformed.stderr
    document = json.loads(planned.read_text())
    document["vehicles"][1]["sorties"][0]["setpoints"] = "gone.setpoints.csv"
    lost = planned.parent / "lost.fleet.json"
    lost.write_text(json.dumps(document))
    no_file = _fly_cli([str(lost), "--log", str(logs)], tmp_path)
    assert no_file.returncode == 2 and "vehicles[1].sorties[0].setpoints" in no_file.stderr
    assert "gone.setpoints.csv" in no_file.stderr
    other_link = _fly_cli([str(planned), "--link", "serial:/dev/ttyUSB0", "--log", str(logs)], tmp_path)
    assert other_link.returncode == 2 and "--link" in other_link.stderr and "sim, crazyflie:" in other_link.stderr
    one_url = _fly_cli([str(planned), "--link", "px4:udpin://0.0.0.0:14540", "--log", str(logs)], tmp_path)
    assert one_url.returncode == 2 and "3 MAVSDK URLs" in one_url.stderr
    one_uri = _fly_cli([str(planned), "--link", "crazyflie:udp://127.0.0.1:19850", "--log", str(logs)], tmp_path)
    assert one_uri.returncode == 2 and "3 Crazyflie URIs" in one_uri.stderr and "1: udp://127.0.0.1:19850" in one_uri.stderr
    for result in (missing, malformed, no_file, other_link, one_url, one_uri):
        assert "Traceback" not in result.stderr
    assert not logs.exists()


def test_the_cli_flies_a_fleet_and_prints_json(planned, tmp_path):
    done = _fly_cli([str(planned), "--link", "sim", "--log", str(tmp_path / "logs"), "--json"], tmp_path)
    assert done.returncode == 0, done.stderr[-2000:]
    result = json.loads(done.stdout)
    assert result["outcome"] == "completed" and len(result["vehicles"]) == 3
    assert math.isfinite(result["separation"]["flown_min_horizontal_m"])
    assert "separation flown" in done.stderr
