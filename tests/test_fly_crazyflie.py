"""``flightops fly`` end to end on a simulated Crazyflie: stock cflib over UDP, the real executor.

Every flight is ``python -m flightops fly ... --link crazyflie:udp://127.0.0.1:PORT`` in a
subprocess, against :class:`~flightops.sim.crazyflie.SimulatedCrazyflie` in this process flying the
simulator's physics core (``crazyflie21``). What is asserted comes from three independent places:
the exit code and ``--json`` report of the command, the MCAP log it wrote (read back with the
flight-log reader, reviewed with ``review_logs``), and the peer's TRUE vehicle state and
supervisor (never the link's report of them).

The mission is ``missions/crazyflie_lab.yaml`` planned into a temporary folder, flown shortened
with ``--duration`` (the whole 35.6 s mission is ``tools/bench_executor.py --full``). The peers run
in real time on a shared machine, so the failsafe flights use ``LOADED_MACHINE`` bounds (a cycle may
start 1 s late, a state may be 0.3 s old before a failsafe fires), the flights that must fire none
``QUIET_FLIGHT`` (0.5 s), and the assertions are on outcomes and bounds, never on timing.

Tracking bounds (RMS of the true-vs-reference distance over the MISSION phase, computed from the
log): what the three loops achieve today on the first 6 s of the lab mission (a 1.6 m traverse
along x climbing 0.3 m, and a dwell), with margin for a loaded machine. Measured: NLH∞ on the
ground 0.013 m (0.06 m once, under load), the firmware-style onboard position controller 0.030 m,
the uploaded trajectory through the high-level commander 0.028 m; the executor's own running
figure agreed with the log's within 3 mm.
"""

from __future__ import annotations

import socket

import numpy as np
import pytest

from crazyflie_flights import (LOADED_MACHINE, QUIET_FLIGHT, SimulatedVehicle, fly_command, interrupt,
                               logged_failsafes, logged_phases, plan_lab_mission, run_fly, run_fly_with_signals,
                               tracking_rms_from_log, write_hold_rich_trajectory)
from flightops.flightlog import read_log
from log_figures import mission_rms_at_states
from flightops.sim.crazyflie import FaultPlan
from flightops.sim.faults import BatterySag, Push, Window
from flightops.sim.crazyflie.setpoint import SetpointKind
from flightops.sim.crazyflie.supervisor import SupervisorState

pytestmark = pytest.mark.timeout(240)

MISSION_SECONDS = "6"
RMS_BOUND = {"nlhinf": 0.10, "onboard": 0.08, "uploaded": 0.08}
NOMINAL_PHASES = ["CONNECT", "PREFLIGHT", "ARM", "TAKEOFF", "MISSION", "LAND", "DISARM", "DONE"]


@pytest.fixture(scope="module")
def lab(tmp_path_factory):
    return plan_lab_mission(tmp_path_factory.mktemp("lab"))


def _planned_top(lab) -> float:
    """The highest setpoint (m) of the shortened mission the flights fly."""
    from flightops.setpoints import read_setpoints

    table = read_setpoints(lab.setpoints)
    return float(table.position[table.t <= float(MISSION_SECONDS), 2].max())


def _assert_landed_and_safe(vehicle: SimulatedVehicle, locked_ok: bool = False):
    """The peer's truth: on the floor, still, motors off; and (unless allowed) not locked."""
    truth = vehicle.wait_at_rest_on_ground()
    if not locked_ok:
        assert vehicle.peer.supervisor.state != SupervisorState.LOCKED, vehicle.supervisor_states()
        assert not truth.crashed
    return truth


# --- 1. the three control modes, to the end ----------------------------------------------------------
@pytest.mark.parametrize("control", ["nlhinf", "onboard", "uploaded"])
def test_flies_the_lab_mission_to_the_end_in_each_control_mode(lab, tmp_path, control):
    from flightops.review import review_logs

    with SimulatedVehicle(lab.first) as vehicle:
        result = run_fly(fly_command(lab.setpoints, f"crazyflie:{vehicle.uri}", tmp_path / "logs", "--control", control,
                                     "--duration", MISSION_SECONDS, *QUIET_FLIGHT))
        assert result.returncode == 0, result.stderr
        report = result.report
        assert report["outcome"] == "completed" and report["failsafes"] == []
        assert result.phases == NOMINAL_PHASES
        assert report["mission_time_flown_s"] >= float(MISSION_SECONDS) - 0.02
        assert report["link"]["state_rate_hz"] > 30  # as measured in flight (it read 0 after the link closed)
        assert vehicle.max_height() > _planned_top(lab) - 0.1  # it really flew the plan's climb
        _assert_landed_and_safe(vehicle)
        streamed = vehicle.streamed_setpoints()

    # what went over the wire is what the mode says
    kinds = {s.kind for s in streamed if s.kind != SetpointKind.STOP and not (
        s.kind == SetpointKind.ATTITUDE and s.thrust_command == 0)}
    expected = {"nlhinf": {SetpointKind.ATTITUDE}, "onboard": {SetpointKind.POSITION}, "uploaded": set()}[control]
    assert kinds == expected, kinds  # uploaded: the vehicle flew its memory, the executor only supervised
    if control == "uploaded":
        assert len(vehicle.trajectories) >= 3  # take-off, the uploaded trajectory, landing
        flown = [t for t in vehicle.trajectories if len(t.pieces) > 1]
        assert len(flown) == 1 and len(flown[0].pieces) == 3  # the first 6 s: climb, dwell, part of a leg

    # the log: readable, the same phases, and the tracking error computed from it alone
    log_path = report["log"]
    assert logged_phases(log_path) == NOMINAL_PHASES
    rms, samples = tracking_rms_from_log(log_path)
    assert samples > 0.8 * 100 * float(MISSION_SECONDS)
    assert rms < RMS_BOUND[control], rms
    assert rms == pytest.approx(report["tracking_rms_m"], abs=0.02)
    review = review_logs([log_path], rrd=tmp_path / "flight.rrd")
    assert review.rrd is not None and review.rrd.stat().st_size > 0
    metrics = review.metrics[0]
    assert metrics["complete_log"] and metrics["samples"] > 0
    # the Crazyflie's log block timestamps beside the receive times: the state delay is reviewable
    assert metrics["state_delay"]["stamped_states"] > 0.8 * samples and metrics["state_delay"]["p50_ms"] < 30
    # the review's MISSION window, against the same pairing (setpoints at the states' times): the
    # pairing at the setpoints above weights a stalled loop differently (0.052 against 0.042 m once)
    at_states, _ = mission_rms_at_states(read_log(log_path))
    assert metrics["mission_phase"]["rms_error_m"] == pytest.approx(at_states, abs=0.002)



def test_a_crazyflie_set_down_turned_away_flies_the_mission_and_turns_to_the_plan(lab, tmp_path):
    """Set down at 120° from the plan's yaw. The firmware applies roll and pitch at its own heading, so
    the link re-expresses them there, and steers the heading to the plan's yaw through the yaw rate.
    Without that, every force would be turned by 120° and the loop would diverge."""
    with SimulatedVehicle(lab.first, heading=np.radians(120.0)) as vehicle:
        result = run_fly(fly_command(lab.setpoints, f"crazyflie:{vehicle.uri}", tmp_path / "logs",
                                     "--control", "nlhinf", "--duration", MISSION_SECONDS, *QUIET_FLIGHT))
        assert result.returncode == 0, result.stderr
        assert result.report["failsafes"] == []
        _assert_landed_and_safe(vehicle)
        q = vehicle.peer.physics.state.quaternion
        final_heading = np.degrees(np.arctan2(2 * (q[0] * q[3] + q[1] * q[2]), 1 - 2 * (q[2] ** 2 + q[3] ** 2)))
    rms, _ = tracking_rms_from_log(result.report["log"])
    assert rms < RMS_BOUND["nlhinf"], rms
    assert abs(final_heading) < 10.0  # the plan's yaw is 0: 120° turned at <= 45°/s in the flight's ~9 s

# --- 2. every failsafe, by fault injection on the peer -----------------------------------------------
def _fly_with_fault(lab, tmp_path, faults: FaultPlan, *options: str, **peer_options):
    with SimulatedVehicle(lab.first, faults=faults, **peer_options) as vehicle:
        result = run_fly(fly_command(lab.setpoints, f"crazyflie:{vehicle.uri}", tmp_path / "logs",
                                     "--duration", "8", *LOADED_MACHINE, *options))
        assert vehicle.faults_armed_at is not None, "the vehicle never got up to where the fault is armed"
        truth = vehicle.wait_at_rest_on_ground()
        states = vehicle.supervisor_states()
    assert result.report is not None, result.stderr
    log = read_log(result.report["log"])  # readable, and it says what the report says
    assert logged_failsafes(result.report["log"]) == [f.upper() for f in result.failsafes]
    assert str(log.mode.mode[-1]) == "DONE"
    return result, truth, states


def _flight_ending(failsafes: list[str]) -> list[str]:
    """The failsafes that can end a flight: without a late state and its recovery, which do not (a loaded
    test machine delays a state now and then, and the flight goes on)."""
    return [f for f in failsafes if f not in ("stale_state", "stale_state_cleared")]


def _ends_landed(result, code: int = 5):
    """Exit code 5: landed before the end (0 is for a whole mission only); the last phases LAND -> DONE."""
    assert result.returncode == code and result.report["exit_code"] == code, result.stderr
    assert result.phases[-3:] == ["LAND", "DISARM", "DONE"]
    assert result.report["outcome"] == "landed_early"


def test_a_stale_state_hands_the_vehicle_to_its_controller_then_lands(lab, tmp_path):
    # the log blocks stop for 2.5 s while the link keeps answering pings: stale, not lost; the
    # vehicle's position controller tracks the mission for the stale_state_land_after second, then lands
    result, truth, states = _fly_with_fault(lab, tmp_path, FaultPlan(stalls=(Window(0.0, 2.5),)))
    decisive = _flight_ending(result.failsafes)
    assert decisive[0] == "stale_state_persists"
    assert result.failsafes[result.failsafes.index("stale_state_persists") - 1] == "stale_state"
    assert "link_lost" not in result.failsafes
    assert result.phases[-4:] == ["MISSION", "LAND", "DISARM", "DONE"]
    _ends_landed(result)
    assert SupervisorState.LOCKED not in states and not truth.crashed  # a controlled landing


def test_link_loss_the_vehicle_levels_then_the_executor_reconnects_and_lands(lab, tmp_path):
    # a 1.2 s cut: the vehicle's watchdog levels it after 0.5 s; the link is back before its 2 s cut-off
    result, truth, states = _fly_with_fault(lab, tmp_path, FaultPlan(cuts=(Window(0.0, 1.2),)))
    assert "link_lost" in result.failsafes and "link_recovered" in result.failsafes
    assert result.failsafes.index("link_lost") < result.failsafes.index("link_recovered")
    level = states.index(SupervisorState.WARNING_LEVEL_OUT)
    assert SupervisorState.FLYING in states[level:]  # back under control after the outage
    assert SupervisorState.EXCEPTION_FREE_FALL not in states and not truth.crashed
    _ends_landed(result)


def test_long_link_loss_the_vehicle_stops_its_motors_and_the_executor_ends_on_the_ground(lab, tmp_path):
    # a 3 s cut: the vehicle's own watchdog levels it, then stops the motors at 2 s; the executor
    # reconnects once the link is back, finds it on the ground and ends
    result, truth, states = _fly_with_fault(lab, tmp_path, FaultPlan(cuts=(Window(0.0, 3.0),)))
    assert result.failsafes[result.failsafes.index("link_lost"):][:2] == ["link_lost", "link_recovered"]
    level = states.index(SupervisorState.WARNING_LEVEL_OUT)
    assert states[level + 1] == SupervisorState.EXCEPTION_FREE_FALL  # the watchdog's motors off
    assert result.returncode == 5 and result.phases[-2:] == ["DISARM", "DONE"]


def test_tracking_error_holds_then_lands(lab, tmp_path):
    # a 0.15 N push along +y (half the vehicle's weight) for 0.5 s, into the workspace and across the
    # first leg (which runs along x at y = -0.85): more than the 15 deg tilt envelope can hold
    # (~2.6 m/s^2 of 5.5), so the error passes the bound, but short enough that the vehicle is caught
    # well inside the fence
    faults = FaultPlan(pushes=(Push((0.0, 0.15, 0.0), start=0.0, duration=0.5),))
    result, truth, states = _fly_with_fault(lab, tmp_path, faults, "--tracking-bound", "0.3")
    assert _flight_ending(result.failsafes)[0] == "tracking_error" and "geofence" not in result.failsafes
    assert result.phases.index("HOLD") < result.phases.index("LAND")
    _ends_landed(result)


def test_geofence_breach_lands(lab, tmp_path):
    # a 0.25 N push along -x for 1 s, out of the workspace (the fence is 0.3 m beyond it)
    faults = FaultPlan(pushes=(Push((-0.25, 0.0, 0.0), start=0.0, duration=1.0),))
    result, truth, states = _fly_with_fault(lab, tmp_path, faults, "--tracking-bound", "5")
    assert _flight_ending(result.failsafes)[0] == "geofence"
    assert "HOLD" not in result.phases  # straight to LAND
    _ends_landed(result)


def test_battery_low_lands(lab, tmp_path):
    faults = FaultPlan(sags=(BatterySag(1.0, start=0.0),))
    result, truth, states = _fly_with_fault(lab, tmp_path, faults, "--battery-land", "3.3")
    assert _flight_ending(result.failsafes)[0] == "battery_low"
    assert "HOLD" not in result.phases
    _ends_landed(result)


def test_interrupt_lands_and_exits_cleanly(lab, tmp_path):
    with SimulatedVehicle(lab.first) as vehicle:
        result = run_fly_with_signals(fly_command(lab.setpoints, f"crazyflie:{vehicle.uri}", tmp_path / "logs",
                                                  "--duration", "8", *QUIET_FLIGHT), vehicle, interrupt("SIGINT"))
        _assert_landed_and_safe(vehicle)
    assert result.failsafes == ["interrupt"]
    _ends_landed(result)
    assert "Traceback" not in result.stderr
    assert logged_failsafes(result.report["log"]) == ["INTERRUPT"]


def test_sigterm_lands_and_a_second_interrupt_stops_the_motors(lab, tmp_path):
    # SIGTERM is handled as Ctrl-C is (the landing starts), and the next one is the emergency stop
    with SimulatedVehicle(lab.first) as vehicle:
        result = run_fly_with_signals(fly_command(lab.setpoints, f"crazyflie:{vehicle.uri}", tmp_path / "logs",
                                                  "--duration", "8", *QUIET_FLIGHT), vehicle,
                                      interrupt("SIGTERM", "SIGINT"))
        vehicle.wait_at_rest_on_ground()  # it fell: the motors were stopped in the air
        states = vehicle.supervisor_states()
    assert result.returncode == 6 and result.report["outcome"] == "emergency_stop", result.stderr
    assert result.failsafes == ["interrupt", "second_interrupt"]
    assert "ABORT" in result.phases and result.phases[-1] == "DONE"
    assert SupervisorState.EXCEPTION_FREE_FALL in states  # the peer's own record of the emergency stop
    assert logged_failsafes(result.report["log"]) == ["INTERRUPT", "SECOND_INTERRUPT"]


# --- uploaded trajectories longer than the memory -----------------------------------------------------
def test_uploaded_trajectory_longer_than_the_memory_flies_double_buffered(lab, tmp_path):
    # seven pieces against a memory of six (792 bytes; three per half): four chunks, seamed in holds
    mission = write_hold_rich_trajectory(tmp_path / "mission", lab.first)
    with SimulatedVehicle(mission.first, trajectory_memory_bytes=6 * 132) as vehicle:
        result = run_fly(fly_command(mission.setpoints, f"crazyflie:{vehicle.uri}", tmp_path / "logs",
                                     "--control", "uploaded", *QUIET_FLIGHT))
        _assert_landed_and_safe(vehicle)
        flown = [len(t.pieces) for t in vehicle.trajectories if len(t.pieces) > 1]
        streamed = vehicle.streamed_setpoints()
    assert result.returncode == 0 and result.report["outcome"] == "completed", result.stderr
    assert flown == [2, 3, 3, 2]  # the chunks the peer's high-level commander flew, in order
    assert not any(s.kind == SetpointKind.POSITION for s in streamed)  # nothing streamed: it flew its memory
    rms, _ = tracking_rms_from_log(result.report["log"])
    assert rms < RMS_BOUND["uploaded"], rms  # the seams (in holds) cost nothing visible


def test_uploaded_trajectory_that_cannot_be_split_is_refused_before_arming(lab, tmp_path):
    # the lab mission's first leg and dwell (3 pieces) against a two-piece memory: no chunk fits
    with SimulatedVehicle(lab.first, trajectory_memory_bytes=2 * 132, auto_arming=False) as vehicle:
        result = run_fly(fly_command(lab.setpoints, f"crazyflie:{vehicle.uri}", tmp_path / "logs",
                                     "--control", "uploaded", "--duration", "6", *QUIET_FLIGHT))
        armed = vehicle.peer.supervisor.armed
    assert result.returncode == 3, result.stderr
    assert "cannot be split" in result.stderr and "--control onboard" in result.stderr
    assert not armed and not vehicle.thrust_ever_commanded()


# --- 3. connections that fail, and bad input -----------------------------------------------------------
def test_connect_to_a_port_where_nothing_answers_fails_within_the_timeout(lab, tmp_path):
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as quiet:  # bound, so no ICMP: it just never answers
        quiet.bind(("127.0.0.1", 0))
        port = quiet.getsockname()[1]
        result = run_fly(fly_command(lab.setpoints, f"crazyflie:udp://127.0.0.1:{port}", tmp_path / "logs",
                                     "--connect-timeout", "2"), timeout=60.0)
        quiet.settimeout(0.1)
        heard = []
        try:
            while True:
                heard.append(quiet.recv(64))
        except OSError:
            pass
    assert result.returncode == 3
    assert "no connection within 2 s (timeout 2 s" in result.stderr and "nothing answered" in result.stderr
    assert heard and not any(datagram[0] >> 4 in (3, 7, 8, 9) for datagram in heard)  # no commander, no arming


def test_connect_to_a_peer_that_stops_answering_fails_within_the_timeout(lab, tmp_path):
    with SimulatedVehicle(lab.first, faults=None, auto_arming=False) as vehicle:
        vehicle.peer.set_faults(FaultPlan(silent_after=40))  # dies part-way through the TOC download ...
        result = run_fly(fly_command(lab.setpoints, f"crazyflie:{vehicle.uri}", tmp_path / "logs",
                                     "--connect-timeout", "3"), timeout=60.0,
                         XDG_CACHE_HOME=str(tmp_path / "empty-cache"))  # ... which an empty TOC cache needs
        counters = vehicle.peer.link_counters()
        armed = vehicle.peer.supervisor.armed
    assert result.returncode == 3
    assert "no connection within 3 s (timeout 3 s" in result.stderr and "packets received" in result.stderr
    assert counters.dropped_out > 0  # it did go silent
    assert not armed and not vehicle.thrust_ever_commanded()
    assert not set(counters.by_port_in) & {3, 7, 8, 9}  # no commander, high-level or supervisor packet arrived


def _setpoints_outside_the_geofence(lab, folder):
    lines = lab.setpoints.read_text().splitlines()
    header = next(k for k, line in enumerate(lines) if line.startswith("t,"))
    row = lines[header + 50].split(",")
    row[1] = "-1.5"  # x: the workspace ends at -1.0 and the geofence 0.3 m beyond
    lines[header + 50] = ",".join(row)
    path = folder / "outside.setpoints.csv"
    path.write_text("\n".join(lines) + "\n")
    return path


@pytest.mark.parametrize("case", ["missing file", "not a setpoint file", "outside the geofence", "unknown scheme",
                                  "malformed URI", "no duration"])
def test_bad_input_is_refused_before_anything_is_armed(lab, tmp_path, case):
    with SimulatedVehicle(lab.first, auto_arming=False) as vehicle:
        link = f"crazyflie:{vehicle.uri}"
        setpoints, options, expected = lab.setpoints, [], ""
        if case == "missing file":
            setpoints, expected = tmp_path / "nowhere.setpoints.csv", "nowhere.setpoints.csv"
        elif case == "not a setpoint file":
            setpoints = tmp_path / "garbage.setpoints.csv"
            setpoints.write_text("t,x,y\n0,1\n")
            expected = "garbage.setpoints.csv"
        elif case == "outside the geofence":
            setpoints, expected = _setpoints_outside_the_geofence(lab, tmp_path), "outside.setpoints.csv"
        elif case == "unknown scheme":
            link, expected = f"telepathy:{vehicle.uri}", "--link"
        elif case == "malformed URI":
            link, expected = f"crazyflie:udp://127.0.0.1:{vehicle.peer.port}:extra", "--link"
        else:
            options, expected = ["--duration", "0"], "--duration"
        result = run_fly(fly_command(setpoints, link, tmp_path / "logs", *options), timeout=60.0)
        counters = vehicle.peer.link_counters()
    assert result.returncode == 2, result.stderr
    message = result.stderr.strip().splitlines()
    assert len(message) == 1 and expected in message[0] and "Traceback" not in result.stderr
    assert counters.received == 0 and not vehicle.peer.supervisor.armed  # nothing was even connected
    assert not (tmp_path / "logs").exists() or not any((tmp_path / "logs").iterdir())  # no log either


# --- the pieces behind --control uploaded, and an executor regression (no peer needed) -----------------
def _random_pieces(rng, kinds: str):
    """Pieces from a string of 'm' (a random cubic move) and 'h' (a hold), continuous in position."""
    from flightops.fly.link import TrajectoryPiece

    pieces, where = [], np.zeros(3)
    for kind in kinds:
        coefficients = np.zeros((4, 8))
        coefficients[:3, 0] = where
        if kind == "m":
            coefficients[:3, 1:4] = rng.normal(size=(3, 3)) * 0.1
        duration = float(rng.uniform(0.5, 2.0))
        pieces.append(TrajectoryPiece(duration, coefficients))
        where = (duration ** np.arange(8)) @ coefficients[:3].T
    return pieces


@pytest.mark.parametrize("kinds, capacity", [("mhmhmhmhm", 6), ("mhmmhmhmmhmhmhmmhm", 8), ("mhm", 31),
                                             ("hmmhmmhmmh", 8)])
def test_split_for_memory_keeps_the_trajectory_and_seams_only_in_holds(kinds, capacity):
    from flightops.fly.pieces import evaluate_pieces, is_hold, split_for_memory

    rng = np.random.default_rng(len(kinds) * 100 + capacity)
    pieces = _random_pieces(rng, kinds)
    chunks = split_for_memory(pieces, capacity)
    limit = capacity if len(chunks) == 1 else capacity // 2
    assert all(len(c.pieces) <= limit for c in chunks)
    # the chunks, flown one after the other from their start times, are the trajectory (checked by
    # evaluating both at random times, an independent evaluation of the same polynomials)
    t = np.sort(rng.uniform(0.0, sum(p.duration for p in pieces), 400))
    flown = np.zeros((t.size, 3))
    for c in chunks:
        inside = (t >= c.t0) & (t <= c.t0 + c.duration)
        flown[inside] = evaluate_pieces(list(c.pieces), t[inside] - c.t0)
    np.testing.assert_allclose(flown, evaluate_pieces(pieces, t), atol=1e-12)
    for before, after in zip(chunks, chunks[1:]):  # every seam is a hold cut in two
        assert is_hold(before.pieces[-1]) and is_hold(after.pieces[0])
        assert after.t0 == pytest.approx(before.t0 + before.duration)


def test_split_for_memory_refuses_a_long_stretch_without_a_hold():
    from flightops.fly.pieces import SplitRefused, split_for_memory

    pieces = _random_pieces(np.random.default_rng(3), "mhmmmmhm")
    with pytest.raises(SplitRefused, match="hold nowhere"):
        split_for_memory(pieces, 6)  # four moves in a row do not fit a half of three


def test_truncate_pieces_is_exact():
    from flightops.fly.pieces import evaluate_pieces, truncate_pieces

    rng = np.random.default_rng(5)
    pieces = _random_pieces(rng, "mhmhm")
    cut = float(pieces[0].duration + pieces[1].duration + 0.3)
    short = truncate_pieces(pieces, cut)
    assert len(short) == 3 and sum(p.duration for p in short) == pytest.approx(cut)
    t = np.linspace(0.0, cut, 97)
    np.testing.assert_allclose(evaluate_pieces(short, t), evaluate_pieces(pieces, t), atol=1e-12)
    assert truncate_pieces(pieces, 1e6) == pieces


def test_a_stale_state_in_the_mission_lands_from_where_the_mission_was_not_from_the_first_setpoint():
    # regression: without a fresh state, HOLD took its point from the take-off reference; the landing a
    # state that stays stale ends in must start from the mission's reference, too
    from executor_doubles import Faults, PDOuterLoop, PointMassLink, PointMassVehicle
    from flightops.fly.executor import ExecutorConfig, FlightExecutor
    from flightops.fly.link import CAP_ATTITUDE
    from flightops.fly.phases import Failsafe, Phase
    from flightops.fly.preflight import FlightLimits
    from flightops.setpoints import SetpointMeta, SetpointTable

    t = np.arange(0.0, 6.0 + 1e-9, 0.02)
    position = np.column_stack([0.2 * t, 0 * t, 1.0 + 0 * t])  # 0.2 m/s along x at 1 m
    velocity = np.column_stack([0.2 + 0 * t, 0 * t, 0 * t])
    meta = SetpointMeta("line", "paper", 50.0, workspace_center=(1.0, 0.0, 1.5), workspace_half_extents=(2, 2, 1.5))
    table = SetpointTable(t, position, velocity, 0 * position, 0 * t, np.full(len(t), -1), meta)
    landings = []

    class Watching(FlightExecutor):
        def _enter(self, phase, why):
            super()._enter(phase, why)
            if phase == Phase.LAND:
                landings.append((self._mission_time, self._reference.start.copy()))

    vehicle = PointMassVehicle(faults=Faults(stale_from=8.0, stale_until=60.0))
    link = PointMassLink(vehicle)
    link.capabilities = frozenset({CAP_ATTITUDE})  # no full-state hand-over: the ground loop flies blind
    report = Watching(link, table, ExecutorConfig(limits=FlightLimits(tracking_error_bound=1.0)),
                      controller=PDOuterLoop()).run()
    assert [e.failsafe for e in report.failsafes][:2] == [Failsafe.STALE_STATE, Failsafe.STALE_STATE_PERSISTS]
    (mission_time, start), = landings
    assert mission_time > 2.0
    np.testing.assert_allclose(start, table.at(mission_time).position, atol=0.05)  # the old code: (0, 0, 1)


def test_the_simulated_crazyflie_command_line_takes_a_start_a_log_stall_and_a_memory_size():
    import argparse

    from flightops.errors import InputError
    from flightops.sim.crazyflie.cli import add_arguments, fault_plan_from_args
    from flightops.sim.crazyflie.faults import FaultInjector

    parser = add_arguments(argparse.ArgumentParser())
    args = parser.parse_args(["--start=-0.8,-0.8", "--log-stall", "1.5:2", "--trajectory-memory", "792"])
    assert args.start == "-0.8,-0.8" and args.trajectory_memory == 792
    plan = fault_plan_from_args(args)
    assert plan.stalls == (Window(1.5, 2.0),)
    injector = FaultInjector(plan, now=100.0)
    assert [injector.log_stalled(100.0 + t) for t in (1.4, 1.5, 3.4, 3.5)] == [False, True, True, False]
    assert injector.admit_outbound(101.6)  # a stalled log is not a cut link
    with pytest.raises(InputError, match="--log-stall"):
        fault_plan_from_args(parser.parse_args(["--log-stall", "2"]))
