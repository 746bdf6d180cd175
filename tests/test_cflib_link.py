"""The cflib link adapter, end to end: stock cflib over real UDP to the simulated Crazyflie.

The vehicle behind the peer is the point-mass TEST DOUBLE; what is checked is the adapter: its
connect timeout, the units and signs it puts on the wire, the state it reports, and its failures.
"""

from __future__ import annotations

import math
import socket
import struct
import threading
import time

import numpy as np
import pytest

from crazyflie_helpers import cflib_drivers, peer_fixture, recorder, start_peer, wait_until, wait_vehicle_time  # noqa: F401
from flightops.errors import FlightopsError, InputError
from flightops.fly.link import (AttitudeSetpoint, FullStateSetpoint, LinkError, TrajectoryPiece, VehicleLink)
from flightops.fly.links import open_link, parse_link_spec
from flightops.fly.links.cflib_link import CflibLink
from flightops.sim.crazyflie import FaultPlan
from flightops.sim.crazyflie.high_level_commander import PlannerState
from flightops.sim.crazyflie.setpoint import SetpointKind
from flightops.sim.crazyflie.supervisor import SupervisorState
from flightops.sim.crazyflie.thrust_map import ThrustMap

pytestmark = pytest.mark.timeout(120)

CFLIB_THREADS = ("UdpReceiveThread", "IncomingPacketHandlerThread", "ParamUpdaterThread", "ping_thread",
                 "cflib-open-link", "cflib-cleanup")


peer = peer_fixture(check_errors=False)


@pytest.fixture
def link(peer):
    link = open_link(f"crazyflie:{peer.uri}", "crazyflie21")
    link.connect(10.0)
    yield link
    link.close()


def _cflib_threads() -> list[str]:
    return [t.name for t in threading.enumerate() if t.name in CFLIB_THREADS and t.is_alive()]


# --- open_link ---------------------------------------------------------------------------------------
def test_open_link_parses_specs_and_refuses_bad_ones():
    assert parse_link_spec("crazyflie:radio://0/80/2M/E7E7E7E7E7") == ("crazyflie", "radio://0/80/2M/E7E7E7E7E7")
    assert parse_link_spec("sim") == ("sim", "")
    link = open_link("crazyflie:udp://127.0.0.1:19850")
    assert isinstance(link, VehicleLink) and isinstance(link, CflibLink)
    assert link.name == "crazyflie:udp://127.0.0.1:19850"
    for bad in ("", "telepathy:now", "crazyflie:", "crazyflie:radio://0/200/2M", "crazyflie:udp://host",
                "crazyflie:udp://127.0.0.1:70000", "crazyflie:serial://x"):
        with pytest.raises(InputError) as error:
            open_link(bad)
        assert str(error.value).startswith("--link")
    with pytest.raises(InputError, match="--uplink"):
        open_link("crazyflie:usb://x", source="--uplink")


def test_open_link_names_a_link_missing_from_the_installation():
    try:
        import flightops.fly.links.sim_link  # noqa: F401
    except ModuleNotFoundError:
        with pytest.raises(FlightopsError, match="'sim' link is not available"):
            open_link("sim")
    else:
        assert isinstance(open_link("sim"), VehicleLink)


# --- connect -----------------------------------------------------------------------------------------
def test_connect_to_a_port_where_nothing_answers_fails_within_the_timeout():
    silent = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    silent.bind(("127.0.0.1", 0))  # bound, so no ICMP "unreachable": cflib alone would wait forever
    try:
        link = open_link(f"crazyflie:udp://127.0.0.1:{silent.getsockname()[1]}")
        started = time.monotonic()
        with pytest.raises(LinkError, match="nothing answered") as error:
            link.connect(1.5)
        elapsed = time.monotonic() - started
        assert elapsed < 1.5 + 2.0  # bounded: the timeout plus scheduling slack, not forever
        assert "timeout" in str(error.value)
        link.close()
        assert wait_until(lambda: not _cflib_threads(), 10.0), _cflib_threads()
    finally:
        silent.close()


def test_connect_to_a_closed_port_fails_with_cflibs_reason():
    probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    probe.bind(("127.0.0.1", 0))
    port = probe.getsockname()[1]
    probe.close()  # now nothing listens: the kernel answers "port unreachable"
    link = open_link(f"crazyflie:udp://127.0.0.1:{port}")
    with pytest.raises(LinkError, match="crazyflie:udp"):
        link.connect(3.0)
    link.close()


def test_connect_to_a_peer_that_stops_answering_mid_connect_fails_within_the_timeout(tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))  # an empty TOC cache: the peer dies mid-download
    peer, _ = start_peer(faults=FaultPlan(silent_after=40))
    try:
        link = open_link(f"crazyflie:{peer.uri}")
        started = time.monotonic()
        with pytest.raises(LinkError, match="packets received") as error:
            link.connect(1.5)
        assert time.monotonic() - started < 1.5 + 2.0
        assert "TOC" in str(error.value) or "parameter" in str(error.value)
        link.close()
        assert wait_until(lambda: not _cflib_threads(), 10.0), _cflib_threads()
    finally:
        peer.stop()


def test_connect_streams_state_at_100_hz_with_vehicle_timestamps(link, peer):
    states = []
    while len(states) < 60:
        state = link.latest_state()
        if state is not None and (not states or state.vehicle_time != states[-1].vehicle_time):
            states.append(state)
        time.sleep(0.002)
    stamps = np.array([s.vehicle_time for s in states])
    steps = np.diff(stamps)
    assert np.median(steps) == pytest.approx(0.010, abs=1e-9)
    assert all(s.received <= time.monotonic() for s in states)
    state = states[-1]
    np.testing.assert_allclose(state.quaternion, [1, 0, 0, 0], atol=1e-6)
    assert state.battery_voltage == pytest.approx(4.0, abs=0.01)  # FP16
    assert state.armed and state.landed and "armed" in state.mode
    assert link.stats().loss == 0.0
    assert wait_until(lambda: link.stats().extra["echoes"] > 0, 5.0)  # cflib's pings, echoed
    assert 0.0 < link.stats().latency_s < 0.5
    # connecting again while the link is fresh is a no-op
    link.connect(5.0)
    assert link.latest_state() is not None


# --- commands ----------------------------------------------------------------------------------------
def test_a_second_connect_reads_the_tocs_from_the_cache(peer, tmp_path, monkeypatch):
    """cflib's TOC cache, keyed by CRC: the first connect downloads every TOC item, the next one none."""
    from flightops.fly.links.cflib_link import default_toc_cache

    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    assert default_toc_cache() == str(tmp_path / "flightops" / "cflib-toc")
    served = []
    for _ in range(2):
        before = peer.log.toc.items_served + peer.param.toc.items_served
        link = open_link(f"crazyflie:{peer.uri}", "crazyflie21")
        try:
            link.connect(10.0)
            assert wait_until(lambda: link.latest_state() is not None)
        finally:
            link.close()
        served.append(peer.log.toc.items_served + peer.param.toc.items_served - before)
    assert served[0] == len(peer.log.toc) + len(peer.param.toc)
    assert served[1] == 0
    assert len(list((tmp_path / "flightops" / "cflib-toc").iterdir())) == 2  # the log and the param TOC


def test_send_attitude_units_pitch_sign_and_thrust(link, peer, recorder):
    link.arm(5.0)
    thrust_map = ThrustMap()
    link.send_attitude(AttitudeSetpoint(roll=0.1, pitch=-0.05, yaw=0.0, yaw_rate=0.2, thrust=0.3))
    assert wait_until(lambda: any(s.source == "rpyt" and s.thrust_command > 0 for s in recorder.setpoints()), 5.0)
    decoded = [s for s in recorder.setpoints() if s.source == "rpyt" and s.thrust_command > 0][-1]
    assert decoded.roll == pytest.approx(0.1, rel=1e-6)
    assert decoded.pitch == pytest.approx(-0.05, rel=1e-6)  # same sign on the vehicle: right-handed pitch
    assert decoded.yaw_rate == pytest.approx(0.2, rel=1e-6)
    assert thrust_map.newtons(decoded.thrust_command) == pytest.approx(0.3, abs=2e-5)
    assert decoded.thrust_command == round(thrust_map.pwm(0.3))
    # a thrust beyond what the firmware takes is clamped, and counted
    link.send_attitude(AttitudeSetpoint(0.0, 0.0, 0.0, 0.0, 5.0))
    assert wait_until(lambda: recorder.setpoints()[-1].thrust_command == 60000, 5.0)
    assert link.stats().extra["thrust_clamps"] == 1
    with pytest.raises(LinkError, match="non-finite"):
        link.send_attitude(AttitudeSetpoint(math.nan, 0.0, 0.0, 0.0, 0.3))


def test_streamed_attitude_flies_the_vehicle_the_right_way(link, peer):
    link.arm(5.0)
    weight = peer.double.mass * 9.81
    start = peer.snapshot().time
    while peer.snapshot().time < start + 0.5:
        link.send_attitude(AttitudeSetpoint(roll=0.0, pitch=0.15, yaw=0.0, yaw_rate=0.0,
                                            thrust=1.3 * weight / math.cos(0.15)))
        time.sleep(0.01)
    assert wait_until(lambda: link.latest_state().velocity[0] > 0.3, 5.0)  # +x, as body FLU pitch says
    assert link.stats().command_rate_hz > 0


def test_send_full_state_reaches_the_position_controller(link, recorder):
    link.send_full_state(FullStateSetpoint(position=np.array([0.25, -0.5, 1.2]), velocity=np.array([0.1, 0.0, -0.2]),
                                           acceleration=np.array([0.0, 0.3, 0.0]), yaw=0.7))
    assert wait_until(lambda: any(s.source == "generic-full-state" for s in recorder.setpoints()), 5.0)
    decoded = [s for s in recorder.setpoints() if s.source == "generic-full-state"][-1]
    assert decoded.kind == SetpointKind.POSITION
    np.testing.assert_allclose(decoded.position, [0.25, -0.5, 1.2], atol=1e-3)
    np.testing.assert_allclose(decoded.velocity, [0.1, 0.0, -0.2], atol=1e-3)
    np.testing.assert_allclose(decoded.acceleration, [0.0, 0.3, 0.0], atol=1e-3)
    assert decoded.yaw == pytest.approx(0.7, abs=3e-3)
    with pytest.raises(LinkError, match="32.767"):
        link.send_full_state(FullStateSetpoint(np.array([40.0, 0, 0]), np.zeros(3), np.zeros(3)))


def test_takeoff_and_land_through_the_high_level_commander(link, peer):
    link.arm(5.0)
    link.send_attitude(AttitudeSetpoint(0, 0, 0, 0, 0.0))  # a stream first: take-off must hand over from it
    link.takeoff(0.4, 1.0)
    assert wait_until(lambda: abs(link.latest_state().position[2] - 0.4) < 0.03, 20.0)
    assert peer.snapshot().planner_state == PlannerState.FLYING
    assert not link.latest_state().landed
    link.land(1.0)
    assert wait_until(lambda: peer.snapshot().planner_state == PlannerState.IDLE, 20.0)  # landed: motors off
    assert wait_until(lambda: link.latest_state().position[2] < 0.01, 5.0)
    assert not peer.snapshot().motors_running


def _pieces(count: int) -> list[TrajectoryPiece]:
    pieces = []
    for index in range(count):
        coefficients = np.zeros((4, 8))
        coefficients[:, 0] = [0.1 * index, 0.0, 0.5, 0.0]
        coefficients[0, 1] = 0.1
        pieces.append(TrajectoryPiece(duration=1.0, coefficients=coefficients))
    return pieces


def test_upload_trajectory_refuses_what_does_not_fit(link):
    assert link.trajectory_capacity() == 31
    with pytest.raises(LinkError, match="32 poly4d pieces.*holds 31"):
        link.upload_trajectory(_pieces(32), timeout=5.0)
    with pytest.raises(LinkError, match="shape"):
        link.upload_trajectory([TrajectoryPiece(1.0, np.zeros((3, 8)))], timeout=5.0)
    with pytest.raises(LinkError, match="no trajectory uploaded"):
        link.start_trajectory()


def test_upload_and_start_a_full_trajectory_memory(link, peer):
    pieces = _pieces(31)
    link.upload_trajectory(pieces, timeout=20.0)
    memory = bytes(peer.memory.trajectory_memory)
    expected = b"".join(struct.pack("<33f", *p.coefficients.reshape(32), p.duration) for p in pieces)
    assert memory[:len(expected)] == expected
    assert wait_until(lambda: peer.high_level.definitions.get(1) == (1, 0, 0, 31), 5.0)
    link.arm(5.0)
    link.takeoff(0.5, 1.0)
    assert wait_until(lambda: abs(link.latest_state().position[2] - 0.5) < 0.05, 20.0)
    link.start_trajectory()
    assert wait_until(lambda: peer.high_level.trajectory is not None
                      and len(peer.high_level.trajectory.pieces) == 31, 5.0)
    wait_vehicle_time(peer, 1.5)
    assert peer.snapshot().setpoint.source == "high-level"
    assert link.latest_state().velocity[0] == pytest.approx(0.1, abs=0.05)


def test_arm_through_the_supervisor_and_refuse_when_locked():
    peer, _ = start_peer(auto_arming=False)
    link = open_link(f"crazyflie:{peer.uri}")
    try:
        link.connect(10.0)
        assert not link.latest_state().armed
        link.arm(5.0)
        assert peer.snapshot().armed and link.latest_state().armed
        link.emergency_stop()
        assert wait_until(lambda: peer.snapshot().supervisor_state == SupervisorState.LOCKED, 5.0)
        assert wait_until(lambda: "locked" in link.latest_state().mode, 5.0)
        with pytest.raises(LinkError, match="locked"):
            link.arm(2.0)
    finally:
        link.close()
        peer.stop()


def test_health_reports_a_lost_link_and_close_cleans_up(peer):
    link = open_link(f"crazyflie:{peer.uri}")
    link.connect(10.0)
    assert link.health() is None
    peer.stop()  # the port closes: cflib's next ping meets "port unreachable"
    assert wait_until(lambda: not link.stats().extra["link_alive"], 10.0)
    message = link.health()
    assert message is not None and "link lost" in message
    assert link.health() is None  # reported once
    link.close()
    link.close()  # idempotent
    assert wait_until(lambda: not _cflib_threads(), 10.0), _cflib_threads()
    with pytest.raises(LinkError, match="not connected"):
        link.send_attitude(AttitudeSetpoint(0, 0, 0, 0, 0.1))


def test_close_never_commands_the_vehicle(link, peer, recorder):
    link.arm(5.0)
    link.takeoff(0.4, 1.0)
    assert wait_until(lambda: abs(link.latest_state().position[2] - 0.4) < 0.03, 20.0)
    count = len(recorder.setpoints())
    link.close()
    time.sleep(0.3)
    assert len(recorder.setpoints()) == count  # no zero-thrust setpoint from cflib's close_link
    assert peer.snapshot().planner_state == PlannerState.FLYING


def test_latency_fault_shows_in_the_link_statistics(link, peer):
    assert wait_until(lambda: link.stats().latency_s < 0.03, 5.0)
    peer.set_faults(FaultPlan(latency=0.03))
    # one way: half the median round trip, which now crosses two 30 ms delays
    assert wait_until(lambda: link.stats().latency_s >= 0.03, 15.0)
    assert link.stats().latency_s < 0.5


def test_a_landing_is_handed_over_only_after_its_copies_had_time_to_arrive():
    """The firmware's idle planner asks for motors off once the stream's priority is relaxed: the notice
    that our stream stopped follows the landing's copies after HANDOVER_DELAY, is sent again by a later
    ask, and is called off when our stream takes the vehicle back first."""
    from flightops.fly.links import cflib_handover

    calls = []

    class Recording:
        def __getattr__(self, name):
            return lambda *args, **kwargs: calls.append((time.monotonic(), name))

    class FakeCrazyflie:
        commander = Recording()
        high_level_commander = Recording()

    link = CflibLink("udp://127.0.0.1:19850")
    link._cf = FakeCrazyflie()
    asked = time.monotonic()
    link.land(2.0)
    link.land(2.0)  # asked again at once (a degraded link): more copies, still no notice
    assert [name for _, name in calls] == ["land"] * 2 * cflib_handover.LAND_COPIES
    assert wait_until(lambda: any(name == "send_notify_setpoint_stop" for _, name in calls), 2.0)
    first_notice = next(t for t, name in calls if name == "send_notify_setpoint_stop")
    assert first_notice - asked >= cflib_handover.HANDOVER_DELAY
    assert calls[-1][1] == "send_notify_setpoint_stop" and calls[-3][1] == "land"
    count = len(calls)
    link.land(2.0)  # after the hand-over: the notice again, after the landings
    assert [name for _, name in calls[count:]] == (["land"] * cflib_handover.LAND_COPIES
                                                   + ["send_notify_setpoint_stop"] * cflib_handover.STREAM_STOP_COPIES)
    calls.clear()
    link._landing.cancel()
    link.land(2.0)
    link._landing.cancel()  # our stream took the vehicle back before the delay was over
    time.sleep(cflib_handover.HANDOVER_DELAY + 0.1)
    assert {name for _, name in calls} == {"land"}
