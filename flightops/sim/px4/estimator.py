"""The error of PX4's position estimate (EKF2 on an IMU and a GNSS receiver), for the simulated PX4.

What the imitation publishes as LOCAL_POSITION_NED is the physics' true state plus this error, not
the truth plus white noise: EKF2 trusts an RTK-grade receiver far less than it could
(EKF2_GPS_P_NOISE = 0.5 m and EKF2_GPS_V_NOISE = 0.3 m/s are floors under the accuracies the receiver
reports), so its position is an inertial solution pulled slowly towards the fixes. Its error is
smooth and wanders over tens of seconds; a loop that tracks the estimate carries that error into the
vehicle's true path.

Per axis the model is EKF2's position-velocity part with its default noise figures: a steady-state
Kalman filter that predicts with the accelerometer (EKF2_ACC_NOISE) at the IMU rate and fuses a
fix of position and velocity at 10 Hz. Its error is driven by

- the sensors' own noise: accelerometer, fix position and fix velocity (an RTK receiver, as
  :mod:`flightops.sim.px4_firmware.sensors` gives real PX4; the figures are restated here);
- a slowly varying acceleration error (a first-order Gauss-Markov process): what EKF2's
  accelerometer-bias and tilt states leave over. Its size is CALIBRATED on real PX4 SITL
  (PX4-Autopilot main of 2026-08, `flightops sim px4 --firmware`, paper_sil, two seeds): the
  estimate's error, mean over the 111 s mission relative to the start it was anchored at, was
  1.0-2.0 cm per horizontal axis (0.2-1.1 cm vertical) with 0.7-0.9 cm about it, correlated over
  1.5-2.4 s; with noiseless sensors 0.4 cm. The steady-state filter alone reproduces the fast part
  (0.5 cm, 2.5 s) but not the slow one; 3.5 mm/s^2 (1.7 vertical) over 100 s does: 1.6 cm and
  0.9 cm over a simulated 110 s.

Differences from EKF2: no attitude, bias or magnetometer states (their effect is the slow term),
the GNSS delay is taken as compensated (PX4 is told it), and the barometer is not fused (EKF2_HGT_REF
is GNSS on current PX4).
"""

from __future__ import annotations

import functools
import math

import numpy as np

#: EKF2's defaults: accelerometer process noise m/s^2; GNSS position and velocity noise floors m, m/s
EKF2_ACC_NOISE = 0.35
EKF2_GPS_P_NOISE = 0.5
EKF2_GPS_V_NOISE = 0.3
#: EKF2 takes a fix's vertical position noise as 1.5 x the horizontal
VERTICAL_NOISE_FACTOR = 1.5
#: the sensors' own 1-sigma noise per sample: accelerometer m/s^2; fix position (east, north, up) m; fix velocity m/s
ACCELEROMETER_NOISE = 0.02
FIX_POSITION_NOISE = (0.02, 0.02, 0.03)
FIX_VELOCITY_NOISE = 0.02
FIX_RATE_HZ = 10.0
IMU_RATE_HZ = 250.0
#: the slow acceleration error (m/s^2 per axis, 1-sigma) and its correlation time (s): CALIBRATED, see above
SLOW_ACCELERATION_ERROR = (0.0035, 0.0035, 0.0017)
SLOW_CORRELATION_TIME = 100.0


@functools.lru_cache(maxsize=None)
def steady_state_gain(position_noise: float, velocity_noise: float, dt: float = 1.0 / IMU_RATE_HZ,
                      fix_period: float = 1.0 / FIX_RATE_HZ) -> np.ndarray:
    """The (2, 2) gain of a position-velocity Kalman filter after many fixes: predict with the
    accelerometer every ``dt`` s, fuse a fix of both every ``fix_period`` s (EKF2's noises). Read-only and
    computed once per set of arguments (0.2 s each: every simulated PX4 asks for the same two)."""
    transition = np.array([[1.0, dt], [0.0, 1.0]])
    shaping = np.array([[0.5 * dt * dt], [dt]])
    process = shaping @ shaping.T * EKF2_ACC_NOISE ** 2
    noise = np.diag([position_noise ** 2, velocity_noise ** 2])
    steps = max(1, int(round(fix_period / dt)))
    covariance = np.eye(2)
    gain = np.zeros((2, 2))
    for _ in range(2000):
        for _ in range(steps):
            covariance = transition @ covariance @ transition.T + process
        gain = covariance @ np.linalg.inv(covariance + noise)
        covariance = (np.eye(2) - gain) @ covariance
    gain.setflags(write=False)
    return gain


class Ekf2Error:
    """The position and velocity error (m, m/s, ENU) of PX4's estimate, advanced with the physics.

    ``rng`` draws every noise; ``noise=False`` leaves the sensors noiseless (the error is then zero).
    """

    def __init__(self, rng: np.random.Generator, noise: bool = True):
        self._rng = rng
        self._noise = bool(noise)
        horizontal = steady_state_gain(EKF2_GPS_P_NOISE, EKF2_GPS_V_NOISE)
        vertical = steady_state_gain(EKF2_GPS_P_NOISE * VERTICAL_NOISE_FACTOR, EKF2_GPS_V_NOISE * VERTICAL_NOISE_FACTOR)
        self._gains = (horizontal, horizontal, vertical)
        self.position = np.zeros(3)
        self.velocity = np.zeros(3)
        self._slow_sigma = np.array(SLOW_ACCELERATION_ERROR)
        self._fix_sigma = np.array(FIX_POSITION_NOISE)
        self._slow = rng.normal(0.0, 1.0, 3) * self._slow_sigma if noise else np.zeros(3)
        self._since_fix = 0.0
        self._since_imu = 0.0
        self._decay = math.exp(-1.0 / IMU_RATE_HZ / SLOW_CORRELATION_TIME)  # of the slow term per IMU step
        self._spread = math.sqrt(1.0 - self._decay ** 2)

    def advance(self, dt: float) -> None:
        """Let ``dt`` s pass: IMU predictions at the IMU rate, a fix every 0.1 s."""
        if not self._noise or dt <= 0.0:
            return
        self._since_imu += dt
        step = 1.0 / IMU_RATE_HZ
        while self._since_imu >= step:
            self._since_imu -= step
            self._predict(step)
            self._since_fix += step
            if self._since_fix >= 1.0 / FIX_RATE_HZ - 1e-9:
                self._since_fix = 0.0
                self._fuse_fix()

    def _predict(self, dt: float) -> None:
        decay = self._decay
        spread = self._spread
        self._slow = decay * self._slow + spread * self._rng.normal(0.0, 1.0, 3) * self._slow_sigma
        acceleration = self._slow + self._rng.normal(0.0, ACCELEROMETER_NOISE, 3)
        self.position = self.position + self.velocity * dt + 0.5 * acceleration * dt * dt
        self.velocity = self.velocity + acceleration * dt

    def _fuse_fix(self) -> None:
        fix_position = self._rng.normal(0.0, 1.0, 3) * self._fix_sigma
        fix_velocity = self._rng.normal(0.0, FIX_VELOCITY_NOISE, 3)
        for axis, gain in enumerate(self._gains):
            innovation = np.array([self.position[axis] - fix_position[axis], self.velocity[axis] - fix_velocity[axis]])
            correction = gain @ innovation
            self.position[axis] -= correction[0]
            self.velocity[axis] -= correction[1]
