"""The simulated PX4's estimate error (flightops/sim/px4/estimator.py) and its allocator's torque scale."""

from __future__ import annotations

import math

import numpy as np

from flightops.sim.px4.estimator import Ekf2Error, steady_state_gain
from flightops.vehicle.profiles import get_profile, px4_torque_per_unit


def _error_series(seed: int, seconds: float, tick: float = 0.004) -> np.ndarray:
    error = Ekf2Error(np.random.default_rng(seed))
    out = []
    for _ in range(int(seconds / tick)):
        error.advance(tick)
        out.append(error.position.copy())
    return np.array(out)


def test_noiseless_sensors_give_an_exact_estimate():
    error = Ekf2Error(np.random.default_rng(1), noise=False)
    for _ in range(1000):
        error.advance(0.004)
    assert not error.position.any() and not error.velocity.any()


def test_the_error_is_smooth_and_centimetre_sized_as_measured_on_real_px4():
    """Real PX4 SITL on our physics: 1-2 cm per horizontal axis over a flight, correlated over
    seconds. White noise of the same size (what the imitation had) has no correlation at 1 s."""
    tick = 0.004
    series = _error_series(3, 400.0, tick)[int(100.0 / tick):]  # past the start-up
    spread = series.std(axis=0)
    assert np.all((spread[:2] > 0.005) & (spread[:2] < 0.04)), spread
    assert spread[2] < spread[:2].max()
    lag = int(1.0 / tick)
    for axis in range(3):
        x = series[:, axis] - series[:, axis].mean()
        assert float(np.dot(x[:-lag], x[lag:]) / np.dot(x, x)) > 0.6


def test_the_error_is_seeded():
    assert np.array_equal(_error_series(7, 5.0), _error_series(7, 5.0))
    assert not np.array_equal(_error_series(7, 5.0), _error_series(8, 5.0))


def test_the_filter_gain_weights_the_fix_as_ekf2s_noise_floors_do():
    """EKF2's floors (0.5 m, 0.3 m/s) make a fix move the estimate little; a receiver believed at its
    own 2 cm would move it twice as far and its velocity ten times. The error's cycle is stable."""
    floors = steady_state_gain(0.5, 0.3)
    believed = steady_state_gain(0.02, 0.02)
    assert 0.0 < floors[0, 0] < 0.1 and believed[0, 0] > 2.0 * floors[0, 0] and believed[1, 1] > 10.0 * floors[1, 1]
    dt = 0.1
    cycle = (np.eye(2) - floors) @ np.array([[1.0, dt], [0.0, 1.0]])
    assert np.all(np.abs(np.linalg.eigvals(cycle)) < 1.0)


def test_px4s_torque_scale_matches_the_x_quadrotor_by_hand():
    """For a symmetric X quadrotor of diagonal arm l and rotor thrust T, PX4's normalised mixer moves every
    rotor by 1/sqrt(2) per unit roll torque (its column scaled to |m|^2 = n/2), so one unit is
    4 (l / sqrt 2) T / sqrt 2 = 2 l T N·m; in yaw the largest entry is 1: 4 k T (k the moment ratio)."""
    rotors = get_profile("px4_x500").rotors
    unit = px4_torque_per_unit(rotors)
    assert math.isclose(unit[0], 2.0 * rotors.arm_length * rotors.thrust_max, rel_tol=1e-9)
    assert math.isclose(unit[1], unit[0], rel_tol=1e-12)
    assert math.isclose(unit[2], 4.0 * rotors.torque_ratio * rotors.thrust_max, rel_tol=1e-9)
