"""The flight executor: CONNECT -> PREFLIGHT -> ARM -> TAKEOFF -> MISSION -> LAND -> DISARM.

One fixed-rate loop on a monotonic clock reads the latest state from the :class:`VehicleLink`,
takes the reference of the current phase (the setpoint file at mission time during MISSION),
checks the failsafes, and sends one command:

- ``control="nlhinf"``: our outer loop (the same code as in the simulator) turns the reference
  and the measured state into roll, pitch, yaw, yaw rate and thrust, sent as an attitude setpoint.
- ``control="onboard"``: the reference goes to the vehicle's own position controller as a
  full-state setpoint; landing is the vehicle's own.
- ``control="uploaded"``: the trajectory was written into the vehicle's memory before take-off and
  the vehicle flies it; the executor only supervises (and streams a hold point if it must).

HOLD and ABORT are reachable from every airborne phase; every transition and failsafe is an event
in the flight log. The executor knows nothing of any protocol: that is the link's job.
"""

from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass, field
from typing import Callable, Protocol, Sequence

import numpy as np

from flightops.fly.clock import Clock, MonotonicClock
from flightops.fly.link import (CAP_ATTITUDE, CAP_FULL_STATE, CAP_TRAJECTORY, AttitudeSetpoint, FullStateSetpoint,
                                LinkError, LinkState, TrajectoryPiece, VehicleLink)
from flightops.fly.phases import TRANSITIONS, Failsafe, Outcome, Phase
from flightops.fly.preflight import FlightLimits, PreflightRefused, check_vehicle
from flightops.fly.rate import LoopTiming, RateMonitor
from flightops.fly.references import HoldReference, LandingReference, MoveReference, tilt_of, yaw_of
from flightops.setpoints import Setpoint, SetpointTable

CONTROL_MODES = ("nlhinf", "onboard", "uploaded")
#: s past a landing's expected end after which the executor hands the landing to the vehicle
LANDING_GRACE = 3.0
#: how far (x the tracking-error bound) our landing may leave its reference before the vehicle lands itself
LANDING_DIVERGENCE = 2.0


class OuterLoopLike(Protocol):
    """What the executor needs of an outer loop (see ``flightops.control``)."""

    def reset(self, t: float, position, velocity, setpoint: Setpoint | None = None) -> None: ...

    def update(self, t: float, position, velocity, yaw: float, setpoint: Setpoint): ...


class Recorder(Protocol):
    """Where the executor records the flight (``flightops.flightlog`` provides the MCAP one)."""

    def state(self, t: float, log_time_ns: int, position, velocity, quaternion_wxyz, body_rates,
              battery_v: float) -> None: ...

    def setpoint(self, t: float, log_time_ns: int, setpoint: Setpoint) -> None: ...

    def command(self, t: float, log_time_ns: int, thrust: float, roll: float, pitch: float, yaw: float,
                yaw_rate: float, error, estimate) -> None: ...

    def event(self, t: float, log_time_ns: int, level: str, kind: str, text: str) -> None: ...

    def mode(self, t: float, log_time_ns: int, mode: str) -> None: ...

    def link_stats(self, t: float, log_time_ns: int, rate_hz: float, latency_s: float, loss: float) -> None: ...


class NullRecorder:
    """Records nothing (for tests that only look at the report)."""

    def __getattr__(self, name):
        return lambda *args, **kwargs: None


@dataclass(frozen=True)
class ExecutorConfig:
    """How to fly. rate_hz: the outer-loop rate; control: one of CONTROL_MODES."""

    rate_hz: float = 100.0
    control: str = "nlhinf"
    limits: FlightLimits = field(default_factory=FlightLimits)
    connect_timeout: float = 10.0
    arm_timeout: float = 5.0
    preflight_window: float = 1.0
    takeoff_settle: float = 1.0  # s after the take-off move ends before the mission starts
    landed_height: float = 0.05  # m: below this, still for landed_still s, counts as landed
    landed_still: float = 0.3


@dataclass
class FailsafeEvent:
    t: float
    failsafe: Failsafe
    detail: str


@dataclass
class FlightReport:
    """What happened, for the summary, ``--json`` and the exit code."""

    outcome: Outcome
    phases: list[tuple[float, str]]
    failsafes: list[FailsafeEvent]
    timing: LoopTiming | None
    mission_time_flown: float
    mission_duration: float
    tracking_rms: float
    tracking_max: float
    final_state: LinkState | None
    link_stats: dict
    log_path: str | None = None

    def as_dict(self) -> dict:
        final = None
        if self.final_state is not None:
            s = self.final_state
            final = {"position": s.position.tolist(), "velocity": s.velocity.tolist(), "armed": s.armed,
                     "landed": s.landed, "battery_voltage": s.battery_voltage}
        return {
            "outcome": self.outcome.name.lower(),
            "outcome_text": self.outcome.value,
            "exit_code": self.outcome.exit_code,
            "phases": [{"t": t, "phase": p} for t, p in self.phases],
            "failsafes": [{"t": e.t, "failsafe": e.failsafe.name.lower(), "text": e.failsafe.value,
                           "detail": e.detail} for e in self.failsafes],
            "loop": self.timing.as_dict() if self.timing else None,
            "mission_time_flown_s": self.mission_time_flown,
            "mission_duration_s": self.mission_duration,
            "tracking_rms_m": self.tracking_rms,
            "tracking_max_m": self.tracking_max,
            "final_state": final,
            "link": self.link_stats,
            "log": self.log_path,
        }


class FlightExecutor:
    """Fly one setpoint table over one link.

    Parameters
    ----------
    link
        The vehicle (any :class:`VehicleLink`).
    table
        The validated setpoints (``flightops.setpoints.read_setpoints`` and ``preflight.check_plan``).
    config
        Rate, control mode and limits.
    controller
        The outer loop for ``control="nlhinf"`` (ignored otherwise).
    recorder
        Where the flight is logged; ``NullRecorder()`` records nothing.
    clock
        The loop's clock; by default the link's own (the in-process simulator's lock-step clock)
        or the host's monotonic clock.
    trajectory_pieces
        The trajectory to upload for ``control="uploaded"``.
    """

    def __init__(self, link: VehicleLink, table: SetpointTable, config: ExecutorConfig,
                 controller: OuterLoopLike | None = None, recorder: Recorder | None = None,
                 clock: Clock | None = None, trajectory_pieces: Sequence[TrajectoryPiece] | None = None,
                 epoch_ns: int | None = None, on_phase: Callable[[Phase, str], None] | None = None):
        if config.control not in CONTROL_MODES:
            raise ValueError(f"control must be one of {CONTROL_MODES}")
        needed = {"nlhinf": CAP_ATTITUDE, "onboard": CAP_FULL_STATE, "uploaded": CAP_TRAJECTORY}[config.control]
        if needed not in link.capabilities:
            raise LinkError(f"the {link.name} link cannot fly --control {config.control} "
                            f"(it supports: {', '.join(sorted(link.capabilities))})")
        if config.control == "nlhinf" and controller is None:
            raise ValueError("control='nlhinf' needs a controller")
        if config.control == "uploaded" and not trajectory_pieces:
            raise ValueError("control='uploaded' needs trajectory pieces")
        self.link = link
        self.table = table
        self.config = config
        self.limits = config.limits
        self.controller = controller
        self.recorder = recorder or NullRecorder()
        self.clock = clock or getattr(link, "clock", None) or MonotonicClock()
        self.pieces = list(trajectory_pieces or [])
        self.on_phase = on_phase
        self._epoch_ns = epoch_ns if epoch_ns is not None else time.time_ns()
        self._t_zero = self.clock.now()
        self._interrupts = 0
        self._interrupt_lock = threading.Lock()
        self.phase = Phase.CONNECT
        self._phases: list[tuple[float, str]] = []
        self._failsafes: list[FailsafeEvent] = []
        self._reference = None
        self._phase_start = 0.0
        self._mission_start: float | None = None
        self._mission_time = 0.0
        self._mission_completed = False
        self._landed_since: float | None = None
        self._battery_low_since: float | None = None
        self._stale_since: float | None = None
        self._last_state_seen: float | None = None
        self._errors: list[float] = []
        self._monitor = RateMonitor(config.rate_hz)
        self._link_lost = False
        self._last_stats_log = -math.inf
        self._landing_commanded = False
        self._own_landing_refused_at = -math.inf  # clock time the link last refused the vehicle's own landing
        self._handed_over = False  # the vehicle's own controller holds while our state is stale
        self._final_state: LinkState | None = None
        self._flight_stats = None  # the newest LinkStats taken while flying

    # ------------------------------------------------------------------ public

    def request_stop(self) -> None:
        """Ctrl-C / SIGTERM: the first lands, the second stops the motors. Safe from a signal handler."""
        with self._interrupt_lock:
            self._interrupts += 1

    def run(self) -> FlightReport:
        """Fly; return the report. LinkError (connect) and PreflightRefused propagate, unarmed."""
        self._event("info", "phase", f"{Phase.CONNECT.value} over {self.link.name}")
        self._phases.append((0.0, Phase.CONNECT.name))
        self.recorder.mode(0.0, self._epoch_ns, Phase.CONNECT.name)
        try:
            self.link.connect(self.config.connect_timeout)
            self._enter(Phase.PREFLIGHT, "link up")
            states = self._collect_states(self.config.preflight_window)
            check_vehicle(states, self.table, self.limits, self.clock.now())
            if self.config.control == "uploaded":
                self.link.upload_trajectory(self.pieces, timeout=30.0)
                self._event("info", "upload", f"uploaded {len(self.pieces)} trajectory pieces")
            if self._interrupts:
                self._enter(Phase.DONE, "interrupted before arming")
                return self._report(Outcome.NOT_FLOWN)
            self._enter(Phase.ARM, "preflight passed")
            self.link.arm(self.config.arm_timeout)
        except (LinkError, PreflightRefused) as exc:
            self._event("error", "refused", str(exc))
            self._safe_close()
            raise
        try:
            self._start_takeoff()
            self._fly_loop()
        except BaseException as exc:
            # A bug or an unexpected error in the air: the vehicle must not be left flying our last
            # command. Hand it the landing (its own controller and estimator), then let the error out.
            self._emergency_landing(exc)
            raise
        self._safe_close()
        if self.phase == Phase.DONE and self._mission_completed and not self._any_landing_failsafe():
            outcome = Outcome.COMPLETED
        elif self._link_lost:
            outcome = Outcome.LINK_LOST
        elif any(e.failsafe in (Failsafe.SECOND_INTERRUPT, Failsafe.VEHICLE_CRASHED) for e in self._failsafes):
            outcome = Outcome.EMERGENCY_STOP
        else:
            outcome = Outcome.LANDED_EARLY
        return self._report(outcome)

    # ------------------------------------------------------------------ phases

    def _now(self) -> float:
        return self.clock.now() - self._t_zero

    def _log_ns(self, t: float) -> int:
        return self._epoch_ns + int(round(t * 1e9))

    def _event(self, level: str, kind: str, text: str) -> None:
        t = self._now()
        self.recorder.event(t, self._log_ns(t), level, kind, text)

    def _enter(self, phase: Phase, why: str) -> None:
        if phase == self.phase:
            return
        if phase not in TRANSITIONS[self.phase]:
            raise RuntimeError(f"illegal transition {self.phase.name} -> {phase.name}")  # a bug, not a user error
        t = self._now()
        self.phase = phase
        self._phase_start = t
        self._phases.append((t, phase.name))
        self.recorder.mode(t, self._log_ns(t), phase.name)
        self.recorder.event(t, self._log_ns(t), "info", "phase", f"{phase.name}: {phase.value} ({why})")
        if self.on_phase:
            self.on_phase(phase, why)

    def _failsafe(self, failsafe: Failsafe, detail: str = "") -> None:
        t = self._now()
        self._failsafes.append(FailsafeEvent(t, failsafe, detail))
        level = "info" if failsafe == Failsafe.LINK_RECOVERED else "warning"
        self.recorder.event(t, self._log_ns(t), level, "failsafe", f"{failsafe.name}: {failsafe.value}" +
                            (f" ({detail})" if detail else ""))

    def _any_landing_failsafe(self) -> bool:
        return bool(self._failsafes)

    def _collect_states(self, window: float) -> list[LinkState]:
        states: list[LinkState] = []
        end = self.clock.now() + window
        seen = None
        while self.clock.now() < end:
            state = self.link.latest_state()
            if state is not None and state.received != seen:
                states.append(state)
                seen = state.received
                self._record_state(state)
            self.clock.sleep_until(self.clock.now() + 0.01)
        return states

    def _start_takeoff(self) -> None:
        state = self.link.latest_state()
        ground = state.position.copy() if state is not None else self.table.position[0] * [1, 1, 0]
        t = self._now()
        goal = self.table.position[0]
        if self.controller is not None:
            self.controller.reset(t, ground, np.zeros(3))
        if self.config.control == "uploaded":
            self.link.takeoff(float(goal[2]), max(2.0, float(goal[2]) / self.limits.takeoff_speed))
        self._reference = MoveReference.between(t, ground, goal, self.limits.takeoff_speed, min_duration=2.0,
                                                 yaw=float(self.table.yaw[0]))
        self._enter(Phase.TAKEOFF, "armed")

    def _start_mission(self, t: float) -> None:
        self._mission_start = t
        self._enter(Phase.MISSION, "at the first setpoint")
        if self.config.control == "uploaded":
            self.link.start_trajectory()

    def _start_hold(self, t: float, state: LinkState | None, why: str) -> None:
        if self.phase in (Phase.HOLD, Phase.LAND, Phase.DISARM, Phase.DONE, Phase.ABORT):
            return
        current = self._reference_at(t)  # during MISSION the setpoint file's, not the take-off move's
        where = state.position.copy() if state is not None else current.position
        self._reference = HoldReference(where, yaw=float(current.yaw))
        self._enter(Phase.HOLD, why)

    def _start_landing(self, t: float, state: LinkState | None, why: str) -> None:
        if self.phase in (Phase.LAND, Phase.DISARM, Phase.DONE, Phase.ABORT):
            return
        current = self._reference_at(t) if self._reference is not None else None
        if state is not None:
            start = state.position.copy()
        else:
            start = current.position if current is not None else self.table.position[0]
        yaw = float(current.yaw) if current is not None else float(self.table.yaw[0])
        self._reference = LandingReference(t, start, self.limits.landing_speed, yaw=yaw)
        self._landing_commanded = False
        self._enter(Phase.LAND, why)

    def _abort(self, why: str) -> None:
        if self.phase in (Phase.ABORT, Phase.DONE):
            return
        try:
            self.link.emergency_stop()
        finally:
            self._enter(Phase.ABORT, why)

    # ------------------------------------------------------------------ the loop

    def _fly_loop(self) -> None:
        period = 1.0 / self.config.rate_hz
        deadline = self.clock.now()
        previous_start = None
        while self.phase not in (Phase.DONE,):
            if self.phase == Phase.ABORT:
                self._enter(Phase.DONE, "motors stopped")
                break
            start = self.clock.now()
            # A cycle that overran realigns the deadline below, so its successor starts on time: the
            # stall shows only as the gap since the previous cycle's start.
            lateness = max(0.0, start - deadline)
            if previous_start is not None:
                lateness = max(lateness, start - previous_start - period)
            previous_start = start
            self._tick(start, lateness=lateness)
            busy = self.clock.now() - start
            self._monitor.record(start, deadline, busy)
            deadline += period
            now = self.clock.now()
            if now > deadline + period:  # more than a whole period behind: skip, never burst
                deadline = now + period - ((now - deadline) % period)
            self.clock.sleep_until(deadline)

    def _tick(self, now_clock: float, lateness: float) -> None:
        t = now_clock - self._t_zero
        limits = self.limits
        state = self.link.latest_state()
        health = self.link.health()
        if health:
            self._event("warning", "link", health)

        with self._interrupt_lock:
            interrupts = self._interrupts
        if interrupts >= 2 and self.phase != Phase.ABORT:
            self._failsafe(Failsafe.SECOND_INTERRUPT)
            self._abort("second interrupt")
            return
        if interrupts == 1 and self.phase in (Phase.TAKEOFF, Phase.MISSION, Phase.HOLD):
            self._failsafe(Failsafe.INTERRUPT)
            self._start_landing(t, self._fresh(state, now_clock), "interrupted")

        age = state.age(now_clock) if state is not None else math.inf
        if state is not None and state.received != self._last_state_seen:
            self._last_state_seen = state.received
            self._record_state(state)
            self._final_state = state

        # Link lost: the vehicle's own watchdog owns it now; reconnect, then land.
        heard = self.link.last_heard()
        silence = now_clock - heard if heard is not None else math.inf
        if silence > limits.link_lost_after and self.phase.airborne:
            self._handle_link_loss(t, silence)
            return

        if lateness > limits.loop_stall_bound and self.phase in (Phase.TAKEOFF, Phase.MISSION):
            self._failsafe(Failsafe.LOOP_STALL, f"cycle started {lateness * 1000:.0f} ms late")
            self._start_hold(t, self._fresh(state, now_clock), "loop stalled")

        if age > limits.stale_state_bound:
            if self._stale_since is None:
                self._stale_since = t
                if self.phase in (Phase.TAKEOFF, Phase.MISSION):
                    self._failsafe(Failsafe.STALE_STATE, f"{age * 1000:.0f} ms old")
                    self._start_hold(t, None, "state estimate stale")
            elif t - self._stale_since > limits.stale_state_land_after and self.phase == Phase.HOLD:
                self._failsafe(Failsafe.STALE_STATE_PERSISTS, f"{age * 1000:.0f} ms old")
                self._start_landing(t, None, "state estimate stayed stale")
        else:
            self._stale_since = None

        fresh = age <= limits.stale_state_bound
        if fresh and self.phase.airborne:
            self._check_vehicle_failsafes(t, state)

        self._advance_phase(t, state, fresh)
        if self.phase in (Phase.DONE, Phase.ABORT, Phase.DISARM):
            return
        reference = self._reference_at(t)
        self._command(t, state, age, reference)
        if t - self._last_stats_log >= 1.0:
            self._last_stats_log = t
            stats = self.link.stats()
            if self.phase in (Phase.TAKEOFF, Phase.MISSION, Phase.HOLD) or self._flight_stats is None:
                # the link in flight, for the report (once closed, its one-second rates read 0; in
                # the vehicle's own landing nothing is streamed)
                self._flight_stats = stats
            self.recorder.link_stats(t, self._log_ns(t), stats.state_rate_hz, stats.latency_s, stats.loss)

    def _fresh(self, state: LinkState | None, now_clock: float) -> LinkState | None:
        if state is None or state.age(now_clock) > self.limits.stale_state_bound:
            return None
        return state

    def _check_vehicle_failsafes(self, t: float, state: LinkState) -> None:
        limits = self.limits
        meta = self.table.meta
        if tilt_of(state.quaternion) > math.radians(75.0) and self.phase != Phase.LAND:
            self._failsafe(Failsafe.VEHICLE_CRASHED, f"tilt {math.degrees(tilt_of(state.quaternion)):.0f} deg")
            self._abort("vehicle tumbled")
            return
        if meta.workspace_center is not None and meta.workspace_half_extents is not None:
            center = np.array(meta.workspace_center)
            half = np.array(meta.workspace_half_extents) + limits.geofence_margin
            delta = np.abs(state.position - center) - half
            # the floor is not a fence: take-off and landing cross it
            delta[2] = state.position[2] - (center[2] + half[2])
            if np.any(delta > 0) and self.phase != Phase.LAND:
                self._failsafe(Failsafe.GEOFENCE, f"at ({state.position[0]:.2f}, {state.position[1]:.2f}, "
                                                  f"{state.position[2]:.2f})")
                self._start_landing(t, state, "geofence breach")
                return
        if math.isfinite(limits.battery_land_v) and math.isfinite(state.battery_voltage):
            if state.battery_voltage < limits.battery_land_v:
                if self._battery_low_since is None:
                    self._battery_low_since = t
                elif t - self._battery_low_since > 0.5 and self.phase != Phase.LAND:
                    self._failsafe(Failsafe.BATTERY_LOW, f"{state.battery_voltage:.2f} V")
                    self._start_landing(t, state, "battery low")
                    return
            else:
                self._battery_low_since = None
        if self.phase == Phase.MISSION:
            reference = self._reference_at(t)
            error = float(np.linalg.norm(state.position - reference.position))
            self._errors.append(error)
            if error > limits.tracking_error_bound:
                self._failsafe(Failsafe.TRACKING_ERROR, f"{error:.2f} m (bound {limits.tracking_error_bound:.2f} m)")
                self._start_hold(t, state, "tracking error")

    def _advance_phase(self, t: float, state: LinkState | None, fresh: bool) -> None:
        cfg = self.config
        if self.phase == Phase.TAKEOFF:
            if t >= self._reference.end_time + cfg.takeoff_settle:
                self._start_mission(t)
        elif self.phase == Phase.MISSION:
            self._mission_time = t - self._mission_start
            if self._mission_time >= self.table.duration:
                self._mission_completed = True
                self._start_landing(t, state if fresh else None, "mission complete")
        elif self.phase == Phase.HOLD:
            if t - self._phase_start >= self.limits.hold_before_land:
                self._start_landing(t, state if fresh else None, "hold time over")
        elif self.phase == Phase.LAND:
            if self._is_landed(t, state, fresh):
                self._finish_landing(t)

    def _is_landed(self, t: float, state: LinkState | None, fresh: bool) -> bool:
        if state is not None and fresh:
            low = state.position[2] < self.config.landed_height and abs(state.velocity[2]) < 0.15
            if state.landed is True or low:
                if self._landed_since is None:
                    self._landed_since = t
                return t - self._landed_since >= self.config.landed_still
            self._landed_since = None
            return False
        # No state: trust the reference once it has reached the floor, with a margin.
        ref = self._reference
        return isinstance(ref, LandingReference) and t - ref.t0 > ref.expected_duration + 3.0

    def _finish_landing(self, t: float) -> None:
        if self.config.control == "nlhinf":
            self.link.send_attitude(AttitudeSetpoint(0.0, 0.0, 0.0, 0.0, 0.0))
        self._enter(Phase.DISARM, "on the ground")
        try:
            self.link.disarm(self.config.arm_timeout)
        except LinkError as exc:
            self._event("warning", "disarm", str(exc))
        self._enter(Phase.DONE, "disarmed")

    def _reference_at(self, t: float) -> Setpoint:
        if self.phase == Phase.MISSION:
            return self.table.at(t - self._mission_start)
        return self._reference.at(t)

    def _command(self, t: float, state: LinkState | None, age: float, reference: Setpoint) -> None:
        self.recorder.setpoint(t, self._log_ns(t), reference)
        control = self.config.control
        own_landing = control in ("onboard", "uploaded") and self.phase == Phase.LAND
        if own_landing:
            if not self._landing_commanded:
                self.link.land(max(2.0, self._reference.expected_duration))
                self._landing_commanded = True
            return
        if control == "uploaded" and self.phase in (Phase.TAKEOFF, Phase.MISSION):
            return  # the vehicle flies its memory; we supervise
        if control in ("onboard", "uploaded"):
            self.link.send_full_state(FullStateSetpoint(reference.position, reference.velocity,
                                                        reference.acceleration, reference.yaw))
            return
        if state is None:
            return  # nothing to control with yet; the vehicle's watchdog keeps it safe
        if self._landing_commanded:
            return  # the vehicle owns the landing now
        stale = age > self.limits.stale_state_bound
        if self.phase == Phase.LAND and (stale or self._handed_over):
            # We cannot close the loop on the ground, or the vehicle's controller holds already.
            self._vehicle_lands_itself("state stale" if stale else "after holding on its own controller")
            return
        if self.phase == Phase.LAND:
            # Defence in depth: a landing is the last thing our loop flies, so if the vehicle moves
            # away from the landing reference instead of following it (an outer loop gone wrong: a
            # wound-up loop once climbed to 14 m through a landing), the vehicle's own controller,
            # with its own estimate, lands it.
            off = float(np.linalg.norm(state.position - reference.position))
            if off > LANDING_DIVERGENCE * self.limits.tracking_error_bound:
                if self._vehicle_lands_itself(f"the landing is {off:.2f} m off its reference"):
                    return
        if self.phase == Phase.LAND and t - self._reference.t0 > self._reference.expected_duration + LANDING_GRACE:
            # Our landing has not reached the ground: the vehicle may have left the mode that takes our
            # commands (a PX4 failsafe switched it to Hold). Hand the landing to the vehicle.
            self._vehicle_lands_itself(f"not on the ground {LANDING_GRACE:.0f} s after the landing should have ended")
            return
        if stale and CAP_FULL_STATE in self.link.capabilities:
            # Our copy of the estimate is stale, the vehicle's own is not. (A ground loop flying a
            # frozen estimate for a second diverges: dead reckoning drove a simulated Crazyflie into
            # the floor at 1.8 m/s, and an x500 climbing at 1.2 m/s into the ground at 5 m/s.)
            self._handed_over = True
        if self._handed_over:
            # The vehicle's position controller holds the reference until the landing, which it flies
            # itself; our loop does not take a moving vehicle back mid-air (a reset output-feedback
            # loop starts its estimate from nothing, and a stale one from the past).
            self.link.send_full_state(FullStateSetpoint(reference.position, reference.velocity,
                                                        reference.acceleration, reference.yaw))
            return
        position, velocity = state.position, state.velocity
        if stale:
            # A link without an onboard position controller: no feedback on a stale estimate, so fly
            # the reference open loop (level hover in HOLD) until the estimate returns or we land.
            position, velocity = reference.position, reference.velocity
        command = self.controller.update(t, position, velocity, yaw_of(state.quaternion), reference)
        self.link.send_attitude(AttitudeSetpoint(command.roll, command.pitch, command.yaw, command.yaw_rate,
                                                 command.thrust))
        self.recorder.command(t, self._log_ns(t), command.thrust, command.roll, command.pitch, command.yaw,
                              command.yaw_rate, getattr(command, "error", None), getattr(command, "estimate", None))

    def _vehicle_lands_itself(self, why: str) -> bool:
        """Command the vehicle's own landing (once); if the link refuses, our loop keeps landing it.

        True once the vehicle owns the landing. A refused landing is asked again at most once a second.
        """
        if self._landing_commanded:
            return True
        if self.clock.now() - self._own_landing_refused_at < 1.0:
            return False
        try:
            self.link.land(max(2.0, self._reference.expected_duration))
        except LinkError as exc:
            self._own_landing_refused_at = self.clock.now()
            self._event("warning", "landing", f"{why}: the vehicle's own landing was refused ({exc}); landing it")
            return False
        self._landing_commanded = True
        self._event("warning", "landing", f"{why}: the vehicle lands itself")
        return True

    def _handle_link_loss(self, t: float, age: float) -> None:
        if not self._link_lost:
            self._link_lost = True
            self._failsafe(Failsafe.LINK_LOST, f"no state for {age:.2f} s; the vehicle's own failsafe takes over")
        deadline = self.clock.now() + self.limits.link_reconnect_timeout
        while self.clock.now() < deadline:
            with self._interrupt_lock:
                if self._interrupts >= 2:
                    break
            try:
                self.link.connect(min(2.0, max(0.1, deadline - self.clock.now())))
            except LinkError:
                self.clock.sleep_until(self.clock.now() + 0.2)
                continue
            state = self.link.latest_state()
            if state is not None and state.age(self.clock.now()) <= self.limits.stale_state_bound:
                self._link_lost = False
                self._failsafe(Failsafe.LINK_RECOVERED, "landing")
                self._stale_since = None
                t_now = self._now()
                self._start_landing(t_now, state, "link recovered")
                if self.controller is not None:  # in case our loop must land it after all
                    self.controller.reset(t_now, state.position, state.velocity, self._reference.at(t_now))
                # The vehicle lands itself: that needs the link for one command, not for every cycle of
                # a landing over a link that has just failed, and our loop's state is from before the
                # outage (the vehicle flew its own failsafe meanwhile).
                self._vehicle_lands_itself("link recovered")
                return
        # It did not come back: the vehicle's watchdog has stopped it. Nothing more we can do.
        self._event("error", "link", "the link did not come back; the vehicle's own failsafe has it")
        self.phase = Phase.DONE
        self._phases.append((self._now(), Phase.DONE.name))

    # ------------------------------------------------------------------ bookkeeping

    def _record_state(self, state: LinkState) -> None:
        t = state.received - self._t_zero
        self.recorder.state(t, self._log_ns(t), state.position, state.velocity, state.quaternion, state.body_rates,
                            state.battery_voltage)

    def _emergency_landing(self, exc: BaseException) -> None:
        self._event("error", "executor", f"the flight loop failed ({type(exc).__name__}: {exc}); "
                                         "the vehicle lands itself")
        try:
            self.link.land(5.0)
        except Exception as land_exc:  # then the vehicle's own failsafe (setpoint loss) takes over
            self._event("error", "executor", f"the vehicle's own landing was refused too: {land_exc}")
        self._safe_close()

    def _safe_close(self) -> None:
        try:
            self.link.close()
        except Exception as exc:  # closing must never hide the flight's outcome
            self._event("warning", "link", f"closing the link failed: {exc}")

    def _report(self, outcome: Outcome) -> FlightReport:
        errors = np.array(self._errors) if self._errors else np.zeros(1)
        try:
            stats = self._flight_stats or self.link.stats()
            link_stats = {"state_rate_hz": stats.state_rate_hz, "command_rate_hz": stats.command_rate_hz,
                          "latency_s": stats.latency_s, "loss": stats.loss}
        except Exception:
            link_stats = {}
        return FlightReport(
            outcome=outcome, phases=self._phases, failsafes=self._failsafes,
            timing=self._monitor.timing() if self._monitor._n else None,
            mission_time_flown=self._mission_time, mission_duration=self.table.duration,
            tracking_rms=float(np.sqrt(np.mean(errors**2))), tracking_max=float(errors.max()),
            final_state=self._final_state, link_stats=link_stats)
