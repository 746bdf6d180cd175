"""The simulator's true obstacles use the planner's fit; collisions against independent distances;
the planned trajectories of the shipped missions do not touch them with perfect tracking."""

from pathlib import Path

import numpy as np
import pytest
from matplotlib.path import Path as PolygonPath
from scipy.spatial import cKDTree

from flightops.planning import risk
from flightops.planning.planner import plan
from flightops.sim.obstacles import circumscribed_polygon, collisions, nominal_obstacles, true_obstacles
from flightops.vehicle.profiles import PROFILES
from flightops.world import Obstacle, load_mission

MISSIONS = Path(__file__).resolve().parent.parent / "missions"
SHIPPED = [MISSIONS / "paper_sil.yaml", MISSIONS / "crazyflie_lab.yaml", "default"]


def _raw_least_squares(points):
    """Eq. 9 as printed, independently: pseudo-inverse on the unscaled centred design matrix."""
    centre = points.mean(axis=0)
    u, v = (points - centre).T
    design = np.column_stack([u * u, v * v, u * v, u, v])
    return centre, np.linalg.pinv(design) @ -np.ones(len(points))


@pytest.mark.parametrize("path", SHIPPED)
def test_nominal_obstacles_are_the_planners_fits(path):
    spec = load_mission(path)
    fits = risk.fit_obstacles(spec)
    for truth, fit in zip(nominal_obstacles(spec.obstacles), fits):
        assert truth.model is not None
        np.testing.assert_array_equal(truth.model.theta, fit.theta)
        np.testing.assert_array_equal(truth.model.semi_axes, fit.semi_axes)
        assert truth.top == fit.top


def test_true_obstacles_refit_the_perturbed_points_like_eq_9():
    spec = load_mission(MISSIONS / "paper_sil.yaml")
    rng_probe = np.random.default_rng(99)
    for seed in range(20):
        truth = true_obstacles(spec.obstacles, np.random.default_rng(seed))
        rng = np.random.default_rng(seed)  # the same draws, in the same order
        for obstacle, true in zip(spec.obstacles, truth):
            perturbed = obstacle.points + rng.normal(0.0, obstacle.sigma, size=obstacle.points.shape)
            centre, theta = _raw_least_squares(perturbed)
            assert true.model is not None  # these priors always fit an ellipse at Table I's sigma
            # the same conic, written about the fitted centre and scaled to f = 1 there
            probes = rng_probe.uniform(-6.0, 6.0, (50, 2))
            raw = lambda xy: np.column_stack([(xy - centre)[:, 0] ** 2, (xy - centre)[:, 1] ** 2,  # noqa: E731
                                              (xy - centre)[:, 0] * (xy - centre)[:, 1],
                                              xy - centre]) @ theta + 1.0
            peak = raw(np.asarray(true.model.centre)[None])[0]
            np.testing.assert_allclose(risk.conic_value(true.model, probes), raw(probes) / peak, rtol=1e-8, atol=1e-9)
    # the draws differ from the priors' fit (the world is uncertain)
    nominal = nominal_obstacles(spec.obstacles)
    assert not np.allclose(truth[0].model.semi_axes, nominal[0].model.semi_axes, atol=1e-3)


def test_points_that_fit_no_ellipse_fall_back_to_their_convex_hull():
    t = np.linspace(-1.2, 1.2, 7)
    branch = np.column_stack([np.cosh(t), np.sinh(t)])
    points = np.vstack([branch, -branch])  # a hyperbola: the fit refuses it
    (truth,) = nominal_obstacles([Obstacle("h", points, 0.0, 2.0)])
    assert truth.model is None
    assert len(truth.polygon) >= 4
    assert np.all(PolygonPath(truth.polygon).contains_points(points, radius=1e-9) |
                  np.isin(points, truth.polygon).all(axis=1))
    inside = np.array([[0.0, 0.0, 1.0]])
    assert collisions((truth,), inside, 0.0)[0]
    assert not collisions((truth,), np.array([[0.0, 0.0, 2.5]]), 0.0)[0]  # above its top
    assert not collisions((truth,), np.array([[5.0, 0.0, 1.0]]), 0.5)[0]


def test_the_circumscribed_polygon_contains_the_ellipse():
    spec = load_mission(MISSIONS / "paper_sil.yaml")
    for fit in risk.fit_obstacles(spec):
        polygon = circumscribed_polygon(fit)
        outline = risk.ellipse_outline(fit, 0.0, 20001)
        assert PolygonPath(polygon).contains_points(outline, radius=1e-9).all()
        assert np.all(risk.conic_value(fit, polygon) < 0)  # the vertices are outside the ellipse
        # and hugs it: its vertices are within 1 % of the major semi-axis of the ellipse
        assert risk.clearance((fit,), np.column_stack([polygon, np.zeros(len(polygon))])).max() < 0.01 * fit.semi_axes[0]


def test_collisions_agree_with_brute_force_distance_to_the_ellipse():
    rng = np.random.default_rng(5)
    spec = load_mission(MISSIONS / "paper_sil.yaml")
    truth = nominal_obstacles(spec.obstacles)
    radius = PROFILES["paper"].body_radius
    xy = rng.uniform(-5, 5, (6000, 2))
    points = np.column_stack([xy, rng.uniform(0.5, 5.0, len(xy))])
    hit = collisions(truth, points, radius)
    expected = np.zeros(len(xy), dtype=bool)
    for true in truth:
        outline = risk.ellipse_outline(true.model, 0.0, 100001)
        distance, _ = cKDTree(outline).query(xy)
        inside = risk.conic_value(true.model, xy) > 0
        expected |= (points[:, 2] < true.top) & (inside | (distance < radius))
    near_edge = np.zeros(len(xy), dtype=bool)
    for true in truth:
        d = np.abs(risk.clearance((true.model,), np.column_stack([xy, np.zeros(len(xy))])) - radius)
        near_edge |= d < 1e-4
    assert 0.05 < hit.mean() < 0.6
    assert np.array_equal(hit[~near_edge], expected[~near_edge])


@pytest.mark.parametrize("path", SHIPPED)
def test_perfect_tracking_of_the_plan_never_collides(path):
    spec = load_mission(path)
    planned = plan(spec)
    truth = nominal_obstacles(spec.obstacles)
    body = PROFILES[spec.vehicle.profile].body_radius
    assert spec.vehicle.radius == body  # the shipped missions plan for the simulated body
    t = np.linspace(0.0, planned.trajectory.duration, int(planned.trajectory.duration * 200) + 1)
    positions = planned.trajectory.evaluate(t)[0]
    assert not collisions(truth, positions, body).any()
    # with the safety margin to spare
    assert not collisions(truth, positions, body + spec.planner.safety_margin - 1e-6).any()
    # the check can fire: a body 2 m larger would hit something
    assert collisions(truth, positions, body + spec.planner.safety_margin + 2.0).any()


def test_the_point_vehicle_plan_collided_and_the_body_plan_does_not():
    # The bug this fixes: paper_sil planned for a point (the paper's method, no shortcutting)
    # passes 0.26 m from the wall's fit, closer than the paper vehicle's 0.297 m body radius.
    from dataclasses import replace

    spec = load_mission(MISSIONS / "paper_sil.yaml")
    point = replace(spec, vehicle=replace(spec.vehicle, radius=0.0),
                    planner=replace(spec.planner, safety_margin=0.0, shortcut_path=False))
    truth = nominal_obstacles(spec.obstacles)
    body = PROFILES["paper"].body_radius
    for mission, collides in ((point, True), (replace(spec, planner=replace(spec.planner, shortcut_path=False)), False)):
        planned = plan(mission)
        t = np.linspace(0.0, planned.trajectory.duration, int(planned.trajectory.duration * 200) + 1)
        assert collisions(truth, planned.trajectory.evaluate(t)[0], body).any() == collides
