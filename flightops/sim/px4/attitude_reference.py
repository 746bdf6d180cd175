"""PX4's attitude reference model: the attitude setpoint as mc_att_control tracks it.

Since PX4-Autopilot 2a0e048171 (2026-06-26, "feedforward filtered q_d derivative on rate sp") the
attitude P law no longer tracks the attitude setpoint itself but a reference attitude ``q_ref``
that follows it through a critically damped second-order model of bandwidth ``MC_REF_W_N``
(50 rad/s by default), discretised exactly (zero-order hold). Its rate output is fed forward
only with ``MC_REF_FF`` > 0 (default 0), but the filtering is always there: about 2 / w_n = 40 ms
of lag on every offboard attitude setpoint, measured on real PX4 SITL (the attitude response to
SET_ATTITUDE_TARGET had 15.7 deg of phase at 1 rad/s, 8.5 deg without this model and PX4's
older MC_ROLL_P).

PX4 runs the model in the tangent space of ``q_ref``; here it runs on the ZYX Euler angles of the
setpoint (the tilts an outer loop commands are small, where the two agree; yaw is wrapped). The
model restarts at the setpoint whenever the vehicle was not in attitude control on the previous
tick, as PX4's does on its first call.
"""

from __future__ import annotations

import math

import numpy as np

from flightops.angles import wrap_angle

#: MC_REF_W_N's default (rad/s)
DEFAULT_BANDWIDTH = 50.0


class AttitudeReference:
    """The reference (roll, pitch, yaw) that PX4's attitude P law tracks, for one vehicle."""

    def __init__(self, bandwidth: float = DEFAULT_BANDWIDTH):
        self.bandwidth = float(bandwidth)  # rad/s (MC_REF_W_N); PX4 takes at least 0.1
        self._angles: np.ndarray | None = None
        self._rates = np.zeros(3)

    def reset(self) -> None:
        """Forget the reference: the next setpoint is taken as it is."""
        self._angles = None
        self._rates = np.zeros(3)

    def update(self, roll: float, pitch: float, yaw: float, dt: float) -> tuple[float, float, float]:
        """Advance the model ``dt`` s towards the setpoint; the reference angles (rad)."""
        target = np.array([roll, pitch, yaw], dtype=float)
        if self._angles is None or dt <= 0.0:
            if self._angles is None:
                self._angles = target
            return tuple(float(v) for v in self._angles)
        error = target - self._angles
        error[2] = wrap_angle(error[2])
        bandwidth = max(self.bandwidth, 0.1)
        w_dt = bandwidth * dt
        decay = math.exp(-w_dt)
        a = (1.0 + w_dt) * decay
        b = dt * decay
        gamma = bandwidth ** 2 * dt * decay
        delta = (1.0 - w_dt) * decay
        step = (1.0 - a) * error + b * self._rates
        self._rates = gamma * error + delta * self._rates
        self._angles = self._angles + step
        self._angles[2] = wrap_angle(self._angles[2])
        return tuple(float(v) for v in self._angles)
