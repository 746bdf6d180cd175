"""A TEST DOUBLE of the physics core: a point mass with an instantaneous attitude. Not the physics.

The simulated Crazyflie drives the simulator's ``SimulatedQuadrotor`` (6-DOF, RK4, motors, the
profile's inner loop); this double has its methods (a test pins their signatures) and reports its state
as the real ``VehicleState``. The tests of
the CRTP protocol only need a vehicle whose response to a command is obvious and exact, so they use
this double: the attitude is whatever was commanded, the acceleration is the thrust along the body z
axis plus gravity plus the disturbance over the mass, and the position controller is an ideal PD law.
The ground is z = 0. Nothing here is random; ``measure()`` returns the truth.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from flightops.sim.quadrotor import VehicleState
from flightops.sim.vehicles import CrashReason

GRAVITY = 9.81


def quaternion_from_euler(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """(w, x, y, z) of ZYX Euler angles (rad), body to world."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return np.array([cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
                     cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy])


@dataclass
class PointMassTestDouble:
    """Stands in for SimulatedQuadrotor in protocol tests; records every command it was given."""

    mass: float = 0.030
    battery_voltage: float = 4.0
    kp: float = 6.0
    kd: float = 4.0
    position: np.ndarray = field(default_factory=lambda: np.zeros(3))
    velocity: np.ndarray = field(default_factory=lambda: np.zeros(3))
    roll: float = 0.0
    pitch: float = 0.0
    yaw: float = 0.0
    yaw_rate: float = 0.0
    thrust: float = 0.0
    mode: str = "off"
    target: tuple = ()
    disturbance: np.ndarray = field(default_factory=lambda: np.zeros(3))
    battery_sag: float = 0.0
    commands: list = field(default_factory=list)
    time: float = 0.0

    def command_attitude(self, roll, pitch, thrust_n, yaw=None, yaw_rate=None):
        self.mode = "attitude"
        self.roll, self.pitch, self.thrust = float(roll), float(pitch), float(thrust_n)
        self.yaw_rate = 0.0 if yaw_rate is None else float(yaw_rate)
        if yaw is not None:
            self.yaw = float(yaw)
        self.commands.append(("attitude", self.roll, self.pitch, self.thrust, yaw_rate, yaw))

    def command_position(self, setpoint):
        self.mode = "position"
        self.target = (np.array(setpoint.position, float), np.array(setpoint.velocity, float),
                       np.array(setpoint.acceleration, float), float(setpoint.yaw))
        self.commands.append(("position", self.target))

    def command_motors_off(self):
        self.mode = "off"
        self.thrust = 0.0
        self.commands.append(("off",))

    def set_disturbance(self, force, torque=(0.0, 0.0, 0.0)):
        self.disturbance = np.array(force, dtype=float)

    def set_battery_sag(self, volts):
        self.battery_sag = float(volts)

    def _thrust_vector(self) -> np.ndarray:
        w, x, y, z = quaternion_from_euler(self.roll, self.pitch, self.yaw)
        body_z = np.array([2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)])
        return self.thrust * body_z

    def advance(self, dt) -> int:
        on_ground = self.position[2] <= 0.0
        if self.mode == "position":
            position, velocity, acceleration, yaw = self.target
            wanted = acceleration + self.kp * (position - self.position) + self.kd * (velocity - self.velocity)
            force = self.mass * (wanted + np.array([0.0, 0.0, GRAVITY]))
            self.thrust = float(np.linalg.norm(force))
            self.yaw = yaw
            if self.thrust > 0:
                c, s = math.cos(yaw), math.sin(yaw)
                fx, fy, fz = force
                forward, left = c * fx + s * fy, -s * fx + c * fy
                self.pitch = math.atan2(forward, fz)
                self.roll = math.atan2(-left, math.hypot(forward, fz))
        elif self.mode == "attitude":
            self.yaw += self.yaw_rate * dt
        thrust = self._thrust_vector() if self.mode != "off" else np.zeros(3)
        acceleration = (thrust + self.disturbance) / self.mass - np.array([0.0, 0.0, GRAVITY])
        if on_ground and acceleration[2] <= 0.0:
            acceleration = np.zeros(3)
            self.velocity = np.zeros(3)
        self.velocity = self.velocity + acceleration * dt
        self.position = self.position + self.velocity * dt
        if self.position[2] < 0.0:
            self.position[2] = 0.0
            self.velocity = np.zeros(3)
        self.time += dt
        return 1

    @property
    def state(self) -> VehicleState:
        rates = np.array([0.0, 0.0, self.yaw_rate if self.mode == "attitude" else 0.0])
        thrust = self.thrust if self.mode != "off" else 0.0
        return VehicleState(self.time, self.position.copy(), self.velocity.copy(),
                            quaternion_from_euler(self.roll, self.pitch, self.yaw), rates, np.full(4, thrust / 4.0),
                            self.battery_voltage - self.battery_sag, bool(self.position[2] <= 0.0), False,
                            CrashReason.NONE, self.mode != "off")

    def measure(self):
        return self.position.copy(), self.velocity.copy()
