"""Stock MAVSDK 4.1 and stock pymavlink 2.4.50 fly the simulated PX4 over real UDP on loopback.

Every test runs the real libraries against :class:`flightops.sim.px4.server.SimulatedPx4` (with
the test-only physics double until the physics core lands), in real time, and asserts on the
vehicle's true state, not only on what the link reports.
"""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from flightops.fly.link import LinkError, VehicleLink
from flightops.fly.links.px4_frames import quaternion_to_euler
from flightops.fly.links.px4_mission import MissionItem, waypoint
from flightops.sim.faults import FaultPlan
from px4_fixtures import (LINKS, angle_error, fly_to, hover_attitude, open_link, start_vehicle, stream_position,
                          wait_for, yaw_of)

pytestmark = pytest.mark.timeout(60)


@pytest.mark.parametrize("kind", LINKS)
def test_offboard_attitude_hover_then_position_then_land(kind):
    """Arm, OFFBOARD with attitude setpoints (hover), position setpoints (reach a point), land, disarm."""
    peer = start_vehicle()
    link = open_link(kind, peer)
    try:
        assert isinstance(link, VehicleLink)
        link.connect(10.0)
        state, truth = link.latest_state(), peer.truth()
        origin = peer.local_origin  # the local frame starts where the vehicle booted, as a real PX4's does
        assert np.linalg.norm(state.position - (truth.position - origin)) < 0.12  # ENU both sides
        # dated on the vehicle's clock (pymavlink: LOCAL_POSITION_NED's; MAVSDK: the attitude's), not the host's
        assert abs(state.vehicle_clock(time.monotonic()) - peer.boot_ms() * 1e-3) < 0.1
        assert link.thrust_map.hover_normalised == pytest.approx(peer.params["MPC_THR_HOVER"], abs=1e-6)
        link.arm(10.0)
        assert peer.armed and peer.mode_name == "OFFBOARD"

        hover_attitude(link, peer.profile.mass, 1.0, 0.6, 2.0)  # yaw 0.6 rad ENU: north of east
        truth = peer.truth()
        assert truth.position[2] == pytest.approx(1.0, abs=0.2)
        assert angle_error(yaw_of(truth.quaternion), 0.6) < 0.05  # the attitude conversions hold end to end
        assert angle_error(yaw_of(link.latest_state().quaternion), 0.6) < 0.05
        assert np.linalg.norm(truth.position[:2] - [1.0, -2.0]) < 0.15

        goal = np.array([2.2, -2.8, 1.2])
        fly_to(link, truth.position - origin, goal - origin, yaw=0.6, move=1.8, hold=1.2)  # in the local frame
        truth = peer.truth()
        assert np.linalg.norm(truth.position - goal) < 0.15
        assert angle_error(yaw_of(truth.quaternion), 0.6) < 0.05
        assert link.latest_state().mode == "OFFBOARD" and link.latest_state().armed

        with pytest.raises(LinkError, match="(?i)reject|denied|refused"):
            link.disarm(0.5)  # PX4 will not disarm in the air without force
        assert peer.armed

        link.land(3.0)
        assert wait_for(lambda: not peer.armed, 15.0)
        assert peer.truth().position[2] < 0.05 and peer.commander.landed
        assert wait_for(lambda: link.latest_state().landed is True and not link.latest_state().armed, 3.0)
        link.disarm(2.0)  # already disarmed by COM_DISARM_LAND: a no-op, no error
        assert link.stats().state_rate_hz > 20
        assert link.health() is None
    finally:
        link.close()
        peer.stop()


@pytest.mark.parametrize("kind", LINKS)
def test_mission_upload_and_auto_mission_flight(kind):
    peer = start_vehicle(params=(("MPC_XY_CRUISE", 3.0), ("MPC_TKO_SPEED", 3.0)))
    link = open_link(kind, peer)
    try:
        link.connect(10.0)
        # the telemetry path pinned by hand: the vehicle rests at x = 1 m east, y = -2 m north of the world's
        # origin, where its local frame starts (as a real PX4's does where its estimator started)
        state = link.latest_state()
        assert peer.local_origin == pytest.approx([1.0, -2.0, 0.0])
        assert state.position == pytest.approx([0.0, 0.0, 0.0], abs=0.08)
        roll, pitch, yaw = quaternion_to_euler(state.quaternion)
        assert abs(roll) < 0.02 and abs(pitch) < 0.02 and angle_error(yaw, 0.0) < 0.02  # level, nose east
        assert wait_for(lambda: link.latest_state().mode == "HOLD" and link.latest_state().landed is True, 3.0)
        targets = [(2.0, -2.0, 1.0), (2.0, -1.2, 1.0)]
        items = []
        for east, north, up in targets:
            lat, lon, _ = peer.geo.to_global([east, north, 0.0])
            items.append(waypoint(lat, lon, up, hold=0.3, acceptance=0.25))
        link.upload_mission(items, 10.0)
        assert len(peer.mission.items[0]) == 2
        link.start_mission(10.0)
        assert peer.mode_name == "AUTO.MISSION" and peer.armed
        assert wait_for(lambda: peer.mission.reached == [0, 1], 25.0)
        assert np.linalg.norm(peer.truth().position - np.array(targets[1])) < 0.3
        events = {text: t for t, text in peer.events}
        assert "mode AUTO.LOITER (mission complete)" in events
        if kind == "mavsdk":
            assert wait_for(lambda: link.mission_progress == (2, 2), 3.0)
        else:
            assert wait_for(lambda: link.mission_reached == [0, 1], 3.0)
        # (landing is the flight test's business; the vehicle is left holding here)
    finally:
        link.close()
        peer.stop()


def test_offboard_refused_without_a_setpoint_stream():
    """PX4's rule: no OFFBOARD without a proof-of-life stream (> 2 Hz for about 1 s)."""
    from flightops.fly.link import AttitudeSetpoint
    from flightops.fly.links.pymavlink_link import PX4_MAIN, M

    peer = start_vehicle()
    link = open_link("pymavlink", peer)
    try:
        link.connect(10.0)
        link.command(M.MAV_CMD_COMPONENT_ARM_DISARM, [1, 0], 3.0, "arming")
        with pytest.raises(LinkError, match="temporarily rejected"):
            link.set_mode(PX4_MAIN["OFFBOARD"], 0, 3.0)  # nothing streamed
        for _ in range(4):  # 0.2 s of stream: not yet proof of life
            link.send_attitude(AttitudeSetpoint(0, 0, 0, 0, 0))
            time.sleep(0.05)
        with pytest.raises(LinkError, match="temporarily rejected"):
            link.set_mode(PX4_MAIN["OFFBOARD"], 0, 3.0)
        assert peer.mode_name == "AUTO.LOITER"
        for _ in range(25):  # 1.25 s at 20 Hz: granted
            link.send_attitude(AttitudeSetpoint(0, 0, 0, 0, 0))
            time.sleep(0.05)
        link.set_mode(PX4_MAIN["OFFBOARD"], 0, 3.0)
        assert peer.mode_name == "OFFBOARD"
    finally:
        link.close()
        peer.stop()


@pytest.mark.parametrize("kind", LINKS)
def test_refused_arming_and_refused_offboard_are_link_errors(kind):
    peer = start_vehicle(faults=FaultPlan(refuse_arming=True))
    link = open_link(kind, peer)
    try:
        link.connect(10.0)
        with pytest.raises(LinkError, match="(?i)arming"):
            link.arm(6.0)
        assert not peer.armed
    finally:
        link.close()
        peer.stop()
    peer = start_vehicle(faults=FaultPlan(refuse_modes=("OFFBOARD",)))
    link = open_link(kind, peer)
    try:
        link.connect(10.0)
        with pytest.raises(LinkError, match="(?i)offboard"):
            link.arm(6.0)
        assert wait_for(lambda: not peer.armed, 3.0)  # the adapter disarms what it armed
        assert peer.mode_name != "OFFBOARD"
    finally:
        link.close()
        peer.stop()


@pytest.mark.parametrize("kind", LINKS)
@pytest.mark.timeout(20)
def test_discovery_times_out_with_nothing_listening(kind):
    from flightops.sim.px4.server import find_free_port

    port = find_free_port()
    if kind == "mavsdk":
        from flightops.fly.links.mavsdk_link import open_px4_link

        link = open_px4_link(f"udpin://127.0.0.1:{port}", 2.0)
    else:
        from flightops.fly.links.pymavlink_link import open_mavlink_link

        link = open_mavlink_link(f"udpin:127.0.0.1:{port}", 2.0)
    try:
        with pytest.raises(LinkError, match="no PX4 autopilot"):
            link.connect(1.0)
    finally:
        link.close()


def test_offboard_loss_lands_when_the_stream_stops():
    """pymavlink sends only what it is given: stop giving, and PX4's COM_OBL_RC_ACT (4: Land) acts."""
    peer = start_vehicle(params=(("COM_OF_LOSS_T", 0.5), ("COM_OBL_RC_ACT", 4), ("COM_FAIL_ACT_T", 0.0)))
    link = open_link("pymavlink", peer)
    try:
        link.connect(10.0)
        link.arm(10.0)
        stream_position(link, [1.0, -2.0, 1.0], 1.6)
        assert peer.truth().position[2] > 0.7
        stopped = time.monotonic()
        assert wait_for(lambda: peer.mode_name == "AUTO.LAND", 3.0)
        assert time.monotonic() - stopped > 0.45  # not before COM_OF_LOSS_T
        assert any("offboard signal lost" in text for _, text in peer.events)
        assert wait_for(lambda: not peer.armed, 10.0)
        assert peer.truth().position[2] < 0.05 and not peer.truth().crashed
    finally:
        link.close()
        peer.stop()


def test_mavsdk_hides_a_stalled_loop_but_a_link_cut_triggers_the_offboard_failsafe():
    peer = start_vehicle(params=(("COM_OF_LOSS_T", 0.5), ("COM_OBL_RC_ACT", 5)))
    link = open_link("mavsdk", peer)
    try:
        link.connect(10.0)
        link.arm(10.0)
        goal = np.array([1.0, -2.0, 1.0])
        stream_position(link, goal - peer.local_origin, 1.6)  # the local frame: straight up from the boot spot
        time.sleep(1.2)  # the "outer loop" stalls: MAVSDK keeps re-sending the last setpoint
        assert peer.mode_name == "OFFBOARD"
        assert peer.offboard.age(time.monotonic()) < 0.2
        assert link.stats().extra["setpoint_age_s"] > 1.1  # what the executor's watchdog reads
        peer.cut_link(1.0)
        assert wait_for(lambda: peer.mode_name == "AUTO.LOITER", 3.0)  # 5: Hold
        assert any("offboard signal lost" in text for _, text in peer.events)
        assert np.linalg.norm(peer.truth().position - goal) < 0.3  # holding where it was
        link.emergency_stop()  # forced disarm in the air: the last resort
        assert wait_for(lambda: not peer.armed, 3.0)
    finally:
        link.close()
        peer.stop()


def test_preflight_auto_disarm():
    from flightops.fly.links.pymavlink_link import M

    peer = start_vehicle(params=(("COM_DISARM_PRFLT", 1.0),))
    link = open_link("pymavlink", peer)
    try:
        link.connect(10.0)
        link.command(M.MAV_CMD_COMPONENT_ARM_DISARM, [1, 0], 3.0, "arming")
        assert peer.armed
        assert wait_for(lambda: not peer.armed, 4.0)
        assert any("auto preflight disarming" in text for _, text in peer.events)
        assert wait_for(lambda: not link.latest_state().armed, 2.0)
    finally:
        link.close()
        peer.stop()


def test_wire_faults_parameters_and_message_intervals():
    from flightops.fly.links.pymavlink_link import M

    peer = start_vehicle(faults=FaultPlan(loss=0.2, latency=0.01, seed=5), params=(("COM_OBL_RC_ACT", 7),))
    link = open_link("pymavlink", peer)
    try:
        link.connect(10.0)
        assert link.read_param("COM_OBL_RC_ACT", 3.0) == 7  # INT32, bytewise on the wire
        link.write_param("COM_OF_LOSS_T", 0.8, 3.0)
        assert peer.params["COM_OF_LOSS_T"] == pytest.approx(0.8)
        link.write_param("NAV_DLL_ACT", 2, 3.0, integer=True)
        assert peer.params["NAV_DLL_ACT"] == 2
        link.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, [M.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 100_000], 3.0, "interval")
        time.sleep(2.5)  # longer than the link's 2 s rate window, so the old 50 Hz stream has left it
        stats = link.stats()
        assert 5.0 < stats.state_rate_hz < 10.5  # 10 Hz asked, 20 % lost on the way
        assert 0.1 < stats.loss < 0.3  # from pymavlink's sequence-number gaps
        assert stats.latency_s > 0.009  # half the TIMESYNC round trip, with 10 ms each way
        with pytest.raises(LinkError, match="unsupported"):
            link.command(31999, [], 3.0, "an unknown command")
    finally:
        link.close()
        peer.stop()


def test_link_cut_and_battery_sag_reach_the_ground_station():
    from flightops.sim.faults import BatterySag, Window

    plan = FaultPlan(cuts=(Window(1.0, 1.5),), sags=(BatterySag(2.0, start=0.0),))
    peer = start_vehicle(faults=plan, params=(("COM_DISARM_PRFLT", 0.0),))
    link = open_link("pymavlink", peer)
    try:
        link.connect(10.0)
        wait_for(lambda: not math.isnan(link.latest_state().battery_voltage), 2.0)
        full = link.latest_state().battery_voltage
        from flightops.fly.links.pymavlink_link import M

        link.command(M.MAV_CMD_COMPONENT_ARM_DISARM, [1, 0], 3.0, "arming")  # the fault clock starts
        assert wait_for(lambda: link.latest_state().battery_voltage < full - 1.5, 3.0)
        assert wait_for(lambda: time.monotonic() - link.last_heard() > 0.8, 3.0)  # the cut
        assert wait_for(lambda: time.monotonic() - link.last_heard() < 0.2, 4.0)  # and back
    finally:
        link.close()
        peer.stop()


def test_mission_refusals_and_clear():
    peer = start_vehicle()
    link = open_link("pymavlink", peer)
    try:
        link.connect(10.0)
        bad = [MissionItem(command=31, frame=3, latitude=47.4, longitude=8.5, altitude=2.0)]  # loiter-to-alt
        with pytest.raises(LinkError, match="refused the mission"):
            link.upload_mission(bad, 5.0)
        with pytest.raises(LinkError, match="no mission"):
            link.start_mission(2.0)
        lat, lon, _ = peer.geo.to_global([0.0, 0.0, 0.0])
        link.upload_mission([waypoint(lat, lon, 2.0)], 5.0)
        assert peer.mission.has_mission()
        link._send(lambda mav: mav.mission_clear_all_send(1, 1, 0))
        assert wait_for(lambda: not peer.mission.has_mission(), 2.0)
    finally:
        link.close()
        peer.stop()


def test_mavsdk_link_lands_the_vehicle_when_the_executor_stops_for_good():
    """A ground loop that never resumes: MAVSDK keeps re-sending, PX4 never sees a loss, so the
    adapter's own watchdog (on MAVSDK's thread) commands PX4's landing after DEAD_LOOP_S."""
    from flightops.fly.links.mavsdk_link import DEAD_LOOP_S

    peer = start_vehicle(params=(("COM_OF_LOSS_T", 0.5), ("COM_OBL_RC_ACT", 5)))
    link = open_link("mavsdk", peer)
    try:
        link.connect(10.0)
        link.arm(10.0)
        stream_position(link, [1.0, -2.0, 1.0], 2.0)
        stopped = time.monotonic()
        assert wait_for(lambda: peer.mode_name == "AUTO.LAND", DEAD_LOOP_S + 3.0)
        assert time.monotonic() - stopped > DEAD_LOOP_S - 0.2  # not before the bound
        assert "landing the vehicle" in (link.health() or "")
        assert wait_for(lambda: peer.truth().position[2] < 0.1, 15.0)
    finally:
        link.close()
        peer.stop()
