"""The simulator's side of the Crazyflie SITL firmware's socket, as the firmware's source defines it.

The firmware (crazyflie-firmware built for SITL, the CrazySim fork's ``sitl_make`` target, binary
``cf2``) has one UDP socket. It binds a port of its own and sends to the simulator at the port given
on its command line (``cf2 PORT ADDRESS``). Every datagram is one CRTP packet (header byte, up to 30
bytes); what the simulator and the firmware say, from ``src/hal/src/socketlink.c``,
``src/hal/src/sensors_sitl.c``, ``src/modules/src/power_distribution_sitl.c`` and
``src/modules/src/crtp_localization_service.c``:

- **Handshake.** At boot the firmware sends the lone byte ``0xF3`` every ~100 ms until the simulator
  answers ``0xF3``; only then does it start its tasks. The simulator learns the firmware's address from
  that datagram.
- **Sensors, simulator -> firmware**, CRTP port 9 (``CRTP_PORT_SETPOINT_SIM``) channel 0, first data
  byte the sensor type: 0 accelerometer + gyroscope (six int16: acceleration in units of
  ``2 * 16 / 65536`` g, then angular rate in units of ``2 * 2000 / 65536`` deg/s, body frame), 1
  magnetometer (three int16, 1/666.7 gauss), 2 barometer (three floats: pressure mbar, temperature
  degC, height above sea level m). Every accelerometer + gyroscope packet wakes the stabilizer loop
  once: the firmware's 1 kHz loop runs at the rate these packets arrive.
- **Motors, firmware -> simulator**: port 9 channel 0, four uint16 (M1..M4, 0..65535), at most once
  per 1 ms tick. M1 is front right, M2 back right, M3 back left, M4 front left (the firmware's
  force-torque mixer); M1 and M3 turn anticlockwise seen from above (their reaction torque is
  clockwise), M2 and M4 clockwise.
- The firmware answers the first sensor packet after its gyroscope bias is found with a one-byte
  packet on port 9 (the bias-found flag).
- **External pose** (a positioning system that the firmware hears as ``EXT_POSE``): port 6
  (localization) channel 1 (generic), data ``[8, x, y, z, qx, qy, qz, qw]`` (a type byte then seven
  little-endian floats; m and the body-to-world quaternion).
- Every other packet, either way, is the Crazyflie's own CRTP traffic with its client (cflib).

Port 9 is the supervisor's on current Crazyflies (CRTP protocol 12 and later); this SITL build speaks
protocol 7, where it is the simulator's. A client packet on port 9 would reach the firmware's sensor
task as a sensor reading, so the bridge never relays one (cflib sends none to a protocol-7 vehicle:
its supervisor calls fall back to the platform and localization ports).
"""

from __future__ import annotations

import math
import struct

import numpy as np

#: The datagram both sides send to open the firmware's socket.
HANDSHAKE = b"\xF3"
SIM_PORT = 0x09
LOCALIZATION_PORT = 0x06
GENERIC_LOCALIZATION_CHANNEL = 1
EXT_POSE = 8

SENSOR_GYRO_ACC = 0
SENSOR_MAG = 1
SENSOR_BARO = 2

#: firmware units: ``SENSORS_G_PER_LSB_CFG``, ``SENSORS_DEG_PER_LSB_CFG``
G_PER_LSB = 2.0 * 16.0 / 65536.0
DEG_PER_LSB = 2.0 * 2000.0 / 65536.0
#: the gravity the firmware scales accelerations by (``GRAVITY_MAGNITUDE``)
FIRMWARE_GRAVITY = 9.81

_IMU = struct.Struct("<BB6h")
_BARO = struct.Struct("<BBfff")
_EXT_POSE = struct.Struct("<BB7f")
_MOTORS = struct.Struct("<4H")

#: the firmware's motors, M1..M4, in the order of our rotors (``profiles.ROTOR_AZIMUTHS``:
#: front left, front right, back right, back left): ours[k] = firmware's motor MOTOR_OF_ROTOR[k]
MOTOR_OF_ROTOR = (3, 0, 1, 2)


def crtp_header(port: int, channel: int) -> int:
    """The header byte the firmware's ``CRTP_HEADER`` macro makes (no link bits)."""
    return ((port & 0x0F) << 4) | (channel & 0x0F)


def port_of(datagram: bytes) -> int:
    return datagram[0] >> 4


def _int16(values) -> list[int]:
    """Rounded half to even (as numpy) and clamped to int16; plain floats: an IMU reading a millisecond."""
    return [max(-32768, min(32767, round(float(v)))) for v in values]


def imu_datagram(specific_force: np.ndarray, body_rates: np.ndarray) -> bytes:
    """One accelerometer + gyroscope reading: specific force m/s^2 and body rates rad/s, body FLU."""
    acc = [float(c) / FIRMWARE_GRAVITY / G_PER_LSB for c in specific_force]  # plain floats: one a millisecond
    gyro = [math.degrees(float(c)) / DEG_PER_LSB for c in body_rates]
    return _IMU.pack(crtp_header(SIM_PORT, 0), SENSOR_GYRO_ACC, *_int16(acc), *_int16(gyro))


def barometer_datagram(height: float, sea_level_pressure: float = 101325.0) -> bytes:
    """A barometer reading at ``height`` m above sea level (ISA troposphere)."""
    temperature = 288.15 - 0.0065 * height
    pressure = sea_level_pressure * (temperature / 288.15) ** 5.25588
    return _BARO.pack(crtp_header(SIM_PORT, 0), SENSOR_BARO, pressure / 100.0, temperature - 273.15, float(height))


def ext_pose_datagram(position: np.ndarray, quaternion_wxyz: np.ndarray) -> bytes:
    """An external pose: position m (world), quaternion (w, x, y, z) body to world."""
    x, y, z = (float(v) for v in position)
    qw, qx, qy, qz = (float(v) for v in quaternion_wxyz)
    return _EXT_POSE.pack(crtp_header(LOCALIZATION_PORT, GENERIC_LOCALIZATION_CHANNEL), EXT_POSE,
                          x, y, z, qx, qy, qz, qw)


def motor_command(datagram: bytes) -> tuple[int, int, int, int] | None:
    """The four motor commands (M1..M4) if ``datagram`` is the firmware's motor packet, else None."""
    if len(datagram) == 1 + _MOTORS.size and port_of(datagram) == SIM_PORT and datagram[0] & 0x03 == 0:
        return _MOTORS.unpack_from(datagram, 1)
    return None


def is_simulator_packet(datagram: bytes) -> bool:
    """Whether a datagram from the firmware is for the simulator (port 9), not for its client."""
    return len(datagram) >= 1 and port_of(datagram) == SIM_PORT


class MotorModel:
    """Each rotor's thrust (N) from the firmware's 16-bit motor command: ``a u^2 + b u``, ``u = pwm / 65535``.

    The coefficients are the vehicle profile's (``ThrustMap`` of kind ``crazyflie_pwm``: Bitcraze's
    thrust-stand identification of a Crazyflie 2.1). The rotor speed's lag behind its command is the
    physics core's (the profile's motor time constant).
    """

    def __init__(self, pwm_a: float, pwm_b: float):
        if not (math.isfinite(pwm_a) and math.isfinite(pwm_b)):
            raise ValueError("the motor model needs finite coefficients")
        self.a, self.b = float(pwm_a), float(pwm_b)

    @classmethod
    def for_profile(cls, profile) -> "MotorModel":
        own = getattr(profile, "thrust_map", None)
        if own is None or getattr(own, "kind", None) != "crazyflie_pwm":
            raise ValueError(f"profile {getattr(profile, 'name', profile)!r} has no Crazyflie PWM thrust curve")
        return cls(own.pwm_a, own.pwm_b)

    def rotor_thrusts(self, motors: tuple[int, int, int, int]) -> np.ndarray:
        """Thrusts (N, shape (4,)) in the order of our rotors for the firmware's M1..M4."""
        u = np.array([motors[m] for m in MOTOR_OF_ROTOR], dtype=float) / 65535.0
        return self.a * u * u + self.b * u
