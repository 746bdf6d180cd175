"""Coverage of the free volume (not of the roadmap), and sensor.min_coverage."""

from pathlib import Path

import numpy as np
import pytest
from scipy.spatial import cKDTree

from flightops.errors import InputError, PlanningError
from flightops.planning import coverage
from flightops.planning import risk as risk_model
from flightops.planning.planner import configuration_space, plan, roadmap_config
from flightops.planning.scenes import tiled_document
from flightops.world import load_mission, parse_mission

MISSIONS = Path(__file__).resolve().parent.parent / "missions"


def _sparse_2x(min_coverage=None):
    """The 2x tiled paper scene with the paper's 150 nodes: about 81 % covered by Alg. 6 alone."""
    document = tiled_document(load_mission(MISSIONS / "paper_sil.yaml").document, 2)
    document["planner"]["nodes"] = 150
    if min_coverage is not None:
        document["sensor"]["min_coverage"] = min_coverage
    return parse_mission(document, "sparse_2x.yaml")


def _monte_carlo_share(spec, inflated, targets, count=40000, seed=3):
    """The covered share by uniform random points in the free volume: independent of the grid."""
    rng = np.random.default_rng(seed)
    points = rng.uniform(spec.workspace.lower, spec.workspace.upper, (count, 3))
    points = points[~risk_model.inside_any(tuple(inflated), points)]
    distance, _ = cKDTree(targets).query(points)
    return float(np.mean(distance <= spec.sensor_radius)), len(points)


def test_the_grid_share_is_the_brute_force_share():
    spec = load_mission(MISSIONS / "paper_sil.yaml")
    planned = plan(spec)
    grid = coverage.free_grid(spec.workspace.lower, spec.workspace.upper, planned.inflated, spec.sensor_radius)
    seen = coverage.measure(grid, planned.targets.points, spec.sensor_radius)
    brute = np.linalg.norm(grid.cells[:, None, :] - planned.targets.points[None, :, :], axis=2).min(axis=1)
    assert seen.covered_cells == int(np.sum(brute <= spec.sensor_radius))
    assert not risk_model.inside_any(tuple(planned.inflated), grid.cells).any()
    assert np.all(spec.workspace.contains(grid.cells))
    assert planned.summary["coverage"] == pytest.approx(seen.share, abs=1e-6)


def test_alg6_alone_leaves_a_sparse_roadmaps_space_uncovered_and_the_report_says_so():
    planned = plan(_sparse_2x())
    share = planned.summary["coverage"]
    assert 0.7 < share < 0.9  # the nodes are covered, a fifth of the space is not
    independent, samples = _monte_carlo_share(planned.spec, planned.inflated, planned.targets.points)
    assert samples > 20000 and independent == pytest.approx(share, abs=0.02)
    assert planned.summary["coverage_targets_added"] == 0


def test_min_coverage_adds_linked_targets_until_the_share_is_met():
    planned = plan(_sparse_2x(0.99))
    spec, targets = planned.spec, planned.targets
    assert planned.summary["coverage"] >= 0.99
    independent, _ = _monte_carlo_share(spec, planned.inflated, targets.points)
    assert independent >= 0.975  # the grid's figure holds between its cells
    added = np.flatnonzero(targets.for_coverage)
    assert planned.summary["coverage_targets_added"] == len(added) > 0
    config = roadmap_config(spec, configuration_space(spec, planned.models))
    assert config.node_valid(targets.points[added]).all()
    edges = targets.roadmap.edges
    for index in targets.node_index[added]:
        linked = edges[(edges == index).any(axis=1)]
        assert len(linked) > 0
        ends = targets.roadmap.nodes[linked]
        assert config.link_valid(ends[:, 0], ends[:, 1]).all()
    held = set(planned.tour.waypoint_targets[planned.tour.waypoint_targets >= 0].tolist())
    assert set(added.tolist()) <= held  # the tour visits them


def test_a_region_no_target_can_see_fails_naming_it():
    # Two tall obstacles 0.5 m apart with a sensor of 0.3 m: the gap between them lies in their
    # risk band, where no admissible target can be placed.
    document = {
        "format": "flightops-mission/1", "name": "gap",
        "workspace": {"center": [0.0, 0.0, 1.0], "half_extents": [2.0, 1.5, 0.5]},
        "start": [-1.7, -1.2, 1.0],
        "obstacles": [
            {"name": "left", "points": [[-0.85 + 0.6 * np.cos(t), 0.6 * np.sin(t)] for t in np.linspace(0, 6.0, 8)],
             "top": 3.0},
            {"name": "right", "points": [[0.85 + 0.6 * np.cos(t), 0.6 * np.sin(t)] for t in np.linspace(0, 6.0, 8)],
             "top": 3.0}],
        "sensor": {"radius": 0.3, "min_coverage": 1.0},
        "arrival": {"distance": 0.1, "dwell": 0.5},
        "vehicle": {"profile": "crazyflie21", "max_speed": 1.0, "max_acceleration": 1.0},
        "planner": {"seed": 2, "nodes": 300, "neighbour_distance": 0.8, "safety_margin": 0.05},
    }
    spec = parse_mission(document, "gap.yaml")
    with pytest.raises(PlanningError) as caught:
        plan(spec)
    message = str(caught.value)
    assert "gap.yaml" in message and "sensor.min_coverage" in message
    assert "x " in message and "cells" in message


@pytest.mark.parametrize("value", [0, 1.5, "most"])
def test_a_bad_min_coverage_names_the_field(value):
    document = load_mission(MISSIONS / "paper_sil.yaml").document
    document["sensor"]["min_coverage"] = value
    with pytest.raises(InputError) as caught:
        parse_mission(document, "m.yaml")
    assert "sensor.min_coverage" in str(caught.value) and "m.yaml" in str(caught.value)
