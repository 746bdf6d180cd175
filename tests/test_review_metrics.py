"""The review's metrics against hand-computed cases and independent methods (scipy)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from flightops.flightlog.plan_geometry import ObstacleShape
from flightops.review import metrics as m


def test_ise_of_a_sinusoid_is_a2_t_over_2():
    amplitude, period, periods = 0.3, 2.0, 5
    t = np.linspace(0.0, period * periods, 20001)
    e = np.column_stack([amplitude * np.sin(2 * np.pi * t / period), np.zeros_like(t), np.full_like(t, 0.1)])
    ise = m.ise(t, e)
    assert ise[0] == pytest.approx(amplitude ** 2 * period * periods / 2, rel=1e-6)
    assert ise[1] == 0.0 and ise[2] == pytest.approx(0.01 * period * periods, rel=1e-9)


def test_iadu_is_the_total_variation():
    rng = np.random.default_rng(2)
    u = np.cumsum(rng.normal(size=(500, 2)), axis=0)
    np.testing.assert_allclose(m.iadu(u), np.abs(np.diff(u, axis=0)).sum(axis=0))
    up_down = np.concatenate([np.linspace(0, 1, 50), np.linspace(1, -0.5, 80)])
    assert m.iadu(up_down) == pytest.approx(2.5)


def test_tilt_roll_pitch_against_scipy():
    rng = np.random.default_rng(4)
    euler = np.column_stack([rng.uniform(-np.pi, np.pi, 200), rng.uniform(-1.2, 1.2, 200), rng.uniform(-1.2, 1.2, 200)])
    rotation = Rotation.from_euler("ZYX", euler)  # yaw, pitch, roll
    xyzw = rotation.as_quat()
    wxyz = np.column_stack([xyzw[:, 3], xyzw[:, :3]])
    roll, pitch = m.roll_pitch(wxyz)
    np.testing.assert_allclose(roll, euler[:, 2], atol=1e-9)
    np.testing.assert_allclose(pitch, euler[:, 1], atol=1e-9)
    body_up = rotation.apply([0.0, 0.0, 1.0])
    np.testing.assert_allclose(m.tilt(wxyz), np.arccos(np.clip(body_up[:, 2], -1, 1)), atol=1e-7)


def test_path_length_and_tracking_error():
    t = np.linspace(0, 1, 11)
    p = np.column_stack([3 * t, 4 * t, np.zeros_like(t)])
    assert m.path_length(p) == pytest.approx(5.0)
    e = m.tracking_error(t, p, np.array([0.0, 1.0]), np.array([[0.0, 0.0, 0.0], [3.0, 4.0, 1.0]]))
    np.testing.assert_allclose(e[:, 2], -t)
    np.testing.assert_allclose(e[:, :2], 0.0, atol=1e-12)


def _pass_through(hold: float, speed: float = 0.5, rate: float = 37.0):
    """x = v (t - 2) before t = 2, 0 during the hold, v (t - 2 - hold) after: the distance to the
    target at the origin is piecewise linear, so the interpolated crossings are exact."""
    t = np.arange(0.0, 4.0 + hold + 1e-9, 1.0 / rate)
    x = np.where(t < 2.0, speed * (t - 2.0), np.where(t <= 2.0 + hold, 0.0, speed * (t - 2.0 - hold)))
    return t, np.column_stack([x, np.zeros_like(t), np.zeros_like(t)])


def test_target_reached_per_eq_4():
    radius, speed, hold = 0.1, 0.5, 0.7
    t, p = _pass_through(hold, speed)
    stay = hold + 2 * radius / speed  # 1.1 s within d_arv
    target = np.array([[0.0, 0.0, 0.0], [5.0, 5.0, 5.0]])
    visits = m.target_visits(t, p, target, radius, stay - 0.01)
    assert visits[0].reached and visits[0].longest_stay == pytest.approx(stay, abs=1e-9)
    assert visits[0].time == pytest.approx(2.0 - radius / speed + stay - 0.01, abs=1e-9)
    assert not visits[1].reached and visits[1].longest_stay == 0.0
    assert not m.target_visits(t, p, target[:1], radius, stay + 0.01)[0].reached


def test_two_short_stays_do_not_add_up():
    t = np.linspace(0, 10, 1001)
    x = np.where((t > 2) & (t < 3) | (t > 5) & (t < 6), 0.0, 1.0)  # two 1 s stays
    p = np.column_stack([x, np.zeros_like(t), np.zeros_like(t)])
    assert not m.target_visits(t, p, [[0, 0, 0]], 0.1, 1.5)[0].reached
    assert m.target_visits(t, p, [[0, 0, 0]], 0.1, 0.9)[0].reached


def test_coverage_of_one_sphere_two_spheres_and_an_obstacle():
    lower, upper = np.zeros(3), np.full(3, 4.0)
    sphere = 4.0 / 3.0 * np.pi
    one = m.coverage_efficiency(lower, upper, [[2, 2, 2]], 1.0, voxel_size=0.02)
    assert one.covered_volume == pytest.approx(sphere, rel=5e-3) and one.repeated_volume == 0.0
    assert one.efficiency == pytest.approx(sphere / 64.0, rel=5e-3)
    d = 0.5  # lens of two unit spheres d apart: pi (4R + d)(2R - d)^2 / 12
    lens = np.pi * (4 + d) * (2 - d) ** 2 / 12
    two = m.coverage_efficiency(lower, upper, [[2, 2, 2], [2 + d, 2, 2]], 1.0, voxel_size=0.02)
    assert two.repeated_volume == pytest.approx(lens, rel=5e-3)
    assert two.covered_volume == pytest.approx(2 * sphere - lens, rel=5e-3)
    assert two.efficiency == pytest.approx((2 * sphere - 2 * lens) / 64.0, rel=1e-2)
    column = ObstacleShape("c", np.array([1.0, 1.0]), np.array([0.5, 0.3]), 0.3, top=2.0, sigma=0.0)
    blocked = m.coverage_efficiency(lower, upper, [[1.0, 1.0, 1.0]], 1.0, [column], voxel_size=0.02)
    column_volume = np.pi * 0.5 * 0.3 * 2.0
    assert blocked.free_volume == pytest.approx(64.0 - column_volume, rel=2e-3)
    # The obstacle takes its share of the sphere: the slab of the column inside it.
    inside = m.coverage_efficiency(lower, upper, [[1.0, 1.0, 1.0]], 1.0, voxel_size=0.02)
    assert blocked.covered_volume < inside.covered_volume - 0.5


def test_failsafes_fired():
    assert m.failsafes_fired(np.array(["mode", "failsafe", "warning", "failsafe"], dtype=object)) == 2
    assert m.failsafes_fired(np.array([], dtype=object)) == 0


def test_path_length_ignores_estimate_noise_with_sample_times():
    rng = np.random.default_rng(0)
    t = np.arange(0, 20, 0.01)
    true = np.column_stack([0.25 * t, 0 * t, 1 + 0 * t])  # 5 m in 20 s
    noisy = true + rng.normal(0, 0.02, true.shape)
    assert m.path_length(noisy) > 30.0  # raw steps: the noise's length dominates
    assert m.path_length(noisy, t) == pytest.approx(5.0, rel=0.05)


def test_the_state_delay_is_measured_above_the_fastest_delivery_on_a_drifting_clock():
    """A vehicle clock 3.2 s behind and 50 ppm slow, deliveries of 2 ms plus exponential jitter
    and a few 80 ms stalls: the delay above the fastest comes back to within the window's fastest
    jitter, the drift to within a few ppm, and the recorder's running estimate finds the offset."""
    from flightops.fly.recording import ClockOffset
    from flightops.review.metrics import delivery_delay

    rng = np.random.default_rng(12)
    stamp = np.arange(0.0, 120.0, 0.01)  # the vehicle's clock, 100 Hz
    delay = 0.002 + rng.exponential(0.003, len(stamp))
    delay[rng.choice(len(stamp), 20, replace=False)] += 0.08
    received = 3.2 + stamp * (1 + 50e-6) + delay
    measured, drift = delivery_delay(received, stamp)
    truth = delay - 0.002
    assert np.percentile(np.abs(measured - truth), 99) < 0.002
    assert abs(np.percentile(measured, 99) - np.percentile(truth, 99)) < 0.002
    assert measured.max() > 0.08 and drift == pytest.approx(50.0, abs=5.0)
    offset = ClockOffset(window=10.0)
    for r, s in zip(received, stamp):
        offset.update(r, s)
    assert offset.value == pytest.approx(3.2 + 120.0 * 50e-6 + 0.002, abs=0.002)
    assert np.isnan(ClockOffset().value)
