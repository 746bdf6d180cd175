"""``flightops fly`` end to end against the simulated PX4 (issue 6): the three ways to fly, AUTO.MISSION,
the failsafes by fault injection, and the refusals.

Each test runs stock MAVSDK 4 (``px4:``) or stock pymavlink (``mavlink:``) against
:class:`~flightops.sim.px4.server.SimulatedPx4` over UDP on loopback, in real time, and checks three
things the flight cannot fake: the peer's true state (on the ground, disarmed, never crashed), the
MCAP log (read back whole and reviewed), and the exit code ``flightops fly`` documents
(:class:`flightops.fly.phases.Outcome`: 0 mission completed, 3 link lost or a refusal by the
vehicle (:class:`~flightops.fly.link.LinkError`), 4 preflight refused / not flown, 5 landed early,
6 emergency stop).

Flights are short: ``missions/paper_sil.yaml`` (planned here with the x500 profile, the shipped file
untouched) flown for its first 2-3 s, the failsafes injected during the take-off. Assertions are on
outcomes and bounds, never on wall-clock speed.
"""

from __future__ import annotations

import re
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from flightops.fly.phases import Failsafe, Outcome, Phase
from flightops.fly.session import FlightRequest, prepare_flight, run_flight
from flightops.sim.faults import BatterySag, FaultPlan, Push, Window
from flightops.sim.px4.telemetry import ID_LOCAL_POSITION_NED
from px4_flights import (
    CLI_STALE_BOUND,
    HOP_SPEC,
    HOP_START,
    PAPER_SIL_START,
    QUICK_LIMITS,
    REPO,
    TruthWatch,
    assert_on_the_ground,
    disarmed_after_landing_detected,
    link_spec,
    mission_rms_at_states,
    peer_events,
    phase_interval,
    quick,
    read_and_review,
    report_of,
    run_cli,
    start_vehicle,
    wait_for,
)

pytestmark = pytest.mark.timeout(120)

#: The RMS tracking error bound over the flown part of paper_sil (m). Measured: 0.03-0.05 m for all three
#: ways on an idle machine (the x500's sensor noise alone is 2 cm per axis); 0.19 m was the worst seen
#: for --control onboard over MAVSDK with the machine loaded (late cycles, a stale state).
RMS_BOUND = 0.25
#: The executor's tracking-error failsafe for these flights (m; the default is 0.5 m): on a loaded machine a
#: late state can push one error sample past 0.5 m, and a flight that holds is not the one under test.
TRACKING_BOUND = 1.0


@pytest.fixture(scope="module")
def paper_sil(tmp_path_factory):
    """missions/paper_sil.yaml planned for the px4_x500 profile (a test-local copy of the spec)."""
    from flightops.planning.outputs import plan_to_files

    folder = tmp_path_factory.mktemp("paper_sil")
    text = (REPO / "missions" / "paper_sil.yaml").read_text()
    assert "profile: paper\n" in text
    spec = folder / "paper_sil_x500.yaml"
    spec.write_text(text.replace("profile: paper\n", "profile: px4_x500\n"))
    plan_to_files(str(spec), folder)
    return folder / "paper_sil.setpoints.csv"


@pytest.fixture(scope="module")
def hop_plan(tmp_path_factory):
    """A small mission exported as a QGroundControl .plan by ``flightops plan SPEC --export qgc``."""
    folder = tmp_path_factory.mktemp("hop")
    spec = folder / "hop.yaml"
    spec.write_text(HOP_SPEC)
    process = run_cli("plan", str(spec), "-o", str(folder), "--export", "qgc")
    assert process.returncode == 0, process.stderr
    return folder / "hop.plan"


def _fly(setpoints, kind, peer, log_dir, control="nlhinf", duration=2.0, limits=QUICK_LIMITS, on_phase=None,
         patch=None, **request):
    """One flight in the test process (so that a fault can be injected into the executor)."""
    session = prepare_flight(FlightRequest(setpoints=str(setpoints), link=link_spec(kind, peer), control=control,
                                           log_dir=str(log_dir), duration=duration, limits=limits, **request))
    if on_phase is not None:
        session.executor.on_phase = on_phase
    if patch is not None:
        patch(session)
    return run_flight(session)


def _failsafes(report) -> list[Failsafe]:
    return [e.failsafe for e in report.failsafes]


def _at_takeoff(delay: float, action, phase: Phase = Phase.TAKEOFF):
    """An ``on_phase`` callback that runs ``action`` ``delay`` s after ``phase`` (the take-off) begins, on its
    own thread."""
    def on_phase(entered, why):
        if entered == phase:
            threading.Timer(delay, action).start()
    return on_phase


# ---------------------------------------------------------------------------------------------- the three ways


@pytest.mark.parametrize("kind, control, through", [("px4", "nlhinf", "library"), ("px4", "onboard", "cli"),
                                                    ("mavlink", "nlhinf", "library")])
def test_paper_sil_flies_to_the_end_and_reviews_cleanly(paper_sil, tmp_path, kind, control, through):
    peer = start_vehicle(start=PAPER_SIL_START)
    watch = TruthWatch(peer)
    try:
        if through == "cli":
            process = run_cli("fly", str(paper_sil), "--link", link_spec(kind, peer), "--control", control,
                              "--duration", "2", "--log", str(tmp_path), "--stale-bound", CLI_STALE_BOUND,
                              "--tracking-bound", str(TRACKING_BOUND), "--json")
            assert process.returncode == 0, process.stderr
            report = report_of(process)
            assert "flight: mission flown to the end and landed (exit code 0)" in process.stderr
        else:
            report = _fly(paper_sil, kind, peer, tmp_path, control=control, duration=2.0,
                          limits=quick(tracking_error_bound=TRACKING_BOUND)).as_dict()
        assert report["outcome"] == "completed" and report["exit_code"] == 0, report["failsafes"]
        assert report["failsafes"] == []
        assert [p["phase"] for p in report["phases"]] == ["CONNECT", "PREFLIGHT", "ARM", "TAKEOFF", "MISSION",
                                                          "LAND", "DISARM", "DONE"]
        assert report["mission_time_flown_s"] >= report["mission_duration_s"] > 1.9
        assert_on_the_ground(peer, watch)
        assert np.linalg.norm(peer.truth().position[:2] - PAPER_SIL_START[:2]) < 0.5  # paper_sil climbs first
        # PX4's land detector: the disarm came after it saw the landing, and nothing was forced
        assert disarmed_after_landing_detected(peer)

        log, metrics = read_and_review(report["log"])
        rms, used = mission_rms_at_states(log)
        assert used > 20  # 50 Hz of states over the 2 s flown, fewer on a loaded machine
        assert rms < RMS_BOUND
        assert abs(rms - report["tracking_rms_m"]) < 0.05  # the executor's own figure agrees
        assert metrics["mission_phase"]["rms_error_m"] == pytest.approx(rms, abs=0.002)  # the review's MISSION window
        assert metrics["failsafes"]["count"] == 0 and set(metrics["ise_m2s"]) == {"x", "y", "z"}
        assert metrics["peak_tilt_deg"] < 35.0
        assert log.vehicle["profile"] == "px4_x500" and log.vehicle["link"].startswith(kind + ":")
        assert log.controller["control"] == control
        # The vehicle's own clock (time_boot_ms) is logged beside the receive time: a steady offset
        # (localhost delivers within milliseconds) that the link statistics carry too.
        assert metrics["state_delay"]["stamped_states"] > 20 and metrics["state_delay"]["p50_ms"] < 20
        assert np.all(np.diff(log.state.vehicle_stamp[np.isfinite(log.state.vehicle_stamp)]) >= 0)
        assert np.isfinite(log.link.clock_offset_s).any()

        # The x500's preflight: the position estimate over the preflight window moves (EKF2's error,
        # smooth: about 2 mm over the window, flightops/sim/px4/estimator.py) and passed the 5 cm
        # steadiness bound.
        t0, t1 = phase_interval(log, "PREFLIGHT")
        window = log.state.position[(log.state.t >= t0) & (log.state.t < t1)]
        assert len(window) > 20
        spread = window.std(axis=0).max()
        assert 0.0005 < spread < 0.05
    finally:
        watch.stop()
        peer.stop()


# ---------------------------------------------------------------------------------------------- AUTO.MISSION


@pytest.mark.parametrize("kind", ["px4", "mavlink"])
def test_qgc_plan_uploads_and_flies_in_auto_mission(hop_plan, tmp_path, kind):
    import json

    items = json.loads(hop_plan.read_text())["mission"]["items"]
    assert [item["command"] for item in items] == [22, 178, 16, 16, 21]  # take-off, speed, target, home, land
    peer = start_vehicle(start=HOP_START, params=(("MPC_XY_CRUISE", 3.0), ("MPC_TKO_SPEED", 3.0)))
    watch = TruthWatch(peer)
    try:
        process = run_cli("fly", str(hop_plan), "--link", link_spec(kind, peer), "--log", str(tmp_path), "--json")
        assert process.returncode == 0, process.stderr
        report = report_of(process)
        assert report["outcome"] == "completed" and report["failsafes"] == []
        assert report["link"]["mission_items"] == 5 and report["link"]["mission_items_reached"] == 5
        assert "mission upload (5 items): result 0" in peer_events(peer)
        assert "mode AUTO.MISSION" in peer_events(peer)
        assert peer.mission.reached[-1] == 4  # the LAND item
        assert report["final_state"]["landed"] is True and report["final_state"]["armed"] is False
        assert_on_the_ground(peer, watch)
        assert np.linalg.norm(peer.truth().position[:2] - HOP_START[:2]) < 0.5  # landed back at home
        highest = max(s.position[2] for s in watch.samples)
        assert 1.4 < highest < 1.9  # it flew the target waypoint's 1.62 m
        log, metrics = read_and_review(report["log"])
        texts = list(log.events.text)
        assert "uploaded 5 mission items" in texts and "5 of 5 mission items done" in texts
        assert metrics["controller"] == "px4-auto-mission" and metrics["distance_m"] > 2.5
    finally:
        watch.stop()
        peer.stop()


def test_a_link_that_never_returns_during_auto_mission_ends_as_link_lost(hop_plan, tmp_path):
    """PX4 owns an AUTO.MISSION flight: cut the link for good after take-off, and the vehicle flies its
    mission to the LAND item by itself while the supervisor gives up and reports LINK_LOST (exit 3)."""
    from flightops.fly.mission_flight import MissionRequest, fly_mission_file

    peer = start_vehicle(start=HOP_START, params=(("MPC_XY_CRUISE", 3.0), ("MPC_TKO_SPEED", 3.0)),
                         faults=FaultPlan(cuts=(Window(1.5, 600.0),)))
    watch = TruthWatch(peer)
    try:
        report = fly_mission_file(MissionRequest(plan=str(hop_plan), link=link_spec("mavlink", peer),
                                                 log_dir=str(tmp_path), limits=quick(link_reconnect_timeout=2.0)))
        assert report.outcome == Outcome.LINK_LOST and report.outcome.exit_code == 3
        assert _failsafes(report) == [Failsafe.LINK_LOST]
        assert wait_for(lambda: peer.mission.reached[-1:] == [4], 20.0)  # ... and PX4 flew on to its LAND item
        assert_on_the_ground(peer, watch)
        log, _ = read_and_review(report.log_path)
        assert "the link did not come back" in list(log.events.text)
    finally:
        watch.stop()
        peer.stop()


@pytest.mark.parametrize("kind", ["px4", "mavlink"])
def test_a_refused_auto_mission_disarms_at_once(hop_plan, tmp_path, kind):
    peer = start_vehicle(start=HOP_START, faults=FaultPlan(refuse_modes=("AUTO.MISSION",)))
    try:
        process = run_cli("fly", str(hop_plan), "--link", link_spec(kind, peer), "--log", str(tmp_path), timeout=60)
        assert process.returncode == 3, process.stderr
        line = process.stderr.strip().splitlines()[-1]
        assert "AUTO.MISSION" in line and ("refused" in line or "rejected" in line), line
        assert wait_for(lambda: not peer.armed, 3.0)  # not PX4's preflight auto-disarm 10 s later
        assert "Disarmed (commanded)" in peer_events(peer)
    finally:
        peer.stop()


# ---------------------------------------------------------------------------------------------- failsafes


def test_setpoint_stream_stop_hands_the_vehicle_to_px4s_offboard_loss_action(paper_sil, tmp_path):
    """pymavlink sends only what it is given: the executor's sends stop, and after COM_OF_LOSS_T PX4's
    COM_OBL_RC_ACT (4: Land) takes the vehicle down; the executor notices by the tracking error."""
    peer = start_vehicle(start=PAPER_SIL_START, params=(("COM_OF_LOSS_T", 0.5), ("COM_OBL_RC_ACT", 4),
                                                        ("COM_FAIL_ACT_T", 0.0)))
    watch = TruthWatch(peer)
    stopped = threading.Event()

    def patch(session):
        send = session.link.send_attitude
        session.link.send_attitude = lambda setpoint: None if stopped.is_set() else send(setpoint)

    try:
        report = _fly(paper_sil, "mavlink", peer, tmp_path, duration=2.0, on_phase=_at_takeoff(2.5, stopped.set),
                      patch=patch)
        assert wait_for(lambda: "Failsafe activated: offboard signal lost" in peer_events(peer), 5.0)
        assert "mode AUTO.LAND (offboard signal lost)" in peer_events(peer)
        assert report.outcome == Outcome.LANDED_EARLY and report.outcome.exit_code == 5
        assert Failsafe.TRACKING_ERROR in _failsafes(report)
        assert_on_the_ground(peer, watch)
        read_and_review(report.log_path)
    finally:
        watch.stop()
        peer.stop()


def test_stale_telemetry_hands_the_vehicle_to_px4_then_it_lands_itself(paper_sil, tmp_path):
    """The estimate stops reaching us (LOCAL_POSITION_NED off) 1 s into the mission while the link lives:
    PX4's position controller tracks the mission's reference for a second (full-state setpoints), then,
    still stale, the vehicle's own landing (AUTO.LAND, on its own estimator)."""
    peer = start_vehicle(start=PAPER_SIL_START)
    watch = TruthWatch(peer)
    stop_stream = lambda: peer.telemetry.set_interval(ID_LOCAL_POSITION_NED, -1)  # noqa: E731
    try:
        report = _fly(paper_sil, "px4", peer, tmp_path, duration=4.0,
                      on_phase=_at_takeoff(1.0, stop_stream, Phase.MISSION))
        assert _failsafes(report)[:2] == [Failsafe.STALE_STATE, Failsafe.STALE_STATE_PERSISTS]
        assert Failsafe.LINK_LOST not in _failsafes(report)  # heartbeats and attitude kept coming
        assert report.outcome == Outcome.LANDED_EARLY and report.outcome.exit_code == 5
        assert "mode AUTO.LAND" in peer_events(peer)
        assert_on_the_ground(peer, watch)
        log, _ = read_and_review(report.log_path)
        assert any("the vehicle lands itself" in text for text in log.events.text)
        commanders = [text.split(":")[0] for text, kind in zip(log.events.text, log.events.kind) if kind == "commander"]
        assert commanders[:3] == ["OUR_LOOP", "VEHICLE_TRACKS", "VEHICLE_FLIES"]
        stale, persists = (e.t for e in report.failsafes[:2])
        tracked = log.setpoint.position[(log.setpoint.t > stale + 0.1) & (log.setpoint.t < persists)]
        assert len(tracked) > 50 and np.ptp(tracked, axis=0).max() > 0.05  # the mission's reference, moving
    finally:
        watch.stop()
        peer.stop()


def test_link_cut_lets_px4_hold_then_the_executor_hands_it_the_landing(paper_sil, tmp_path):
    """A 2 s cut in both directions: PX4's offboard loss holds (COM_OBL_RC_ACT 5), the link comes back,
    the executor's own landing is ignored by a vehicle in Hold, so it hands the landing to PX4."""
    peer = start_vehicle(start=PAPER_SIL_START, params=(("COM_OF_LOSS_T", 0.5), ("COM_OBL_RC_ACT", 5)))
    watch = TruthWatch(peer)
    try:
        report = _fly(paper_sil, "mavlink", peer, tmp_path, accept_px4_failsafes=True,
                      on_phase=_at_takeoff(1.5, lambda: peer.cut_link(2.0)))
        kinds = _failsafes(report)
        assert Failsafe.LINK_LOST in kinds and Failsafe.LINK_RECOVERED in kinds
        assert kinds.index(Failsafe.LINK_LOST) < kinds.index(Failsafe.LINK_RECOVERED)
        assert "mode AUTO.LOITER (offboard signal lost)" in peer_events(peer)
        assert "mode AUTO.LAND" in peer_events(peer)
        assert report.outcome == Outcome.LANDED_EARLY and report.outcome.exit_code == 5
        assert_on_the_ground(peer, watch)
        log, _ = read_and_review(report.log_path)
        assert any("the vehicle lands itself" in text for text in log.events.text)
        assert any("COM_OBL_RC_ACT 5 (Hold)" in text and "accepted with --accept-px4-failsafes" in text
                   for text in log.events.text)
    finally:
        watch.stop()
        peer.stop()


def test_a_vehicle_whose_offboard_loss_would_not_land_it_is_refused_until_told_to(paper_sil, tmp_path):
    """PX4's default offboard-loss action is Position: a crashed ground station would leave the vehicle
    hovering. The flight is refused, nothing armed; --px4-param COM_OBL_RC_ACT=4 sets Land, and it flies."""
    peer = start_vehicle(start=PAPER_SIL_START, params=(("COM_OBL_RC_ACT", 0),))
    try:
        refused = run_cli("fly", str(paper_sil), "--link", link_spec("mavlink", peer), "--log", str(tmp_path),
                          "--duration", "2", timeout=60)
        assert refused.returncode == 4, refused.stderr
        assert "COM_OBL_RC_ACT is 0 (Position)" in refused.stderr and "--px4-param COM_OBL_RC_ACT=4" in refused.stderr
        assert not any(text.startswith("Armed") for text in peer_events(peer))
        flown = run_cli("fly", str(paper_sil), "--link", link_spec("mavlink", peer), "--log", str(tmp_path),
                        "--duration", "2", "--px4-param", "COM_OBL_RC_ACT=4", "--stale-bound", CLI_STALE_BOUND,
                        "--tracking-bound", str(TRACKING_BOUND), "--json", timeout=90)
        assert flown.returncode == 0, flown.stderr
        assert peer.params["COM_OBL_RC_ACT"] == 4
        log, _ = read_and_review(report_of(flown)["log"])
        assert any(text.startswith("PX4 failsafes: COM_OF_LOSS_T 1, COM_OBL_RC_ACT 4 (Land)")
                   for text in log.events.text), list(log.events.text)
    finally:
        peer.stop()


@pytest.mark.timeout(120)
@pytest.mark.parametrize("kind", ["px4", "mavlink"])
def test_a_px4_param_is_written_with_the_vehicles_own_type(paper_sil, tmp_path, kind):
    """A whole number for a float parameter (MPC_XY_CRUISE=3) goes as a float, as the vehicle reports its type:
    PX4 refuses a PARAM_SET of the wrong type ("param types mismatch"). A parameter the vehicle does not have
    is named, and nothing is armed."""
    peer = start_vehicle(start=PAPER_SIL_START)
    try:
        missing = run_cli("fly", str(paper_sil), "--link", link_spec(kind, peer), "--log", str(tmp_path),
                          "--duration", "1", "--px4-param", "COM_OBL_RC_ACT=4", "--px4-param", "NO_SUCH_PARAM=1",
                          timeout=60)
        assert missing.returncode != 0 and "NO_SUCH_PARAM" in missing.stderr and "no such parameter" in missing.stderr
        assert not any(text.startswith("Armed") for text in peer_events(peer))
        flown = run_cli("fly", str(paper_sil), "--link", link_spec(kind, peer), "--log", str(tmp_path),
                        "--duration", "1", "--px4-param", "COM_OBL_RC_ACT=4", "--px4-param", "MPC_XY_CRUISE=3",
                        "--stale-bound", CLI_STALE_BOUND, "--tracking-bound", str(TRACKING_BOUND), timeout=90)
        assert flown.returncode == 0, flown.stderr
        assert peer.params["MPC_XY_CRUISE"] == 3.0 and peer.params["COM_OBL_RC_ACT"] == 4
    finally:
        peer.stop()


@pytest.mark.parametrize("kind", ["px4", "mavlink"])
def test_a_refused_auto_land_is_landed_from_the_ground_station(paper_sil, tmp_path, kind):
    """The vehicle's own controller flies the mission (onboard) and is asked to land itself at its end; PX4
    refuses AUTO.LAND. The vehicle, still in OFFBOARD, is descended by its position controller on our
    reference, and its motors stop only on the ground (its land detector, then a disarm)."""
    peer = start_vehicle(start=PAPER_SIL_START, faults=FaultPlan(refuse_modes=("AUTO.LAND",)))
    watch = TruthWatch(peer)
    try:
        report = _fly(paper_sil, kind, peer, tmp_path, control="onboard", duration=2.0)
        assert "AUTO.LAND refused (simulated)" in peer_events(peer)
        assert report.outcome == Outcome.COMPLETED, report.outcome
        assert_on_the_ground(peer, watch)
        assert disarmed_after_landing_detected(peer)
        log, _ = read_and_review(report.log_path)
        texts = list(log.events.text)
        assert any("it is landed from the ground station instead" in text for text in texts), texts[-10:]
        assert "AUTO.LAND" not in [text.split()[-1] for text in peer_events(peer) if text.startswith("mode ")]
    finally:
        watch.stop()
        peer.stop()


def test_a_bad_px4_param_is_named():
    process = run_cli("fly", "missing.setpoints.csv", "--px4-param", "COM_OBL_RC_ACT", timeout=30)
    assert process.returncode == 2 and "--px4-param" in process.stderr and "NAME=VALUE" in process.stderr


def test_a_stalled_loop_that_mavsdk_hides_from_px4_is_caught_by_the_executor(paper_sil, tmp_path):
    """The outer loop stalls for 1.5 s (longer than COM_OF_LOSS_T): MAVSDK re-sends the last setpoint, so
    PX4 sees a live stream and stays in OFFBOARD; the executor's loop watchdog holds, then lands."""
    peer = start_vehicle(start=PAPER_SIL_START)
    watch = TruthWatch(peer)
    stall = {}

    def patch(session):
        executor = session.executor
        update = executor.controller.update

        def slow_update(t, *args):
            if executor.phase == Phase.TAKEOFF and t - executor._phase_start > 2.0 and not stall:
                stall["from"] = time.monotonic()
                time.sleep(1.5)
                stall["to"] = time.monotonic()
            return update(t, *args)

        executor.controller.update = slow_update

    try:
        report = _fly(paper_sil, "px4", peer, tmp_path, patch=patch)
        assert stall
        assert _failsafes(report)[0] == Failsafe.LOOP_STALL
        phases = [p for _, p in report.phases]
        assert phases[phases.index("TAKEOFF") + 1:] == ["HOLD", "LAND", "DISARM", "DONE"]
        assert report.outcome == Outcome.LANDED_EARLY and report.outcome.exit_code == 5
        during = watch.between(stall["from"] + 0.2, stall["to"])
        assert len(during) > 10
        assert all(s.mode == "OFFBOARD" for s in during)  # PX4 could not notice ...
        assert max(s.offboard_age for s in during) < 0.5  # ... MAVSDK kept its stream alive (COM_OF_LOSS_T 1 s)
        assert not any("offboard signal lost" in text for text in peer_events(peer))
        assert_on_the_ground(peer, watch)
        read_and_review(report.log_path)
    finally:
        watch.stop()
        peer.stop()


def test_geofence_breach_lands(paper_sil, tmp_path):
    """A 15 N push west for 1 s (more than the x500's tilt-limited authority) carries the vehicle past the
    fence 1.05 m away: it lands where it is."""
    arming_to_takeoff = 1.2  # s: the OFFBOARD priming between arming (the fault clock's zero) and TAKEOFF
    peer = start_vehicle(start=PAPER_SIL_START,
                         faults=FaultPlan(pushes=(Push((-15.0, 0.0, 0.0), start=arming_to_takeoff + 1.5, duration=1.0),)))
    watch = TruthWatch(peer)
    try:
        report = _fly(paper_sil, "mavlink", peer, tmp_path, limits=quick(geofence_margin=0.05))
        assert Failsafe.GEOFENCE in _failsafes(report)
        breach = next(e for e in report.failsafes if e.failsafe == Failsafe.GEOFENCE)
        x_at_breach = float(re.match(r"at \(([-\d.]+),", breach.detail).group(1))
        assert -6.0 < x_at_breach <= -5.05  # the fence: x = -5 m plus the 0.05 m margin (the detail rounds to cm)
        assert report.outcome == Outcome.LANDED_EARLY and report.outcome.exit_code == 5
        assert_on_the_ground(peer, watch)
        assert peer.truth().position[0] < -5.0  # landed outside, where the breach was
        read_and_review(report.log_path)
    finally:
        watch.stop()
        peer.stop()


def test_battery_sag_lands(paper_sil, tmp_path):
    peer = start_vehicle(start=PAPER_SIL_START, faults=FaultPlan(sags=(BatterySag(3.0, start=2.5, ramp=0.3),)))
    watch = TruthWatch(peer)
    try:
        report = _fly(paper_sil, "px4", peer, tmp_path, limits=quick(battery_min_v=15.0, battery_land_v=14.0))
        low = [e for e in report.failsafes if e.failsafe == Failsafe.BATTERY_LOW]
        assert len(low) == 1 and float(low[0].detail.split()[0]) < 14.0
        assert report.outcome == Outcome.LANDED_EARLY and report.outcome.exit_code == 5
        assert_on_the_ground(peer, watch)
        log, _ = read_and_review(report.log_path)
        assert np.nanmin(log.state.battery_v) < 14.0 < np.nanmax(log.state.battery_v)
    finally:
        watch.stop()
        peer.stop()


@pytest.mark.timeout(150)
def test_ctrl_c_lands(paper_sil, tmp_path):
    """SIGINT to ``flightops fly`` in the air: it lands, disarms, writes its log and exits 5."""
    peer = start_vehicle(start=PAPER_SIL_START)
    watch = TruthWatch(peer)
    process = subprocess.Popen([sys.executable, "-m", "flightops", "fly", str(paper_sil), "--link",
                                link_spec("mavlink", peer), "--duration", "2", "--log", str(tmp_path),
                                "--stale-bound", CLI_STALE_BOUND, "--json"],
                               cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert wait_for(lambda: peer.truth().position[2] > 0.4, 60.0), process.poll()
        process.send_signal(signal.SIGINT)
        out, err = process.communicate(timeout=90)
        assert process.returncode == 5, err
        assert "landing (Ctrl-C again stops the motors)" in err
        report = __import__("json").loads(out)
        assert "interrupt" in [e["failsafe"] for e in report["failsafes"]]
        assert report["outcome"] == "landed_early"
        assert_on_the_ground(peer, watch)
        assert max(s.position[2] for s in watch.samples) < 1.3  # it did not go on to the mission
        read_and_review(report["log"])
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()
        watch.stop()
        peer.stop()


# ---------------------------------------------------------------------------------------------- refusals


@pytest.mark.timeout(60)
@pytest.mark.parametrize("kind", ["px4", "mavlink"])
def test_discovery_times_out_with_nothing_listening(paper_sil, hop_plan, tmp_path, kind):
    from flightops.sim.px4.server import find_free_port

    port = find_free_port()
    spec = f"px4:udpin://127.0.0.1:{port}" if kind == "px4" else f"mavlink:udpin:127.0.0.1:{port}"
    for flight in (paper_sil, hop_plan) if kind == "px4" else (paper_sil,):
        process = run_cli("fly", str(flight), "--link", spec, "--connect-timeout", "1.5", "--log", str(tmp_path),
                          timeout=40)
        assert process.returncode == 3
        lines = process.stderr.strip().splitlines()
        assert len(lines) == 1 and "no PX4 autopilot" in lines[0] and "within 1.5 s" in lines[0], process.stderr
        assert "Traceback" not in process.stderr


@pytest.mark.timeout(90)
@pytest.mark.parametrize("kind", ["px4", "mavlink"])
def test_a_vehicle_that_refuses_arming_or_offboard(paper_sil, tmp_path, kind):
    for faults, words in ((FaultPlan(refuse_arming=True), "arming"), (FaultPlan(refuse_modes=("OFFBOARD",)),
                                                                      "offboard")):
        peer = start_vehicle(start=PAPER_SIL_START, faults=faults)
        try:
            process = run_cli("fly", str(paper_sil), "--link", link_spec(kind, peer), "--duration", "2", "--log",
                              str(tmp_path), timeout=60)
            assert process.returncode == 3, process.stderr
            line = process.stderr.strip().splitlines()[-1]
            assert words in line.lower() and ("refused" in line or "rejected" in line), line
            assert "Traceback" not in process.stderr
            assert wait_for(lambda: not peer.armed, 5.0)  # a vehicle armed for a refused OFFBOARD is disarmed
            assert peer.truth().position[2] < 0.05 and peer.mode_name != "OFFBOARD"
        finally:
            peer.stop()


def test_preflight_refuses_a_vehicle_away_from_the_first_setpoint(paper_sil, tmp_path):
    peer = start_vehicle(start=(0.0, 0.0, 0.0))
    try:
        process = run_cli("fly", str(paper_sil), "--link", link_spec("mavlink", peer), "--log", str(tmp_path),
                          "--anchor", "plan", timeout=60)
        assert process.returncode == 4, process.stderr
        assert re.search(r"preflight: the vehicle sits 5\.[5-7]\d m from below the first setpoint", process.stderr)
        assert not any(text.startswith("Armed") for text in peer_events(peer))
    finally:
        peer.stop()


# --- the plan where it was planned on Earth: --anchor geo --------------------------------------------

PAPER_SIL_HOME = (47.397742, 8.545594, 488.0)  # missions/paper_sil.yaml's home_geo


@pytest.mark.parametrize("kind", ["mavlink", "px4"])
def test_the_geo_anchor_flies_the_plan_where_it_was_planned(paper_sil, tmp_path, kind):
    """The simulated PX4's world is the mission's (origin at home_geo) and, as a real PX4's, its local frame
    starts where it boots: at the plan's start, 4 m west and 4 m south of home_geo. Its GPS_GLOBAL_ORIGIN
    says so, and ``--anchor geo`` places the plan by it: the offset is the boot spot's, the start check
    passes and the hop flies."""
    from flightops.sim.px4.geo import GeoOrigin

    peer = start_vehicle(start=PAPER_SIL_START, origin=GeoOrigin(*PAPER_SIL_HOME))
    try:
        process = run_cli("fly", str(paper_sil), "--link", link_spec(kind, peer), "--anchor", "geo", "--duration", "2",
                          "--log", str(tmp_path), "--json", timeout=90)
        assert process.returncode == 0, process.stderr
        report = report_of(process)
        # the vehicle frame minus the plan's: the boot spot (-4, -4) is the local origin. The two sides
        # project differently (WGS84 tangent plane against PX4's sphere): millimetres at 6 m
        assert report["link"]["extra"]["anchor_offset_m"] == pytest.approx([4.0, 4.0, 0.0], abs=0.03)
        # said before it arms, and again in the summary
        assert "preflight: the plan anchored at its home_geo through the vehicle's GPS_GLOBAL_ORIGIN" in process.stderr
        assert "anchor: the plan at its home_geo through the vehicle's GPS_GLOBAL_ORIGIN" in process.stderr
        assert process.stderr.index("preflight: the plan anchored") < process.stderr.index("flight: mission flown")
        assert_on_the_ground(peer)
    finally:
        peer.stop()


def test_the_geo_anchor_refuses_a_vehicle_that_is_not_at_the_planned_start(paper_sil, tmp_path):
    from flightops.sim.px4.geo import GeoOrigin

    peer = start_vehicle(start=(0.0, 0.0, 0.0), origin=GeoOrigin(*PAPER_SIL_HOME))  # at home_geo itself
    try:
        process = run_cli("fly", str(paper_sil), "--link", link_spec("mavlink", peer), "--anchor", "geo",
                          "--log", str(tmp_path), timeout=60)
        assert process.returncode == 4, process.stderr
        assert re.search(r"preflight: the vehicle sits 5\.[5-7]\d m from below the first setpoint", process.stderr)
        assert not any(text.startswith("Armed") for text in peer_events(peer))
    finally:
        peer.stop()


def test_the_geo_anchor_needs_a_plan_with_home_geo(paper_sil, tmp_path):
    lines = [line for line in paper_sil.read_text().splitlines() if not line.startswith("# home_geo:")]
    bare = tmp_path / "no_home.setpoints.csv"
    bare.write_text("\n".join(lines) + "\n")
    process = run_cli("fly", str(bare), "--link", "mavlink:udpin:127.0.0.1:9", "--anchor", "geo", "--log",
                      str(tmp_path / "logs"), timeout=30)
    assert process.returncode == 2, process.stderr
    assert "home_geo" in process.stderr and "Traceback" not in process.stderr
    assert not (tmp_path / "logs").exists() or not any((tmp_path / "logs").iterdir())
