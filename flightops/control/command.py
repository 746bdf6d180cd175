"""What every outer loop gives the inner loop, and the common force-to-attitude step.

An outer loop turns a desired force vector ``f`` (N, world ENU) into what an attitude interface
takes: collective thrust ``|f|`` and the roll and pitch that point the body z axis along ``f``
for the commanded yaw (ZYX Euler angles, FLU body). Both outer loops share
:func:`force_to_attitude`, with the same saturation: the tilt of ``f`` is limited to
``max_tilt`` by shortening its horizontal part (height first, as PX4 does), and the thrust to
``[thrust_min, thrust_max]``. The axes it had to cut are reported so the caller can stop its
integrators there (anti-windup).

**Yaw lead** (:func:`bounded_yaw`, not in the paper). The yaw both loops command is the setpoint's
yaw, but never more than ``YAW_LEAD`` (30°) from the measured heading. When a yaw torque exceeds
what the rotors can resist, the vehicle cannot hold an absolute yaw setpoint and turns away.
Table I's d_eta, drawn at its 2-sigma tail, exceeds the paper vehicle's yaw authority at hover
(0.11-0.15 N·m), and so does a strong real gust on a small vehicle. The onboard attitude loop
then sees its yaw error sweep through ±180°, where the shortest-way rule flips its sign. Every
half turn the yaw rate loop reverses from fighting the torque to helping it, and the rotor
pairs swing between idle and full thrust. Through the motors' lag that upsets roll and pitch:
the true tilt reached 40-80° under commands of 15°, and 2 of 50 Table I vehicles on paper_sil
crashed with NLH∞.

A command that leads the heading by at most 30° keeps the yaw demand on the side that fights the
torque, always, and turns the vehicle back at the most the rotors allow. A vehicle that holds its
yaw (the nominal case: errors of a few degrees) never meets the bound, and flies exactly as
before. Measured in ``tools/compare_controllers.py`` and tested in ``tests/test_yaw_lead.py``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from flightops.angles import wrap_angle
from flightops.setpoints import Setpoint


@dataclass(frozen=True)
class AttitudeCommand:
    """One outer-loop output. t s; roll, pitch, yaw rad; yaw_rate rad/s; thrust N (collective).

    error (9,): the measured tracking error [∫(ξ-ξd) (m·s), ξ-ξd (m), ξ̇-ξ̇d (m/s)], per axis x, y, z;
    estimate (9,): the controller's estimate of it (the NLH∞ estimator of eq. 29; the PID baseline
    reports its own integral, position and velocity errors).
    """

    t: float
    roll: float
    pitch: float
    yaw: float
    yaw_rate: float
    thrust: float
    error: np.ndarray
    estimate: np.ndarray


class OuterLoop(Protocol):
    """The interface the executor calls at its loop rate (50-500 Hz)."""

    def reset(self, t: float, position, velocity, setpoint: Setpoint | None = None) -> None:
        """Start (or restart) at time t from a measured position (3,) m and velocity (3,) m/s."""

    def update(self, t: float, position_meas, velocity_meas, yaw_meas: float, setpoint: Setpoint) -> AttitudeCommand:
        """One step: measurements (3,) m, (3,) m/s, yaw rad, and the setpoint at t."""


#: The most the commanded yaw leads the measured heading, rad (see the module docstring).
YAW_LEAD = float(np.radians(30.0))


def bounded_yaw(yaw_setpoint, yaw_measured, lead: float = YAW_LEAD) -> np.ndarray:
    """The yaw to command (rad, (N,)): the setpoint's, or the measured heading plus at most ``lead`` towards it."""
    yaw_measured = np.asarray(yaw_measured, dtype=float)
    error = wrap_angle(np.asarray(yaw_setpoint, dtype=float) - yaw_measured)
    return np.where(np.abs(error) <= lead, yaw_setpoint, yaw_measured + np.clip(error, -lead, lead))


@dataclass(frozen=True)
class Limits:
    """Saturation of the outer loop's output. thrust N; max_tilt rad."""

    thrust_min: float
    thrust_max: float
    max_tilt: float


@dataclass(frozen=True)
class AttitudeBatch:
    """:func:`force_to_attitude` for N vehicles: arrays (N,), force (N, 3), saturated (N, 3) bool."""

    thrust: np.ndarray
    roll: np.ndarray
    pitch: np.ndarray
    yaw: np.ndarray
    force: np.ndarray
    saturated: np.ndarray


def force_to_attitude(force: np.ndarray, yaw: np.ndarray, limits: Limits) -> AttitudeBatch:
    """Thrust (N) and roll, pitch (rad) that realise the desired force ``force`` (N, 3) at ``yaw`` (N,).

    Returns the saturated force actually commanded and which axes were cut.
    """
    f = np.array(force, dtype=float)
    sat = np.zeros(f.shape, dtype=bool)
    # thrust range on the vertical part first
    fz = np.clip(f[:, 2], limits.thrust_min * np.cos(limits.max_tilt), limits.thrust_max)
    sat[:, 2] = fz != f[:, 2]
    f[:, 2] = fz
    # tilt limit: shorten the horizontal part
    horizontal = np.hypot(f[:, 0], f[:, 1])
    allowed = fz * np.tan(limits.max_tilt)
    # and keep |f| <= thrust_max
    allowed = np.minimum(allowed, np.sqrt(np.maximum(limits.thrust_max ** 2 - fz ** 2, 0.0)))
    cut = horizontal > allowed
    scale = np.where(cut, allowed / np.maximum(horizontal, 1e-12), 1.0)
    f[:, 0] *= scale
    f[:, 1] *= scale
    sat[:, 0] |= cut
    sat[:, 1] |= cut
    thrust = np.sqrt((f * f).sum(axis=1))
    c, s = np.cos(yaw), np.sin(yaw)
    fx = c * f[:, 0] + s * f[:, 1]  # the force in the yaw-rotated frame
    fy = -s * f[:, 0] + c * f[:, 1]
    roll = np.arcsin(np.clip(-fy / np.maximum(thrust, 1e-12), -1.0, 1.0))
    pitch = np.arctan2(fx, f[:, 2])
    return AttitudeBatch(thrust, roll, pitch, np.asarray(yaw, dtype=float), f, sat)


def setpoint_arrays(setpoints: list[Setpoint] | Setpoint, n: int):
    """Stack one setpoint (shared) or N setpoints into arrays: position, velocity, acceleration (N, 3), yaw (N,)."""
    if isinstance(setpoints, Setpoint):
        return (np.broadcast_to(setpoints.position, (n, 3)), np.broadcast_to(setpoints.velocity, (n, 3)),
                np.broadcast_to(setpoints.acceleration, (n, 3)), np.full(n, setpoints.yaw))
    return (np.array([s.position for s in setpoints]), np.array([s.velocity for s in setpoints]),
            np.array([s.acceleration for s in setpoints]), np.array([s.yaw for s in setpoints]))
