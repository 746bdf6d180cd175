"""PX4 ULog in the review: reading (frames, modes, events), alignment beside our ground log, the CLI.

The ULogs here are written by ``tests/ulog_format.py`` from PX4's documented file format, with the
topics and fields of PX4 main's messages, in PX4's frames (NED, FRD) converted from a known ENU
flight by hand and with scipy's rotations, not by flightops' frame code.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from flightops.errors import InputError
from flightops.flightlog import read_log
from flightops.flightlog.alignment import align, aligned
from flightops.flightlog.synthetic import synthetic_flight
from flightops.flightlog.ulog import read_ulog
from tests.ulog_format import write_ulog

ENU_TO_NED = np.array([[0, 1, 0], [1, 0, 0], [0, 0, -1]], dtype=float)
FLU_TO_FRD = np.diag([1.0, -1.0, -1.0])
BOOT_TO_MISSION_S = 37.123  # PX4 had been up this long when the ground log's mission time was 0
ANCHOR = np.array([2.0, -3.0, 0.5])  # the plan frame = the vehicle's local ENU frame + ANCHOR


def _ned(v):
    return np.asarray(v) @ ENU_TO_NED.T


def _px4_quaternions(q_enu_flu_wxyz):
    r = Rotation.from_quat(np.asarray(q_enu_flu_wxyz)[:, [1, 2, 3, 0]]).as_matrix()
    q = Rotation.from_matrix(ENU_TO_NED @ r @ FLU_TO_FRD).as_quat()  # x, y, z, w
    return q[:, [3, 0, 1, 2]]


def _pos_fields():
    return [("uint64_t", "timestamp"), ("uint64_t", "timestamp_sample"), ("bool", "xy_valid"), ("bool", "z_valid"),
            ("float", "x"), ("float", "y"), ("float", "z"), ("float", "vx"), ("float", "vy"), ("float", "vz"),
            ("float", "heading")]


def px4_ulog_of(flight, path, *, position_hz=10.0, boot_offset=BOOT_TO_MISSION_S, anchor=ANCHOR,
                setpoints=True, messages=True):
    """A ULog that PX4 would have written of ``flight`` (a SyntheticFlight in the plan's ENU frame)."""
    state = flight.state
    start_us = 1_000_000
    us = lambda t: (np.asarray(t) + boot_offset) * 1e6 + start_us  # noqa: E731

    def every(rate):
        step = max(1, int(round((1.0 / rate) / np.median(np.diff(state.t)))))
        return np.arange(0, len(state), step)

    k = every(position_hz)
    p_ned, v_ned = _ned(state.position[k] - anchor), _ned(state.velocity[k])
    positions = [{"timestamp": int(us(state.t[i])), "timestamp_sample": int(us(state.t[i])), "xy_valid": True,
                  "z_valid": True, "x": p[0], "y": p[1], "z": p[2], "vx": v[0], "vy": v[1], "vz": v[2], "heading": 0.0}
                 for i, p, v in zip(k, p_ned, v_ned)]
    a = every(50.0)
    q = _px4_quaternions(state.quaternion_wxyz[a])
    attitudes = [{"timestamp": int(us(state.t[i])), "q": list(qq)} for i, qq in zip(a, q)]
    rates = [{"timestamp": int(us(state.t[i])), "xyz": list(state.body_rates[i] @ FLU_TO_FRD.T)} for i in a]
    battery = [{"timestamp": int(us(state.t[i])), "voltage_v": float(state.battery_v[i]), "remaining": 0.5}
               for i in every(5.0)]
    end = float(state.t[-1])
    nav = [(-0.5, 4), (0.0, 14), (end - 1.0, 18)]  # AUTO_LOITER, OFFBOARD, AUTO_LAND
    status = [{"timestamp": int(us(t)), "arming_state": 2 if t >= 0 else 1, "nav_state": n,
               "failsafe": 1 if t == end - 1.0 else 0} for t, n in nav]
    topics = {
        "vehicle_local_position": (_pos_fields(), positions),
        "vehicle_attitude": ([("uint64_t", "timestamp"), ("float[4]", "q")], attitudes),
        "vehicle_angular_velocity": ([("uint64_t", "timestamp"), ("float[3]", "xyz")], rates),
        "battery_status": ([("uint64_t", "timestamp"), ("float", "voltage_v"), ("float", "remaining")], battery),
        "vehicle_status": ([("uint64_t", "timestamp"), ("uint8_t", "arming_state"), ("uint8_t", "nav_state"),
                            ("bool", "failsafe")], status),
    }
    c = every(50.0)
    cmd = flight.command
    r_enu = Rotation.from_euler("ZYX", np.column_stack([cmd.yaw[c], cmd.pitch[c], cmd.roll[c]]))
    q_d = Rotation.from_matrix(ENU_TO_NED @ r_enu.as_matrix() @ FLU_TO_FRD).as_quat()[:, [3, 0, 1, 2]]
    topics["vehicle_attitude_setpoint"] = (
        [("uint64_t", "timestamp"), ("float", "yaw_sp_move_rate"), ("float[4]", "q_d"), ("float[3]", "thrust_body")],
        [{"timestamp": int(us(cmd.t[i])), "yaw_sp_move_rate": -0.3, "q_d": list(q), "thrust_body": [0.0, 0.0, -0.55]}
         for i, q in zip(c, q_d)])
    if setpoints:
        sp = flight.setpoint
        s = np.arange(0, len(sp), max(1, len(sp) // int(5 * (end + 1))))
        rows = [{"timestamp": int(us(sp.t[i])), "position": list(_ned(sp.position[i] - anchor)),
                 "velocity": list(_ned(sp.velocity[i])), "acceleration": list(_ned(sp.acceleration[i])),
                 "jerk": [0.0, 0.0, 0.0], "yaw": float(np.pi / 2 - sp.yaw[i]), "yawspeed": 0.0} for i in s]
        topics["trajectory_setpoint"] = ([("uint64_t", "timestamp"), ("float[3]", "position"), ("float[3]", "velocity"),
                                          ("float[3]", "acceleration"), ("float[3]", "jerk"), ("float", "yaw"),
                                          ("float", "yawspeed")], rows)
    logged = [(int(us(1.0)), 6, "Takeoff detected"), (int(us(end - 1.0)), 4, "Failsafe activated")] if messages else []
    write_ulog(path, start_us=start_us, topics=topics, info={"sys_name": "PX4", "ver_hw": "PX4_SITL", "ver_sw": "abc123"},
               parameters={"SYS_AUTOSTART": 10016, "MPC_THR_HOVER": 0.6}, messages=logged)
    return path


@pytest.fixture(scope="module")
def flight():
    return synthetic_flight(rate_hz=100.0, seed=7)


@pytest.fixture(scope="module")
def ground_log(flight, tmp_path_factory):
    path = tmp_path_factory.mktemp("ground") / "ground.mcap"
    flight.write(path)
    return path


def test_a_ulog_reads_in_our_frames(flight, tmp_path):
    path = px4_ulog_of(flight, tmp_path / "flight.ulg", anchor=np.zeros(3), boot_offset=0.0)
    log = read_ulog(path)
    state = flight.state
    # t counts from the log's start, which is PX4's boot here: the mission time.
    expected = np.column_stack([np.interp(log.state.t, state.t, state.position[:, k]) for k in range(3)])
    assert np.abs(log.state.position - expected).max() < 1e-5
    expected_v = np.column_stack([np.interp(log.state.t, state.t, state.velocity[:, k]) for k in range(3)])
    assert np.abs(log.state.velocity - expected_v).max() < 1e-5
    # Attitude: the same rotation as the flight's (interpolated between 50 Hz samples).
    at = np.searchsorted(state.t, log.state.t)
    angle = (Rotation.from_quat(log.state.quaternion_wxyz[:, [1, 2, 3, 0]]).inv()
             * Rotation.from_quat(state.quaternion_wxyz[at][:, [1, 2, 3, 0]])).magnitude()
    assert np.degrees(angle).max() < 1.5
    assert np.abs(log.state.body_rates - state.body_rates[at]).max() < 0.1
    assert 11.0 < np.nanmin(log.state.battery_v) < np.nanmax(log.state.battery_v) < 12.5
    sp = flight.setpoint
    k = np.searchsorted(sp.t, log.setpoint.t)
    assert len(log.setpoint) > 50 and np.abs(log.setpoint.position - sp.position[k]).max() < 1e-4
    assert np.abs(log.setpoint.yaw - sp.yaw[k]).max() < 1e-5
    c = np.searchsorted(flight.command.t, log.command.t)
    assert np.abs(log.command.roll - flight.command.roll[c]).max() < 1e-5
    assert np.abs(log.command.pitch - flight.command.pitch[c]).max() < 1e-5
    assert np.allclose(log.command.yaw_rate, 0.3) and np.allclose(log.command.thrust, 0.55)  # NED -0.3 rad/s: ENU +0.3
    assert list(log.mode.mode) == ["AUTO_LOITER", "OFFBOARD", "AUTO_LAND"]
    kinds = list(log.events.kind)
    assert kinds.count("failsafe") == 1 and kinds.count("px4") == 2 and "arming" in kinds
    assert "Failsafe activated" in list(log.events.text)
    assert log.events.level[list(log.events.text).index("Failsafe activated")] == 3  # foxglove WARNING
    assert log.vehicle["airframe"] == 10016 and log.vehicle["software"] == "abc123"


def test_the_review_of_a_ulog_alone_tracks_against_px4s_setpoints(flight, tmp_path):
    from flightops.review import review_logs

    path = px4_ulog_of(flight, tmp_path / "flight.ulg")
    result = review_logs([path], tmp_path / "out.rrd", report_dir=tmp_path / "report")
    m = result.metrics[0]
    truth = float(np.sqrt(np.mean(np.sum(flight.error ** 2, axis=1))))
    assert m["rms_error_m"] == pytest.approx(truth, rel=0.15)
    assert m["failsafes"]["count"] == 1
    assert "thrust_N" not in m.get("iadu", {})
    # battery_status at 5 Hz: the flight's 12.4 -> 11.2 V sag, from PX4's own topic
    assert m["battery_v"]["start"] == pytest.approx(12.4, abs=0.02) and m["battery_v"]["min"] == pytest.approx(11.2, abs=0.05)
    assert (tmp_path / "out.rrd").stat().st_size > 0
    assert json.loads((tmp_path / "report" / "metrics.json").read_text())["flights"][0]["samples"] == m["samples"]


def test_a_ulog_beside_the_ground_log_is_aligned_in_time_and_frame(flight, ground_log, tmp_path):
    ulog = read_ulog(px4_ulog_of(flight, tmp_path / "flight.ulg", setpoints=False))
    ground = read_log(ground_log)
    alignment = align(ulog, ground)
    # The log starts at PX4's boot (1 s of ULog header time): vehicle t = mission t + 37.123 s.
    assert alignment.shift_s == pytest.approx(BOOT_TO_MISSION_S, abs=0.005)
    assert np.allclose(alignment.offset_m, ANCHOR, atol=0.01)
    assert alignment.correlation > 0.99
    moved = aligned(ulog, ground, alignment)
    assert moved.plan == ground.plan and len(moved.setpoint) == len(ground.setpoint)  # the ground's setpoints
    k = np.searchsorted(ground.state.t, moved.state.t).clip(0, len(ground.state) - 1)
    assert np.abs(moved.state.position - ground.state.position[k]).max() < 0.05


def test_the_overlay_review_gives_both_flights_on_one_timeline(flight, ground_log, tmp_path):
    from flightops.review import review_logs

    path = px4_ulog_of(flight, tmp_path / "vehicle.ulg", setpoints=False)
    result = review_logs([ground_log, path], tmp_path / "both.rrd")
    ours, vehicle = result.metrics
    assert vehicle["aligned_to"]["shift_s"] == pytest.approx(BOOT_TO_MISSION_S, abs=0.005)
    assert vehicle["rms_error_m"] == pytest.approx(ours["rms_error_m"], rel=0.15)
    assert vehicle["targets"]["reached"] == ours["targets"]["reached"] > 0


def test_a_ulog_of_another_flight_is_refused(flight, ground_log, tmp_path):
    other = synthetic_flight(rate_hz=100.0, seed=7, duration=12.0)
    ulog = read_ulog(px4_ulog_of(other, tmp_path / "short.ulg", setpoints=False))
    reversed_state = ulog.state.__class__(t=ulog.state.t, position=ulog.state.position[::-1],
                                          velocity=-ulog.state.velocity[::-1] * [1, -1, 1],
                                          quaternion_wxyz=ulog.state.quaternion_wxyz, body_rates=ulog.state.body_rates,
                                          battery_v=ulog.state.battery_v, log_time_ns=ulog.state.log_time_ns)
    from dataclasses import replace

    with pytest.raises(InputError, match="the same flight"):
        align(replace(ulog, state=reversed_state), read_log(ground_log))


def test_bad_ulogs_get_one_clear_message(tmp_path):
    with pytest.raises(InputError, match="no such file"):
        read_ulog(tmp_path / "missing.ulg")
    text = tmp_path / "notes.ulg"
    text.write_text("not a log")
    with pytest.raises(InputError, match="ULog magic"):
        read_ulog(text)
    empty_topics = tmp_path / "nopos.ulg"
    write_ulog(empty_topics, start_us=0, topics={"vehicle_status": ([("uint64_t", "timestamp"),
                                                                      ("uint8_t", "nav_state")],
                                                                     [{"timestamp": 5, "nav_state": 14}])})
    with pytest.raises(InputError, match="vehicle_local_position"):
        read_ulog(empty_topics)


def test_the_cli_reviews_and_converts_a_ulog(flight, tmp_path):
    from flightops.cli import main

    path = px4_ulog_of(flight, tmp_path / "flight.ulg")
    assert main(["review", str(path), "-o", str(tmp_path / "flight.rrd")]) == 0
    out = tmp_path / "flight.mcap"
    assert main(["log", "convert", str(path), "-o", str(out)]) == 0
    converted, original = read_log(out), read_ulog(path)
    assert np.allclose(converted.state.position, original.state.position)
    assert np.array_equal(converted.state.log_time_ns, original.state.log_time_ns)
    assert list(converted.mode.mode) == list(original.mode.mode)
    assert list(converted.events.text) == list(original.events.text)
    assert converted.topics["/tf"] == len(original.state)
    # A bad input: exit 2 (input error), nothing written.
    bad = tmp_path / "bad.ulg"
    bad.write_bytes(b"ULog\x01\x12\x35\x01" + b"\x00" * 3)
    assert main(["log", "convert", str(bad), "-o", str(tmp_path / "bad.mcap")]) != 0
    assert not (tmp_path / "bad.mcap").exists() and not list(tmp_path.glob(".bad.mcap*"))


@pytest.mark.parametrize("clock_error, method", [(0.0, "vehicle clock"), (100.0, "velocity")])
def test_the_vehicle_clock_aligns_when_both_logs_have_it_and_it_agrees(flight, tmp_path, clock_error, method):
    """Our ground log with PX4's boot time per state (as the PX4 links log time_boot_ms): the shift
    comes from the stamps. Stamps of another boot (100 s off) disagree with the velocities, so the
    velocity search is used instead."""
    from dataclasses import replace

    from flightops.flightlog import write_flight

    stamps = flight.state.t + BOOT_TO_MISSION_S + 1.0 + clock_error  # the ULog starts 1 s after PX4's boot
    state = replace(flight.state, vehicle_stamp=stamps)
    ground_path = write_flight(tmp_path / "ground.mcap", mission={"name": "g"}, vehicle={}, controller={}, state=state,
                               setpoint=flight.setpoint, start_time_ns=1_700_000_000_000_000_000)
    ground = read_log(ground_path)
    assert np.allclose(ground.state.vehicle_stamp, stamps)
    ulog = read_ulog(px4_ulog_of(flight, tmp_path / "v.ulg", setpoints=False))
    alignment = align(ulog, ground)
    assert alignment.method == method
    assert alignment.shift_s == pytest.approx(BOOT_TO_MISSION_S, abs=0.005 if method == "velocity" else 1e-6)


def test_a_real_px4_sitl_flight_reviews_beside_our_ground_log(tmp_path):
    """PX4 SITL's own ULog of a flight and our ground log of it (``tests/data/README.md``): read,
    aligned on PX4's boot clock, and the vehicle's record matches what the ground received."""
    import gzip
    import shutil

    from flightops.review import review_logs

    data = Path(__file__).parent / "data"
    ulg = tmp_path / "px4_sitl_paper_sil.ulg"
    with gzip.open(data / "px4_sitl_paper_sil.ulg.gz", "rb") as source, open(ulg, "wb") as target:
        shutil.copyfileobj(source, target)
    vehicle, ground = read_ulog(ulg), read_log(data / "px4_sitl_paper_sil.mcap")
    assert vehicle.vehicle["autopilot"] == "PX4" and vehicle.recovery.complete
    # PX4's own view of the flight: our executor's OFFBOARD, then PX4's landing it confirmed
    assert list(vehicle.mode.mode)[:3] == ["AUTO_LOITER", "OFFBOARD", "AUTO_LAND"]
    texts = [x for k, x in zip(vehicle.events.kind, vehicle.events.text) if k != "px4"]
    assert texts.index("armed") < texts.index("in the air") < texts.index("mode: AUTO_LAND") < len(texts) - 1 - \
        texts[::-1].index("landed") < len(texts) - 1 - texts[::-1].index("disarmed")
    assert 9.0 < len(vehicle.state) / vehicle.duration < 11.0  # PX4's default 10 Hz
    alignment = align(vehicle, ground)
    assert alignment.method == "vehicle clock" and alignment.correlation > 0.999
    # the plan was anchored where PX4 booted: the plan frame is PX4's local frame moved to the start (-4, -4)
    assert np.allclose(alignment.offset_m, [-4.0, -4.0, 0.0], atol=0.05)
    # The velocity search, run on its own, finds the same shift.
    from flightops.flightlog.alignment import _shift_by_velocity

    by_velocity = _shift_by_velocity(vehicle.state.t, vehicle.state.velocity, ground.state.t, ground.state.velocity)
    assert by_velocity == pytest.approx(alignment.shift_s, abs=0.02)
    moved = aligned(vehicle, ground, alignment)
    k = np.clip(np.searchsorted(ground.state.t, moved.state.t), 0, len(ground.state) - 1)
    inside = (moved.state.t > ground.state.t[0] + 1) & (moved.state.t < ground.state.t[-1] - 1)
    assert np.percentile(np.linalg.norm(moved.state.position[inside] - ground.state.position[k[inside]], axis=1), 95) < 0.05
    ours, theirs = review_logs([data / "px4_sitl_paper_sil.mcap", ulg], tmp_path / "both.rrd").metrics
    assert theirs["targets"]["reached_indices"] == ours["targets"]["reached_indices"] and ours["targets"]["reached"] >= 3
    assert theirs["rms_error_m"] == pytest.approx(ours["rms_error_m"], abs=0.01)
    assert ours["state_delay"]["p99_ms"] < 50


def test_one_bad_attitude_sample_does_not_spoil_the_rest():
    """A zero quaternion in vehicle_attitude (a sensor reset) is left out, not carried as NaN."""
    from flightops.flightlog.ulog import _attitude_at

    rows = [[1, 0, 0, 0], [0, 0, 0, 0], [1, 0, 0, 0], [0.9, 0.1, 0, 0]]
    attitude = {"timestamp": np.array([0, 1e5, 2e5, 3e5]), **{f"q[{k}]": np.array([r[k] for r in rows], float)
                                                                for k in range(4)}}
    q = _attitude_at(np.array([0.0, 1e5, 2e5, 3e5]), attitude)
    assert np.isfinite(q).all() and np.allclose(np.linalg.norm(q, axis=1), 1.0)
