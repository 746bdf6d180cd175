"""Attitude setpoints for a vehicle whose yaw is a rate: roll and pitch at its own heading.

An outer loop gives roll and pitch as ZYX Euler angles for the yaw it commands
(:func:`~flightops.control.command.force_to_attitude`). On PX4, SET_ATTITUDE_TARGET carries that
whole attitude, so the angles arrive with the yaw they were made for. The Crazyflie's legacy
commander takes roll, pitch, a yaw *rate* and thrust. The firmware applies roll and pitch at the
vehicle's own heading, which is wherever the vehicle points: where it stood on the ground, plus
whatever it has turned since.

A Crazyflie set down at 90° from the plan's yaw would therefore receive every force turned by
90°, a loop that diverges. So before sending, the Crazyflie link re-expresses the tilt at the
measured heading (:func:`tilt_at_heading`), which keeps the force direction in the world. It
also steers the heading towards the commanded yaw through the yaw rate (:func:`heading_rate`):
a slow proportional turn, bounded, so the vehicle ends up facing the way the plan says.
"""

from __future__ import annotations

import math

from flightops.angles import wrap_angle

#: 1/s: the yaw rate per radian of heading error (a turn of 1 rad takes a few seconds)
HEADING_GAIN = 1.0
#: rad/s: the fastest turn towards the commanded yaw
MAX_HEADING_RATE = math.radians(45.0)


def tilt_at_heading(roll: float, pitch: float, yaw: float, heading: float) -> tuple[float, float]:
    """Roll and pitch (rad) at ``heading`` that tilt the body z axis where (roll, pitch) at ``yaw`` do.

    ZYX Euler angles of the FLU body in the ENU world. In the frame turned by the yaw, the body z
    axis is ``(cos r sin p, -sin r, cos r cos p)``. Turn it by ``yaw - heading`` and read the
    angles back, as force_to_attitude does: ``r' = asin(-z_y)``, ``p' = atan2(z_x, z_z)``.
    """
    x = math.cos(roll) * math.sin(pitch)
    y = -math.sin(roll)
    z = math.cos(roll) * math.cos(pitch)
    d = yaw - heading
    c, s = math.cos(d), math.sin(d)
    x, y = c * x - s * y, s * x + c * y
    return math.asin(max(-1.0, min(1.0, -y))), math.atan2(x, z)


def heading_rate(yaw: float, heading: float, gain: float = HEADING_GAIN, limit: float = MAX_HEADING_RATE) -> float:
    """The yaw rate (rad/s) that turns ``heading`` towards ``yaw`` the short way round, at most ``limit``."""
    error = wrap_angle(yaw - heading)
    return max(-limit, min(limit, gain * error))
