"""The flight state machine's phases, the failsafes, and how a flight ended.

Each is an enum whose value is a sentence a person understands (RotorPy's exit reasons are the
model): the executor logs it as an event and prints it in the summary.
"""

from __future__ import annotations

import enum


class Phase(enum.Enum):
    CONNECT = "connecting to the vehicle"
    PREFLIGHT = "running preflight checks"
    ARM = "arming"
    TAKEOFF = "taking off to the first setpoint"
    MISSION = "flying the mission"
    HOLD = "holding position"
    LAND = "landing"
    DISARM = "disarming"
    DONE = "on the ground, disarmed"
    ABORT = "emergency stop: motors off"

    @property
    def airborne(self) -> bool:
        return self in (Phase.TAKEOFF, Phase.MISSION, Phase.HOLD, Phase.LAND)


#: The transitions the executor may take. HOLD, LAND and ABORT are reachable from every airborne phase;
#: HOLD goes back to TAKEOFF or MISSION only when a fleet hold (:meth:`FlightExecutor.request_hold`) is resumed.
#: A stale state estimate or a degraded link changes who commands the vehicle (:class:`Commander`), not
#: the phase: the mission goes on where the vehicle can fly it without us.
TRANSITIONS: dict[Phase, frozenset[Phase]] = {
    Phase.CONNECT: frozenset({Phase.PREFLIGHT, Phase.DONE}),
    Phase.PREFLIGHT: frozenset({Phase.ARM, Phase.DONE}),
    Phase.ARM: frozenset({Phase.TAKEOFF, Phase.DISARM, Phase.DONE, Phase.ABORT}),
    Phase.TAKEOFF: frozenset({Phase.MISSION, Phase.HOLD, Phase.LAND, Phase.ABORT}),
    Phase.MISSION: frozenset({Phase.LAND, Phase.HOLD, Phase.ABORT}),
    Phase.HOLD: frozenset({Phase.LAND, Phase.ABORT, Phase.TAKEOFF, Phase.MISSION}),  # back: a fleet hold resumed
    Phase.LAND: frozenset({Phase.DISARM, Phase.DONE, Phase.ABORT}),  # DONE: the link never came back
    Phase.DISARM: frozenset({Phase.DONE, Phase.ABORT}),
    Phase.DONE: frozenset(),
    Phase.ABORT: frozenset({Phase.DONE}),
}


class Failsafe(enum.Enum):
    STALE_STATE = "the state estimate is older than the bound"
    STALE_STATE_PERSISTS = "the state estimate stayed stale"
    STALE_STATE_CLEARED = "the state estimate is fresh again"
    LINK_DEGRADED = "the link is losing most of its packets"
    LINK_LOST = "the link to the vehicle was lost"
    LINK_RECOVERED = "the link came back"
    TRACKING_ERROR = "the tracking error exceeded the bound"
    GEOFENCE = "the vehicle left the geofence"
    BATTERY_LOW = "the battery fell below its threshold"
    LOOP_STALL = "the executor's own control loop stalled"
    INTERRUPT = "interrupted (Ctrl-C or SIGTERM): landing"
    SECOND_INTERRUPT = "interrupted again: emergency stop"
    VEHICLE_CRASHED = "the vehicle reports a crash or tumble"
    TIME_LIMIT = "the mission ran past its time limit"


class Outcome(enum.Enum):
    COMPLETED = "mission flown to the end and landed"
    LANDED_EARLY = "landed before the end of the mission"
    EMERGENCY_STOP = "emergency stop"
    NOT_FLOWN = "the vehicle never took off"
    LINK_LOST = "the link was lost and did not come back"

    @property
    def exit_code(self) -> int:
        return {Outcome.COMPLETED: 0, Outcome.LANDED_EARLY: 5, Outcome.EMERGENCY_STOP: 6, Outcome.NOT_FLOWN: 4,
                Outcome.LINK_LOST: 3}[self]


class Commander(enum.Enum):
    """Who commands the vehicle: one explicit state of the executor, logged at every change."""

    OUR_LOOP = "our outer loop (attitude setpoints)"
    VEHICLE_TRACKS = "the vehicle's position controller, tracking our reference (full-state setpoints)"
    VEHICLE_FLIES = "the vehicle on its own (its uploaded trajectory, or its own landing)"
    NOBODY = "nobody (on the ground)"
