"""The simulated PX4's parts without the network, its command line, and QGC .plan reading."""

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from flightops.errors import InputError
from flightops.fly.links.px4_mission import NAV_WAYPOINT, read_qgc_plan
from flightops.sim.px4 import modes
from flightops.sim.px4.commander import _datalink_loss_action, _offboard_loss_action
from flightops.sim.faults import FaultPlan
from flightops.sim.peer_options import parse_push, parse_sag, parse_window
from flightops.sim.px4.flight_tasks import LineMove
from flightops.sim.px4.heartbeat import FLAG_ARMED, FLAG_CUSTOM, heartbeat_fields
from flightops.sim.px4.parameters import PARAM_INT32, PARAM_REAL32, ParameterTable, decode_value, encode_value

ROOT = Path(__file__).resolve().parents[1]


def test_custom_modes_on_the_wire():
    assert modes.OFFBOARD.custom_mode == 6 << 16 == 393216
    assert modes.AUTO_LOITER.custom_mode == (4 << 16) | (3 << 24)
    assert modes.AUTO_MISSION.custom_mode == 0x04040000
    assert modes.mode_from_main_sub(4, 6) is modes.AUTO_LAND
    assert modes.mode_from_main_sub(4, 0) is modes.AUTO_LOITER
    assert modes.mode_from_main_sub(9, 0) is None
    base, custom, status = heartbeat_fields(modes.OFFBOARD, armed=True)
    assert base & FLAG_CUSTOM and base & FLAG_ARMED and custom == 393216 and status == 4
    from pymavlink import mavutil

    for mode in modes.ALL_MODES:  # pymavlink's own decoder reads our encoding the same way
        expected = {"AUTO.LOITER": "LOITER", "AUTO.MISSION": "MISSION", "AUTO.RTL": "RTL", "AUTO.LAND": "LAND",
                    "AUTO.TAKEOFF": "TAKEOFF", "AUTO.READY": "UNKNOWN"}.get(mode.name, mode.name)
        assert mavutil.interpret_px4_mode(1, mode.custom_mode) == expected


def test_failsafe_actions_follow_px4s_parameter_values():
    # COM_OBL_RC_ACT: 0 Position, 1 Altitude, 2 Stabilized (no RC here: descend), 3 Return, 4 Land, 5 Hold, ...
    assert [_offboard_loss_action(v) for v in range(8)] == ["land", "land", "land", "rtl", "land", "hold",
                                                            "terminate", "disarm"]
    # NAV_DLL_ACT: 0 off, 1 Hold, 2 Return, 3 Land, 5 Terminate, 6 Disarm
    assert [_datalink_loss_action(v) for v in (0, 1, 2, 3, 5, 6)] == [None, "hold", "rtl", "land", "terminate",
                                                                      "disarm"]


def test_int32_parameters_travel_bytewise():
    assert decode_value(encode_value(7, PARAM_INT32), PARAM_INT32) == 7
    assert encode_value(7, PARAM_INT32) != 7.0  # not a cast: the integer's bytes in a float
    assert encode_value(0.45, PARAM_REAL32) == 0.45
    table = ParameterTable({"COM_OBL_RC_ACT": 5.4})
    assert table["COM_OBL_RC_ACT"] == 5.0
    with pytest.raises(InputError):
        table.set("NOT_A_PARAM", 1)


def test_line_move_trapezoid():
    move = LineMove(np.zeros(3), np.array([3.0, 4.0, 0.0]), speed=2.0, accel=1.0, t0=10.0)
    assert move.duration == pytest.approx(2 * 2.0 + (5.0 - 4.0) / 2.0)
    p, v, a = move.at(10.0 + move.duration)
    assert p == pytest.approx([3.0, 4.0, 0.0]) and np.allclose(v, 0)
    p, v, a = move.at(12.2)  # cruising
    assert np.linalg.norm(v) == pytest.approx(2.0) and np.allclose(a, 0)
    short = LineMove(np.zeros(3), np.array([1.0, 0.0, 0.0]), speed=5.0, accel=1.0, t0=0.0)
    assert short.duration == pytest.approx(2.0)  # triangular: never reaches 5 m/s


def test_fault_plan_parsing_and_timing():
    plan = FaultPlan(cuts=(parse_window("5:2"),), sags=(parse_sag("1:3:2"),), pushes=(parse_push("2:1:3,0,-1"),))
    assert not plan.is_cut(None) and not plan.is_cut(4.9) and plan.is_cut(6.0)
    assert plan.voltage_drop_at(2.0) == pytest.approx(1.5) and plan.voltage_drop_at(9) == pytest.approx(3.0)
    assert plan.push_at(2.5).tolist() == [3.0, 0.0, -1.0] and plan.push_at(3.5).tolist() == [0, 0, 0]
    rng = np.random.default_rng(0)
    lossy = FaultPlan(loss=0.25)
    assert 0.2 < np.mean([lossy.drops(0.0, rng) for _ in range(4000)]) < 0.3
    for bad in ("5", "a:b", "-1:2"):
        with pytest.raises(InputError):
            parse_window(bad)
    with pytest.raises(InputError):
        FaultPlan(loss=1.5)


def test_read_qgc_plan(tmp_path):
    plan = {"fileType": "Plan", "version": 1, "groundStation": "QGroundControl",
            "mission": {"items": [
                {"type": "SimpleItem", "command": 22, "frame": 3, "params": [0, 0, 0, None, 47.39, 8.54, 2.0],
                 "autoContinue": True, "doJumpId": 1},
                {"type": "SimpleItem", "command": 16, "frame": 3, "params": [1.5, 0.3, 0, None, 47.3901, 8.5401, 2.5],
                 "autoContinue": True, "doJumpId": 2}],
                "plannedHomePosition": [47.39, 8.54, 488.0]}}
    path = tmp_path / "demo.plan"
    path.write_text(json.dumps(plan))
    items = read_qgc_plan(path)
    assert [i.command for i in items] == [22, NAV_WAYPOINT]
    assert items[1].params[:2] == (1.5, 0.3) and math.isnan(items[1].params[3])
    assert items[1].x == 473901000 and items[1].y == 85401000 and items[1].altitude == 2.5
    plan["mission"]["items"][1]["type"] = "ComplexItem"
    path.write_text(json.dumps(plan))
    with pytest.raises(InputError, match=r"mission.items\[1\].type"):
        read_qgc_plan(path)
    path.write_text("{not json")
    with pytest.raises(InputError, match="line 1"):
        read_qgc_plan(path)


def _cli(*args, timeout=30):
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return subprocess.run([sys.executable, "-m", "flightops.sim.px4", *args], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=timeout)


def test_cli_rejects_bad_options_with_one_line():
    result = _cli("--param", "COM_OBL_RC_ACT=abc")
    assert result.returncode == 2 and "COM_OBL_RC_ACT" in result.stderr and "Traceback" not in result.stderr
    result = _cli("--cut", "nonsense")
    assert result.returncode == 2 and "--cut" in result.stderr


@pytest.mark.timeout(40)
def test_cli_serves_a_vehicle_pymavlink_can_talk_to():
    from flightops.fly.links.pymavlink_link import open_mavlink_link
    from flightops.sim.px4.server import find_free_port

    port = find_free_port()
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    server = subprocess.Popen([sys.executable, "-m", "flightops.sim.px4", "--port", str(port), "--duration", "2",
                               "--json", "--param", "COM_OBL_RC_ACT=5", "--start", "2,3"],
                              cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    link = open_mavlink_link(f"udpin:127.0.0.1:{port}", 2.0)
    try:
        link.connect(10.0)
        # booted at (2, 3) of its world: its local frame starts there, as a real PX4's does where its estimator started
        assert link.latest_state().position[:2] == pytest.approx([0.0, 0.0], abs=0.05)
        assert link.read_param("COM_OBL_RC_ACT", 3.0) == 5
    finally:
        link.close()
        out, err = server.communicate(timeout=20)
    assert server.returncode == 0, err
    summary = json.loads(out)
    assert summary["received"]["HEARTBEAT"] >= 1 and summary["received"]["PARAM_REQUEST_READ"] >= 1  # our GCS heartbeat


def _offline_vehicle(params, faults=None):
    """A simulated PX4 that is never started (no socket): ticked by hand on a synthetic clock."""
    from flightops.sim.px4.server import Px4PeerConfig, SimulatedPx4
    from flightops.sim.quadrotor import build_quadrotor

    model = build_quadrotor("px4_x500", seed=4)
    return SimulatedPx4(model, model.profile, Px4PeerConfig(params=tuple(params)), faults or FaultPlan())


def _run(peer, start: float, seconds: float, until=None, dt: float = 0.004) -> float:
    now = start
    while now < start + seconds:
        now += dt
        peer._tick(now, dt)
        if until is not None and until():
            break
    return now


def test_battery_failsafe_lands_and_the_strongest_failsafe_wins():
    """Offline, on a synthetic clock: take off (AUTO.TAKEOFF), a battery sag below the emergency
    level lands the vehicle (COM_LOW_BAT_ACT 2) and a Hold failsafe does not override it."""
    from flightops.sim.px4.commander import ACCEPTED
    from flightops.sim.faults import BatterySag

    params = [("COM_LOW_BAT_ACT", 2), ("COM_FAIL_ACT_T", 0.0), ("MIS_TAKEOFF_ALT", 1.0), ("MPC_TKO_SPEED", 3.0),
              ("MPC_LAND_SPEED", 1.5), ("LNDMC_TRIG_TIME", 0.3), ("COM_DISARM_LAND", 0.3), ("NAV_DLL_ACT", 1),
              ("COM_DL_LOSS_T", 0)]
    peer = _offline_vehicle(params, FaultPlan(sags=(BatterySag(4.0, start=2.0),)))
    commander = peer.commander
    now = 100.0
    peer.heartbeats.last_gcs = now + 1.2  # the "ground station" goes silent after 1.2 s: a Hold failsafe
    assert commander.request_mode(modes.AUTO_TAKEOFF, now) == ACCEPTED
    assert commander.request_arm(True, False, now) == ACCEPTED
    now = _run(peer, now, 1.2)
    assert peer.true_state().position[2] > 0.8 and commander.mode == modes.AUTO_LOITER
    now = _run(peer, now, 0.4)  # data link silent: Hold (already holding)
    assert commander.failsafe is not None and commander.failsafe.action == "hold"
    now = _run(peer, now, 0.5)  # the sag: battery emergency, stronger than Hold
    assert commander.failsafe.action == "land" and commander.mode == modes.AUTO_LAND
    _run(peer, now, 4.0, until=lambda: not commander.armed)
    assert not commander.armed and peer.true_state().position[2] < 0.05
    texts = [text for _, text in peer.events]
    assert "Failsafe activated: battery emergency" in texts and "Landing detected" in texts


def test_offboard_temporarily_rejected_is_asked_again_while_the_stream_goes_on_a_denial_is_not():
    """PX4 answers "temporarily rejected" when it has not seen the setpoint stream long enough (a busy ground
    station paused it): the arming sequence asks again; a denial ends it, disarmed."""
    import time as _time

    from flightops.fly.link import LinkError
    from flightops.fly.links import px4_sequences

    calls, undone = [], []

    def enter(answers):
        def enter_offboard(seconds, what):
            calls.append(_time.monotonic())
            answer = answers.pop(0)
            if answer:
                raise LinkError(f"x: {what}: the vehicle answered {answer}")
        return enter_offboard

    px4_sequences.OFFBOARD_PRIME, prime = 0.05, px4_sequences.OFFBOARD_PRIME
    try:
        px4_sequences.arm_then_enter_offboard("x", _time.monotonic() + 5.0, _time.monotonic(), lambda *a: None,
                                              enter(["temporarily rejected", None]), lambda: undone.append(1))
        assert len(calls) == 2 and not undone
        calls.clear()
        with pytest.raises(LinkError, match="denied"):
            px4_sequences.arm_then_enter_offboard("x", _time.monotonic() + 5.0, _time.monotonic(), lambda *a: None,
                                                  enter(["denied", None]), lambda: undone.append(1))
        assert len(calls) == 1 and undone == [1]
    finally:
        px4_sequences.OFFBOARD_PRIME = prime
