"""The profile's latency, where each simulated vehicle puts it (flightops.vehicle.profiles.SensorNoise).

The state the ground receives is ``sensor.latency`` late. A simulated vehicle without an estimator
(the in-process simulator) delays its measurements by all of it; one that runs an estimator (the
Crazyflie imitation's Kalman filter, the firmware in the loop) feeds that estimator the position
source's readings, late by ``sensor.source_latency`` only, since its filter makes the rest. These
tests read the delay off the motion itself: a vehicle climbing at a known rate is measured where it
was that many seconds before.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from flightops.vehicle.profiles import PROFILES, SensorNoise

CRAZYFLIE = PROFILES["crazyflie21"]
QUIET = replace(CRAZYFLIE, sensor=SensorNoise(0.0, 0.0, latency=0.016, source_latency=0.004))


def _measured_delay(vehicle, seconds: float = 1.5) -> float:
    """Climb on a thrust above the weight; the time (s) by which the measured height trails the true one."""
    vehicle.command_attitude(0.0, 0.0, 1.3 * QUIET.weight, yaw=0.0)
    t, truth, measured = [], [], []
    dt = 1.0 / 500.0
    for k in range(int(seconds / dt)):
        vehicle.advance(dt)
        t.append((k + 1) * dt)
        truth.append(float(vehicle.state.position[2]))
        measured.append(float(vehicle.measure()[0][2]))
    t, truth, measured = map(np.asarray, (t, truth, measured))
    late = t > 0.5  # climbing well clear of the ground
    # the time at which the truth had the measured height, by interpolation on the monotonic climb
    when = np.interp(measured[late], truth, t)
    return float(np.median(t[late] - when))


def test_the_in_process_vehicle_is_late_by_the_whole_latency():
    from flightops.sim.quadrotor import build_quadrotor

    assert _measured_delay(build_quadrotor(QUIET, seed=1)) == pytest.approx(0.016, abs=1e-3)


def test_a_vehicle_with_its_own_estimator_is_fed_the_source_latency_only():
    from flightops.sim.quadrotor import build_quadrotor

    assert _measured_delay(build_quadrotor(QUIET, seed=1, onboard_estimator=True)) == pytest.approx(0.004, abs=1e-3)


def test_the_crazyflie_imitation_feeds_its_kalman_filter_the_source_latency():
    """The imitation's physics is built for its estimator (a 16 ms latency there would be the
    Kalman filter's lag counted twice)."""
    from flightops.sim.crazyflie.server import SimulatedCrazyflie

    steps = SimulatedCrazyflie(seed=1).physics._batch.delay.steps  # built, not started: no socket
    assert CRAZYFLIE.sensor.latency == 0.016 and CRAZYFLIE.sensor.source_latency == 0.0
    assert steps == 0


def test_a_source_latency_beyond_the_latency_is_refused():
    with pytest.raises(ValueError, match="source_latency"):
        SensorNoise(0.0, 0.0, latency=0.01, source_latency=0.02)


@pytest.mark.parametrize("name, latency", [("crazyflie21", 0.016), ("px4_x500", 0.012), ("paper", 0.0)])
def test_every_shipped_profile_carries_a_latency_with_its_source(name, latency):
    """The real vehicles' figures as measured on their firmwares' SITL builds; the paper's vehicle has
    none, as the paper's simulation (its profile reproduces the paper's figures)."""
    profile = PROFILES[name]
    assert profile.sensor.latency == latency and profile.sensor.source_latency == 0.0
    assert any("latency" in key for key in profile.sources), profile.sources
