"""The Crazyflie's position and velocity estimate: the firmware's Kalman filter on its IMU and a positioning system.

What the simulated Crazyflie logs as ``stateEstimate.x/y/z/vx/vy/vz`` is this filter's output, not the
truth plus white noise. Written from crazyflie-firmware's source (``kalman_core.c``, ``estimator_kalman.c``,
``crtp_localization_service.c``), not from our link's code:

- **Prediction at 100 Hz** (``PREDICT_RATE``) with the accelerometer averaged since the last one.
- **In flight the only acceleration it models is along the body z axis** (``predictDt``: "only
  acceleration in z direction", its model says "drag negligible"): the horizontal acceleration is the
  thrust's tilt and nothing else. On the ground (not ``supervisorIsFlying``) it uses all three axes.
  On a vehicle with drag the velocity estimate therefore runs ahead of the truth while the vehicle
  accelerates against the drag, until the positions pull it back.
- **Process noise** every round of its task (``kalmanCoreAddProcessNoise``; the task runs once per
  stabilizer step, 1 kHz): ``procNoiseAcc_xy`` 0.5 and ``procNoiseAcc_z`` 1.0 (m/s^2, per round as
  ``(q dt)^2`` on the velocity and ``(q dt^2)^2`` on the position).
- **Each external position** is three scalar updates with the variance the client's packet carries
  (``extPosStdDev`` 0.01 m by default), however good the positioning system really is.
- **Initial covariance** (``kalmanCoreInit``): position 100 m (x, y) and 1 m (z), velocity 0.01 m/s.

Measured on the real firmware (CrazySim's SITL build on our physics, crazyflie_lab with NLH∞):
its velocity estimate was 1.032 x the truth and 11-12 ms late, its position estimate without lag;
the ground loop, which tracks the estimate, then trails the plan ~10 ms less than with the truth.
Flying the imitation on the truth plus white noise instead tracked 50 % worse than the firmware.

Differences from the firmware, on purpose: per axis in the world frame, without the filter's attitude
error states (the firmware rotates a body-frame velocity by its attitude estimate, which is within
0.1 deg of the truth here), and the attitude estimate itself stays the truth; the barometer is not fused
(``estimator_kalman.c`` fuses it only when built with ``KALMAN_USE_BARO_UPDATE``, which the stock
build is not); the filter restarts where the positioning system has the vehicle (the firmware restarts
at ``kalman.initialX/Y/Z``, which our link sets to that pose first).
"""

from __future__ import annotations

import numpy as np

GRAVITY = 9.81
PREDICT_RATE_HZ = 100.0
#: rounds of the firmware's estimator task per second (one per stabilizer step)
TASK_RATE_HZ = 1000.0
#: procNoiseAcc_xy, procNoiseAcc_z (m/s^2)
PROCESS_NOISE_ACCELERATION = np.array([0.5, 0.5, 1.0])
#: extPosStdDev (m): the variance every external position is fused with
EXTERNAL_POSITION_STD = 0.01
#: stdDevInitialPosition_xy, _z (m) and stdDevInitialVelocity (m/s)
INITIAL_POSITION_STD = np.array([100.0, 100.0, 1.0])
INITIAL_VELOCITY_STD = 0.01
#: the accelerometer's white noise per sample at 1 kHz (m/s^2), as the SITL bridge gives the firmware
ACCELEROMETER_NOISE_1KHZ = 0.04


def modelled_acceleration(specific_force: np.ndarray, q: np.ndarray, flying: bool) -> np.ndarray:
    """The world acceleration the filter's model sees (m/s^2): in flight the thrust axis times the
    accelerometer's reading along it, on the ground the whole accelerometer (``specific_force`` is what
    the accelerometer reads, in the world frame; ``q`` the attitude, w, x, y, z)."""
    gravity = np.array([0.0, 0.0, GRAVITY])
    if not flying:
        return specific_force - gravity
    w, x, y, z = q
    thrust_axis = np.array([2.0 * (x * z + w * y), 2.0 * (y * z - w * x), 1.0 - 2.0 * (x * x + y * y)])
    return thrust_axis * float(specific_force @ thrust_axis) - gravity


class CrazyflieKalman:
    """Position and velocity (m, m/s, world ENU) as the Crazyflie's Kalman filter estimates them.

    Call :meth:`step` once per physics step with the truth and the positioning system's reading;
    :attr:`position` and :attr:`velocity` are the estimate after the last step.

    Parameters
    ----------
    rng : draws the accelerometer's noise (None: a noiseless accelerometer).
    positioning_rate_hz : how often a position reading is fused (a motion-capture system, Lighthouse).
    """

    def __init__(self, rng: np.random.Generator | None = None, positioning_rate_hz: float = 100.0):
        self._rng = rng
        self._positioning_period = 1.0 / float(positioning_rate_hz)
        self._predict_period = 1.0 / PREDICT_RATE_HZ
        q = PROCESS_NOISE_ACCELERATION
        rounds = TASK_RATE_HZ / PREDICT_RATE_HZ
        task_dt = 1.0 / TASK_RATE_HZ
        #: process noise added over one prediction period (rounds of the task), per axis
        self._q_position = rounds * (q * task_dt * task_dt) ** 2
        self._q_velocity = rounds * (q * task_dt) ** 2
        self.position = np.zeros(3)
        self.velocity = np.zeros(3)
        self._covariance = np.zeros((3, 2, 2))
        self._acceleration_sum = np.zeros(3)
        self._samples = 0
        self._since_predict = 0.0
        self._since_fix = 0.0
        self._started = False

    def reset(self, position) -> None:
        """Restart at ``position`` at rest with the initial covariance (``kalman.resetEstimation``)."""
        self.position = np.array(position, dtype=float)
        self.velocity = np.zeros(3)
        self._covariance = np.zeros((3, 2, 2))
        self._covariance[:, 0, 0] = INITIAL_POSITION_STD ** 2
        self._covariance[:, 1, 1] = INITIAL_VELOCITY_STD ** 2
        self._acceleration_sum[:] = 0.0
        self._samples = 0
        self._since_predict = 0.0
        self._since_fix = 0.0
        self._started = True

    def position_variances(self) -> np.ndarray:
        """The filter's position variances (m^2, x, y, z): ``kalman.varPX/varPY/varPZ``."""
        return self._covariance[:, 0, 0].copy()

    def step(self, dt: float, acceleration, quaternion_wxyz, measured_position, flying: bool) -> None:
        """Advance by one physics step of ``dt`` s.

        acceleration : the true acceleration (m/s^2, world) over the step, gravity not included;
        quaternion_wxyz : the attitude (body FLU to world ENU);
        measured_position : what the positioning system reads now (m, world);
        flying : the supervisor's "is flying" (the firmware's prediction model switches on it).
        """
        if not self._started:
            self.reset(measured_position)
        specific_force = np.asarray(acceleration, dtype=float) + np.array([0.0, 0.0, GRAVITY])
        if self._rng is not None:  # 0.04 m/s^2 per 1 ms sample: the same spread over a prediction at any dt
            specific_force = specific_force + self._rng.normal(0.0, ACCELEROMETER_NOISE_1KHZ * np.sqrt(1e-3 / dt), 3)
        self._acceleration_sum += modelled_acceleration(specific_force, np.asarray(quaternion_wxyz, dtype=float),
                                                        flying)
        self._samples += 1
        self._since_predict += dt
        self._since_fix += dt
        if self._since_predict >= self._predict_period - 1e-9:
            self._predict(self._acceleration_sum / self._samples, self._since_predict)
            self._acceleration_sum[:] = 0.0
            self._samples = 0
            self._since_predict = 0.0
        if self._since_fix >= self._positioning_period - 1e-9:
            self._fuse(np.asarray(measured_position, dtype=float))
            self._since_fix = 0.0

    def _predict(self, acceleration: np.ndarray, dt: float) -> None:
        self.position = self.position + self.velocity * dt + 0.5 * acceleration * dt * dt
        self.velocity = self.velocity + acceleration * dt
        p = self._covariance
        p00 = p[:, 0, 0] + dt * (p[:, 0, 1] + p[:, 1, 0]) + dt * dt * p[:, 1, 1] + self._q_position
        p01 = p[:, 0, 1] + dt * p[:, 1, 1]
        p11 = p[:, 1, 1] + self._q_velocity
        p[:, 0, 0], p[:, 0, 1], p[:, 1, 0], p[:, 1, 1] = p00, p01, p01, p11

    def _fuse(self, measured: np.ndarray) -> None:
        p = self._covariance
        innovation_variance = p[:, 0, 0] + EXTERNAL_POSITION_STD ** 2
        gain_position = p[:, 0, 0] / innovation_variance
        gain_velocity = p[:, 1, 0] / innovation_variance
        innovation = measured - self.position
        self.position = self.position + gain_position * innovation
        self.velocity = self.velocity + gain_velocity * innovation
        p00 = (1.0 - gain_position) * p[:, 0, 0]
        p01 = (1.0 - gain_position) * p[:, 0, 1]
        p11 = p[:, 1, 1] - gain_velocity * p[:, 0, 1]
        p[:, 0, 0], p[:, 0, 1], p[:, 1, 0], p[:, 1, 1] = p00, p01, p01, p11
