"""Alg. 1 end to end: the shipped missions' plans clear the obstacles, respect the limits, and
the plan document keeps its contract."""

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from flightops.planning import risk
from flightops.planning.planner import PLAN_FORMAT, STAGES, plan, plan_document, plan_hash
from flightops.setpoints import format_setpoints, parse_setpoints
from flightops.world import load_mission

MISSIONS = Path(__file__).resolve().parent.parent / "missions"


@pytest.fixture(scope="module", params=["paper_sil", "crazyflie_lab"])
def planned(request):
    spec = load_mission(MISSIONS / f"{request.param}.yaml")
    return plan(spec)


def test_every_sample_keeps_the_body_clear_of_the_fitted_obstacles_and_stays_in_the_box(planned):
    table = planned.setpoints
    spec = planned.spec
    assert spec.vehicle.radius > 0 and spec.planner.safety_margin > 0
    clearance = risk.clearance(planned.models, table.position)
    below = np.isfinite(clearance)
    assert below.mean() > 0.5  # the check has something to check
    # the body (radius r) keeps the safety margin from every fitted ellipse it is below the top of
    assert np.all(clearance[below] - spec.vehicle.radius >= spec.planner.safety_margin - 1e-6)
    assert np.all(spec.workspace.contains(table.position))
    # the summary reports the body's clearance: 0 would be touching
    assert planned.summary["min_clearance_m"] == pytest.approx(clearance[below].min() - spec.vehicle.radius)
    assert planned.summary["min_clearance_m"] >= spec.planner.safety_margin - 1e-6
    # Risk-aware links (the default): the samples keep the link rule, risk <= P_adm, against the
    # configuration-space obstacles.
    p = spec.planner
    assert np.all(risk.risk_of(planned.inflated, table.position, p.risk_lambda) <= p.allowable_risk * (1 + 1e-6))


def test_the_whole_curve_misses_the_grown_obstacles_between_samples(planned):
    # Densely, not only at the setpoint rate: 2 mm of arc at most between checks.
    trajectory = planned.trajectory
    t = np.linspace(0.0, trajectory.duration, int(trajectory.duration * 1000) + 1)
    pos = trajectory.evaluate(t)[0]
    assert np.max(np.linalg.norm(np.diff(pos, axis=0), axis=1)) < 0.002
    assert not risk.inside_any(planned.inflated, pos).any()
    body = risk.clearance(planned.models, pos) - planned.spec.vehicle.radius
    assert np.nanmin(body[np.isfinite(body)]) >= planned.spec.planner.safety_margin - 1e-6


def test_the_plan_records_the_grown_obstacles(planned):
    doc = plan_document(planned)
    spec = planned.spec
    for ob, fit in zip(doc["obstacles"], planned.models):
        grown = ob["inflation"]
        assert grown["radius"] == spec.vehicle.radius and grown["margin"] == spec.planner.safety_margin
        assert grown["distance"] == pytest.approx(spec.vehicle.radius + spec.planner.safety_margin)
        assert grown["growth"] >= grown["distance"] - 1e-12
        assert np.allclose(np.array(grown["ellipse"]["semi_axes"]) - fit.semi_axes, grown["growth"])
        assert grown["top"] == pytest.approx(fit.top + spec.planner.safety_margin)
        assert len(grown["theta"]) == 5
        # the fit itself is unchanged in the contract keys
        assert ob["ellipse"]["semi_axes"] == fit.semi_axes.tolist() and ob["theta"] == fit.theta.tolist()


def test_the_trajectory_respects_the_vehicle_limits(planned):
    table = planned.setpoints
    limits = planned.spec.vehicle
    assert np.max(np.linalg.norm(table.velocity, axis=1)) <= limits.max_speed * (1 + 1e-9)
    assert np.max(np.linalg.norm(table.acceleration, axis=1)) <= limits.max_acceleration * (1 + 1e-9)


def test_the_setpoints_start_at_the_start_hold_each_target_and_end_at_home(planned):
    table = planned.setpoints
    spec = planned.spec
    assert np.allclose(table.position[0], spec.start, rtol=0, atol=1e-12)
    assert np.allclose(table.position[-1], spec.start, rtol=0, atol=1e-9)
    assert np.allclose(table.velocity[-1], 0.0, rtol=0, atol=1e-9)
    assert table.t[-1] >= planned.trajectory.duration - 1e-12
    held = sorted(set(table.target[table.target >= 0].tolist()))
    assert held == list(range(len(planned.targets)))
    for k, point in enumerate(planned.targets.points):
        rows = table.target == k
        assert rows.sum() >= round((spec.dwell_time + spec.hold_margin) * spec.setpoint_rate) - 1
        assert np.allclose(table.position[rows], point, rtol=0, atol=1e-9)
    assert np.all(table.yaw == 0.0)
    dt = np.diff(table.t)
    assert np.allclose(dt, 1.0 / spec.setpoint_rate)


def test_the_setpoint_file_of_a_plan_passes_the_reader(planned):
    text = format_setpoints(planned.setpoints)
    table = parse_setpoints(text, "plan.csv")
    assert table.meta.extra["plan_hash"] == planned.plan_hash
    assert np.allclose(table.position, planned.setpoints.position, atol=1e-6)


def test_the_plan_document_keeps_the_contract(planned):
    doc = plan_document(planned)
    for key in ("format", "name", "seed", "spec", "workspace", "start", "obstacles", "roadmap", "targets", "tour",
                "waypoints", "segments", "limits", "sensor_radius", "arrival", "timings", "summary", "plan_hash"):
        assert key in doc, key
    assert doc["format"] == PLAN_FORMAT
    assert set(doc["workspace"]) == {"center", "half_extents"}
    for ob in doc["obstacles"]:
        assert len(ob["theta"]) == 5 and len(ob["centre"]) == 2
        assert set(ob["ellipse"]) == {"center", "semi_axes", "angle"}
    assert set(doc["roadmap"]) >= {"nodes", "edges"}
    assert sorted(doc["tour"]) == list(range(len(doc["targets"])))
    for seg in doc["segments"]:
        assert seg["kind"] in ("move", "hold") and np.shape(seg["coeffs"]) == (3, 4)
        assert isinstance(seg["target"], int)
    assert doc["plan_hash"] == plan_hash(doc)
    assert set(doc["timings"]) == set(STAGES) == {"risk", "roadmap", "targets", "coverage", "tour", "trajectory",
                                                  "sorties", "setpoints"}
    assert doc["coverage"]["share"] == pytest.approx(doc["summary"]["coverage"], abs=1e-6) and doc["sorties"] == []
    # theta is eq. 8 centred on centre: f(prior point) ~ 0 on the boundary.
    ob = doc["obstacles"][0]
    u, v = (np.asarray(planned.spec.obstacles[0].points) - ob["centre"]).T
    f = np.column_stack([u * u, v * v, u * v, u, v]) @ np.array(ob["theta"]) + 1
    assert np.sqrt(np.mean(f**2)) < 0.3


def test_same_seed_same_plan_other_seed_other_plan():
    spec = load_mission("default")
    first, second = plan(spec), plan(spec)
    assert first.plan_hash == second.plan_hash
    a, b = plan_document(first), plan_document(second)
    a.pop("timings"), b.pop("timings")
    assert a == b
    assert plan(spec, seed=spec.planner.seed + 1).plan_hash != first.plan_hash


def test_the_paper_configuration_plans_too():
    spec = load_mission("default")
    spec = replace(spec, planner=replace(spec.planner, risk_aware_links=False, shortcut_path=False))
    result = plan(spec)
    clearance = risk.clearance(result.models, result.setpoints.position)
    body = clearance[np.isfinite(clearance)] - spec.vehicle.radius
    assert np.all(body >= spec.planner.safety_margin - 1e-6)
    assert "paper" in result.config_name
    assert np.array_equal(result.tour.waypoints, result.roadmap_waypoints)


def test_a_point_vehicle_plans_against_the_fit_itself():
    spec = load_mission("default")
    spec = replace(spec, vehicle=replace(spec.vehicle, radius=0.0), planner=replace(spec.planner, safety_margin=0.0))
    result = plan(spec)
    assert all(g is m for g, m in zip(result.inflated, result.models))
    assert result.summary["min_clearance_m"] > 0.0


def test_shortcutting_keeps_the_targets_and_the_link_rule_and_shortens_the_path():
    from flightops.planning.planner import roadmap_config

    spec = load_mission(MISSIONS / "paper_sil.yaml")
    on = plan(spec)
    off = plan(replace(spec, planner=replace(spec.planner, shortcut_path=False)))
    # the same roadmap, targets and order: shortcutting acts only on the waypoint path
    assert np.array_equal(on.tour.result.order, off.tour.result.order)
    assert np.array_equal(on.roadmap_waypoints, off.tour.waypoints)
    kept, full = on.tour.waypoints, off.tour.waypoints
    assert len(kept) < len(full)
    # the kept waypoints are a subsequence of the roadmap path that holds the same targets in turn
    rows = iter(range(len(full)))
    assert all(any(np.array_equal(full[i], w) for i in rows) for w in kept)  # in order (a subsequence)
    assert np.array_equal(on.tour.waypoint_targets[on.tour.waypoint_targets >= 0],
                          off.tour.waypoint_targets[off.tour.waypoint_targets >= 0])
    # every new link obeys the roadmap's link rule against the grown obstacles
    config = roadmap_config(spec, on.inflated)
    assert np.all(config.link_valid(kept[:-1], kept[1:]))
    assert on.summary["path_length_m"] < off.summary["path_length_m"]
    assert on.summary["distance_m"] < off.summary["distance_m"]
    assert on.summary["duration_s"] < off.summary["duration_s"]


def test_progress_reports_each_stage():
    seen = []
    plan(load_mission("default"), progress=seen.append)
    assert seen == ["risk", "roadmap", "targets", "coverage", "tour", "trajectory", "sorties", "setpoints"]


def test_the_hold_margin_lengthens_every_hold_and_zero_reproduces_the_paper():
    """Each target is held delta t_DA + arrival.hold_margin; with 0 the plan holds exactly delta t_DA."""
    spec = load_mission(MISSIONS / "crazyflie_lab.yaml")
    assert spec.hold_margin == 1.0  # the default
    tables = {margin: plan(replace(spec, hold_margin=margin)).setpoints for margin in (0.0, 0.5)}
    for margin, table in tables.items():
        for k in sorted(set(table.target[table.target >= 0].tolist())):
            held = (table.target == k).sum() / spec.setpoint_rate
            assert held == pytest.approx(spec.dwell_time + margin, abs=1.5 / spec.setpoint_rate)
    extra = tables[0.5].duration - tables[0.0].duration
    assert extra == pytest.approx(0.5 * len(set(tables[0.5].target[tables[0.5].target >= 0].tolist())), abs=0.05)
