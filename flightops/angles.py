"""Angle wrapping: one definition for the planner, the simulators, the controllers and the links.

:func:`wrap_angle` is floored modulo, which Python's ``%`` on floats, numpy's ``%`` on arrays and
numba's compiled ``%`` all compute the same way. The batch simulator (numpy), the single-vehicle
step (numba) and the links (floats) therefore wrap to the same bits, which the tests of batch
against single runs rely on.
"""

from __future__ import annotations

import math


def wrap_angle(angle):
    """An angle (rad; a float or a numpy array) wrapped to [-pi, pi)."""
    return (angle + math.pi) % (2.0 * math.pi) - math.pi
