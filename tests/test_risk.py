"""Risk stage (eq. 8-9, Alg. 2, eq. 11): each function against an independent check."""

import dataclasses
import math

import numpy as np
import pytest
from scipy.spatial import cKDTree

from flightops.errors import InputError
from flightops.planning import risk
from flightops.world import Obstacle


def _ellipse_points(rng, centre, a, b, angle, count, noise):
    phi = rng.uniform(0.0, 2.0 * math.pi, count)
    local = np.column_stack([a * np.cos(phi), b * np.sin(phi)])
    c, s = math.cos(angle), math.sin(angle)
    return local @ np.array([[c, s], [-s, c]]) + centre + rng.normal(0.0, noise, (count, 2))


def _model(rng, centre=(1.0, -2.0), a=1.5, b=0.6, angle=0.5, top=3.0, count=60, noise=0.0):
    points = _ellipse_points(rng, np.array(centre), a, b, angle, count, noise)
    return risk.fit_obstacle(Obstacle("e", points, noise, top))


def _circle(centre, radius, top, count=12):
    """A circle from evenly spaced points: their mean is its centre, so f = 1 - (r / R)^2."""
    phi = np.arange(count) * 2.0 * math.pi / count
    points = np.column_stack([radius * np.cos(phi), radius * np.sin(phi)]) + np.asarray(centre, dtype=float)
    return risk.fit_obstacle(Obstacle("c", points, 0.0, top))


def _angle_difference(a, b):
    return abs((a - b + math.pi / 2) % math.pi - math.pi / 2)


@pytest.mark.parametrize("seed", range(6))
def test_fit_recovers_a_known_ellipse_from_noisy_points(seed):
    rng = np.random.default_rng(seed)
    centre = rng.uniform(-5, 5, 2)
    b = rng.uniform(0.3, 1.5)
    a = b * rng.uniform(1.3, 3.0)
    angle = rng.uniform(-math.pi / 2, math.pi / 2)
    model = _model(rng, centre, a, b, angle, count=80, noise=0.01 * b)
    assert np.allclose(model.ellipse_center, centre, atol=0.03 * b)
    assert np.allclose(model.semi_axes, [a, b], rtol=0.03)
    assert _angle_difference(model.angle, angle) < 0.05


def test_exact_points_give_the_exact_conic():
    rng = np.random.default_rng(1)
    model = _model(rng, (2.0, 3.0), 2.0, 1.0, 0.3, count=12)
    assert np.allclose(model.ellipse_center, [2.0, 3.0], atol=1e-9)
    assert np.allclose(model.semi_axes, [2.0, 1.0], atol=1e-9)
    assert _angle_difference(model.angle, 0.3) < 1e-9


def test_sign_is_fixed_by_centring_even_where_the_paper_form_fails():
    # An ellipse whose boundary passes through the world origin: the paper's world-coordinate form
    # (constant term 1) cannot represent it. Centred on its own points it fits, with f > 0 inside.
    rng = np.random.default_rng(2)
    model = _model(rng, (1.0, 0.0), 1.0, 0.5, 0.0, count=20)
    assert model.semi_axes == pytest.approx([1.0, 0.5], abs=1e-9)
    assert risk.conic_value(model, model.centre) == pytest.approx(1.0)
    assert risk.conic_value(model, model.ellipse_center) > 0
    assert risk.conic_value(model, np.array([3.0, 0.0])) < 0
    assert abs(risk.conic_value(model, np.array([0.0, 0.0]))) < 1e-9  # on the boundary
    # Translation invariance: the same shape anywhere has the same theta.
    shifted = risk.fit_obstacle(Obstacle("s", _ellipse_points(np.random.default_rng(2), np.array([101.0, -50.0]),
                                                              1.0, 0.5, 0.0, 20, 0.0), 0.0, 3.0))
    assert np.allclose(shifted.theta, model.theta, atol=1e-7)


def test_a_hyperbola_is_refused_naming_the_field():
    t = np.linspace(-1.2, 1.2, 7)
    branch = np.column_stack([np.cosh(t), np.sinh(t)])
    points = np.vstack([branch, -branch])
    with pytest.raises(InputError) as info:
        risk.fit_obstacle(Obstacle("h", points, 0.0, 2.0), "m.yaml", 3)
    assert info.value.field == "obstacles[3].points" and "m.yaml" in str(info.value)


def test_points_that_fix_no_unique_conic_are_refused():
    points = np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0], [3.0, 0.0], [1.0, 1.0]])
    with pytest.raises(InputError) as info:
        risk.fit_obstacle(Obstacle("d", points, 0.0, 2.0), "m.yaml", 0)
    assert info.value.field == "obstacles[0].points"


def test_risk_is_lambda_over_minus_f_outside_infinite_inside_zero_above():
    model = _circle((0.0, 0.0), 1.0, top=2.0)
    points = np.array([[0.0, 0.0, 1.0], [2.0, 0.0, 1.0], [2.0, 0.0, 2.5], [1.0, 0.0, 1.0]])
    value = risk.risk_of((model,), points, 0.1)
    f = 1.0 - 4.0  # f = 1 - r^2 for the unit circle
    assert value[0] == math.inf
    assert value[1] == pytest.approx(0.1 / -f)
    assert value[2] == 0.0
    assert value[3] == math.inf  # on the boundary


def test_each_obstacle_tests_its_own_top():
    # A point above a low obstacle but next to a tall one carries the tall one's risk (Alg. 3
    # as printed would test only the riskiest obstacle's top).
    low = _circle((0.0, 0.0), 1.0, top=1.0)
    tall = _circle((3.0, 0.0), 1.0, top=5.0)
    point = np.array([[1.2, 0.0, 2.0]])
    expected = 0.1 / -(1.0 - 1.8**2)
    assert risk.risk_of((low, tall), point, 0.1)[0] == pytest.approx(expected)


def _random_segments(rng, count, low, high):
    a = rng.uniform(low, high, (count, 3))
    b = a + rng.normal(0.0, 1.5, (count, 3))
    vertical = rng.random(count) < 0.05
    b[vertical, :2] = a[vertical, :2]
    level = rng.random(count) < 0.05
    b[level, 2] = a[level, 2]
    return a, b


def _dense_parameters(a, b, tops, samples=4001):
    """A dense grid of the segment parameter, plus where each segment crosses each top (where the
    part below a top ends, a maximum can sit between grid points)."""
    grid = np.broadcast_to(np.linspace(0.0, 1.0, samples), (len(a), samples))
    dz = b[:, 2] - a[:, 2]
    extra = []
    for top in tops:
        with np.errstate(divide="ignore", invalid="ignore"):
            s = np.clip((top - a[:, 2]) / dz, 0.0, 1.0)
        extra.append(np.where(np.isfinite(s), s, 0.0))
    return np.column_stack([grid] + extra)


def _dense_peak(model, a, b, samples=4001):
    s = _dense_parameters(a, b, [model.top], samples)
    points = a[:, None, :] + s[:, :, None] * (b - a)[:, None, :]
    f = risk.conic_value(model, points[..., :2])
    f = np.where(points[..., 2] <= model.top, f, -np.inf)
    return f.max(axis=1)


def test_segment_hits_agrees_with_dense_sampling():
    rng = np.random.default_rng(5)
    models = (_model(rng, (0.0, 0.0), 1.5, 0.7, 0.4, top=2.0), _model(rng, (3.0, 1.0), 0.8, 0.5, -1.0, top=4.0))
    a, b = _random_segments(rng, 4000, [-3, -3, 0], [5, 4, 5])
    hits = risk.segment_hits(models, a, b)
    sampled_peak = np.max([_dense_peak(m, a, b) for m in models], axis=0)
    sampled_hits = sampled_peak >= 0.0
    assert 0.1 < hits.mean() < 0.9  # the case mix tests both answers
    # Sampling can only miss a hit; where it misses, the segment barely grazes the ellipse.
    assert not np.any(sampled_hits & ~hits)
    grazing = hits & ~sampled_hits
    assert np.all(sampled_peak[grazing] > -1e-4)


def test_segment_peak_is_exact_against_dense_sampling():
    rng = np.random.default_rng(6)
    model = _model(rng, (0.0, 0.0), 1.2, 0.8, 0.2, top=2.5)
    a, b = _random_segments(rng, 3000, [-3, -3, 0], [3, 3, 5])
    exact = risk._segment_conic_peak(model, a, b)
    sampled = _dense_peak(model, a, b)
    present = np.isfinite(sampled)
    assert not np.any(present & (exact == -np.inf))  # a part below the top that sampling saw exists
    assert np.all(exact[present] >= sampled[present] - 1e-12)
    assert np.all(exact[present] - sampled[present] < 1e-4)


def test_segment_max_risk_agrees_with_dense_sampling():
    rng = np.random.default_rng(7)
    models = (_model(rng, (0.0, 0.0), 1.0, 0.6, 0.0, top=2.0), _model(rng, (2.5, 0.0), 0.7, 0.7, 0.0, top=3.0))
    a, b = _random_segments(rng, 3000, [-3, -3, 0], [5, 3, 4])
    exact = risk.segment_max_risk(models, a, b, 0.1)
    s = _dense_parameters(a, b, [m.top for m in models])
    points = (a[:, None, :] + s[:, :, None] * (b - a)[:, None, :]).reshape(-1, 3)
    sampled = risk.risk_of(models, points, 0.1).reshape(len(a), -1).max(axis=1)
    finite = np.isfinite(sampled)
    assert finite.sum() > 1000 and (~finite).sum() > 100
    assert np.all(np.isinf(exact[~finite]))
    both = finite & np.isfinite(exact)
    assert np.all(exact[both] >= sampled[both] * (1 - 1e-12))
    assert np.allclose(exact[both], sampled[both], rtol=1e-4)
    # Where the exact maximum is infinite but sampling saw only finite values, it is a graze.
    assert np.all(sampled[finite & ~np.isfinite(exact)] > 100.0)


def test_clearance_is_the_distance_to_the_fitted_boundary():
    rng = np.random.default_rng(8)
    model = _model(rng, (1.0, 1.0), 2.0, 0.5, 0.7, top=3.0)
    xy = np.vstack([rng.uniform(-3, 5, (3000, 2)), model.ellipse_center[None] + rng.normal(0, 0.05, (50, 2))])
    points = np.column_stack([xy, np.full(len(xy), 1.0)])
    value = risk.clearance((model,), points)
    outline = risk.ellipse_outline(model, 0.0, 400001)
    distance, _ = cKDTree(outline).query(xy)
    inside = risk.conic_value(model, xy) > 0
    expected = np.where(inside, -distance, distance)
    assert np.max(np.abs(value - expected)) < 1e-4  # the outline's own spacing is ~3e-5 m
    above = np.column_stack([xy[:5], np.full(5, 3.5)])
    assert np.all(np.isinf(risk.clearance((model,), above)))


def test_clearance_on_the_major_axis_inside():
    rng = np.random.default_rng(9)
    model = _model(rng, (0.0, 0.0), 2.0, 1.0, 0.0, top=3.0, count=30)
    # On the major axis inside the evolute the nearest boundary point is off the axis.
    x = np.array([0.0, 0.5, 1.0, 1.9])
    points = np.column_stack([x, np.zeros(4), np.ones(4)])
    outline = risk.ellipse_outline(model, 0.0, 400001)
    expected = -cKDTree(outline).query(points[:, :2])[0]
    assert np.allclose(risk.clearance((model,), points), expected, atol=1e-4)


def test_inside_any_matches_the_conic_and_the_top():
    rng = np.random.default_rng(10)
    model = _model(rng, (0.0, 0.0), 1.0, 1.0, 0.0, top=2.0)
    points = np.array([[0.0, 0.0, 1.0], [0.0, 0.0, 2.1], [1.5, 0.0, 1.0]])
    assert risk.inside_any((model,), points).tolist() == [True, False, False]


# --------------------------------------------------------------------------- configuration space


def _offset_points(model, distance, count=20001):
    """The exact offset curve of the fit at ``distance`` (along the outward normals)."""
    return risk.ellipse_outline(model, distance, count)


def _grown(model, axes):
    """The fit with its semi-axes replaced (same centre, direction), as a model to test points against."""
    return dataclasses.replace(risk.inflate_obstacle(model, 1.0), semi_axes=np.asarray(axes, dtype=float))


def _inside_ellipse(center, axes, angle, xy):
    c, s = math.cos(angle), math.sin(angle)
    rel = xy - center
    u, v = rel[:, 0] * c + rel[:, 1] * s, -rel[:, 0] * s + rel[:, 1] * c
    return (u / axes[0]) ** 2 + (v / axes[1]) ** 2


@pytest.mark.parametrize("seed", range(8))
def test_the_grown_ellipse_contains_the_offset_curve_and_the_naive_one_does_not(seed):
    rng = np.random.default_rng(100 + seed)
    b = rng.uniform(0.1, 1.5)
    a = b * rng.uniform(1.5, 6.0)  # eccentric: where semi-axes + d is not enough
    d = rng.uniform(0.05, 1.0)
    model = _model(rng, rng.uniform(-5, 5, 2), a, b, rng.uniform(-1.5, 1.5), count=20)
    grown = risk.inflate_obstacle(model, d)
    ring = _offset_points(model, d)
    ours = _inside_ellipse(grown.ellipse_center, grown.semi_axes, grown.angle, ring)
    assert ours.max() <= 1.0 + 1e-12  # every point of the offset curve is inside or on it
    assert ours.max() > 1.0 - 1e-6  # and it touches: no smaller equal growth would do
    naive = _inside_ellipse(model.ellipse_center, model.semi_axes + d, model.angle, ring)
    assert naive.max() > 1.0 + 1e-4  # a + d, b + d leaves part of the offset curve outside
    # The grown model's own conic (eq. 8, centred on the same centre) agrees with its axes.
    assert risk.conic_value(grown, grown.centre) == pytest.approx(1.0)
    assert np.allclose(risk.conic_value(grown, risk.ellipse_outline(grown)), 0.0, atol=1e-9)
    assert np.all(risk.conic_value(grown, ring) >= -1e-9)  # f >= 0: inside or on


def test_growth_is_the_smallest_equal_growth_found_by_brute_force():
    rng = np.random.default_rng(11)
    phi = np.linspace(0.0, math.pi / 2, 200001)
    c2 = np.cos(phi) ** 2
    for _ in range(20):
        b = rng.uniform(0.05, 2.0)
        a = b * rng.uniform(1.0, 8.0)
        d = rng.uniform(0.0, 1.5)
        need = np.sqrt(a * a * c2 + b * b * (1 - c2)) + d  # support function of the offset region

        def contains(g):
            return np.all(np.sqrt((a + g) ** 2 * c2 + (b + g) ** 2 * (1 - c2)) >= need - 1e-12)

        lo, hi = d, d + a  # d + a always suffices: the disc of radius a + d contains everything
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            lo, hi = (lo, mid) if contains(mid) else (mid, hi)
        g = risk.inflation_growth(a, b, d)
        assert g == pytest.approx(hi, abs=1e-7)
        # the grown ellipse overshoots the offset region by at most g - d, reached at the axes
        excess = np.sqrt((a + g) ** 2 * c2 + (b + g) ** 2 * (1 - c2)) - need
        assert excess.max() == pytest.approx(g - d, abs=1e-9) and excess.min() >= -1e-9
    assert risk.inflation_growth(1.0, 1.0, 0.3) == 0.3  # a circle grows by d exactly
    assert risk.inflation_growth(2.0, 0.5, 0.0) == 0.0
    # the figure quoted in the module notes
    assert risk.inflation_growth(1.5, 0.6, 0.35) - 0.35 == pytest.approx(0.0264, abs=5e-5)


def test_outside_the_grown_model_the_body_clears_the_fit():
    # Independent check by distance: points outside the grown ellipse are >= d from the fit
    # (brute force over a dense outline), and the grown model's risk is infinite wherever the body
    # would touch.
    rng = np.random.default_rng(12)
    model = _model(rng, (1.0, -1.0), 2.0, 0.6, 0.4, top=3.0)
    d = 0.45
    grown = risk.inflate_obstacle(model, d, raise_top=0.1)
    assert grown.top == pytest.approx(3.1) and grown.inflation == d
    xy = rng.uniform(-3, 5, (20000, 2))
    outline = risk.ellipse_outline(model, 0.0, 200001)
    distance, _ = cKDTree(outline).query(xy)
    inside_fit = risk.conic_value(model, xy) > 0
    outside_grown = risk.conic_value(grown, xy) < 0
    assert outside_grown.sum() > 5000 and (~outside_grown).sum() > 1500
    assert np.all(distance[outside_grown & ~inside_fit] >= d - 1e-4)
    touching = (distance < d) | inside_fit
    points = np.column_stack([xy, np.ones(len(xy))])
    assert np.all(np.isinf(risk.risk_of((grown,), points[touching], 0.1)))
    # and the grown model keeps the segment tests' exactness (segments missing it keep d clear)
    a_, b_ = _random_segments(rng, 1200, [-3, -3, 0], [5, 3, 2.5])
    miss = ~risk.segment_hits((grown,), a_, b_)
    s = np.linspace(0, 1, 201)
    pts = (a_[miss, None, :] + s[None, :, None] * (b_ - a_)[miss, None, :]).reshape(-1, 3)
    assert miss.sum() > 300
    assert np.all(risk.clearance((model,), pts[pts[:, 2] <= model.top]) >= d - 1e-6)


def test_inflating_nothing_returns_the_fit_and_twice_is_refused():
    model = _circle((0.0, 0.0), 1.0, top=2.0)
    assert risk.inflate_obstacle(model, 0.0) is model
    grown = risk.inflate_obstacle(model, 0.2)
    assert np.allclose(grown.semi_axes, 1.2) and np.allclose(grown.theta[:2], -1 / 1.44)
    with pytest.raises(ValueError, match="already inflated"):
        risk.inflate_obstacle(grown, 0.1)


def test_a_one_sided_observation_is_as_cautious_as_a_full_one():
    # The same unit circle seen all round and through a 90 degree arc: one conic, one risk field.
    # Normalised at the points' mean (the earlier rule), the arc's field was 4x weaker.
    full = np.arange(12) * 2.0 * math.pi / 12
    arc = np.linspace(0.0, 0.5 * math.pi, 8)
    circle = lambda phi: np.column_stack([np.cos(phi), np.sin(phi)])  # noqa: E731
    round_model = risk.fit_obstacle(Obstacle("full", circle(full), 0.0, 3.0))
    arc_model = risk.fit_obstacle(Obstacle("arc", circle(arc), 0.0, 3.0))
    probes = np.array([[1.5 * math.cos(t), 1.5 * math.sin(t), 1.0] for t in np.linspace(0, 2 * math.pi, 24)])
    full_risk = risk.risk_of((round_model,), probes, 0.1)
    arc_risk = risk.risk_of((arc_model,), probes, 0.1)
    assert np.all(arc_risk >= full_risk * (1 - 1e-6))
    assert full_risk[0] == pytest.approx(0.1 / (1.5 ** 2 - 1.0), rel=1e-6)  # f = 1 - r^2 about the centre
    assert np.allclose(arc_model.centre, [0.0, 0.0], atol=1e-9) and np.allclose(arc_model.theta[3:], 0.0)


def _scattered_models(seed, count=25):
    rng = np.random.default_rng(seed)
    models = []
    for k in range(count):
        centre = rng.uniform(-20.0, 20.0, 2)
        models.append(_model(rng, centre=centre, a=rng.uniform(0.5, 2.0), b=0.4, angle=rng.uniform(0, 3),
                             top=rng.uniform(1.0, 4.0), count=12))
    return tuple(models)


@pytest.mark.parametrize("seed", range(3))
def test_the_pruned_tests_agree_with_testing_every_obstacle(seed):
    # Pruning by reach must not change a single answer: compare with the unpruned definitions.
    models = _scattered_models(seed)
    rng = np.random.default_rng(100 + seed)
    lam, bound = 0.1, 0.2
    points = rng.uniform([-22, -22, 0], [22, 22, 5], (6000, 3))
    ends = points + rng.normal(0.0, 2.0, points.shape)
    assert np.array_equal(risk.risk_within(models, points, lam, bound), risk.risk_of(models, points, lam) <= bound)
    assert np.array_equal(risk.segment_risk_within(models, points, ends, lam, bound),
                          risk.segment_max_risk(models, points, ends, lam) <= bound)
    every_inside = np.zeros(len(points), dtype=bool)
    every_hit = np.zeros(len(points), dtype=bool)
    for m in models:
        every_inside |= (points[:, 2] <= m.top) & (risk.conic_value(m, points[:, :2]) >= 0.0)
        every_hit |= risk._segment_conic_peak(m, points, ends) >= 0.0
    assert np.array_equal(risk.inside_any(models, points), every_inside)
    assert np.array_equal(risk.segment_hits(models, points, ends), every_hit)
    assert every_inside.any() and every_hit.sum() > every_inside.sum()  # the test sees both kinds


@pytest.mark.parametrize("seed", range(3))
def test_clearance_and_its_minimum_agree_with_every_obstacle(seed):
    models = _scattered_models(seed)
    rng = np.random.default_rng(200 + seed)
    points = rng.uniform([-22, -22, 0], [22, 22, 5], (5000, 3))
    every = np.full(len(points), np.inf)
    for m in models:
        below = points[:, 2] <= m.top
        every[below] = np.minimum(every[below], risk._ellipse_distance(m, points[below, :2]))
    assert np.array_equal(risk.clearance(models, points), every)
    outside = points[every > 0.0]  # a minimum that is a clearance, not a depth
    assert risk.min_clearance(models, outside) == np.min(every[every > 0.0])
    assert risk.min_clearance(models, points) == np.min(every)
    assert risk.min_clearance(models, points + [0, 0, 10]) == math.inf
