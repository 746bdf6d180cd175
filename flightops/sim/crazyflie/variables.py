"""What this simulated Crazyflie exposes: its log variables and its parameters, with the firmware's names.

Log variables read a :class:`Telemetry` the server refreshes after every physics step. Units and
frames are the firmware's, as cflib users expect them:

- ``stateEstimate.x/y/z`` (m), ``vx/vy/vz`` (m/s), ``ax/ay/az`` (world acceleration in G, gravity
  removed), ``roll/pitch/yaw`` (deg, with the firmware's legacy inverted pitch: ``pitch`` is minus the
  right-handed pitch), ``qx/qy/qz/qw`` (the body-to-world quaternion, not inverted).
- ``stateEstimateZ.*``: the same compressed to int16 (mm, mm/s, mrad/s) and a packed quaternion.
- ``stabilizer.roll/pitch/yaw`` (deg, legacy pitch as above) and ``stabilizer.thrust`` (the 16-bit
  thrust command of an attitude setpoint, else the thrust-map equivalent of the physics' thrust).
- ``gyro.x/y/z`` (deg/s, body FLU), ``acc.x/y/z`` (specific force in G, body FLU; 1 at rest).
- ``pm.vbat`` (V), ``pm.state`` (0 on battery, 3 low power below 3.2 V), ``pm.batteryLevel`` (%).
- ``supervisor.info`` (the supervisor bitfield), ``sys.canfly/isFlying/isTumbled``.
- ``kalman.varPX/varPY/varPZ`` (m^2): the position variances of the estimator
  (:class:`~flightops.sim.crazyflie.estimator.CrazyflieKalman`): 100^2 (x, y) and 1 (z) after
  ``kalman.resetEstimation``, about 1e-4 once the positioning system's readings come in.
- ``motor.m1..m4``: the thrust command per motor (the same for all four here).

Parameters include ``commander.enHighLevel`` (deprecated in the firmware, no effect),
``stabilizer.estimator`` / ``controller`` (recorded; the physics core's controller is what flies),
``stabilizer.stop`` (emergency stop), ``kalman.resetEstimation`` (resets the variances above and
clears itself), ``kalman.initialX/Y/Z/Yaw``, ``hlCommander.vtoff`` / ``vland`` (the take-off and
landing velocities), ``supervisor.tmblChckEn``, ``powerDist.idleThrust`` and the read-only
``quadSysId.pwmToThrustA`` / ``pwmToThrustB`` of the thrust map.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from flightops.sim.crazyflie.log import LogVariable
from flightops.sim.crazyflie.param import Parameter
from flightops.sim.crazyflie.thrust_map import ThrustMap

GRAVITY = 9.81
LOW_BATTERY_VOLTS = 3.2
EMPTY_VOLTS, FULL_VOLTS = 3.0, 4.2


def compress_quaternion(x: float, y: float, z: float, w: float) -> int:
    """The firmware's 32-bit "smallest three" quaternion (the inverse of ``decompress_quaternion``)."""
    q = np.array([x, y, z, w], dtype=float)
    q = q / np.linalg.norm(q)
    largest = int(np.argmax(np.abs(q)))
    negate = q[largest] < 0
    packed = largest
    for index in range(4):
        if index == largest:
            continue
        negative = (q[index] < 0) != negate
        magnitude = int(511 * abs(q[index]) * math.sqrt(2.0) + 0.5)
        packed = (packed << 10) | (int(negative) << 9) | min(magnitude, 511)
    return packed


@dataclass
class Telemetry:
    """The vehicle as its log variables see it, refreshed after each physics step."""

    time: float = 0.0
    position: np.ndarray = field(default_factory=lambda: np.zeros(3))
    velocity: np.ndarray = field(default_factory=lambda: np.zeros(3))
    acceleration: np.ndarray = field(default_factory=lambda: np.zeros(3))  # m/s^2, world
    quaternion: np.ndarray = field(default_factory=lambda: np.array([1.0, 0.0, 0.0, 0.0]))  # w, x, y, z
    body_rates: np.ndarray = field(default_factory=lambda: np.zeros(3))  # rad/s, body FLU
    battery_voltage: float = 4.0
    thrust_command: float = 0.0
    supervisor_bits: int = 0
    can_fly: bool = False
    is_flying: bool = False
    is_tumbled: bool = False
    position_variances: np.ndarray = field(default_factory=lambda: np.full(3, 1e-4))  # m^2, the estimator's

    @property
    def euler(self) -> tuple[float, float, float]:
        """Right-handed roll, pitch, yaw (rad) of the quaternion (ZYX)."""
        w, x, y, z = self.quaternion
        roll = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
        pitch = math.asin(max(-1.0, min(1.0, 2.0 * (w * y - z * x))))
        yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
        return roll, pitch, yaw

    def specific_force(self) -> np.ndarray:
        """What an accelerometer reads (G, body FLU): the rotated world acceleration plus gravity."""
        w, x, y, z = self.quaternion
        rotation = np.array([
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ])
        return rotation.T @ (self.acceleration + np.array([0.0, 0.0, GRAVITY])) / GRAVITY


def _int16(value: float) -> float:
    return max(-32768.0, min(32767.0, value))


def log_variables(telemetry: Callable[[], Telemetry]) -> list[LogVariable]:
    """The log TOC, in order. ``telemetry()`` returns the latest :class:`Telemetry`."""
    t = telemetry
    out: list[LogVariable] = []

    def add(group: str, name: str, type_name: str, read: Callable[[], float]) -> None:
        out.append(LogVariable(group, name, type_name, read))

    for axis, i in (("x", 0), ("y", 1), ("z", 2)):
        add("stateEstimate", axis, "float", lambda i=i: t().position[i])
    for axis, i in (("vx", 0), ("vy", 1), ("vz", 2)):
        add("stateEstimate", axis, "float", lambda i=i: t().velocity[i])
    for axis, i in (("ax", 0), ("ay", 1), ("az", 2)):
        add("stateEstimate", axis, "float", lambda i=i: t().acceleration[i] / GRAVITY)
    add("stateEstimate", "roll", "float", lambda: math.degrees(t().euler[0]))
    add("stateEstimate", "pitch", "float", lambda: -math.degrees(t().euler[1]))  # legacy: inverted
    add("stateEstimate", "yaw", "float", lambda: math.degrees(t().euler[2]))
    for axis, i in (("qx", 1), ("qy", 2), ("qz", 3), ("qw", 0)):
        add("stateEstimate", axis, "float", lambda i=i: t().quaternion[i])
    for axis, i in (("x", 0), ("y", 1), ("z", 2)):
        add("stateEstimateZ", axis, "int16_t", lambda i=i: _int16(1000.0 * t().position[i]))
    for axis, i in (("vx", 0), ("vy", 1), ("vz", 2)):
        add("stateEstimateZ", axis, "int16_t", lambda i=i: _int16(1000.0 * t().velocity[i]))
    add("stateEstimateZ", "quat", "uint32_t", lambda: compress_quaternion(*t().quaternion[[1, 2, 3, 0]]))
    for name, i in (("rateRoll", 0), ("ratePitch", 1), ("rateYaw", 2)):
        add("stateEstimateZ", name, "int16_t", lambda i=i: _int16(1000.0 * t().body_rates[i]))
    add("stabilizer", "roll", "float", lambda: math.degrees(t().euler[0]))
    add("stabilizer", "pitch", "float", lambda: -math.degrees(t().euler[1]))
    add("stabilizer", "yaw", "float", lambda: math.degrees(t().euler[2]))
    add("stabilizer", "thrust", "float", lambda: t().thrust_command)
    for axis, i in (("x", 0), ("y", 1), ("z", 2)):
        add("gyro", axis, "float", lambda i=i: math.degrees(t().body_rates[i]))
    for axis, i in (("x", 0), ("y", 1), ("z", 2)):
        add("acc", axis, "float", lambda i=i: t().specific_force()[i])
    add("pm", "vbat", "float", lambda: t().battery_voltage)
    add("pm", "state", "int8_t", lambda: 3 if t().battery_voltage < LOW_BATTERY_VOLTS else 0)
    add("pm", "batteryLevel", "uint8_t",
        lambda: 100.0 * min(1.0, max(0.0, (t().battery_voltage - EMPTY_VOLTS) / (FULL_VOLTS - EMPTY_VOLTS))))
    add("supervisor", "info", "uint16_t", lambda: t().supervisor_bits)
    add("sys", "canfly", "uint8_t", lambda: t().can_fly)
    add("sys", "isFlying", "uint8_t", lambda: t().is_flying)
    add("sys", "isTumbled", "uint8_t", lambda: t().is_tumbled)
    for axis, name in enumerate(("varPX", "varPY", "varPZ")):
        add("kalman", name, "float", lambda axis=axis: float(t().position_variances[axis]))
    for name in ("m1", "m2", "m3", "m4"):
        add("motor", name, "uint32_t", lambda: t().thrust_command)
    return out


@dataclass(frozen=True)
class ParameterHooks:
    """What writing a parameter does to the simulated vehicle."""

    emergency_stop: Callable[[bool], None]
    reset_estimator: Callable[[], None]
    takeoff_velocity: Callable[[float], None]
    landing_velocity: Callable[[float], None]
    tumble_check: Callable[[bool], None]


def parameters(hooks: ParameterHooks, thrust_map: ThrustMap) -> list[Parameter]:
    """The parameter TOC, in order, with its defaults."""
    reset = Parameter("kalman", "resetEstimation", "uint8_t", 0)

    def on_reset(value: float) -> None:
        if value:
            hooks.reset_estimator()
            reset.value = 0  # the estimator clears the flag once it has reset

    reset.on_write = on_reset
    return [
        Parameter("commander", "enHighLevel", "uint8_t", 0),
        Parameter("stabilizer", "estimator", "uint8_t", 2),
        Parameter("stabilizer", "controller", "uint8_t", 1),
        Parameter("stabilizer", "stop", "uint8_t", 0, on_write=lambda v: hooks.emergency_stop(bool(v))),
        reset,
        Parameter("kalman", "initialX", "float", 0.0),
        Parameter("kalman", "initialY", "float", 0.0),
        Parameter("kalman", "initialZ", "float", 0.0),
        Parameter("kalman", "initialYaw", "float", 0.0),
        Parameter("hlCommander", "vtoff", "float", 0.5, on_write=hooks.takeoff_velocity),
        Parameter("hlCommander", "vland", "float", 0.5, on_write=hooks.landing_velocity),
        Parameter("supervisor", "tmblChckEn", "uint8_t", 1, on_write=lambda v: hooks.tumble_check(bool(v))),
        Parameter("powerDist", "idleThrust", "uint32_t", 0),
        Parameter("quadSysId", "pwmToThrustA", "float", thrust_map.a, read_only=True),
        Parameter("quadSysId", "pwmToThrustB", "float", thrust_map.b, read_only=True),
        Parameter("firmware", "modified", "uint8_t", 1, read_only=True),
    ]
