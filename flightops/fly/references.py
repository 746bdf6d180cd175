"""The references the executor flies outside the setpoint file: take-off, hold and landing.

All are smooth so that the same outer loop that tracks the mission tracks them: take-off is a
rest-to-rest quintic move (zero velocity and acceleration at both ends) from where the vehicle
sits to the first setpoint; hold is a fixed point; landing descends at a constant speed from
where the landing began to a little below the ground, so the vehicle settles on its feet
whatever the ground's height error.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from flightops.setpoints import Setpoint


def _smoothstep(tau: float) -> tuple[float, float, float]:
    """The quintic 10t^3 - 15t^4 + 6t^5 and its first two derivatives, tau clamped to [0, 1]."""
    tau = min(max(tau, 0.0), 1.0)
    s = tau**3 * (10 - 15 * tau + 6 * tau**2)
    ds = 30 * tau**2 * (1 - tau) ** 2
    dds = 60 * tau * (1 - tau) * (1 - 2 * tau)
    return s, ds, dds


@dataclass(frozen=True)
class MoveReference:
    """A rest-to-rest quintic move from ``start`` to ``goal`` (m, ENU) starting at ``t0`` (s)."""

    t0: float
    start: np.ndarray
    goal: np.ndarray
    duration: float
    yaw: float = 0.0

    @classmethod
    def between(cls, t0: float, start, goal, max_speed: float, min_duration: float = 1.0, yaw: float = 0.0):
        """The move whose peak speed (1.875 x the mean speed for this quintic) is ``max_speed``."""
        start = np.asarray(start, dtype=float)
        goal = np.asarray(goal, dtype=float)
        distance = float(np.linalg.norm(goal - start))
        duration = max(min_duration, 1.875 * distance / max_speed)
        return cls(t0, start, goal, duration, yaw)

    @property
    def end_time(self) -> float:
        return self.t0 + self.duration

    def at(self, t: float) -> Setpoint:
        s, ds, dds = _smoothstep((t - self.t0) / self.duration)
        delta = self.goal - self.start
        return Setpoint(t, self.start + s * delta, delta * ds / self.duration, delta * dds / self.duration**2,
                        self.yaw, -1)


@dataclass(frozen=True)
class HoldReference:
    """Hold ``position`` (m, ENU) at rest."""

    position: np.ndarray
    yaw: float = 0.0

    def at(self, t: float) -> Setpoint:
        return Setpoint(t, np.array(self.position, dtype=float), np.zeros(3), np.zeros(3), self.yaw, -1)


@dataclass(frozen=True)
class LandingReference:
    """Descend from ``start`` at ``speed`` m/s straight down to ``floor`` m (a little below ground).

    The first second blends in the descent speed (a quintic ramp), so the reference has no step
    in velocity when a landing interrupts a mission.
    """

    t0: float
    start: np.ndarray
    speed: float
    floor: float = -0.05
    yaw: float = 0.0
    ramp: float = 1.0

    def at(self, t: float) -> Setpoint:
        tau = max(0.0, t - self.t0)
        total = self.start[2] - self.floor
        # distance covered: the ramp phase covers speed*ramp/2 (integral of a smoothstep speed profile)
        if tau < self.ramp:
            s, _, _ = _smoothstep(tau / self.ramp)
            # integral of speed*smoothstep(u) du over [0, tau]: approximate with its closed form
            u = tau / self.ramp
            covered = self.speed * self.ramp * (2.5 * u**4 - 3 * u**5 + u**6)
            vz = -self.speed * s
        else:
            covered = self.speed * (0.5 * self.ramp + (tau - self.ramp))
            vz = -self.speed
        if covered >= total:
            covered, vz = total, 0.0
        position = np.array([self.start[0], self.start[1], self.start[2] - covered])
        return Setpoint(t, position, np.array([0.0, 0.0, vz]), np.zeros(3), self.yaw, -1)

    @property
    def expected_duration(self) -> float:
        return max(0.0, (self.start[2] - self.floor) / self.speed + 0.5 * self.ramp)


def yaw_of(quaternion) -> float:
    """Yaw (rad, ENU, about z) of a body-to-world quaternion (w, x, y, z)."""
    w, x, y, z = (float(v) for v in quaternion)
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def tilt_of(quaternion) -> float:
    """Angle (rad) between the body z axis and the world vertical."""
    w, x, y, z = (float(v) for v in quaternion)
    cos_tilt = 1.0 - 2.0 * (x * x + y * y)
    return math.acos(min(1.0, max(-1.0, cos_tilt)))


def braking_advance(held: float, ramp: float) -> float:
    """Mission time (s) a :class:`PathStopReference` of ``ramp`` s advances in its first ``held`` s.

    The mission's time runs at the rate 1 - t/ramp: it advances t - t^2 / (2 ramp), ramp / 2 once stopped.
    """
    if ramp <= 0.0:
        return 0.0
    u = min(max(float(held), 0.0), float(ramp))
    return u - u * u / (2.0 * ramp)


@dataclass(frozen=True)
class PathStopReference:
    """Brake to a stop *along the mission's path* (a fleet hold), not at the current setpoint.

    Holding at the current setpoint with zero velocity asks a vehicle at speed v to stop on the spot:
    it overshoots by about v^2 / (2 a) (0.5 m for an x500 from 1 m/s) off its path and comes back,
    where the plan's deconfliction did not put it. Here the mission's time ``mission_t0`` s at ``t0``
    slows at a constant rate to a stop over ``ramp`` s, so the reference stays on the path and its
    speed falls linearly to 0; it stops :func:`braking_advance` (ramp / 2) s of mission time further
    on. With ``ramp`` at least v_max / a_max the braking asks at most a_max more than the path's own
    acceleration. A fleet gives every vehicle the same ``ramp``: their mission times advance alike,
    so the held fleet stops in a configuration of its plan (one common, later time), which the plan's
    check has already kept apart.
    """

    table: object  # the SetpointTable flown (its .at(mission time))
    t0: float
    mission_t0: float
    ramp: float

    def mission_time(self, t: float) -> float:
        return self.mission_t0 + braking_advance(t - self.t0, self.ramp)

    def at(self, t: float) -> Setpoint:
        u = t - self.t0
        rate = max(0.0, 1.0 - u / self.ramp) if self.ramp > 0.0 else 0.0
        slowing = 1.0 / self.ramp if 0.0 <= u < self.ramp else 0.0
        sp = self.table.at(self.mission_time(t))
        return Setpoint(t, np.array(sp.position, dtype=float), sp.velocity * rate,
                        sp.acceleration * rate * rate - sp.velocity * slowing, sp.yaw, -1)


@dataclass(frozen=True)
class AsideLandingReference:
    """Move level from ``start`` to above ``spot`` (x, y) m, then land straight down there (a fleet's landing
    plan: the column below ``start`` is another vehicle's). ``move``: the level move; the landing follows it."""

    move: MoveReference
    landing: LandingReference

    @classmethod
    def via(cls, t0: float, start, spot, max_speed: float, landing_speed: float, yaw: float = 0.0):
        start = np.asarray(start, dtype=float)
        goal = np.array([spot[0], spot[1], start[2]], dtype=float)
        move = MoveReference.between(t0, start, goal, max_speed, min_duration=1.0, yaw=yaw)
        return cls(move, LandingReference(move.end_time, goal, landing_speed, yaw=yaw))

    @property
    def t0(self) -> float:
        return self.move.t0

    @property
    def expected_duration(self) -> float:
        return self.move.duration + self.landing.expected_duration

    def at(self, t: float) -> Setpoint:
        return self.move.at(t) if t < self.move.end_time else self.landing.at(t)
