"""The one interface the executor knows a vehicle by: :class:`VehicleLink`.

Each adapter (the in-process simulator, cflib, MAVSDK, pymavlink) implements it and keeps every
protocol detail inside itself: frames (PX4 is NED/FRD, we are ENU/FLU), units (cflib takes
degrees and a 16-bit thrust; PX4 takes a normalised thrust), and its library's threads. What
crosses this boundary is SI, world ENU and body FLU.

A template for a new adapter is the docstring of :class:`VehicleLink`: implement each method,
raise :class:`LinkError` with a sentence a person understands, never block longer than the
timeout you were given, and never swallow an exception from a library callback (log it with
context and surface it through :meth:`VehicleLink.health`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Protocol, Sequence, runtime_checkable

import numpy as np

from flightops.errors import FlightopsError


class LinkError(FlightopsError):
    """The vehicle could not be reached, or refused what was asked (exit code 3)."""

    exit_code = 3


@dataclass(frozen=True)
class LinkState:
    """The vehicle's latest state as the ground station received it.

    received: monotonic time (s) at which the ground received it; vehicle_time: the vehicle's
    own timestamp (s). position m, velocity m/s: world ENU, shape (3,); quaternion: body FLU to
    world ENU, (w, x, y, z); body_rates: rad/s, body FLU. battery_voltage: V (nan if unknown).
    """

    received: float
    vehicle_time: float
    position: np.ndarray
    velocity: np.ndarray
    quaternion: np.ndarray
    body_rates: np.ndarray
    battery_voltage: float = math.nan
    armed: bool = False
    landed: bool | None = None
    mode: str = ""

    def age(self, now: float) -> float:
        """Seconds since the ground received this state (``now`` from ``time.monotonic()``)."""
        return now - self.received

    def vehicle_clock(self, now: float) -> float | None:
        """The vehicle's clock at host time ``now`` (s): this state's own timestamp plus the time since it
        arrived; None where the link gives no timestamp."""
        if not math.isfinite(self.vehicle_time):
            return None
        return self.vehicle_time + (now - self.received)


@dataclass(frozen=True)
class AttitudeSetpoint:
    """What the ground outer loop sends: roll, pitch, yaw (rad), yaw rate (rad/s), thrust (N).

    An adapter uses yaw or yaw_rate, whichever its protocol takes (cflib's legacy commander takes
    the yaw rate; PX4's SET_ATTITUDE_TARGET takes the attitude quaternion).
    """

    roll: float
    pitch: float
    yaw: float
    yaw_rate: float
    thrust: float


@dataclass(frozen=True)
class FullStateSetpoint:
    """A full-state setpoint for the vehicle's own position controller (``--control onboard``).

    position m, velocity m/s, acceleration m/s^2: world ENU, shape (3,); yaw rad.
    """

    position: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray
    yaw: float = 0.0


@dataclass(frozen=True)
class TrajectoryPiece:
    """One polynomial piece for an onboard trajectory memory (``--control uploaded``).

    coefficients: shape (4, 8): x, y, z, yaw, ascending powers of local time (s); duration s.
    """

    duration: float
    coefficients: np.ndarray


@dataclass
class LinkStats:
    """Link health as the adapter measures it."""

    state_rate_hz: float = 0.0  # states received per second (recent)
    command_rate_hz: float = 0.0  # commands sent per second (recent)
    latency_s: float = math.nan  # best estimate of one-way or round-trip/2 latency
    loss: float = math.nan  # fraction of packets lost over the last second or so, where the protocol lets us tell
    extra: dict = field(default_factory=dict)


#: Capability names an adapter may declare.
CAP_ATTITUDE = "attitude"  # send_attitude works (``--control nlhinf``)
CAP_FULL_STATE = "full_state"  # send_full_state works (``--control onboard``)
CAP_TRAJECTORY = "trajectory"  # upload_trajectory/start_trajectory work (``--control uploaded``)
CAP_MISSION = "mission"  # upload_mission/start_mission work (PX4 AUTO.MISSION)


@runtime_checkable
class VehicleLink(Protocol):
    """A vehicle as the executor sees it. Every call is thread-safe and bounded in time."""

    name: str
    capabilities: frozenset[str]

    def connect(self, timeout: float) -> None:
        """Open the link and wait for a first state; raise LinkError within ``timeout`` s."""

    def latest_state(self) -> LinkState | None:
        """The newest state received (never blocks), or None before the first one."""

    def last_heard(self) -> float | None:
        """Monotonic time (s) of the last packet of any kind from the vehicle, or None.

        This is how the executor tells a lost link (nothing heard) from a stale state estimate
        (the link is alive, the estimate has stopped updating).
        """

    def prepare(self, timeout: float, own_tracking: bool = False) -> None:
        """Ready the vehicle for a flight, on the ground, before the preflight checks read the state: its
        estimator (the Crazyflie resets its Kalman filter and waits for it to settle) and, with
        ``own_tracking`` (its own controller will track full-state setpoints or its uploaded
        trajectory), the controller that does that well; a no-op where nothing is needed. LinkError
        if it cannot be readied within ``timeout`` s."""

    def arm(self, timeout: float) -> None:
        """Arm the motors (or confirm the vehicle is armable); raise LinkError if refused."""

    def disarm(self, timeout: float) -> None:
        """Disarm; on the ground only."""

    def send_attitude(self, setpoint: AttitudeSetpoint) -> None:
        """Stream one attitude + collective thrust setpoint (never blocks)."""

    def send_full_state(self, setpoint: FullStateSetpoint) -> None:
        """Stream one full-state setpoint to the onboard position controller (never blocks)."""

    def takeoff(self, height: float, duration: float) -> None:
        """Onboard take-off to ``height`` m above the ground in ``duration`` s."""

    def land(self, duration: float) -> None:
        """Onboard controlled landing in about ``duration`` s (the vehicle owns it)."""

    def upload_trajectory(self, pieces: Sequence[TrajectoryPiece], timeout: float) -> None:
        """Write a trajectory into the vehicle's memory; raise LinkError if it does not fit."""

    def start_trajectory(self) -> None:
        """Start flying the uploaded trajectory (relative to nothing: world coordinates)."""

    def emergency_stop(self) -> None:
        """Motors off now. The last resort."""

    def stats(self) -> LinkStats:
        """Rates, latency and loss as measured so far."""

    def health(self) -> str | None:
        """A sentence describing an error the adapter's threads met since the last call, or None."""

    def close(self) -> None:
        """Release the link (idempotent)."""
