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

Who commands the vehicle is one explicit state (:class:`~flightops.fly.phases.Commander`), chosen
every cycle by :meth:`FlightExecutor._choose_commander` and logged at each change: our loop, the
vehicle's position controller tracking our reference, the vehicle on its own, or nobody. A stale
state estimate or a lost link changes the commander, not the mission:

- a state older than ``stale_state_bound``: a STALE_STATE event; with ``--control nlhinf`` the
  vehicle's own position controller tracks the mission reference until the state has been fresh for
  ``stale_state_recovery`` s, then our loop takes it back (reset at the measured state); in the
  other modes the vehicle tracks or flies on as before. A state stale for ``stale_state_land_after``
  s lands the vehicle. So a single late packet never ends a flight, and a real loss still does.
- nothing heard for ``link_lost_after`` s: LINK_LOST, and the vehicle is asked to land itself every
  ``LANDING_ASK_PERIOD`` s until the link is back (a lossy link carries one ask, and the vehicle's own
  landing needs no link). A vehicle flying its uploaded trajectory flies on. The loop never blocks
  on it; a link that reports its connection gone is reconnected every ``RECONNECT_PERIOD`` s, and one
  silent for ``link_reconnect_timeout`` s ends the flight as LINK_LOST, with the transition logged.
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
from flightops.fly.own_landing import OwnLandingWatch
from flightops.fly.phases import TRANSITIONS, Commander, Failsafe, Outcome, Phase
from flightops.fly.preflight import FlightLimits, PreflightRefused, check_vehicle
from flightops.fly.rate import LoopTiming, RateMonitor
from flightops.fly.references import (AsideLandingReference, HoldReference, LandingReference, MoveReference,
                                      PathStopReference, braking_advance, tilt_of, yaw_of)
from flightops.setpoints import Setpoint, SetpointTable

CONTROL_MODES = ("nlhinf", "onboard", "uploaded")
#: s past a landing's expected end after which the executor hands the landing to the vehicle
LANDING_GRACE = 3.0
#: how far (x the tracking-error bound) our landing may leave its reference before the vehicle lands itself
LANDING_DIVERGENCE = 2.0
#: s between two asks for the vehicle's own landing while the link is down or degraded (a lossy link carries one)
LANDING_ASK_PERIOD = 0.1
#: s between two asks for its own landing to a vehicle that refused it, while the ground station lands it
LANDING_REASK_PERIOD = 5.0
#: the link is degraded when it loses more than this share of its packets (as it measures them)
LINK_DEGRADED_LOSS = 0.5
#: s between two looks at the link's rates, and the window a link measures its rates over (LinkStats)
LINK_WATCH_PERIOD = 0.1
RATE_WINDOW = 1.0
#: s between two reconnect attempts of a link that reports its connection gone
RECONNECT_PERIOD = 2.0
#: s the executor waits after the disarm for a state that says so (the report's final state)
FINAL_STATE_WAIT = 1.0


class OuterLoopLike(Protocol):
    """What the executor needs of an outer loop (see ``flightops.control``)."""

    def reset(self, t: float, position, velocity, setpoint: Setpoint | None = None) -> None: ...

    def update(self, t: float, position, velocity, yaw: float, setpoint: Setpoint): ...


class Recorder(Protocol):
    """Where the executor records the flight (``flightops.flightlog`` provides the MCAP one)."""

    def state(self, t: float, log_time_ns: int, position, velocity, quaternion_wxyz, body_rates,
              battery_v: float, vehicle_stamp: float | None = None) -> None: ...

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
    prepare_timeout: float = 10.0  # s for the vehicle's estimator to settle (VehicleLink.prepare)
    arm_timeout: float = 5.0
    preflight_window: float = 1.0
    takeoff_settle: float = 1.0  # s after the take-off move ends before the mission starts
    #: s more the take-off waits for a vehicle that is not yet near the first setpoint (PX4 spools up and
    #: leaves the ground late); then the mission starts anyway and the tracking failsafe judges
    takeoff_patience: float = 5.0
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


#: the preflight's findings a person should read before the vehicle arms (said through ``announce``)
ANNOUNCED_EVENTS = frozenset({"anchor", "vehicle_failsafes"})
#: What of a link's ``stats().extra`` the report carries: the rates the vehicle granted, where the plan was
#: anchored (and how, and how far the vehicle's GPS origin put it from there), the hover thrust the thrust map used
REPORTED_LINK_EXTRAS = ("rates_requested", "anchor_offset_m", "anchor", "anchor_geo_disagreement_m", "hover_thrust",
                        "hover_thrust_from_vehicle", "thr_mdl_fac")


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
        self.announce: Callable[[str], None] | None = None  # says the preflight findings (ANNOUNCED_EVENTS) to a person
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
        self._mission_start_vehicle: float | None = None  # the vehicle's clock at the mission's start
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
        self._own_landing = False  # the vehicle lands itself: asked for, not refused
        self._own_landing_refused_at = -math.inf  # clock time the link last refused the vehicle's own landing
        self._landing_asked_at = -math.inf  # clock time of the last ask
        self._landing_watch = OwnLandingWatch(getattr(link, "own_landing_modes", None))
        self._commander = Commander.NOBODY
        self._fresh_since: float | None = None  # t at which a stale state became fresh again
        self._link_lost_at: float | None = None  # clock time the link fell silent
        self._last_reconnect = -math.inf
        self._link_degraded = False
        self._heard_again_at = -math.inf  # clock time the link was heard again after a silence
        self._last_link_watch = -math.inf
        self._asked_while_heard = False  # the vehicle was asked to land itself over a link that was alive
        self._final_state: LinkState | None = None
        self._flight_stats = None  # the newest LinkStats taken while flying
        # a fleet's requests (request_hold / request_resume / request_land), read once a cycle
        self._fleet_wants_hold = False
        self._fleet_land_why: str | None = None
        self._fleet_hold_why = "fleet hold"
        self._fleet_hold_ramp = 0.0  # s: a fleet hold from MISSION brakes along the path over this (0: on the spot)
        self._fleet_land_spot: tuple[float, float] | None = None  # (x, y) m: land there (moving level first)
        self._fleet_failsafe: Failsafe | None = None  # recorded when a fleet request is acted on (Ctrl-C's INTERRUPT)
        self._fleet_holding: tuple[Phase, float, float] | None = None  # (the phase held, when, its ramp s)

    # ------------------------------------------------------------------ public

    def request_stop(self) -> None:
        """Ctrl-C / SIGTERM: the first lands, the second stops the motors. Safe from a signal handler."""
        with self._interrupt_lock:
            self._interrupts += 1

    def request_hold(self, why: str = "fleet hold", ramp: float = 0.0, failsafe: Failsafe | None = None) -> None:
        """A fleet's hold (thread-safe): from TAKEOFF or MISSION the vehicle holds at its current
        *setpoint* (not its measured position) and the mission's time stops, until
        :meth:`request_resume`; unlike a failsafe's hold it does not land by itself after
        ``hold_before_land``. With ``ramp`` s > 0 a hold from MISSION brakes along the path instead
        (:class:`~flightops.fly.references.PathStopReference`: the mission's time slows to a stop over
        ``ramp`` s, advancing ``ramp / 2``), unless the vehicle flies its uploaded trajectory. Asked before
        take-off, the take-off holds at its first cycle. A vehicle already holding on its own failsafe,
        or landing, is left to it. ``failsafe`` (Ctrl-C's INTERRUPT) is recorded when the hold begins."""
        with self._interrupt_lock:
            self._fleet_wants_hold = True
            self._fleet_hold_why = why
            self._fleet_hold_ramp = float(ramp)
            if failsafe is not None:
                self._fleet_failsafe = failsafe

    def request_resume(self) -> None:
        """End a fleet hold (thread-safe): the take-off or the mission goes on where it stopped."""
        with self._interrupt_lock:
            self._fleet_wants_hold = False

    def request_land(self, why: str = "fleet landing", spot=None, failsafe: Failsafe | None = None) -> None:
        """Land now (thread-safe; as a failsafe's landing): straight down from wherever the vehicle is, or with
        ``spot`` (x, y) m first level to above it, then down there (a fleet's landing plan,
        :mod:`flightops.fly.fleet_landing`). ``failsafe`` is recorded when the landing begins."""
        with self._interrupt_lock:
            self._fleet_land_why = why
            self._fleet_land_spot = None if spot is None else (float(spot[0]), float(spot[1]))
            if failsafe is not None:
                self._fleet_failsafe = failsafe

    @property
    def fleet_holding(self) -> bool:
        """Whether the vehicle is in a fleet hold (:meth:`request_hold`)."""
        return self._fleet_holding is not None

    @property
    def mission_time(self) -> float:
        """Mission time flown so far (s)."""
        return self._mission_time

    def run(self) -> FlightReport:
        """Fly; return the report. LinkError (connect) and PreflightRefused propagate, unarmed."""
        self._event("info", "phase", f"{Phase.CONNECT.value} over {self.link.name}")
        self._phases.append((0.0, Phase.CONNECT.name))
        self.recorder.mode(0.0, self._epoch_ns, Phase.CONNECT.name)
        try:
            self.link.connect(self.config.connect_timeout)
            self._enter(Phase.PREFLIGHT, "link up")
            self.link.prepare(self.config.prepare_timeout, own_tracking=self.config.control in ("onboard", "uploaded"))
            failsafes = getattr(self.link, "failsafe_report", None)
            if failsafes:
                self._event("info", "vehicle_failsafes", failsafes)
            anchor = getattr(self.link, "anchor_offset", None)
            if anchor is not None:
                how = getattr(self.link, "anchor_description", "the plan anchored")
                self._event("info", "anchor", f"{how}: its frame is the vehicle's "
                            f"local frame minus ({anchor[0]:.2f}, {anchor[1]:.2f}, {anchor[2]:.2f}) m")
            states = self._collect_states(self.config.preflight_window)
            check_vehicle(states, self.table, self.limits, self.clock.now(), self.link.stats().state_rate_hz)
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
        if self._interrupts:  # Ctrl-C while arming: do not take off
            self._enter(Phase.DISARM, "interrupted while arming")
            try:
                self.link.disarm(self.config.arm_timeout)
            except LinkError as exc:
                self._event("warning", "disarm", str(exc))
            self._enter(Phase.DONE, "disarmed")
            self._safe_close()
            return self._report(Outcome.NOT_FLOWN)
        try:
            self._start_takeoff()
            self._fly_loop()
        except BaseException as exc:
            # A bug or an unexpected error in the air: the vehicle must not be left flying our last
            # command. Hand it the landing (its own controller and estimator), then let the error out.
            self._emergency_landing(exc)
            raise
        self._safe_close()
        emergency = any(e.failsafe in (Failsafe.SECOND_INTERRUPT, Failsafe.VEHICLE_CRASHED) for e in self._failsafes)
        if self._link_lost:
            outcome = Outcome.LINK_LOST
        elif emergency:
            outcome = Outcome.EMERGENCY_STOP
        elif self.phase == Phase.DONE and self._mission_completed:
            outcome = Outcome.COMPLETED  # flown to the end and landed: recovered failsafes do not change that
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
        if kind in ANNOUNCED_EVENTS and self.announce is not None:
            self.announce(f"preflight: {text}")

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
        if self._on_vehicle_clock():
            self._mission_start_vehicle = self._vehicle_clock()

    def _on_vehicle_clock(self) -> bool:
        """Whether the mission runs on the vehicle's clock: a trajectory it flies from its own memory, and a
        vehicle whose link says it moves on its clock (``moves_on_vehicle_clock``: PX4, whose SITL
        simulation runs in lockstep with the autopilot's clock, below real time on a busy host)."""
        return self.config.control == "uploaded" or bool(getattr(self.link, "moves_on_vehicle_clock", False))

    def _vehicle_clock(self) -> float | None:
        """The vehicle's clock now (s): the newest state's timestamp plus the time since it arrived; None
        without one."""
        state = self.link.latest_state()
        return None if state is None else state.vehicle_clock(self.clock.now())

    def _mission_elapsed(self, t: float) -> float:
        """Mission time (s) at executor time ``t``. A vehicle flying its uploaded trajectory flies it on its
        own clock, so it is supervised on that clock: the SITL firmware's runs some per cent slow on a
        busy host (its clock is the scheduler's tick count), and on the host's clock its trajectory
        would seem to fall further behind every second. So is a vehicle that moves on its clock
        (:meth:`_on_vehicle_clock`); on a real vehicle the two clocks agree and nothing changes."""
        if self._mission_start_vehicle is not None:
            now = self._vehicle_clock()
            if now is not None:
                return now - self._mission_start_vehicle
        return t - self._mission_start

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
        self._enter(Phase.LAND, why)

    def _fleet_requests(self, t: float, state: LinkState | None) -> None:
        """Act on a fleet's requests (:meth:`request_hold`, :meth:`request_resume`, :meth:`request_land`)."""
        with self._interrupt_lock:
            wants_hold, land_why = self._fleet_wants_hold, self._fleet_land_why
            hold_why, ramp, spot = self._fleet_hold_why, self._fleet_hold_ramp, self._fleet_land_spot
            failsafe = self._fleet_failsafe
        if self._fleet_holding is not None and self.phase != Phase.HOLD:
            self._fleet_holding = None  # a failsafe or Ctrl-C ended the hold (it lands)
        acting = ((land_why is not None and self.phase in (Phase.TAKEOFF, Phase.MISSION, Phase.HOLD))
                  or (wants_hold and self._fleet_holding is None and self.phase in (Phase.TAKEOFF, Phase.MISSION)))
        if acting and failsafe is not None:
            with self._interrupt_lock:
                self._fleet_failsafe = None
            self._failsafe(failsafe, "the fleet's")
        if land_why is not None and self.phase in (Phase.TAKEOFF, Phase.MISSION, Phase.HOLD):
            self._fleet_holding = None
            if spot is None:
                self._start_landing(t, state, land_why)
            else:
                self._start_landing_aside(t, state, spot, land_why)
            return
        if wants_hold and self._fleet_holding is None and self.phase in (Phase.TAKEOFF, Phase.MISSION):
            held = self.phase
            current = self._reference_at(t)
            if held == Phase.MISSION and ramp > 0.0 and self.config.control != "uploaded":
                self._reference = PathStopReference(self.table, t, self._mission_elapsed(t), ramp)
            else:
                self._reference = HoldReference(current.position.copy(), yaw=float(current.yaw))
                ramp = 0.0
            self._fleet_holding = (held, t, ramp)
            self._enter(Phase.HOLD, hold_why)
        elif not wants_hold and self._fleet_holding is not None and self.phase == Phase.HOLD:
            held, since, ramp = self._fleet_holding
            self._fleet_holding = None
            where = self._reference.at(t)
            if held == Phase.MISSION:
                # the mission's time stood still while it held, less what it advanced braking along the path
                pause = (t - since) - braking_advance(t - since, ramp)
                self._mission_start += pause
                if self._mission_start_vehicle is not None:
                    self._mission_start_vehicle += pause
                self._enter(Phase.MISSION, f"fleet hold over after {t - since:.2f} s")
            else:
                self._reference = MoveReference.between(t, where.position, self.table.position[0],
                                                        self.limits.takeoff_speed, min_duration=1.0,
                                                        yaw=float(self.table.yaw[0]))
                self._enter(Phase.TAKEOFF, f"fleet hold over after {t - since:.2f} s")

    def _start_landing_aside(self, t: float, state: LinkState | None, spot, why: str) -> None:
        """Land at ``spot`` (x, y) m: level from where the vehicle is (its reference while holding) to above it,
        then straight down (at the take-off's speed level, the landing's down)."""
        if self.phase in (Phase.LAND, Phase.DISARM, Phase.DONE, Phase.ABORT):
            return
        current = self._reference_at(t)
        start = current.position.copy() if self.phase == Phase.HOLD or state is None else state.position.copy()
        self._reference = AsideLandingReference.via(t, start, spot, self.limits.takeoff_speed,
                                                    self.limits.landing_speed, yaw=float(current.yaw))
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
        self._fleet_requests(t, self._fresh(state, now_clock))

        age = state.age(now_clock) if state is not None else math.inf
        if state is not None and state.received != self._last_state_seen:
            self._last_state_seen = state.received
            self._record_state(state)
            self._final_state = state

        heard = self.link.last_heard()
        silence = now_clock - heard if heard is not None else math.inf
        if self.phase.airborne and silence > limits.link_lost_after:
            self._link_silent(t, now_clock, silence)
            return
        if self._link_lost and silence <= limits.link_lost_after:
            self._link_back(t, self._fresh(state, now_clock))
        self._watch_link_quality(t, now_clock, state)

        if lateness > limits.loop_stall_bound and self.phase in (Phase.TAKEOFF, Phase.MISSION):
            self._failsafe(Failsafe.LOOP_STALL, f"cycle started {lateness * 1000:.0f} ms late")
            self._start_hold(t, self._fresh(state, now_clock), "loop stalled")

        self._watch_staleness(t, age)
        fresh = age <= limits.stale_state_bound
        if fresh and self.phase.airborne:
            self._check_vehicle_failsafes(t, state)

        self._advance_phase(t, state, fresh)
        if self.phase in (Phase.DONE, Phase.ABORT, Phase.DISARM):
            return
        if fresh and self.phase == Phase.LAND:
            if self._own_landing:
                refused = self._landing_watch.check(now_clock, state.mode)
                if refused:
                    self._land_it_ourselves(t, state, refused)
            elif self._landing_watch.refused:
                self._ask_again_while_landing_it(now_clock, state)
        reference = self._reference_at(t)
        stale = age > limits.stale_state_bound
        self._set_commander(self._choose_commander(t, state, stale, reference))
        self._command(t, state, stale, reference)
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
            settled = self._reference.end_time + cfg.takeoff_settle
            if t >= settled and (self._near_first_setpoint(state if fresh else None)
                                 or t >= settled + cfg.takeoff_patience):
                self._start_mission(t)
        elif self.phase == Phase.MISSION:
            self._mission_time = self._mission_elapsed(t)
            if self._mission_time >= self.table.duration:
                self._mission_completed = True
                self._start_landing(t, state if fresh else None, "mission complete")
        elif self.phase == Phase.HOLD:
            if isinstance(self._reference, PathStopReference):
                self._mission_time = self._reference.mission_time(t)  # braking along the path
            if self._fleet_holding is None and t - self._phase_start >= self.limits.hold_before_land:
                self._start_landing(t, state if fresh else None, "hold time over")
        elif self.phase == Phase.LAND:
            if self._is_landed(t, state, fresh):
                self._finish_landing(t)

    def _near_first_setpoint(self, state: LinkState | None) -> bool:
        """Within half the tracking-error bound of the mission's first setpoint (so that the mission does not
        start with its failsafe half tripped)."""
        if state is None:
            return False
        off = float(np.linalg.norm(state.position - self.table.position[0]))
        return off <= 0.5 * self.limits.tracking_error_bound

    def _is_landed(self, t: float, state: LinkState | None, fresh: bool) -> bool:
        if state is not None and fresh:
            # The vehicle's own land detector where its link reports one (PX4's EXTENDED_SYS_STATE): a
            # height figure alone cuts the thrust in the air when the estimator's height origin has drifted.
            low = state.position[2] < self.config.landed_height and abs(state.velocity[2]) < 0.15
            on_ground = state.landed if state.landed is not None else low
            if on_ground:
                if self._landed_since is None:
                    self._landed_since = t
                return t - self._landed_since >= self.config.landed_still
            self._landed_since = None
            return False
        # No state: trust the reference once it has reached the floor, with a margin.
        ref = self._reference
        return isinstance(ref, (LandingReference, AsideLandingReference)) and t - ref.t0 > ref.expected_duration + 3.0

    def _finish_landing(self, t: float) -> None:
        if self.config.control == "nlhinf":
            self.link.send_attitude(AttitudeSetpoint(0.0, 0.0, 0.0, 0.0, 0.0))
        self._enter(Phase.DISARM, "on the ground")
        try:
            self.link.disarm(self.config.arm_timeout)
        except LinkError as exc:
            self._event("warning", "disarm", str(exc))
            state = self.link.latest_state()
            if state is not None and state.landed is True and state.armed:
                # on the ground by the vehicle's own land detector, and still armed: stop the motors there
                self._event("warning", "disarm", "the vehicle is on the ground and still armed: motors stopped")
                self.link.emergency_stop()
        self._read_final_state()
        self._enter(Phase.DONE, "disarmed")

    def _read_final_state(self) -> None:
        """The report's ``final_state`` is the vehicle's word *after* the disarm: the newest state received once
        the disarm returned, waited for up to :data:`FINAL_STATE_WAIT` s (the loop's last state was taken
        before the disarm, and said armed). A link whose stream stops at the disarm keeps the last one
        (logged as a warning)."""
        since = self.clock.now()
        period = 1.0 / self.config.rate_hz
        while True:
            state = self.link.latest_state()
            if state is not None and state.received >= since - 1e-9 and state.received != self._last_state_seen:
                self._last_state_seen = state.received
                self._record_state(state)
                self._final_state = state
                if state.armed is not True:
                    return
            if self.clock.now() - since >= FINAL_STATE_WAIT:
                self._event("warning", "disarm", f"no disarmed state within {FINAL_STATE_WAIT:g} s of the disarm: "
                                                 "the report's final state is the last one received")
                return
            self.clock.sleep_until(self.clock.now() + period)

    def _reference_at(self, t: float) -> Setpoint:
        if self.phase == Phase.MISSION:
            return self.table.at(self._mission_elapsed(t))
        return self._reference.at(t)

    # ------------------------------------------------------------------ staleness and the link

    def _watch_staleness(self, t: float, age: float) -> None:
        """STALE_STATE when the state gets older than the bound (the flight goes on: see the module
        docstring), STALE_STATE_PERSISTS and a landing when it stays stale; note when it is fresh again."""
        limits = self.limits
        if age > limits.stale_state_bound:
            flying = self.phase in (Phase.TAKEOFF, Phase.MISSION, Phase.HOLD)
            if self._stale_since is None:
                self._stale_since = t
                self._fresh_since = None
                if flying:
                    self._failsafe(Failsafe.STALE_STATE, f"{age * 1000:.0f} ms old")
            elif t - self._stale_since > limits.stale_state_land_after and flying:
                self._failsafe(Failsafe.STALE_STATE_PERSISTS, f"{age * 1000:.0f} ms old")
                self._start_landing(t, None, "state estimate stayed stale")
        elif self._stale_since is not None:
            self._stale_since = None
            self._fresh_since = t

    def _link_silent(self, t: float, now_clock: float, silence: float) -> None:
        """Nothing heard for ``link_lost_after`` s: the vehicle lands itself (asked again and again) or, on
        its uploaded trajectory, flies on; the loop goes on, and gives up after ``link_reconnect_timeout``."""
        limits = self.limits
        if not self._link_lost:
            self._link_lost = True
            self._link_lost_at = now_clock
            self._failsafe(Failsafe.LINK_LOST, f"nothing heard for {silence:.2f} s")
        if self.config.control == "uploaded" and self.phase in (Phase.TAKEOFF, Phase.MISSION):
            self._set_commander(Commander.VEHICLE_FLIES, "the link is down: the vehicle flies its uploaded trajectory")
            self._advance_phase(t, None, False)  # the mission's time goes on; at its end the vehicle is asked to land
        else:
            self._start_landing(t, None, "link lost")
            self._ask_vehicle_landing("the link is down", repeat=True)
            self._set_commander(Commander.VEHICLE_FLIES, "the link is down")
        if now_clock - self._last_reconnect >= RECONNECT_PERIOD and not self._link_alive():
            self._last_reconnect = now_clock
            try:
                self.link.connect(1.0)
            except LinkError as exc:
                self._event("warning", "link", f"reconnect failed: {exc}")
        if now_clock - self._link_lost_at > limits.link_reconnect_timeout:
            self._event("error", "link", f"the link did not come back within {limits.link_reconnect_timeout:g} s; "
                                         "the vehicle's own landing or failsafe has it")
            self._start_landing(t, None, "link lost")
            self._set_commander(Commander.NOBODY, "the link did not come back")
            self._enter(Phase.DONE, "the link did not come back")

    def _link_alive(self) -> bool:
        """Whether the link still holds its connection (it says so in its stats; True if it does not say)."""
        try:
            return bool(self.link.stats().extra.get("link_alive", True))
        except Exception:
            return True

    def _link_back(self, t: float, state: LinkState | None) -> None:
        """The link answers again. Where the vehicle was asked to land itself over a link that still worked,
        that landing goes on (one more ask). After a sudden silence none of the asks got through: with
        our loop (nlhinf) it takes the vehicle back, reset at the measured state, and lands it from where
        it is (the Crazyflie's own position controller, cold after attitude streaming, dropped a vehicle
        that its watchdog had levelled at 1.1 m/s when handed the landing); otherwise the vehicle is asked
        once more."""
        self._link_lost = False
        self._heard_again_at = self.clock.now()
        self._failsafe(Failsafe.LINK_RECOVERED, f"heard again after {self.clock.now() - self._link_lost_at:.2f} s")
        if self.phase != Phase.LAND:
            return
        if (self.config.control == "nlhinf" and not self._asked_while_heard and state is not None
                and self._commander != Commander.OUR_LOOP):
            self._own_landing = False
            self._reference = LandingReference(t, state.position.copy(), self.limits.landing_speed,
                                               yaw=float(self._reference.at(t).yaw))
            self.controller.reset(t, state.position, state.velocity, self._reference.at(t))
            self._set_commander(Commander.OUR_LOOP, "the link came back: our loop lands the vehicle from where it is")
        elif self._own_landing:
            self._ask_vehicle_landing("the link came back", repeat=True, force=True)

    def _watch_link_quality(self, t: float, now_clock: float, state: LinkState | None) -> None:
        """LINK_DEGRADED when the link loses more than LINK_DEGRADED_LOSS of its packets over the last
        second (its ``stats().loss``): a link that loses most of its packets is about to be lost, and
        while it still carries some, the vehicle is asked to land itself (its own landing needs no link
        afterwards: the Crazyflie's commander watchdog stops the motors 2 s after the last streamed
        setpoint, its high-level commander's landing has no watchdog). A vehicle flying its uploaded
        trajectory flies on. The loss is the link's measure, not the state rate: a stalled estimate
        (no states, the link fine) is a stale state, not a degraded link; a link that cannot tell
        (loss NaN, as MAVSDK's) leaves it to the vehicle's own failsafes."""
        if now_clock - self._last_link_watch < LINK_WATCH_PERIOD or not self.phase.airborne:
            return
        if now_clock - self._heard_again_at < RATE_WINDOW:
            return  # the link's one-second figures still count the silence it just came out of
        self._last_link_watch = now_clock
        loss = self.link.stats().loss
        if not math.isfinite(loss):
            return
        degraded = loss > LINK_DEGRADED_LOSS
        if degraded and not self._link_degraded:
            if self.config.control == "uploaded" and self.phase in (Phase.TAKEOFF, Phase.MISSION):
                return
            self._failsafe(Failsafe.LINK_DEGRADED, f"{loss:.0%} of its packets lost")
            self._start_landing(t, self._fresh(state, now_clock), "link degraded")
        self._link_degraded = degraded
        if degraded and self.phase == Phase.LAND and self._ask_vehicle_landing("the link is degraded", repeat=True):
            self._set_commander(Commander.VEHICLE_FLIES, "the link is degraded")

    # ------------------------------------------------------------------ who commands, and what

    def _set_commander(self, commander: Commander, why: str = "") -> None:
        if commander == self._commander:
            return
        self._commander = commander
        self._event("info", "commander", f"{commander.name}: {commander.value}" + (f" ({why})" if why else ""))

    def _choose_commander(self, t: float, state: LinkState | None, stale: bool, reference: Setpoint) -> Commander:
        """Who commands the vehicle this cycle (asking the vehicle to land itself where it must)."""
        phase, control = self.phase, self.config.control
        if not phase.airborne:
            return Commander.NOBODY
        if self._own_landing:
            return Commander.VEHICLE_FLIES
        if phase == Phase.LAND:
            why = "" if self._landing_watch.refused else self._why_the_vehicle_lands(t, state, stale, reference)
            if why and self._ask_vehicle_landing(why):
                return Commander.VEHICLE_FLIES
        if control == "uploaded":
            return Commander.VEHICLE_FLIES if phase in (Phase.TAKEOFF, Phase.MISSION) else Commander.VEHICLE_TRACKS
        if control == "onboard":
            return Commander.VEHICLE_TRACKS
        if CAP_FULL_STATE not in self.link.capabilities:
            return Commander.OUR_LOOP  # flown open loop on the reference while stale (see _command)
        if stale:
            # Our copy of the estimate is stale, the vehicle's own is not: its controller tracks the
            # reference. (A ground loop flying a frozen estimate for a second diverges: dead reckoning
            # drove a simulated Crazyflie into the floor at 1.8 m/s.)
            return Commander.VEHICLE_TRACKS
        if self._commander == Commander.VEHICLE_TRACKS:
            recovered = self._fresh_since is not None and t - self._fresh_since >= self.limits.stale_state_recovery
            if not recovered or phase == Phase.LAND or state is None:
                return Commander.VEHICLE_TRACKS
            # take the vehicle back, our loop reset at the measured state (its estimate starts at the true error)
            self.controller.reset(t, state.position, state.velocity, reference)
            self._failsafe(Failsafe.STALE_STATE_CLEARED, f"our loop takes the vehicle back after "
                                                         f"{t - self._fresh_since:.2f} s of fresh state")
        return Commander.OUR_LOOP

    def _why_the_vehicle_lands(self, t: float, state: LinkState | None, stale: bool, reference: Setpoint) -> str:
        """Why the vehicle should land itself now, or "" while our loop (or stream) can land it."""
        if self.config.control in ("onboard", "uploaded"):
            return "its own landing"
        if stale or state is None:
            return "state stale"
        if self._commander == Commander.VEHICLE_TRACKS:
            return "after tracking on its own controller"
        # Defence in depth: a landing is the last thing our loop flies, so if the vehicle moves away
        # from the landing reference instead of following it (an outer loop gone wrong: a wound-up
        # loop once climbed to 14 m through a landing), the vehicle's own controller lands it.
        off = float(np.linalg.norm(state.position - reference.position))
        if off > LANDING_DIVERGENCE * self.limits.tracking_error_bound:
            return f"the landing is {off:.2f} m off its reference"
        if t - self._reference.t0 > self._reference.expected_duration + LANDING_GRACE:
            # the vehicle may have left the mode that takes our commands (a PX4 failsafe switched it to Hold)
            return f"not on the ground {LANDING_GRACE:.0f} s after the landing should have ended"
        return ""

    def _command(self, t: float, state: LinkState | None, stale: bool, reference: Setpoint) -> None:
        self.recorder.setpoint(t, self._log_ns(t), reference)
        commander = self._commander
        if commander in (Commander.NOBODY, Commander.VEHICLE_FLIES):
            return
        if commander == Commander.VEHICLE_TRACKS:
            self.link.send_full_state(FullStateSetpoint(reference.position, reference.velocity,
                                                        reference.acceleration, reference.yaw))
            return
        if state is None:
            return  # nothing to control with yet; the vehicle's watchdog keeps it safe
        position, velocity = state.position, state.velocity
        if stale:
            # A link without an onboard position controller: no feedback on a stale estimate, so fly
            # the reference open loop until the estimate returns or we land.
            position, velocity = reference.position, reference.velocity
        command = self.controller.update(t, position, velocity, yaw_of(state.quaternion), reference)
        self.link.send_attitude(AttitudeSetpoint(command.roll, command.pitch, command.yaw, command.yaw_rate,
                                                 command.thrust))
        self.recorder.command(t, self._log_ns(t), command.thrust, command.roll, command.pitch, command.yaw,
                              command.yaw_rate, getattr(command, "error", None), getattr(command, "estimate", None))

    def _ask_vehicle_landing(self, why: str, repeat: bool = False, force: bool = False) -> bool:
        """Ask the vehicle to land itself; True once it does (the link did not refuse).

        Asked once, or with ``repeat`` again every LANDING_ASK_PERIOD s (``force``: now); a refused
        landing is asked again at most once a second, and our loop keeps landing it meanwhile.
        """
        now = self.clock.now()
        if self._own_landing and not repeat:
            return True
        if repeat and not force and now - self._landing_asked_at < LANDING_ASK_PERIOD:
            return self._own_landing
        if now - self._own_landing_refused_at < 1.0 and not self._own_landing:
            return False
        state = self.link.latest_state()
        height = float(state.position[2]) if state is not None else float(self._reference.at(self._now()).position[2])
        try:
            self.link.land(self._own_landing_duration(height))
        except LinkError as exc:
            self._own_landing_refused_at = now
            self._event("warning", "landing", f"{why}: the vehicle's own landing was refused ({exc}); landing it")
            return False
        self._landing_asked_at = now
        self._landing_watch.asked(now)
        if not self._link_lost:
            self._asked_while_heard = True
        if not self._own_landing:
            self._own_landing = True
            self._event("warning" if why != "its own landing" else "info", "landing", f"{why}: the vehicle lands itself")
        return True

    def _own_landing_duration(self, height: float) -> float:
        """s the vehicle's own landing takes from ``height`` m: at the landing speed, at least 2 s."""
        return max(2.0, height / self.limits.landing_speed)

    def _land_it_ourselves(self, t: float, state: LinkState, why: str) -> None:
        """The vehicle did not take its own landing (:mod:`.own_landing`): descend it from where it is, at the
        landing speed, with our loop (nlhinf) or the vehicle's position controller tracking the descent;
        the motors stop only once its land detector says it is on the ground (:meth:`_finish_landing`)."""
        self._own_landing = False
        self._reference = LandingReference(t, state.position.copy(), self.limits.landing_speed,
                                           yaw=yaw_of(state.quaternion))
        if self.config.control == "nlhinf" and CAP_ATTITUDE in self.link.capabilities:
            self.controller.reset(t, state.position, state.velocity, self._reference.at(t))
        self._event("warning", "landing", f"{why}: it is landed from the ground station instead")

    def _ask_again_while_landing_it(self, now_clock: float, state: LinkState) -> None:
        """While we land a vehicle that refused its own landing, ask it again now and then (a failsafe or a
        mode lock that held it may have cleared); it has the landing once its mode says it lands."""
        if self._landing_watch.lands(state.mode):
            self._own_landing = True
            self._event("info", "landing", f"the vehicle lands itself after all ({state.mode})")
            return
        if now_clock - self._landing_asked_at >= LANDING_REASK_PERIOD:
            self._landing_asked_at = now_clock
            try:
                self.link.land(self._own_landing_duration(float(state.position[2])))
            except LinkError as exc:
                self._event("warning", "landing", f"asking the vehicle to land itself again failed: {exc}")

    # ------------------------------------------------------------------ bookkeeping

    def _record_state(self, state: LinkState) -> None:
        t = state.received - self._t_zero
        self.recorder.state(t, self._log_ns(t), state.position, state.velocity, state.quaternion, state.body_rates,
                            state.battery_voltage, vehicle_stamp=state.vehicle_time)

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
                          "latency_s": stats.latency_s, "loss": stats.loss,
                          "extra": {k: stats.extra[k] for k in REPORTED_LINK_EXTRAS if k in stats.extra}}
        except Exception:
            link_stats = {}
        return FlightReport(
            outcome=outcome, phases=self._phases, failsafes=self._failsafes,
            timing=self._monitor.timing() if self._monitor._n else None,
            mission_time_flown=self._mission_time, mission_duration=self.table.duration,
            tracking_rms=float(np.sqrt(np.mean(errors**2))), tracking_max=float(errors.max()),
            final_state=self._final_state, link_stats=link_stats)
