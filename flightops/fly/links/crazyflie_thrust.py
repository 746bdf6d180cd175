"""The Crazyflie link's thrust: collective thrust in newtons -> the legacy commander's 16-bit thrust.

Written from the firmware, not from our imitation of it (which keeps its own map in
``flightops.sim.crazyflie.thrust_map``; a test checks the two against each other and the real
firmware against both):

- ``crtp_commander_rpyt.c``: the packet's thrust below ``MIN_THRUST`` (1000) is no thrust, above
  ``MAX_THRUST`` (60000) it is capped;
- ``power_distribution``: the legacy mixer gives every motor that thrust command plus the attitude
  corrections (which sum to zero), and each motor makes ``a u^2 + b u`` newtons at the command
  ratio ``u = pwm / 65535``. ``a`` and ``b`` are the vehicle profile's (its ``thrust_map`` of kind
  ``crazyflie_pwm``: Bitcraze's thrust-stand fit of a Crazyflie 2.1).
"""

from __future__ import annotations

import math

#: the firmware's legacy commander: no thrust below this command, and none above MAX_COMMAND
MIN_COMMAND = 1000
MAX_COMMAND = 60000
FULL_SCALE = 65535
MOTORS = 4


def crazyflie_profile(profile: object = None):
    """The vehicle profile (a VehicleProfile, its name, or None: the Crazyflie 2.1)."""
    if profile is None or isinstance(profile, str):
        from flightops.vehicle.profiles import get_profile

        return get_profile(profile or "crazyflie21")
    return profile


class LegacyThrust:
    """Newtons of collective thrust to the 16-bit command of ``send_setpoint`` (not clamped here)."""

    def __init__(self, pwm_a: float, pwm_b: float):
        if not (pwm_a > 0 and pwm_b >= 0):
            raise ValueError(f"a Crazyflie thrust curve needs a > 0 and b >= 0, got a={pwm_a}, b={pwm_b}")
        self.a, self.b = float(pwm_a), float(pwm_b)

    @classmethod
    def for_profile(cls, profile: object = None) -> "LegacyThrust":
        """The map of a profile (a VehicleProfile or its name; None: the Crazyflie 2.1)."""
        profile = crazyflie_profile(profile)
        curve = getattr(profile, "thrust_map", None)
        if curve is None or getattr(curve, "kind", None) != "crazyflie_pwm":
            raise ValueError(f"profile {getattr(profile, 'name', profile)!r} has no Crazyflie PWM thrust curve")
        return cls(curve.pwm_a, curve.pwm_b)

    def command(self, newtons: float) -> float:
        """The (unrounded, unclamped) command for ``newtons`` of collective thrust (>= 0)."""
        per_motor = max(float(newtons), 0.0) / MOTORS
        ratio = (-self.b + math.sqrt(self.b * self.b + 4.0 * self.a * per_motor)) / (2.0 * self.a)
        return ratio * FULL_SCALE

    def newtons(self, command: float) -> float:
        """The collective thrust (N) the firmware makes of a command (after its floor and cap)."""
        command = float(command)
        if command < MIN_COMMAND:
            return 0.0
        ratio = min(command, MAX_COMMAND) / FULL_SCALE
        return MOTORS * (self.a * ratio * ratio + self.b * ratio)
