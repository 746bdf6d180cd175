"""The check both simulating verbs (``sim``, ``montecarlo``) make of their physics and control rates."""

from __future__ import annotations

import math

from flightops.errors import InputError

#: Hz: the slowest physics step the closed loop accepts (RK4 of the attitude dynamics)
MIN_PHYSICS_RATE = 500.0


def check_loop_rates(physics_rate: float, control_rate: float, control_option: str) -> None:
    """InputError unless both rates are positive and finite, and the physics rate is at least
    MIN_PHYSICS_RATE and a whole multiple of the control rate (``control_option`` names that option)."""
    for option, value in (("--physics-rate", physics_rate), (control_option, control_rate)):
        if not (math.isfinite(value) and value > 0):
            raise InputError(option, "", "a positive rate in Hz", value)
    ratio = physics_rate / control_rate
    if physics_rate < MIN_PHYSICS_RATE or abs(ratio - round(ratio)) > 1e-9:
        raise InputError("--physics-rate", "", f"at least {MIN_PHYSICS_RATE:g} Hz and a whole multiple of {control_option}",
                         f"{physics_rate:g} Hz with {control_option} {control_rate:g}")
