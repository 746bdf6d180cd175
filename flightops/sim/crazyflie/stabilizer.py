"""The stabilizer step: the winning setpoint, as the controller would act on it, becomes a physics command.

The firmware's controller runs inside the physics core here (its onboard inner loop and position
controller, from the ``crazyflie21`` profile); this module only translates:

- STOP, or an attitude setpoint with zero thrust: motors off (the firmware's controller outputs
  nothing for zero thrust).
- ATTITUDE: roll, pitch and the thrust command through the thrust map to newtons; the yaw rate is
  integrated into a yaw setpoint that the attitude loop holds, as the firmware's PID controller does
  with a rate-mode yaw (``controller_pid.c``: ``attitudeDesired.yaw += attitudeRate.yaw * dt``). Flown
  as a bare rate, with nothing holding the heading, the imitation tracked the lab mission 40 % worse
  than the real firmware on the same physics.
- POSITION: the full-state setpoint to the onboard position controller.
- VELOCITY: a reference position that starts where the vehicle is and moves at the commanded
  velocity (with the yaw following the yaw rate), tracked by the position controller; a hover
  setpoint's body-frame velocity is turned to the world by the current yaw and its height held.
  (The firmware runs its velocity loop directly; integrating a reference gives the same steady
  behaviour with the one position controller the physics core has.)
- LEVEL (the supervisor's watchdog warning): roll = pitch = 0 and yaw rate 0 with the last thrust
  for an attitude setpoint; a hold of the horizontal position where the warning began, at the
  setpoint's height, for a position setpoint (the firmware zeroes the attitude and keeps its height
  loop, so it drifts where this holds).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from flightops.setpoints import Setpoint as FullState
from flightops.sim.crazyflie.setpoint import Setpoint, SetpointKind
from flightops.sim.crazyflie.thrust_map import ThrustMap

if TYPE_CHECKING:
    from flightops.sim.quadrotor import SimulatedQuadrotor


def yaw_of_wxyz(quaternion: np.ndarray) -> float:
    """Yaw (rad) of a (w, x, y, z) body-to-world quaternion."""
    w, x, y, z = quaternion
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


class StabilizerBridge:
    """Turns setpoints into commands on ``physics``; remembers whether the motors run."""

    def __init__(self, physics: SimulatedQuadrotor, thrust_map: ThrustMap):
        self._physics = physics
        self._thrust_map = thrust_map
        self.motors_running = False
        self.thrust_command = 0.0  # the 16-bit thrust of the last attitude-type command (0 otherwise)
        self._velocity_reference: np.ndarray | None = None
        self._yaw_reference: float | None = None
        self._last_kind: SetpointKind | None = None

    def _reference_yaw(self, yaw_now: float, yaw_rate: float, dt: float) -> float:
        if self._yaw_reference is None:
            self._yaw_reference = yaw_now
        self._yaw_reference += yaw_rate * dt
        return self._yaw_reference

    def _position(self, now: float, position, velocity, acceleration, yaw: float) -> None:
        self._physics.command_position(FullState(now, np.array(position, dtype=float), np.array(velocity, dtype=float),
                                                 np.array(acceleration, dtype=float), float(yaw), -1))

    def apply(self, setpoint: Setpoint, position: np.ndarray, quaternion: np.ndarray, dt: float,
              now: float = 0.0) -> None:
        """Command the physics for the next ``dt`` seconds given the vehicle's estimate at ``now`` (s)."""
        kind = setpoint.kind
        if kind != self._last_kind:
            self._velocity_reference = None
            self._yaw_reference = None
            self._last_kind = kind
        physics = self._physics
        if kind == SetpointKind.STOP or (kind == SetpointKind.ATTITUDE and setpoint.thrust_command <= 0):
            physics.command_motors_off()
            self.motors_running = False
            self.thrust_command = 0.0
            return
        if kind == SetpointKind.ATTITUDE or (kind == SetpointKind.LEVEL and setpoint.thrust_command > 0):
            yaw_rate = setpoint.yaw_rate if kind == SetpointKind.ATTITUDE else 0.0
            yaw = self._reference_yaw(yaw_of_wxyz(quaternion), yaw_rate, dt)
            physics.command_attitude(setpoint.roll, setpoint.pitch, self._thrust_map.newtons(setpoint.thrust_command),
                                     yaw=yaw)
            self.motors_running = True
            self.thrust_command = float(setpoint.thrust_command)
            return
        self.thrust_command = 0.0
        self.motors_running = True
        yaw_now = yaw_of_wxyz(quaternion)
        if kind == SetpointKind.POSITION:
            yaw = setpoint.yaw if setpoint.yaw is not None else self._reference_yaw(yaw_now, setpoint.yaw_rate, dt)
            self._position(now, setpoint.position, setpoint.velocity, setpoint.acceleration, yaw)
            return
        if kind == SetpointKind.LEVEL:
            self._position(now, setpoint.position, np.zeros(3), np.zeros(3), self._reference_yaw(yaw_now, 0.0, dt))
            return
        # VELOCITY (world, or hover: body xy + absolute height)
        velocity = np.array(setpoint.velocity, dtype=float)
        yaw = self._reference_yaw(yaw_now, setpoint.yaw_rate, dt)
        hover = setpoint.source == "generic-hover"
        if hover:
            c, s = math.cos(yaw_now), math.sin(yaw_now)
            velocity = np.array([c * velocity[0] - s * velocity[1], s * velocity[0] + c * velocity[1], 0.0])
        if self._velocity_reference is None:
            self._velocity_reference = np.array(position, dtype=float)
        self._velocity_reference = self._velocity_reference + velocity * dt
        if hover:
            self._velocity_reference[2] = setpoint.position[2]
        self._position(now, self._velocity_reference, velocity, np.zeros(3), yaw)
