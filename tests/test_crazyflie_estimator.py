"""The simulated Crazyflie's estimator behaves as the firmware's Kalman filter does (``sim/crazyflie/estimator.py``).

Checked against independent references: its gains after many readings against the steady-state
solution of the discrete Riccati equation (scipy) for the same model and noises, and its in-flight
prediction model (thrust axis only, no drag) against a vehicle slowed by drag.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.linalg import solve_discrete_are

from flightops.sim.crazyflie import estimator as kalman
from flightops.sim.crazyflie.estimator import CrazyflieKalman

LEVEL = np.array([1.0, 0.0, 0.0, 0.0])
DT = 0.002


def _fly(filter_, seconds, position, velocity, acceleration, flying=True, quaternion=LEVEL, noise=None):
    """Step the filter along a trajectory of constant acceleration; returns the final truth."""
    p, v = np.array(position, dtype=float), np.array(velocity, dtype=float)
    for _ in range(int(round(seconds / DT))):
        a = acceleration(v) if callable(acceleration) else np.asarray(acceleration, dtype=float)
        p = p + v * DT + 0.5 * a * DT * DT
        v = v + a * DT
        reading = p if noise is None else p + noise.normal(0.0, 0.001, 3)
        filter_.step(DT, a, quaternion, reading, flying)
    return p, v


def test_its_gain_settles_where_the_riccati_equation_puts_it():
    """After many readings, one more reading moves the estimate by the steady-state Kalman gain of the
    model the firmware's filter has (predict every 10 ms, its process noise per 1 ms round, a reading of
    variance extPosStdDev^2), computed by scipy instead."""
    f = CrazyflieKalman(rng=None, positioning_rate_hz=100.0)
    f.reset([0.0, 0.0, 1.0])
    _fly(f, 20.0, [0.0, 0.0, 1.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0])
    period = 1.0 / kalman.PREDICT_RATE_HZ
    transition = np.array([[1.0, period], [0.0, 1.0]])
    rounds, task_dt = kalman.TASK_RATE_HZ * period, 1.0 / kalman.TASK_RATE_HZ
    for axis in (0, 2):
        q = kalman.PROCESS_NOISE_ACCELERATION[axis]
        process = np.diag([rounds * (q * task_dt ** 2) ** 2, rounds * (q * task_dt) ** 2])
        prior = solve_discrete_are(transition.T, np.array([[1.0], [0.0]]), process,
                                   np.array([[kalman.EXTERNAL_POSITION_STD ** 2]]))
        expected = prior[:, 0] / (prior[0, 0] + kalman.EXTERNAL_POSITION_STD ** 2)
        # the filter's own gain: its covariance just before a reading (predict, then fuse, each 10 ms)
        covariance = f._covariance[axis]
        ahead = transition @ covariance @ transition.T + process
        gain = ahead[:, 0] / (ahead[0, 0] + kalman.EXTERNAL_POSITION_STD ** 2)
        assert gain == pytest.approx(expected, rel=1e-6)
        assert 0.0 < expected[0] < 0.2 and expected[1] > 0.0  # it trusts its prediction over a 1 cm reading


def test_in_flight_it_models_no_drag_so_its_velocity_runs_ahead_of_a_dragged_vehicle():
    """A level vehicle coasting against drag (0.1 /s, the Crazyflie profile's): the firmware's flying model
    sees no horizontal acceleration, so its velocity estimate stays above the truth; the same vehicle
    carried (not flying: the whole accelerometer is used) is followed exactly."""
    drag = 0.1
    coast = lambda v: np.array([-drag * v[0], 0.0, 0.0])  # noqa: E731 - a force law in one line
    results = {}
    for flying in (True, False):
        f = CrazyflieKalman(rng=None)
        f.reset([0.0, 0.0, 1.0])
        _fly(f, 10.0, [0.0, 0.0, 1.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0], flying=flying)
        f.velocity = np.array([1.0, 0.0, 0.0])  # set it moving as the truth below does
        _, v = _fly(f, 5.0, f.position, [1.0, 0.0, 0.0], coast, flying=flying)
        results[flying] = f.velocity[0] / v[0]
    assert 1.01 < results[True] < 1.08  # measured on the real firmware flying the lab mission: 1.032
    assert results[False] == pytest.approx(1.0, abs=1e-3)


def test_in_flight_the_thrust_axis_carries_the_acceleration():
    """Tilted 10 deg about y with the thrust that holds height: the model's acceleration is g tan(10 deg)
    along +x, as the accelerometer's z reading along the tilted thrust axis gives it."""
    tilt = math.radians(10.0)
    q = np.array([math.cos(tilt / 2), 0.0, math.sin(tilt / 2), 0.0])
    true = np.array([kalman.GRAVITY * math.tan(tilt), 0.0, 0.0])
    modelled = kalman.modelled_acceleration(true + [0.0, 0.0, kalman.GRAVITY], q, flying=True)
    assert modelled == pytest.approx(true, abs=1e-9)


def test_a_reset_starts_over_with_the_firmwares_initial_variances_and_the_readings_bring_them_down():
    f = CrazyflieKalman(rng=np.random.default_rng(3))
    f.reset([0.5, -0.5, 0.0])
    assert f.position_variances() == pytest.approx([100.0 ** 2, 100.0 ** 2, 1.0])
    truth, _ = _fly(f, 1.0, [0.6, -0.4, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0], flying=False,
                    noise=np.random.default_rng(4))
    assert np.all(f.position_variances() < 1e-4)
    assert np.linalg.norm(f.position - truth) < 0.005
