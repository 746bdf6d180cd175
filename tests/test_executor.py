"""The executor's state machine, preflight checks and failsafes, against a point-mass test double.

End-to-end flights through the real protocols are in the link tests; these pin the logic.
"""

import math

import numpy as np
import pytest

from flightops.errors import InputError
from flightops.fly.executor import ExecutorConfig, FlightExecutor
from flightops.fly.phases import Failsafe, Outcome, Phase
from flightops.fly.preflight import FlightLimits, PreflightRefused, check_plan
from flightops.setpoints import SetpointMeta, SetpointTable
from flightops.fly.link import LinkError, LinkStats
from tests.executor_doubles import Faults, PDCommand, PDOuterLoop, PointMassLink, PointMassVehicle


def _table(duration=6.0, rate=50.0):
    t = np.arange(0, duration + 1e-9, 1 / rate)
    omega = 2 * math.pi / duration
    pos = np.column_stack([0.5 * np.sin(omega * t), 0.5 * (1 - np.cos(omega * t)), 1.0 + 0 * t])
    vel = np.column_stack([0.5 * omega * np.cos(omega * t), 0.5 * omega * np.sin(omega * t), 0 * t])
    acc = np.column_stack([-0.5 * omega**2 * np.sin(omega * t), 0.5 * omega**2 * np.cos(omega * t), 0 * t])
    meta = SetpointMeta("test", "paper", rate, workspace_center=(0, 0, 1.5), workspace_half_extents=(2, 2, 1.5),
                        max_speed=2, max_acceleration=3)
    return SetpointTable(t, pos, vel, acc, 0 * t, np.full(len(t), -1), meta)


class ListRecorder:
    def __init__(self):
        self.events, self.modes, self.states, self.commands = [], [], 0, 0

    def state(self, *a, **k):
        self.states += 1

    def setpoint(self, *a):
        pass

    def command(self, *a):
        self.commands += 1

    def event(self, t, ns, level, kind, text):
        self.events.append((t, level, kind, text))

    def mode(self, t, ns, mode):
        self.modes.append(mode)

    def link_stats(self, *a):
        pass


def _fly(faults=None, control="nlhinf", limits=None, start=(0.0, 0.0, 0.0), on_phase=None, table=None):
    vehicle = PointMassVehicle(start=start, faults=faults)
    link = PointMassLink(vehicle)
    recorder = ListRecorder()
    config = ExecutorConfig(rate_hz=100, control=control, limits=limits or FlightLimits(tracking_error_bound=0.5))
    executor = FlightExecutor(link, table or _table(), config, controller=PDOuterLoop(), recorder=recorder,
                              on_phase=on_phase)
    report = executor.run()
    return report, vehicle, link, recorder, executor


@pytest.mark.parametrize("control", ["nlhinf", "onboard"])
def test_nominal_flight_completes_and_lands(control):
    report, vehicle, link, recorder, _ = _fly(control=control)
    assert report.outcome == Outcome.COMPLETED, report.as_dict()
    assert [p for _, p in report.phases] == ["CONNECT", "PREFLIGHT", "ARM", "TAKEOFF", "MISSION", "LAND", "DISARM",
                                             "DONE"]
    assert report.mission_time_flown >= report.mission_duration
    assert report.tracking_rms < 0.1
    assert vehicle.p[2] < 0.05 and not vehicle.armed
    assert recorder.modes == [p for _, p in report.phases]
    assert link.closed
    assert report.outcome.exit_code == 0
    assert report.timing.achieved_rate_hz == pytest.approx(100, rel=0.02)


def _commanders(recorder):
    return [text.split(":")[0] for _, _, kind, text in recorder.events if kind == "commander"]


def test_stale_state_hands_the_vehicle_to_its_controller_then_lands_when_it_stays_stale():
    report, vehicle, link, recorder, _ = _fly(Faults(stale_from=6.0, stale_until=60.0))
    kinds = [e.failsafe for e in report.failsafes]
    assert kinds[:2] == [Failsafe.STALE_STATE, Failsafe.STALE_STATE_PERSISTS]
    assert kinds[1:2] and report.failsafes[1].t - report.failsafes[0].t == pytest.approx(1.0, abs=0.05)
    assert [p for _, p in report.phases][-4:] == ["MISSION", "LAND", "DISARM", "DONE"]
    assert _commanders(recorder)[:3] == ["OUR_LOOP", "VEHICLE_TRACKS", "VEHICLE_FLIES"]  # then its own landing
    assert report.outcome == Outcome.LANDED_EARLY and report.outcome.exit_code != 0
    assert vehicle.p[2] < 0.05


def test_a_single_late_state_does_not_end_the_flight():
    """The stale bound still fires on one gap (150 ms > 100 ms), but the mission flies on to the end."""
    report, vehicle, link, recorder, _ = _fly(Faults(stale_from=6.0, stale_until=6.15))
    kinds = [e.failsafe for e in report.failsafes]
    assert kinds == [Failsafe.STALE_STATE, Failsafe.STALE_STATE_CLEARED]
    assert report.outcome == Outcome.COMPLETED and report.outcome.exit_code == 0
    assert _commanders(recorder)[:3] == ["OUR_LOOP", "VEHICLE_TRACKS", "OUR_LOOP"]
    assert link.sent_full_state > 10  # the vehicle's controller tracked the mission through the gap
    assert report.tracking_rms < 0.1


def test_interrupt_while_arming_never_takes_off():
    vehicle = PointMassVehicle()
    link = PointMassLink(vehicle)
    executor = FlightExecutor(link, _table(), ExecutorConfig(rate_hz=100), controller=PDOuterLoop())
    arm = link.arm

    def arm_then_ctrl_c(timeout):
        arm(timeout)
        executor.request_stop()  # Ctrl-C arrives while arm() is still waiting for the vehicle

    link.arm = arm_then_ctrl_c
    report = executor.run()
    assert report.outcome == Outcome.NOT_FLOWN
    assert [p for _, p in report.phases][-3:] == ["ARM", "DISARM", "DONE"]
    assert link.sent_attitude == 0 and not vehicle.armed and vehicle.p[2] == 0.0


def test_link_loss_asks_the_vehicle_to_land_until_the_link_returns():
    report, vehicle, link, recorder, _ = _fly(Faults(cut_from=6.0, cut_until=7.5))
    kinds = [e.failsafe for e in report.failsafes]
    assert Failsafe.LINK_LOST in kinds and Failsafe.LINK_RECOVERED in kinds
    lost = next(e.t for e in report.failsafes if e.failsafe == Failsafe.LINK_LOST)
    recovered = next(e.t for e in report.failsafes if e.failsafe == Failsafe.LINK_RECOVERED)
    assert recovered - lost == pytest.approx(1.0, abs=0.1)  # silent from 6.5 s (0.5 s after the cut) to 7.5 s
    assert [p for _, p in report.phases][-3:] == ["LAND", "DISARM", "DONE"]
    # a sudden cut carried none of the asks: our loop takes the vehicle back and lands it from where it is
    assert not vehicle.landing and vehicle.p[2] < 0.05
    assert _commanders(recorder)[-2:] == ["VEHICLE_FLIES", "OUR_LOOP"]
    assert report.outcome == Outcome.LANDED_EARLY
    # the loop went on through the outage: no cycle waited for a reconnect
    assert report.timing.achieved_rate_hz == pytest.approx(100, rel=0.02)


def test_link_that_never_returns_ends_as_link_lost():
    report, vehicle, link, recorder, _ = _fly(Faults(cut_from=6.0), limits=FlightLimits(link_reconnect_timeout=2.0))
    assert report.outcome == Outcome.LINK_LOST and report.outcome.exit_code == 3
    assert [p for _, p in report.phases][-2:] == ["LAND", "DONE"]  # logged, not silently ended
    assert any("did not come back" in text for *_, text in recorder.events)


def test_tracking_error_holds_then_lands():
    report, *_ = _fly(Faults(push_at=6.0, push=25.0))
    kinds = [e.failsafe for e in report.failsafes]
    assert Failsafe.TRACKING_ERROR in kinds
    phases = [p for _, p in report.phases]
    assert "HOLD" in phases and phases[-1] == "DONE"


def test_geofence_breach_lands():
    report, *_ = _fly(Faults(push_at=6.0, push=60.0), limits=FlightLimits(tracking_error_bound=50.0))
    assert Failsafe.GEOFENCE in [e.failsafe for e in report.failsafes]
    assert [p for _, p in report.phases][-3:] == ["LAND", "DISARM", "DONE"]


def test_battery_low_lands():
    report, *_ = _fly(Faults(battery_sag_at=7.0), limits=FlightLimits(battery_land_v=3.5, battery_min_v=3.7))
    assert Failsafe.BATTERY_LOW in [e.failsafe for e in report.failsafes]
    assert report.outcome == Outcome.LANDED_EARLY


def test_battery_below_takeoff_threshold_refuses_before_arming():
    vehicle = PointMassVehicle(faults=Faults(battery_sag_at=0.0))
    link = PointMassLink(vehicle)
    ex = FlightExecutor(link, _table(), ExecutorConfig(limits=FlightLimits(battery_min_v=3.7)), controller=PDOuterLoop())
    with pytest.raises(PreflightRefused, match="battery"):
        ex.run()
    assert not vehicle.armed and link.closed


def test_vehicle_away_from_first_setpoint_refuses():
    with pytest.raises(PreflightRefused, match="from below the first setpoint"):
        _fly(start=(1.0, 1.0, 0.0))


def test_interrupt_lands_and_second_interrupt_stops_motors():
    state = {}

    def interrupt_in_mission(phase, why):
        if phase == Phase.MISSION:
            state["ex"].request_stop()

    vehicle = PointMassVehicle()
    link = PointMassLink(vehicle)
    ex = FlightExecutor(link, _table(), ExecutorConfig(), controller=PDOuterLoop(), on_phase=interrupt_in_mission)
    state["ex"] = ex
    report = ex.run()
    assert report.failsafes[0].failsafe == Failsafe.INTERRUPT
    assert [p for _, p in report.phases][-3:] == ["LAND", "DISARM", "DONE"]
    assert not link.emergency

    def two_interrupts(phase, why):
        if phase == Phase.MISSION:
            state["ex"].request_stop()
            state["ex"].request_stop()

    vehicle = PointMassVehicle()
    link = PointMassLink(vehicle)
    ex = FlightExecutor(link, _table(), ExecutorConfig(), controller=PDOuterLoop(), on_phase=two_interrupts)
    state["ex"] = ex
    report = ex.run()
    assert link.emergency and report.outcome == Outcome.EMERGENCY_STOP
    assert "ABORT" in [p for _, p in report.phases]


def test_plan_checks_refuse_out_of_geofence_and_too_fast():
    table = _table()
    check_plan(table, "s.csv", FlightLimits(max_speed=2, max_acceleration=3))
    with pytest.raises(InputError, match="geofence"):
        check_plan(table, "s.csv", FlightLimits(geofence_margin=-1.6))
    with pytest.raises(InputError, match="speed"):
        check_plan(table, "s.csv", FlightLimits(max_speed=0.1))


def test_an_error_in_the_flight_loop_hands_the_landing_to_the_vehicle():
    class Broken(PDOuterLoop):
        def update(self, t, position, velocity, yaw, setpoint):
            if t > 3.0:
                raise ZeroDivisionError("a bug in the outer loop")
            return super().update(t, position, velocity, yaw, setpoint)

    vehicle = PointMassVehicle()
    link = PointMassLink(vehicle)
    recorder = ListRecorder()
    ex = FlightExecutor(link, _table(), ExecutorConfig(), controller=Broken(), recorder=recorder)
    with pytest.raises(ZeroDivisionError):
        ex.run()
    assert vehicle.landing and link.closed
    assert any(kind == "executor" and "lands itself" in text for _, _, kind, text in recorder.events)


class _ClimbsWhenLanding(PDOuterLoop):
    """An outer loop gone wrong in the landing: it commands a climb (as a wound-up loop once did)."""

    def update(self, t, position, velocity, yaw, setpoint):
        command = super().update(t, position, velocity, yaw, setpoint)
        if setpoint.velocity[2] < 0:  # the landing reference descends
            return PDCommand(t, 0.0, 0.0, 0.0, 0.0, 1.5 * self.mass * 9.81)
        return command


def _fly_with_loop(loop, link_class=PointMassLink):
    vehicle = PointMassVehicle()
    link = link_class(vehicle)
    recorder = ListRecorder()
    config = ExecutorConfig(rate_hz=100, limits=FlightLimits(tracking_error_bound=0.5))
    report = FlightExecutor(link, _table(), config, controller=loop, recorder=recorder).run()
    return report, vehicle, recorder


def test_a_landing_that_leaves_its_reference_is_handed_to_the_vehicle():
    report, vehicle, recorder = _fly_with_loop(_ClimbsWhenLanding())
    handed = [text for _, _, kind, text in recorder.events if kind == "landing" and "lands itself" in text]
    assert len(handed) == 1 and "m off its reference" in handed[0], recorder.events
    assert vehicle.landing and vehicle.p[2] < 0.05 and report.phases[-1][1] == "DONE"
    assert report.outcome == Outcome.COMPLETED  # the mission itself was flown to the end


def test_a_refused_own_landing_is_asked_again_once_a_second_and_our_loop_keeps_landing():
    class RefusesLanding(PointMassLink):
        def land(self, duration):
            raise LinkError("no landing here")

    class ClimbsBriefly(_ClimbsWhenLanding):  # wrong for the landing's first 0.6 s only
        def update(self, t, position, velocity, yaw, setpoint):
            if setpoint.velocity[2] < 0 and getattr(self, "landing_from", None) is None:
                self.landing_from = t
            if setpoint.velocity[2] < 0 and t - self.landing_from < 0.6:
                return super().update(t, position, velocity, yaw, setpoint)
            return PDOuterLoop.update(self, t, position, velocity, yaw, setpoint)

    report, vehicle, recorder = _fly_with_loop(ClimbsBriefly(), RefusesLanding)
    refused = [t for t, _, kind, text in recorder.events if kind == "landing" and "refused" in text]
    assert len(refused) >= 1 and np.all(np.diff(refused) >= 0.99)  # not once per cycle
    assert not vehicle.landing and vehicle.p[2] < 0.05 and report.phases[-1][1] == "DONE"  # ours landed it


@pytest.mark.parametrize("control", ["nlhinf", "onboard"])
def test_a_plan_anchored_at_the_start_flies_in_the_vehicles_own_frame(control):
    """A PX4 vehicle's local frame starts where its estimator did: with the anchor, a vehicle resting 3 m
    east, 4 m north and 0.4 m up (its height origin drifted) of the plan's start flies the plan there."""
    from flightops.fly.links.anchor import AnchoredLink

    table = _table()
    vehicle = PointMassVehicle(start=(3.0, 4.0, 0.4))
    vehicle.ground = 0.4  # the floor is where its estimate says it rests
    inner = PointMassLink(vehicle)
    link = AnchoredLink(inner, table.position[0])
    recorder = ListRecorder()
    config = ExecutorConfig(rate_hz=100, control=control, limits=FlightLimits(tracking_error_bound=0.5))
    report = FlightExecutor(link, table, config, controller=PDOuterLoop(), recorder=recorder).run()
    assert report.outcome == Outcome.COMPLETED, report.as_dict()
    assert link.anchor_offset == pytest.approx([3.0, 4.0, 0.4], abs=1e-6)
    assert any(kind == "anchor" and "(3.00, 4.00, 0.40)" in text for _, _, kind, text in recorder.events)
    assert report.tracking_rms < 0.1  # in the plan's frame
    assert vehicle.p[2] < 0.45 and not vehicle.armed


def test_without_the_anchor_the_same_vehicle_is_refused():
    with pytest.raises(PreflightRefused, match="from below the first setpoint"):
        _fly(start=(3.0, 4.0, 0.0))


def test_preflight_refuses_a_state_stream_too_slow_for_the_stale_bound():
    vehicle = PointMassVehicle()
    link = PointMassLink(vehicle)
    link.stats = lambda: LinkStats(state_rate_hz=22.0)
    ex = FlightExecutor(link, _table(), ExecutorConfig(), controller=PDOuterLoop())
    with pytest.raises(PreflightRefused, match=r"arrives at 22 Hz; the 100 ms stale-state bound needs at least 30 Hz"):
        ex.run()
    assert not vehicle.armed


def test_a_vehicle_that_moves_on_its_own_clock_flies_the_mission_on_it():
    """PX4 SITL's simulation runs in lockstep with the autopilot's clock, below real time on a busy host:
    the mission's reference advances on the vehicle's clock (here 0.8 s per executor second), so the
    mission takes 1/0.8 as long on the host and is flown at the plan's pace in the vehicle's time."""
    import dataclasses

    class SlowClockLink(PointMassLink):
        moves_on_vehicle_clock = True

        def latest_state(self):
            state = super().latest_state()
            return None if state is None else dataclasses.replace(state, vehicle_time=0.8 * state.received)

    table = _table()
    vehicle = PointMassVehicle()
    link = SlowClockLink(vehicle)
    config = ExecutorConfig(rate_hz=100, control="onboard", limits=FlightLimits(tracking_error_bound=2.0))
    report = FlightExecutor(link, table, config, controller=PDOuterLoop(), recorder=ListRecorder()).run()
    assert report.outcome == Outcome.COMPLETED, report.as_dict()
    phases = dict((p, t) for t, p in report.phases)
    assert phases["LAND"] - phases["MISSION"] == pytest.approx(table.duration / 0.8, abs=0.05)
    assert report.mission_time_flown == pytest.approx(table.duration, abs=0.05)


def test_the_mission_waits_for_a_vehicle_that_leaves_the_ground_late():
    """A PX4 vehicle spools up and leaves the ground seconds after arming: the mission starts once it is near
    the first setpoint, not when the take-off reference says, so it does not start with its failsafe tripped."""
    report, vehicle, _, recorder, _ = _fly(Faults(spool_up=6.0), control="onboard")
    assert report.outcome == Outcome.COMPLETED, report.as_dict()
    assert report.failsafes == []
    phases = dict((p, t) for t, p in report.phases)
    assert phases["MISSION"] - phases["TAKEOFF"] > 6.0  # it leaves the ground 6 s after arming
    assert report.tracking_rms < 0.1


def test_the_reports_final_state_is_read_after_the_disarm():
    """The loop's last state was taken before the disarm (armed True in this double, and on links that stream);
    the report's final state is the first one after it: disarmed, on the ground."""
    report, vehicle, link, recorder, executor = _fly()
    assert report.outcome == Outcome.COMPLETED
    final = report.final_state
    assert final is not None and final.armed is False and bool(final.landed)
    disarm_t = next(t for t, p in report.phases if p == "DISARM")
    assert final.received >= disarm_t + executor._t_zero - 1e-9
    assert report.as_dict()["final_state"]["armed"] is False
