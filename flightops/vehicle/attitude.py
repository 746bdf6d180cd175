"""The onboard inner loop: attitude + collective thrust setpoint -> rotor thrusts, batch-first.

This is what the firmware runs and what a ground outer loop commands on a real link, so the
simulator runs it too, at the physics rate. Two structures, selected by the profile's
``InnerLoopGains.kind``:

- ``"crazyflie"`` (the firmware's default PID controller): an attitude PID on the Euler-angle
  errors gives body-rate setpoints; a rate PID gives torques. The firmware works in degrees and
  PWM counts; :mod:`flightops.vehicle.profiles` converts its default gains to SI.
- ``"px4"`` (mc_att_control + mc_rate_control): the attitude error is taken on the quaternion with
  PX4's tilt priority (:func:`tilt_priority_error`): first the reduced attitude that turns the
  body z axis onto the desired one by the shortest arc, then only a share ``K_yaw / K_roll`` of
  the remaining yaw rotation; rate setpoint ``K 2 sign(q_e,w) q_e,xyz`` (yaw with the roll gain,
  as PX4 does once the weight is taken); then the same rate PID. Without the tilt priority a
  large yaw error (a yaw disturbance beyond the rotors' authority, Table I) leaks into the roll
  and pitch error and can flip the vehicle.

Both take roll and pitch (rad), yaw (rad) or a yaw rate (rad/s), and collective thrust (N). The
angles are ZYX Euler angles of the FLU body in the ENU world: positive roll tilts the thrust
towards -y (body), positive pitch tilts it towards +x (nose down).

The derivative of the rate PID acts on the measured rate (no derivative kick), as PX4 does; the
Crazyflie firmware differentiates the error, which differs only when the setpoint jumps.

Mixing (X configuration) prioritises attitude over thrust, as PX4's allocator does: if the
torques cannot be met within the rotors' thrust range the collective thrust is moved, and only if
the differential part alone exceeds the range is the torque scaled down.
"""

from __future__ import annotations

import numpy as np

from flightops.angles import wrap_angle
from flightops.vehicle.dynamics import euler_from_quaternion, quaternion_from_euler, row_times_matrix
from flightops.vehicle.profiles import VehicleProfile


class InnerLoop:
    """The inner attitude loop of N vehicles of one profile (integrator state per vehicle).

    Parameters
    ----------
    profile : the vehicle profile (gains, rotors).
    n : number of vehicles.
    """

    def __init__(self, profile: VehicleProfile, n: int = 1):
        self.profile = profile
        self.n = n
        g = profile.inner
        self.kind = g.kind
        self.att_p = np.asarray(g.attitude_p)
        self.att_i = np.asarray(g.attitude_i)
        self.att_i_limit = np.asarray(g.attitude_i_limit)
        self.rate_p = np.asarray(g.rate_p)
        self.rate_i = np.asarray(g.rate_i)
        self.rate_d = np.asarray(g.rate_d)
        self.rate_i_limit = np.asarray(g.rate_i_limit)
        self.rate_max = np.asarray(g.rate_max)
        alloc = profile.rotors.allocation()
        self.mix = np.linalg.inv(alloc)  # (4, 4): rotor thrusts from [T, tx, ty, tz]
        self.mix_torque = self.mix[:, 1:].T.copy()  # (3, 4)
        self.thrust_lo = profile.rotors.thrust_min
        self.thrust_hi = profile.rotors.thrust_max
        # PX4 tilt priority: the yaw error is scaled by yaw_weight = K_yaw / K_roll and then gets the roll gain
        self.yaw_weight = float(np.clip(self.att_p[2] / self.att_p[0], 0.0, 1.0)) if self.att_p[0] > 0 else 0.0
        self.att_p_tilt = np.array([self.att_p[0], self.att_p[1], self.att_p[0]])
        # the gains as one (9, 3) table for the compiled step (flightops.vehicle.fast_step)
        self.gain_table = np.array([self.att_p, self.att_i, self.att_i_limit, self.rate_p, self.rate_i, self.rate_d,
                                    self.rate_i_limit, self.rate_max, [self.yaw_weight, 0.0, 0.0]], dtype=float)
        self.reset()

    def reset(self, mask: np.ndarray | None = None) -> None:
        """Zero the integrators (of the vehicles in ``mask``, or all)."""
        if mask is None:
            self.att_integral = np.zeros((self.n, 3))
            self.rate_integral = np.zeros((self.n, 3))
            self.prev_rates = None
        else:
            self.att_integral[mask] = 0.0
            self.rate_integral[mask] = 0.0

    def rate_setpoint(self, q: np.ndarray, roll, pitch, yaw, yaw_rate, yaw_absolute, dt: float) -> np.ndarray:
        """Body-rate setpoints (rad/s, (N, 3)) from the attitude setpoint; updates the attitude integrator."""
        if self.kind == "crazyflie":
            eul = euler_from_quaternion(q)
            err = np.empty((q.shape[0], 3))
            err[:, 0] = roll - eul[:, 0]
            err[:, 1] = pitch - eul[:, 1]
            err[:, 2] = np.where(yaw_absolute, wrap_angle(yaw - eul[:, 2]), 0.0)
            self.att_integral = np.clip(self.att_integral + err * dt, -self.att_i_limit, self.att_i_limit)
            self.att_integral[:, 2] = np.where(yaw_absolute, self.att_integral[:, 2], 0.0)
            rates = self.att_p * err + self.att_i * self.att_integral
        else:
            qd = quaternion_from_euler(roll, pitch, np.where(yaw_absolute, yaw, euler_from_quaternion(q)[:, 2]))
            rates = self.att_p_tilt * tilt_priority_error(q, qd, self.yaw_weight)
        rates[:, 2] += np.where(yaw_absolute, 0.0, yaw_rate)
        return np.clip(rates, -self.rate_max, self.rate_max)

    def torques(self, rates: np.ndarray, rate_sp: np.ndarray, dt: float, integrate: np.ndarray | None = None) -> np.ndarray:
        """Body torques (N·m, (N, 3)) of the rate PID; updates the rate integrator.

        ``integrate`` (N,) bool: integrate only these vehicles (the others, e.g. on the ground
        with low thrust, keep their integrator, as both firmwares freeze it before take-off).
        """
        err = rate_sp - rates
        step = self.rate_i * err * dt
        if integrate is not None:
            step = step * integrate[:, None]
        self.rate_integral = np.clip(self.rate_integral + step, -self.rate_i_limit, self.rate_i_limit)
        prev = rates if self.prev_rates is None else self.prev_rates
        self.prev_rates = rates.copy()
        return self.rate_p * err + self.rate_integral - self.rate_d * (rates - prev) / dt

    def mix_thrusts(self, thrust: np.ndarray, torque: np.ndarray) -> np.ndarray:
        """Per-rotor thrusts (N, (N, 4)) for collective thrust (N,) and torques (N, 3).

        Priorities as PX4's allocator without airmode: roll and pitch first (the collective may
        move to make room, and only if their spread alone exceeds the range are they scaled), then
        yaw, scaled down to what fits without moving the collective further. A yaw demand beyond the
        rotors' authority (a strong yaw disturbance) therefore costs yaw, never a climb-away.
        """
        rp = torque.copy()
        rp[:, 2] = 0.0
        delta = row_times_matrix(rp, self.mix_torque)  # (N, 4) roll/pitch part
        yaw = torque[:, 2:3] * self.mix_torque[2]  # (N, 4) yaw part
        lo, hi = self.thrust_lo, self.thrust_hi
        spread = delta.max(axis=1) - delta.min(axis=1)
        room = hi - lo
        scale = np.where(spread > room, room / np.maximum(spread, 1e-12), 1.0)
        delta = delta * scale[:, None]
        base = np.clip(thrust / 4.0, lo - delta.min(axis=1), hi - delta.max(axis=1))
        level = base[:, None] + delta
        with np.errstate(divide="ignore", invalid="ignore"):
            limit = np.where(yaw > 0, (hi - level) / yaw, np.where(yaw < 0, (lo - level) / yaw, np.inf))
        s = np.clip(limit.min(axis=1), 0.0, 1.0)
        return np.clip(level + s[:, None] * yaw, lo, hi)

    def update(self, q: np.ndarray, rates: np.ndarray, roll, pitch, yaw, yaw_rate, yaw_absolute, thrust, dt: float,
               integrate: np.ndarray | None = None) -> np.ndarray:
        """One inner-loop step: per-rotor thrust commands (N, (N, 4)).

        q (N, 4) attitude quaternions w, x, y, z; rates (N, 3) body rates rad/s; roll, pitch,
        yaw rad, yaw_rate rad/s, yaw_absolute bool (yaw or yaw rate), thrust N: arrays (N,).
        """
        rate_sp = self.rate_setpoint(q, roll, pitch, yaw, yaw_rate, yaw_absolute, dt)
        tau = self.torques(rates, rate_sp, dt, integrate)
        return self.mix_thrusts(np.asarray(thrust, dtype=float), tau)


def _quat_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton products a (x) b of quaternions w, x, y, z (N, 4)."""
    w0, x0, y0, z0 = a[:, 0], a[:, 1], a[:, 2], a[:, 3]
    w1, x1, y1, z1 = b[:, 0], b[:, 1], b[:, 2], b[:, 3]
    return np.column_stack([w0 * w1 - x0 * x1 - y0 * y1 - z0 * z1, w0 * x1 + x0 * w1 + y0 * z1 - z0 * y1,
                            w0 * y1 - x0 * z1 + y0 * w1 + z0 * x1, w0 * z1 + x0 * y1 - y0 * x1 + z0 * w1])


def _conjugate(q: np.ndarray) -> np.ndarray:
    return q * np.array([1.0, -1.0, -1.0, -1.0])


def _body_z(q: np.ndarray) -> np.ndarray:
    """The body z axis in the world (third column of R(q)), (N, 3)."""
    w, x, y, z = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    return np.column_stack([2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)])


def tilt_priority_error(q: np.ndarray, qd: np.ndarray, yaw_weight: float) -> np.ndarray:
    """PX4's attitude error with tilt priority, ``2 sign(w) q_e,xyz`` (N, 3), from q to qd (N, 4).

    The reduced attitude ``qd_red`` rotates the current body z axis onto the desired one by the
    shortest arc (in the world frame) and keeps the current yaw; the desired attitude is then
    ``qd_red (x) q_yaw`` where ``q_yaw`` is the remaining rotation about z scaled by
    ``yaw_weight`` (in angle). Where the two z axes are opposite the full attitude is used.
    """
    ez, ezd = _body_z(q), _body_z(qd)
    dot = (ez * ezd).sum(axis=1)
    cross = np.cross(ez, ezd)
    arc = np.column_stack([1.0 + dot, cross])
    norm = np.sqrt((arc * arc).sum(axis=1))
    opposite = norm < 1e-6
    arc = arc / np.where(opposite, 1.0, norm)[:, None]
    red = _quat_multiply(arc, q)
    red = np.where(opposite[:, None], qd, red)
    mix = _quat_multiply(_conjugate(red), qd)
    mix = np.where((mix[:, 0] < 0.0)[:, None], -mix, mix)
    w = np.clip(mix[:, 0], -1.0, 1.0)
    z = np.clip(mix[:, 3], -1.0, 1.0)
    yaw_part = np.column_stack([np.cos(yaw_weight * np.arccos(w)), np.zeros_like(w), np.zeros_like(w),
                                np.sin(yaw_weight * np.arcsin(z))])
    target = _quat_multiply(red, yaw_part)
    qe = _quat_multiply(_conjugate(q), target)
    sign = np.where(qe[:, 0] < 0.0, -2.0, 2.0)
    return sign[:, None] * qe[:, 1:]
