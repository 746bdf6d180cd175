"""The simulated Crazyflie against stock, unmodified cflib over real UDP on loopback.

Every test starts its own peer on a free port. The physics behind it is the point-mass TEST DOUBLE
(tests/point_mass_test_double.py): these tests are about the protocol, and the double makes the
expected response to a command exact.
"""

from __future__ import annotations

import math
import struct
import threading
import time

import cflib.crtp
import numpy as np
import pytest
from cflib.crazyflie import Crazyflie
from cflib.crazyflie.log import LogConfig
from cflib.crazyflie.mem import MemoryElement, Poly4D
from cflib.crazyflie.syncCrazyflie import SyncCrazyflie
from cflib.utils.encoding import compress_quaternion as cflib_compress
from cflib.utils.encoding import decompress_quaternion as cflib_decompress

from crazyflie_helpers import cflib_drivers, peer_fixture, recorder, start_peer, wait_until, wait_vehicle_time  # noqa: F401
from flightops.sim.crazyflie import FaultPlan, SimulatedCrazyflie
from flightops.sim.faults import BatterySag, Push, Window
from flightops.sim.crazyflie.generic_commander import decompress_quaternion
from flightops.sim.crazyflie.high_level_commander import PlannerState
from flightops.sim.crazyflie.setpoint import SetpointKind
from flightops.sim.crazyflie.supervisor import SupervisorState
from flightops.sim.crazyflie.thrust_map import ThrustMap
from flightops.sim.crazyflie.toc import Toc, TocEntry
from flightops.sim.crazyflie.variables import compress_quaternion

pytestmark = pytest.mark.timeout(120)

GRAVITY = 9.81


peer = peer_fixture(check_errors=True)


def _sync(peer: SimulatedCrazyflie) -> SyncCrazyflie:
    return SyncCrazyflie(peer.uri, cf=Crazyflie())


def test_sync_crazyflie_connects_downloads_tocs_and_reads_parameters(peer):
    with _sync(peer) as scf:
        scf.wait_for_params()
        cf = scf.cf
        assert cf.platform.get_protocol_version() == 12
        for name in ("stateEstimate.x", "stateEstimate.vz", "stateEstimate.qw", "stabilizer.thrust", "pm.vbat",
                     "supervisor.info", "gyro.z", "kalman.varPX"):
            assert cf.log.toc.get_element_by_complete_name(name) is not None, name
        assert cf.log.toc.get_element_by_complete_name("supervisor.info").ctype == "uint16_t"
        assert cf.param.get_value("stabilizer.controller") == "1"
        assert float(cf.param.get_value("hlCommander.vtoff")) == pytest.approx(0.5)
        assert cf.param.toc.get_element_by_complete_name("quadSysId.pwmToThrustA").access == 1  # read-only
        memories = cf.mem.get_mems(MemoryElement.TYPE_TRAJ)
        assert len(memories) == 1 and memories[0].size == 4096
        assert cf.supervisor.read_bitfield() & 0b110 == 0b110  # armed and auto-armed


def test_toc_crc_follows_the_content():
    a = Toc([TocEntry(0, "pm", "vbat", 7), TocEntry(1, "pm", "state", 4)])
    same = Toc([TocEntry(0, "pm", "vbat", 7), TocEntry(1, "pm", "state", 4)])
    renamed = Toc([TocEntry(0, "pm", "vbat", 7), TocEntry(1, "pm", "stat", 4)])
    retyped = Toc([TocEntry(0, "pm", "vbat", 8), TocEntry(1, "pm", "state", 4)])
    assert a.crc == same.crc
    assert len({a.crc, renamed.crc, retyped.crc}) == 3


def test_parameter_write_reaches_the_vehicle(peer):
    with _sync(peer) as scf:
        scf.wait_for_params()
        updated = threading.Event()
        scf.cf.param.add_update_callback(group="hlCommander", name="vland", cb=lambda name, value: updated.set())
        scf.cf.param.set_value("hlCommander.vland", 0.25)
        assert updated.wait(5.0)
        assert float(scf.cf.param.get_value("hlCommander.vland")) == pytest.approx(0.25)
    assert peer.high_level.default_landing_velocity == pytest.approx(0.25)


def test_callback_api_streams_two_log_blocks_at_100_hz(peer):
    cf = Crazyflie()
    connected = threading.Event()
    cf.connected.add_callback(lambda uri: connected.set())
    cf.open_link(peer.uri)
    try:
        assert connected.wait(10.0)
        stamps = {"a": [], "b": []}
        blocks = []
        for key, names in (("a", ("stateEstimate.x", "stateEstimate.y", "stateEstimate.z", "supervisor.info")),
                           ("b", ("stateEstimate.qw", "stateEstimate.qz", "pm.vbat"))):
            config = LogConfig(key, 10)
            for name in names:
                config.add_variable(name)
            cf.log.add_config(config)
            config.data_received_cb.add_callback(lambda ts, data, conf, key=key: stamps[key].append((ts, data)))
            config.start()
            blocks.append(config)
        assert wait_until(lambda: len(stamps["a"]) >= 150 and len(stamps["b"]) >= 150, 30.0)
        for key in ("a", "b"):
            ts = np.array([t for t, _ in stamps[key][:150]])
            steps = np.diff(ts)
            assert np.median(steps) == 10  # ms, the vehicle's clock
            assert np.all(steps > 0)
            # nothing missing: as many samples as 10 ms periods elapsed on the vehicle
            assert len(ts) - 1 == pytest.approx((ts[-1] - ts[0]) / 10.0, abs=2)
        data = stamps["b"][-1][1]
        assert data["stateEstimate.qw"] == pytest.approx(1.0)
        assert data["pm.vbat"] == pytest.approx(4.0)
    finally:
        cf.close_link()


def _connect_and_send(peer, sends):
    with _sync(peer) as scf:
        for send in sends:
            send(scf.cf)
            time.sleep(0.02)
        time.sleep(0.1)


def test_legacy_setpoint_decoding_pitch_sign_units_and_thrust(peer, recorder):
    thrust_map = ThrustMap()
    _connect_and_send(peer, [lambda cf: cf.commander.send_setpoint(0, 0, 0, 0),
                             lambda cf: cf.commander.send_setpoint(5.0, 3.0, -20.0, 40000),
                             lambda cf: cf.commander.send_setpoint(0.0, 0.0, 0.0, 65000),
                             lambda cf: cf.commander.send_setpoint(0.0, 0.0, 0.0, 500)])
    rpyt = [s for s in recorder.setpoints() if s.source == "rpyt"]
    assert rpyt[0].thrust_command == 0
    sp = rpyt[1]
    assert sp.kind == SetpointKind.ATTITUDE
    assert sp.roll == pytest.approx(math.radians(5.0))
    assert sp.pitch == pytest.approx(math.radians(3.0), rel=1e-6)  # cflib's pitch argument, right-handed
    assert sp.yaw_rate == pytest.approx(math.radians(20.0), rel=1e-6)  # inverted, as crtp_commander_rpyt.c does
    assert sp.thrust_command == 40000
    assert rpyt[2].thrust_command == 60000  # the firmware's cap
    assert rpyt[3].thrust_command == 0  # below the firmware's floor
    attitude = [c for c in peer.double.commands if c[0] == "attitude"]
    assert any(c[3] == pytest.approx(thrust_map.newtons(40000)) and c[2] == pytest.approx(math.radians(3.0))
               for c in attitude)


def test_thrust_lock_needs_a_zero_thrust_setpoint_first(peer, recorder):
    _connect_and_send(peer, [lambda cf: cf.commander.send_setpoint(0, 0, 0, 40000),
                             lambda cf: cf.commander.send_setpoint(0, 0, 0, 0),
                             lambda cf: cf.commander.send_setpoint(0, 0, 0, 40000)])
    rpyt = [s.thrust_command for s in recorder.setpoints() if s.source == "rpyt"]
    assert rpyt[:3] == [0, 0, 40000]


def test_positive_pitch_accelerates_along_plus_x(peer):
    hover = peer.double.mass * GRAVITY
    with _sync(peer) as scf:
        cf = scf.cf
        cf.commander.send_setpoint(0, 0, 0, 0)
        pwm = int(round(ThrustMap().pwm(1.2 * hover / math.cos(math.radians(10)))))  # climbing: off the ground
        start = peer.snapshot().time
        while peer.snapshot().time < start + 0.5:
            cf.commander.send_setpoint(0.0, 10.0, 0.0, pwm)
            time.sleep(0.01)
        snap = peer.snapshot()
        logged_pitch = peer.log.variable("stateEstimate.pitch").read()
    assert snap.velocity[0] > 0.5  # about g tan(10 deg) * 0.5 s = 0.86 m/s
    assert abs(snap.velocity[1]) < 0.01 * snap.velocity[0]  # the estimate's: its accelerometer is noisy
    # the logged attitude keeps the firmware's legacy inverted pitch: -10 deg while nose-down
    assert logged_pitch == pytest.approx(-10.0, abs=0.05)


def test_generic_commander_position_velocity_full_state_stop_and_notify(peer, recorder):
    yaw = math.radians(30.0)
    quaternion = [0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2)]
    with _sync(peer) as scf:
        commander = scf.cf.commander
        commander.send_position_setpoint(0.5, -0.25, 1.0, 45.0)
        commander.send_velocity_world_setpoint(0.1, 0.2, -0.3, 15.0)
        commander.send_full_state_setpoint([0.123, -0.456, 0.789], [0.1, 0.2, 0.3], [-0.5, 0.0, 0.25],
                                           quaternion, 0, 0, 0)
        commander.send_stop_setpoint()
        assert wait_until(lambda: len(recorder.setpoints()) >= 4, 5.0)
        assert peer.arbiter.priority == 3  # a streamed setpoint outranks the high-level commander
        commander.send_notify_setpoint_stop(0)
        assert wait_until(lambda: peer.arbiter.priority < 3, 5.0)  # relaxed: the high-level commander may act
    generic = [s for s in recorder.setpoints() if s.source.startswith("generic")]
    position, velocity, full, stop = generic[:4]
    assert position.kind == SetpointKind.POSITION
    np.testing.assert_allclose(position.position, [0.5, -0.25, 1.0])
    assert position.yaw == pytest.approx(math.radians(45.0))
    assert velocity.kind == SetpointKind.VELOCITY
    np.testing.assert_allclose(velocity.velocity, [0.1, 0.2, -0.3], rtol=1e-6)
    assert velocity.yaw_rate == pytest.approx(math.radians(15.0))
    assert full.kind == SetpointKind.POSITION
    np.testing.assert_allclose(full.position, [0.123, -0.456, 0.789], atol=1e-3)
    np.testing.assert_allclose(full.velocity, [0.1, 0.2, 0.3], atol=1e-3)
    np.testing.assert_allclose(full.acceleration, [-0.5, 0.0, 0.25], atol=1e-3)
    assert full.yaw == pytest.approx(yaw, abs=2e-3)  # 9-bit quaternion components
    assert stop.kind == SetpointKind.STOP


def test_quaternion_compression_matches_cflib():
    rng = np.random.default_rng(7)
    for _ in range(300):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        packed = cflib_compress(q)
        assert compress_quaternion(*q) == packed
        ours = decompress_quaternion(packed)
        theirs = cflib_decompress(packed)
        np.testing.assert_allclose(ours, theirs, atol=1e-12)
        assert abs(abs(np.dot(ours, q)) - 1.0) < 1e-4  # the same rotation, to the 9-bit precision


def _line_pieces():
    """Two poly4d pieces: from (0, 0, 0.5) along +x at 0.5 m/s for 1 s, then along +y for 1 s."""
    first = np.zeros((4, 8))
    first[:, 0] = [0.0, 0.0, 0.5, 0.0]
    first[0, 1] = 0.5
    second = np.zeros((4, 8))
    second[:, 0] = [0.5, 0.0, 0.5, 0.0]
    second[1, 1] = 0.5
    second[3, 2] = 0.1  # a slow yaw, to check the yaw polynomial too
    return [(first, 1.0), (second, 1.0)]


def test_trajectory_upload_round_trips_and_plays(peer):
    pieces = _line_pieces()
    with _sync(peer) as scf:
        cf = scf.cf
        memory = cf.mem.get_mems(MemoryElement.TYPE_TRAJ)[0]
        memory.trajectory = [Poly4D(duration, *(Poly4D.Poly(list(row)) for row in coefficients))
                             for coefficients, duration in pieces]
        assert memory.write_data_sync()
        read = {}
        done = threading.Event()

        def on_read(mem, addr, data):
            read["data"] = bytes(data)
            done.set()

        cf.mem.mem_read_cb.add_callback(on_read)
        cf.mem.read(memory, 0, 2 * 132)
        assert done.wait(10.0)
        expected = b"".join(struct.pack("<33f", *coefficients.reshape(32), duration)
                            for coefficients, duration in pieces)
        assert read["data"] == expected
        assert bytes(peer.memory.trajectory_memory[:264]) == expected
        hlc = cf.high_level_commander
        hlc.define_trajectory(1, 0, 2)
        hlc.takeoff(0.5, 1.0)
        assert wait_until(lambda: abs(peer.snapshot().position[2] - 0.5) < 0.05, 20.0)
        wait_vehicle_time(peer, 0.5)
        hlc.start_trajectory(1, 1.0, relative_position=False)
        assert wait_until(lambda: peer.high_level.trajectory is not None
                          and len(peer.high_level.trajectory.pieces) == 2, 5.0)
        t_begin = peer.high_level.trajectory.t_begin
        samples = []
        while True:
            snap = peer.snapshot()
            if snap.time > t_begin + 2.3:
                break
            if snap.setpoint.source == "high-level" and snap.time > t_begin:
                samples.append((snap.time - peer._dt - t_begin, snap.setpoint.position.copy(), snap.setpoint.yaw))
            time.sleep(0.02)
        wait_vehicle_time(peer, 0.6)  # the end point is held, at rest
        held = peer.snapshot()
    np.testing.assert_allclose(held.setpoint.position, [0.5, 0.5, 0.5], atol=1e-6)
    np.testing.assert_allclose(held.setpoint.velocity, [0.0, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(held.position, [0.5, 0.5, 0.5], atol=0.1)  # the test double got there
    assert len(samples) > 20
    for local, position, yaw in samples:
        # independent evaluation of the uploaded polynomials (numpy, ascending coefficients)
        if local <= 1.0:
            coefficients, t = pieces[0][0], local
        elif local <= 2.0:
            coefficients, t = pieces[1][0], local - 1.0
        else:
            coefficients, t = pieces[1][0], 1.0
        want = [np.polynomial.polynomial.polyval(t, coefficients[i]) for i in range(4)]
        np.testing.assert_allclose(position, want[:3], atol=1e-5)
        assert yaw == pytest.approx(want[3], abs=1e-5)


def test_watchdog_levels_then_stops_the_motors(peer):
    thrust = int(round(ThrustMap().pwm(peer.double.mass * GRAVITY)))
    with _sync(peer) as scf:
        cf = scf.cf
        cf.commander.send_setpoint(0, 0, 0, 0)
        start = peer.snapshot().time
        while peer.snapshot().time < start + 0.3:
            cf.commander.send_setpoint(10.0, 0.0, 0.0, thrust)
            time.sleep(0.01)
        assert peer.snapshot().supervisor_state == SupervisorState.FLYING
        assert peer.double.roll == pytest.approx(math.radians(10.0))
        assert wait_until(lambda: peer.snapshot().supervisor_state == SupervisorState.WARNING_LEVEL_OUT, 10.0)
        levelled = peer.snapshot()
        assert levelled.setpoint.kind == SetpointKind.LEVEL and levelled.motors_running
        assert wait_until(lambda: peer.double.roll == 0.0, 2.0)
        assert peer.double.thrust == pytest.approx(ThrustMap().newtons(thrust))  # height kept: same thrust
        assert wait_until(lambda: peer.snapshot().supervisor_state == SupervisorState.LOCKED, 10.0)
        stopped = peer.snapshot()
        assert not stopped.motors_running and peer.double.mode == "off"
        ages = [t for t, state in peer.supervisor.transitions if state == SupervisorState.WARNING_LEVEL_OUT]
        locks = [t for t, state in peer.supervisor.transitions if state == SupervisorState.EXCEPTION_FREE_FALL]
        assert ages and locks
        assert locks[0] - ages[0] == pytest.approx(1.5, abs=0.05)  # 0.5 s level-out, 2 s motors off


def test_watchdog_stays_quiet_while_the_high_level_commander_flies(peer):
    with _sync(peer) as scf:
        scf.cf.high_level_commander.takeoff(0.6, 1.0)
        wait_vehicle_time(peer, 2.5)
        snap = peer.snapshot()
        assert snap.supervisor_state == SupervisorState.FLYING
        assert snap.planner_state == PlannerState.FLYING
        assert snap.position[2] == pytest.approx(0.6, abs=0.05)
        scf.cf.high_level_commander.land(0.0, 1.0)
        assert wait_until(lambda: peer.snapshot().planner_state == PlannerState.IDLE, 10.0)
        assert wait_until(lambda: not peer.snapshot().motors_running, 5.0)
        assert peer.snapshot().position[2] == pytest.approx(0.0, abs=0.02)


def test_arming_request_and_emergency_stop():
    peer, _ = start_peer(auto_arming=False)
    try:
        with _sync(peer) as scf:
            supervisor = scf.cf.supervisor
            assert wait_until(lambda: supervisor.can_be_armed, 5.0)
            assert not supervisor.is_armed
            supervisor.send_arming_request(True)
            assert wait_until(lambda: supervisor.is_armed, 5.0)
            supervisor.send_emergency_stop()
            assert wait_until(lambda: supervisor.is_locked, 5.0)
            assert not supervisor.is_armed
            supervisor.send_arming_request(True)
            time.sleep(0.2)
            assert not supervisor.is_armed  # locked until a reboot
    finally:
        peer.stop()


def test_cflib_scan_finds_the_simulated_crazyflie():
    for port in range(19850, 19860):
        try:
            peer, _ = start_peer(port=port)
            break
        except OSError:
            continue
    else:
        pytest.skip("every port cflib scans (19850-19859) is taken")
    try:
        found = [uri for uri, _ in cflib.crtp.scan_interfaces() if uri.startswith("udp://")]
        assert f"udp://127.0.0.1:{port}" in found
    finally:
        peer.stop()


def _downlink_loss(stamps: list[int], period_ms: int = 10) -> float:
    steps = np.round(np.diff(np.array(stamps)) / period_ms).astype(int)
    steps = steps[steps >= 1]
    return float((steps - 1).sum() / steps.sum())


def _x_log_stamps(scf: SyncCrazyflie) -> list[int]:
    """Start a 100 Hz log block of stateEstimate.x: the vehicle timestamps (ms) of its packets, as they arrive."""
    config = LogConfig("x", 10)
    config.add_variable("stateEstimate.x")
    stamps: list[int] = []
    scf.cf.log.add_config(config)
    config.data_received_cb.add_callback(lambda ts, data, conf: stamps.append(ts))
    config.start()
    assert wait_until(lambda: len(stamps) > 5, 10.0)
    return stamps


def test_fault_loss_rate_is_what_was_asked():
    peer, _ = start_peer()
    try:
        with _sync(peer) as scf:
            stamps = _x_log_stamps(scf)
            peer.set_faults(FaultPlan(loss=0.25, seed=11))
            before = len(stamps)
            wait_vehicle_time(peer, 3.0)
            measured = _downlink_loss(stamps[before:])
            counters = peer.link_counters()
        assert measured == pytest.approx(0.25, abs=0.08)
        assert counters.dropped_out / (counters.sent + counters.dropped_out) == pytest.approx(0.25, abs=0.06)
    finally:
        peer.stop()


def test_fault_cut_is_a_cut_and_the_stream_resumes():
    peer, _ = start_peer()
    try:
        with _sync(peer) as scf:
            arrivals = _x_log_stamps(scf)
            received_before = peer.link_counters().received
            peer.set_faults(FaultPlan(cuts=(Window(0.2, 1.0),)))
            time.sleep(0.5)
            during = peer.link_counters()
            time.sleep(0.3)
            assert peer.link_counters().received == during.received  # nothing got through mid-cut
            assert during.dropped_in > 0  # cflib kept pinging into the cut
            count = len(arrivals)
            assert wait_until(lambda: len(arrivals) > count + 20, 10.0)  # it resumes
            gaps = np.diff(np.array(arrivals))
        assert received_before > 0
        assert gaps.max() == pytest.approx(1000, abs=60)  # one gap of the cut's length, vehicle ms
        assert np.sum(gaps > 100) == 1
    finally:
        peer.stop()


def test_fault_battery_sag_and_disturbance_reach_the_vehicle():
    peer, double = start_peer(faults=FaultPlan(sags=(BatterySag(0.9, start=0.1),),
                                               pushes=(Push((0.01, -0.02, 0.0), start=0.1, duration=60.0),)))
    try:
        wait_vehicle_time(peer, 0.3)
        assert peer.snapshot().battery_voltage == pytest.approx(3.1, abs=1e-6)
        assert peer.log.variable("pm.state").read() == 3  # low power
        np.testing.assert_allclose(double.disturbance, [0.01, -0.02, 0.0])
    finally:
        peer.stop()


def test_the_point_mass_double_keeps_the_physics_core_s_methods():
    """The peer is written against SimulatedQuadrotor and flown on the double here: same methods, same state."""
    import inspect

    from flightops.sim.quadrotor import SimulatedQuadrotor, VehicleState
    from point_mass_test_double import PointMassTestDouble

    for name in ("command_attitude", "command_position", "command_motors_off", "set_disturbance", "set_battery_sag",
                 "advance", "measure"):
        real = list(inspect.signature(getattr(SimulatedQuadrotor, name)).parameters)
        assert list(inspect.signature(getattr(PointMassTestDouble, name)).parameters) == real, name
    assert isinstance(PointMassTestDouble().state, VehicleState)


def test_the_real_physics_core_takes_off_hovers_and_lands():
    """The same, with the simulator's SimulatedQuadrotor (crazyflie21) instead of the test double."""
    peer = SimulatedCrazyflie(port=0, seed=3).start()
    try:
        with _sync(peer) as scf:
            hlc = scf.cf.high_level_commander
            scf.cf.commander.send_setpoint(0, 0, 0, 0)  # open the thrust lock on the ground, for later
            scf.cf.commander.send_notify_setpoint_stop(0)
            hlc.takeoff(0.5, 1.5)
            wait_vehicle_time(peer, 3.0)
            hover = peer.snapshot()
            assert hover.supervisor_state == SupervisorState.FLYING
            np.testing.assert_allclose(hover.position, [0.0, 0.0, 0.5], atol=0.03)
            logged_z = peer.log.variable("stateEstimate.z").read()
            assert logged_z == pytest.approx(0.5, abs=0.03)
            assert 30000 < peer.log.variable("stabilizer.thrust").read() < 45000  # near hover on a Crazyflie 2.1
            # cflib's pitch sign against the simulator's own 6-DOF model: +pitch accelerates along +x
            weight = 0.029 * 9.81
            pwm = int(round(ThrustMap().pwm(weight / math.cos(math.radians(8.0)))))
            start = peer.snapshot().time
            while peer.snapshot().time < start + 0.6:
                scf.cf.commander.send_setpoint(0.0, 8.0, 0.0, pwm)
                time.sleep(0.01)
            pushed = peer.snapshot()
            assert pushed.velocity[0] > 0.3 and abs(pushed.velocity[1]) < 0.1
            assert abs(pushed.position[2] - 0.5) < 0.1
            scf.cf.commander.send_notify_setpoint_stop(0)
            hlc.land(0.0, 1.5)
            assert wait_until(lambda: peer.snapshot().planner_state == PlannerState.IDLE, 20.0)
            assert wait_until(lambda: peer.physics.state.landed, 10.0)
            assert not peer.physics.state.crashed
    finally:
        peer.stop()
    assert peer.errors() == []


def test_command_line_serves_until_sigterm_and_refuses_bad_options(tmp_path):
    import json
    import os
    import signal
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    env = dict(os.environ, PYTHONPATH=str(root))
    for bad in (["--cut", "3"], ["--loss", "2"], ["--disturbance", "1,2@x"], ["--port", "70000"]):
        done = subprocess.run([sys.executable, "-m", "flightops.sim.crazyflie", *bad], cwd=root, env=env,
                              capture_output=True, text=True, timeout=60)
        assert done.returncode == 2, (bad, done.stderr)
        assert "expected" in done.stderr and "Traceback" not in done.stderr
    process = subprocess.Popen([sys.executable, "-m", "flightops", "sim", "crazyflie", "--port", "0", "--json"],
                               cwd=root, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        line = process.stderr.readline()
        assert "udp://127.0.0.1:" in line, line
        uri = line.split()[3]
        with SyncCrazyflie(uri, cf=Crazyflie()) as scf:
            scf.wait_for_params()
            assert scf.cf.param.get_value("stabilizer.estimator") == "2"
        process.send_signal(signal.SIGTERM)
        out, err = process.communicate(timeout=30)
    finally:
        if process.poll() is None:
            process.kill()
    assert process.returncode == 0, err
    summary = json.loads(out)
    assert summary["uri"] == uri and summary["datagrams_received"] > 50 and summary["errors"] == []
