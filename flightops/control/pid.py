"""The baseline outer loop: PX4-style cascaded position P -> velocity PID with feed-forward.

As PX4's mc_pos_control (PositionControl): ``v_sp = v_d + K_pos (xi_d - xi)``; ``a_sp = a_d +
K_P (v_sp - v) + K_I ∫(v_sp - v) - K_D d(v)/dt``; ``f = m̂ (a_sp + g e_z)``. The derivative acts on
the measured velocity through a first-order low-pass (PX4 differentiates its filtered EKF velocity;
MPC_VELD_LP = 5 Hz). Gains are PX4's defaults: MPC_XY_P 0.95, MPC_Z_P 1.0, MPC_XY_VEL_P_ACC 1.8,
MPC_XY_VEL_I_ACC 0.4, MPC_XY_VEL_D_ACC 0.2, MPC_Z_VEL_P_ACC 4.0, MPC_Z_VEL_I_ACC 2.0,
MPC_Z_VEL_D_ACC 0. Saturation is :func:`~flightops.control.command.force_to_attitude`'s, with the
velocity integral frozen on a saturated axis (anti-windup).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from flightops.control.command import AttitudeBatch, Limits, bounded_yaw, force_to_attitude
from flightops.control.nlhinf import SingleOuterLoop, default_limits
from flightops.vehicle.profiles import GRAVITY, VehicleProfile


def _vec(x, y, z):
    return field(default_factory=lambda: np.array([x, y, z], dtype=float))


@dataclass(frozen=True)
class PIDGains:
    """Per axis x, y, z: position P (1/s), velocity P (1/s), I (1/s^2), D (-), D low-pass (Hz)."""

    position_p: np.ndarray = _vec(0.95, 0.95, 1.0)
    velocity_p: np.ndarray = _vec(1.8, 1.8, 4.0)
    velocity_i: np.ndarray = _vec(0.4, 0.4, 2.0)
    velocity_d: np.ndarray = _vec(0.2, 0.2, 0.0)
    derivative_cutoff_hz: float = 5.0
    integral_limit: float = 5.0  # m/s (integral of the velocity error)


class PIDBatch:
    """The PID baseline for N vehicles at ``rate_hz`` (same interface as NLHinfBatch)."""

    def __init__(self, profile: VehicleProfile, n: int, rate_hz: float, gains: PIDGains | None = None,
                 limits: Limits | None = None):
        self.profile = profile
        self.n = n
        self.dt = 1.0 / rate_hz
        self.gains = gains or PIDGains()
        self.limits = limits or default_limits(profile)
        self.mass = profile.mass
        rc = 1.0 / (2 * np.pi * self.gains.derivative_cutoff_hz)
        self.alpha = self.dt / (rc + self.dt)
        self.reset(0.0, np.zeros((n, 3)), np.zeros((n, 3)))

    def reset(self, t: float, position: np.ndarray, velocity: np.ndarray, setpoint_position=None,
              setpoint_velocity=None) -> None:
        self.integral = np.zeros((self.n, 3))
        self.position_integral = np.zeros((self.n, 3))
        self.filtered_velocity = np.array(velocity, dtype=float).reshape(self.n, 3)
        self.previous_filtered = self.filtered_velocity.copy()
        self.saturated = np.zeros((self.n, 3), dtype=bool)

    def update(self, position, velocity, pos_d, vel_d, acc_d, yaw_d,
               yaw_meas=None) -> tuple[AttitudeBatch, np.ndarray, np.ndarray]:
        """One step; the arguments are :meth:`NLHinfBatch.update`'s (the same yaw bound)."""
        g = self.gains
        e_p = position - pos_d
        e_v = velocity - vel_d
        vel_sp = vel_d - g.position_p * e_p
        v_err = vel_sp - velocity
        self.integral = np.where(self.saturated, self.integral, self.integral + v_err * self.dt)
        np.clip(self.integral, -g.integral_limit, g.integral_limit, out=self.integral)
        self.previous_filtered = self.filtered_velocity
        self.filtered_velocity = self.filtered_velocity + self.alpha * (velocity - self.filtered_velocity)
        accel = (self.filtered_velocity - self.previous_filtered) / self.dt
        acc_sp = acc_d + g.velocity_p * v_err + g.velocity_i * self.integral - g.velocity_d * accel
        force = self.mass * acc_sp
        force[:, 2] += self.mass * GRAVITY
        cmd = force_to_attitude(force, yaw_d if yaw_meas is None else bounded_yaw(yaw_d, yaw_meas), self.limits)
        self.saturated = cmd.saturated
        self.position_integral += e_p * self.dt
        error = np.concatenate([self.position_integral, e_p, e_v], axis=1)
        internal = np.concatenate([self.integral, e_p, e_v], axis=1)  # its own integral is of the velocity error
        return cmd, error, internal


def pid_outer_loop(profile: VehicleProfile, rate_hz: float, gains: PIDGains | None = None,
                   limits: Limits | None = None) -> SingleOuterLoop:
    """The PID baseline of one vehicle (what the executor and the simulated vehicle's onboard position mode call)."""
    return SingleOuterLoop(PIDBatch(profile, 1, rate_hz, gains, limits))
