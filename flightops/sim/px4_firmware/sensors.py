"""What PX4's sensors would read on our physics: the HIL_SENSOR and HIL_GPS of one instant.

PX4 SITL with an external simulator (its ``simulator_mavlink`` module) reads its IMU, magnetometer and
barometer from MAVLink HIL_SENSOR and its GNSS receiver from HIL_GPS, in PX4's frames and units:

- IMU: the specific force (m/s^2) and body rates (rad/s) in the body's FRD axes. At rest the
  accelerometer reads -g on z (the reaction of the ground, upwards, is -z in FRD);
- magnetometer: the Earth's field in gauss in FRD axes. The field at the vehicle's place on Earth
  comes from the World Magnetic Model (``pygeomag``, WMM2025) so that PX4's own declination and
  inclination tables (also the WMM) agree with it, as they do on a real vehicle;
- barometer: absolute pressure (hPa) of the International Standard Atmosphere at the altitude,
  the altitude itself, and the air temperature;
- GNSS: latitude, longitude (1e-7 deg), altitude (mm AMSL), NED velocity (cm/s), with a fix,
  ``GNSS_SATELLITES`` satellites and the accuracies the noise model has. The receiver's reports are
  ``GNSS_DELAY`` seconds old, as a real receiver's are; PX4 is told so (:data:`SENSOR_PARAMETERS`).

Our physics is ENU / FLU; the conversions are rotation matrices (see :mod:`flightops.sim.px4.frames`).
The noise is white, drawn from the generator given, per sample; its defaults (:class:`HilNoise`) are
typical of a small autopilot's IMU and of an RTK-grade receiver, named there.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from datetime import date

import numpy as np

from flightops.sim.px4.frames import ENU_TO_NED, FLU_TO_FRD
from flightops.sim.px4.geo import GeoOrigin
from flightops.vehicle.dynamics import rotation_matrices

#: Gravity PX4 assumes (m/s^2; CONSTANTS_ONE_G); our physics' 9.81 differs by 0.03 %.
PX4_GRAVITY = 9.80665
#: HIL_SENSOR.fields_updated bits (MAVLink's HIL_SENSOR_UPDATED_FLAGS)
ACCEL_BITS = 0b111
GYRO_BITS = 0b111 << 3
MAG_BITS = 0b111 << 6
ABS_PRESSURE_BIT = 1 << 9
PRESSURE_ALT_BIT = 1 << 11
TEMPERATURE_BIT = 1 << 12
#: satellites in view (PX4's GNSS check asks for at least EKF2_REQ_NSATS, 6)
GNSS_SATELLITES = 16
#: seconds between a GNSS fix's instant and its report (a u-blox M8/M9-class receiver's latency)
GNSS_DELAY = 0.10
#: PX4's parameters that must agree with these sensors: the GNSS delay its estimator compensates (ms).
#: PX4's external-simulator start-up sets 10 ms (``param set-default`` in px4-rc.mavlinksim); a value set
#: at boot survives that only if it differs from the compiled default (110 ms): 100 ms does. Measured:
#: with the estimator assuming 10 ms for this 100 ms receiver, PX4's position estimate trailed the truth
#: by 0.1 s (0.095 m RMS over paper_sil).
SENSOR_PARAMETERS = {"SENS_GPS0_DELAY": int(round(GNSS_DELAY * 1000.0))}
#: ISA: sea-level pressure (hPa) and temperature (K), lapse rate (K/m), the barometric exponent
_P0, _T0, _LAPSE, _EXPONENT = 1013.25, 288.15, 0.0065, 5.25588


@dataclass(frozen=True)
class HilNoise:
    """1-sigma white noise per sample of each simulated sensor.

    accelerometer m/s^2, gyroscope rad/s (an ICM-42688-class IMU sampled at 250 Hz: about 70 ug/sqrt(Hz)
    and 0.0028 deg/s/sqrt(Hz) over a 125 Hz band, rounded up for vibration); magnetometer gauss;
    barometer m of altitude (about 0.6 Pa); GNSS horizontal and vertical position m and velocity m/s
    (an RTK-fixed receiver, a few centimetres: what a survey flight with a planned 3D tour needs).
    """

    accelerometer: float = 0.02
    gyroscope: float = 0.002
    magnetometer: float = 0.002
    barometer: float = 0.05
    gnss_horizontal: float = 0.02
    gnss_vertical: float = 0.03
    gnss_velocity: float = 0.02


def earth_field_ned(origin: GeoOrigin, when: date | None = None) -> np.ndarray:
    """The Earth's magnetic field at ``origin`` (gauss, NED) from the World Magnetic Model (WMM2025)."""
    from pygeomag import GeoMag

    when = when or date.today()
    year = when.year + (when.timetuple().tm_yday - 0.5) / 365.25
    year = min(max(year, 2025.0), 2029.99)  # the model's validity; its secular change is slow
    field = GeoMag(coefficients_file="wmm/WMM_2025.COF").calculate(
        glat=origin.latitude, glon=origin.longitude, alt=origin.altitude / 1000.0, time=year)
    return np.array([field.x, field.y, field.z]) * 1e-5  # nT -> gauss


def isa_pressure_hpa(altitude_amsl: float) -> float:
    """Static pressure (hPa) of the International Standard Atmosphere at an altitude (m AMSL, troposphere)."""
    return _P0 * (1.0 - _LAPSE * altitude_amsl / _T0) ** _EXPONENT


def isa_temperature_c(altitude_amsl: float) -> float:
    return _T0 - _LAPSE * altitude_amsl - 273.15


@dataclass(frozen=True)
class ImuReading:
    """One HIL_SENSOR's contents in PX4's frames: FRD specific force m/s^2, FRD rates rad/s, FRD field gauss,
    pressure hPa, pressure altitude m, temperature degC."""

    accelerometer: np.ndarray
    gyroscope: np.ndarray
    magnetometer: np.ndarray
    pressure_hpa: float
    pressure_altitude: float
    temperature: float


@dataclass(frozen=True)
class GnssReading:
    """One HIL_GPS's contents: degrees, m AMSL, NED m/s, and the 1-sigma accuracies m it reports."""

    latitude: float
    longitude: float
    altitude: float
    velocity_ned: np.ndarray
    horizontal_accuracy: float
    vertical_accuracy: float


class HilSensors:
    """The sensors of one vehicle: readings from the physics' true state, noise from ``rng``.

    ``origin`` is where the physics' ENU origin lies on Earth. The IMU's specific force is the change of
    the true velocity over the last interval plus gravity, rotated into the body: the reading an ideal
    accelerometer integrates to over that interval.
    """

    def __init__(self, origin: GeoOrigin, rng: np.random.Generator, noise: HilNoise | None = HilNoise(),
                 field_ned: np.ndarray | None = None):
        self.origin = origin
        self._rng = rng
        self._noise = noise
        self._field_enu = ENU_TO_NED @ (earth_field_ned(origin) if field_ned is None else np.asarray(field_ned))
        self._previous_velocity: np.ndarray | None = None
        self._gnss_queue: deque[tuple[float, GnssReading]] = deque()

    def _white(self, sigma: float, n: int = 3):
        if self._noise is None or sigma <= 0.0:
            return np.zeros(n) if n > 1 else 0.0
        draw = self._rng.normal(0.0, sigma, n)
        return draw if n > 1 else float(draw[0])

    def imu(self, t: float, dt: float, position, velocity, quaternion, body_rates) -> ImuReading:
        """The IMU, magnetometer and barometer at true state (ENU/FLU) after an interval of ``dt`` s."""
        velocity = np.asarray(velocity, dtype=float)
        previous = velocity if self._previous_velocity is None else self._previous_velocity
        self._previous_velocity = velocity.copy()
        acceleration = (velocity - previous) / dt
        rotation = rotation_matrices(np.asarray(quaternion, dtype=float).reshape(1, 4))[0]  # body FLU -> world ENU
        noise = self._noise or HilNoise(0, 0, 0, 0, 0, 0, 0)
        force = FLU_TO_FRD @ (rotation.T @ (acceleration + np.array([0.0, 0.0, PX4_GRAVITY])))
        rates = FLU_TO_FRD @ np.asarray(body_rates, dtype=float)
        field = FLU_TO_FRD @ (rotation.T @ self._field_enu)
        altitude = self.origin.altitude + float(position[2]) + self._white(noise.barometer, 1)
        return ImuReading(accelerometer=force + self._white(noise.accelerometer),
                          gyroscope=rates + self._white(noise.gyroscope),
                          magnetometer=field + self._white(noise.magnetometer),
                          pressure_hpa=isa_pressure_hpa(altitude), pressure_altitude=altitude,
                          temperature=isa_temperature_c(altitude))

    def record_gnss(self, t: float, position, velocity) -> None:
        """Take a fix of the true state (ENU) at time ``t`` (s); it is reported ``GNSS_DELAY`` later."""
        noise = self._noise or HilNoise(0, 0, 0, 0, 0, 0, 0)
        east, north, up = (float(v) for v in position)
        horizontal = self._white(noise.gnss_horizontal, 2) if self._noise else np.zeros(2)
        latitude, longitude, altitude = self.origin.to_global(
            (east + horizontal[0], north + horizontal[1], up + self._white(noise.gnss_vertical, 1)))
        fix = GnssReading(latitude, longitude, altitude,
                          ENU_TO_NED @ np.asarray(velocity, dtype=float) + self._white(noise.gnss_velocity),
                          horizontal_accuracy=max(3.0 * noise.gnss_horizontal, 0.1),
                          vertical_accuracy=max(3.0 * noise.gnss_vertical, 0.15))
        self._gnss_queue.append((t, fix))

    def gnss_due(self, t: float) -> GnssReading | None:
        """The newest fix that has become due for report by time ``t`` (None if none has)."""
        due = None
        while self._gnss_queue and self._gnss_queue[0][0] <= t - GNSS_DELAY + 1e-9:
            due = self._gnss_queue.popleft()[1]
        return due


def course_over_ground_cdeg(velocity_ned) -> int:
    """HIL_GPS.cog: the course in centidegrees 0..35999, or UINT16_MAX when not moving."""
    north, east = float(velocity_ned[0]), float(velocity_ned[1])
    if math.hypot(north, east) < 0.2:
        return 65535
    return int(round(math.degrees(math.atan2(east, north)) % 360.0 * 100.0)) % 36000
