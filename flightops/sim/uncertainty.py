"""Table I: parametric uncertainty, disturbances, gusts and measurement noise, drawn per vehicle.

How the paper's figures map to distributions (Table I gives only "30 %", "N(0.5N, 0.3)"):

- **mass ±30 %, inertia ±30 %, drag ±50 %** are bounds: each parameter is multiplied by an
  independent factor uniform in ``[1 - u, 1 + u]``. A bounded box is what a robust controller is
  designed against, and a Gaussian with sigma = 30 % would give non-physical (negative) masses.
  The four inertia entries (Ixx, Iyy, Izz, Ixy) get independent factors; the result stays positive
  definite for Table I (the smallest eigenvalue of the perturbed xy block is >= 2.8e-3 - 1.3e-3).
  Drag factors are independent per axis.
- **d_xi ~ N(0.5 N, 0.3)**: a constant force per flight whose magnitude is drawn from a normal
  of mean 0.5 N and standard deviation 0.3 N (folded at zero), in a direction uniform on the
  sphere. **d_eta ~ N(0.05 N·m, 0.05)** likewise, in the body frame. (The second figure is read
  as a standard deviation, as the mission spec's ``sigma`` is.)
- **gusts** (the "slowly varying" part the paper's L2 disturbances stand for): an
  Ornstein-Uhlenbeck process per axis, ``dg = -g/tau dt + sigma sqrt(2/tau) dW``, stationary
  standard deviation ``gust_force_sigma`` (world) and ``gust_torque_sigma`` (body), correlation
  time ``gust_time_constant``; discretised exactly at the physics step.
- **measurement noise**: the profile's :class:`~flightops.vehicle.profiles.SensorNoise`.

For a profile other than ``paper``, forces are scaled by ``mass / 0.75 kg`` and torques by
``Ixx / 4e-3 kg·m^2``: the same disturbance relative to the vehicle (0.5 N is 7 % of the paper
vehicle's weight but 175 % of a Crazyflie's).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from flightops.vehicle import table1
from flightops.vehicle.profiles import VehicleProfile
from flightops.vehicle.sensors import SensorModel

_PAPER_MASS = table1.PAPER_MASS
_PAPER_IXX = table1.PAPER_IXX


@dataclass(frozen=True)
class VehicleSample:
    """One vehicle's drawn parameters and constant disturbances.

    mass kg; inertia (3, 3) kg·m^2; drag_translational (3,) N/(m/s); drag_rotational (3,)
    N·m/(rad/s); force (3,) N world; torque (3,) N·m body.
    """

    mass: float
    inertia: np.ndarray
    drag_translational: np.ndarray
    drag_rotational: np.ndarray
    force: np.ndarray
    torque: np.ndarray


@dataclass(frozen=True)
class UncertaintyModel:
    """Table I's uncertainty as distributions (see the module docstring for the reading)."""

    name: str = "table1"
    mass: float = table1.MASS  # half-width of the uniform multiplicative factor
    inertia: float = table1.INERTIA
    drag: float = table1.DRAG
    force_mean: float = table1.FORCE_MEAN  # N (scaled to the profile)
    force_sigma: float = table1.FORCE_SIGMA  # N
    torque_mean: float = table1.TORQUE_MEAN  # N·m (scaled to the profile)
    torque_sigma: float = table1.TORQUE_SIGMA  # N·m
    gust_force_sigma: float = 0.2  # N, stationary std per axis (scaled); ASSUMED: 40 % of the mean force
    gust_torque_sigma: float = 0.01  # N·m (scaled); ASSUMED
    gust_time_constant: float = table1.GUST_TIME_CONSTANT  # s
    measurement_noise: bool = True

    @classmethod
    def table1(cls) -> "UncertaintyModel":
        return cls()

    @classmethod
    def none(cls) -> "UncertaintyModel":
        """Nominal parameters, no disturbance, no gusts, noiseless measurements."""
        return cls(name="none", mass=0.0, inertia=0.0, drag=0.0, force_mean=0.0, force_sigma=0.0, torque_mean=0.0,
                   torque_sigma=0.0, gust_force_sigma=0.0, gust_torque_sigma=0.0, measurement_noise=False)

    @classmethod
    def named(cls, name: str) -> "UncertaintyModel":
        return {"table1": cls.table1, "none": cls.none}[name]()

    def without_disturbance(self) -> "UncertaintyModel":
        return replace(self, force_mean=0.0, force_sigma=0.0, torque_mean=0.0, torque_sigma=0.0, gust_force_sigma=0.0,
                       gust_torque_sigma=0.0)

    def force_scale(self, profile: VehicleProfile) -> float:
        return profile.mass / _PAPER_MASS

    def torque_scale(self, profile: VehicleProfile) -> float:
        return float(profile.inertia[0, 0]) / _PAPER_IXX

    def sensor(self, profile: VehicleProfile) -> SensorModel:
        s = profile.sensor
        if not self.measurement_noise:
            return SensorModel(0.0, 0.0, s.latency)
        return SensorModel(s.position_sigma, s.velocity_sigma, s.latency)

    def sample(self, profile: VehicleProfile, rng: np.random.Generator) -> VehicleSample:
        """Draw one vehicle's parameters and constant disturbances from ``rng`` (always 14 + 6 draws)."""
        u = rng.uniform(-1.0, 1.0, size=8)
        mass = profile.mass * (1.0 + self.mass * u[0])
        j = np.array(profile.inertia, dtype=float)
        jxx, jyy, jzz = (1.0 + self.inertia * u[1:4]) * np.diag(j)
        jxy = j[0, 1] * (1.0 + self.inertia * u[4])
        inertia = j.copy()
        inertia[0, 0], inertia[1, 1], inertia[2, 2] = jxx, jyy, jzz
        inertia[0, 1] = inertia[1, 0] = jxy
        drag_t = np.asarray(profile.drag_translational) * (1.0 + self.drag * u[5:8])
        u2 = rng.uniform(-1.0, 1.0, size=3)
        drag_r = np.asarray(profile.drag_rotational) * (1.0 + self.drag * u2)
        magnitudes = np.abs(rng.normal(0.0, 1.0, size=2) * [self.force_sigma, self.torque_sigma]
                            + [self.force_mean, self.torque_mean])
        directions = rng.standard_normal((2, 3))
        directions /= np.linalg.norm(directions, axis=1, keepdims=True)
        force = directions[0] * magnitudes[0] * self.force_scale(profile)
        torque = directions[1] * magnitudes[1] * self.torque_scale(profile)
        return VehicleSample(float(mass), inertia, drag_t, drag_r, force, torque)


class Gusts:
    """Ornstein-Uhlenbeck gusts of N vehicles: force (N, 3) world and torque (N, 3) body.

    ``step(unit_noise)`` advances one physics step with standard normal innovations (N, 6).
    """

    def __init__(self, model: UncertaintyModel, profile: VehicleProfile, n: int, dt: float, initial: np.ndarray):
        self.sigma = np.array([model.gust_force_sigma * model.force_scale(profile)] * 3
                              + [model.gust_torque_sigma * model.torque_scale(profile)] * 3)
        tau = model.gust_time_constant
        self.decay = math.exp(-dt / tau) if tau > 0 else 0.0
        self.innovation = self.sigma * math.sqrt(max(1.0 - self.decay ** 2, 0.0))
        self.value = initial * self.sigma  # start in the stationary distribution
        self.active = bool(np.any(self.sigma > 0))

    def step(self, unit_noise: np.ndarray) -> np.ndarray:
        if self.active:
            self.value = self.decay * self.value + self.innovation * unit_noise
        return self.value
