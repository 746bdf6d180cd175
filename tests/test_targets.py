"""Targets stage (Alg. 6): every node of a sub-domain lies within R_s of its target."""

from pathlib import Path

import networkx as nx
import numpy as np
import pytest
from scipy.cluster.hierarchy import fcluster, linkage

from flightops.planning import risk
from flightops.planning import roadmap as rm
from flightops.planning.targets import find_targets
from flightops.world import Obstacle, load_mission

MISSIONS = Path(__file__).resolve().parent.parent / "missions"


@pytest.fixture(scope="module")
def sil_roadmap():
    spec = load_mission(MISSIONS / "paper_sil.yaml")
    models = risk.fit_obstacles(spec)
    config = rm.risk_aware_config(models, spec.planner.allowable_risk, spec.planner.risk_lambda)
    params = rm.RoadmapParams.from_planner(spec.planner)
    roadmap = rm.build_roadmap(config, spec.workspace.lower, spec.workspace.upper, spec.start, params,
                               np.random.default_rng(0), spec.source)
    return spec, models, config, params, roadmap


def _check(targets, roadmap, radius, config):
    nodes = roadmap.nodes
    assert sorted(set(targets.labels.tolist())) == list(range(len(targets)))
    for label, target in enumerate(targets.points):
        members = nodes[targets.labels == label]
        assert np.max(np.linalg.norm(members - target, axis=1)) <= radius + 1e-12
    assert np.all(config.node_valid(targets.points))
    graph = nx.Graph()
    graph.add_nodes_from(range(len(targets.roadmap.nodes)))
    graph.add_edges_from(map(tuple, targets.roadmap.edges))
    assert nx.is_connected(graph)
    assert np.allclose(targets.roadmap.nodes[targets.node_index], targets.points)


@pytest.mark.parametrize("radius", [0.8, 1.5, 2.5, 4.0])
def test_every_node_lies_within_the_sensor_radius_of_its_target(sil_roadmap, radius):
    spec, models, config, params, roadmap = sil_roadmap
    targets = find_targets(roadmap, radius, config, params, np.random.default_rng(1))
    _check(targets, roadmap, radius, config)
    # Joining targets obey the link rule.
    new = targets.roadmap.edges[targets.roadmap.edges.max(axis=1) >= len(roadmap.nodes)]
    a, b = targets.roadmap.nodes[new[:, 0]], targets.roadmap.nodes[new[:, 1]]
    assert np.all(risk.segment_max_risk(models, a, b, spec.planner.risk_lambda) <= spec.planner.allowable_risk)
    assert np.all(np.linalg.norm(a - b, axis=1) <= params.neighbour_distance)


def test_a_plain_height_cut_would_break_the_radius_which_the_top_down_cut_keeps(sil_roadmap):
    # Why the cut is top-down: average linkage bounds the mean pairwise distance between merged
    # clusters, not the distance from a cluster's mean to its farthest node. Cutting the
    # dendrogram at the height where the average pairwise distance is the sensor's diameter
    # leaves clusters with nodes farther than R_s from the mean; a cut low enough to keep the
    # radius everywhere (here at height R_s) needs more clusters than the top-down cut.
    spec, models, config, params, roadmap = sil_roadmap
    nodes = roadmap.nodes
    radius = 2.5
    merges = linkage(nodes, method="average")

    def worst_radius(height):
        labels = fcluster(merges, height, criterion="distance")
        worst = max(np.max(np.linalg.norm(nodes[labels == k] - nodes[labels == k].mean(axis=0), axis=1))
                    for k in np.unique(labels))
        return worst, len(np.unique(labels))

    assert worst_radius(2 * radius)[0] > radius
    valid_worst, valid_count = worst_radius(radius)
    assert valid_worst <= radius
    targets = find_targets(roadmap, radius, config, params, np.random.default_rng(2))
    _check(targets, roadmap, radius, config)
    assert len(targets) <= valid_count


def test_a_mean_inside_an_obstacle_is_replaced_by_a_cluster_node():
    # Nodes on a ring around a round obstacle: the ring's mean is the obstacle's centre.
    phi = np.arange(24) * 2 * np.pi / 24
    circle = np.column_stack([np.cos(phi), np.sin(phi)])
    obstacle = risk.fit_obstacle(Obstacle("post", 0.5 * circle, 0.0, 5.0))
    config = rm.risk_aware_config((obstacle,), 0.5, 0.05)
    nodes = np.column_stack([1.2 * circle, np.full(24, 1.0)])
    edges = np.array([[k, (k + 1) % 24] for k in range(24)])
    edges = np.sort(edges, axis=1)
    roadmap = rm.Roadmap(nodes=nodes, edges=edges, weakness=np.ones(24), rounds=0, added=0, lambda2=0.0)
    params = rm.RoadmapParams(nodes=24, neighbour_distance=0.5, links_per_node=8, augmentation_nodes=5,
                              max_augmentation_rounds=10)
    radius = 2.5  # a node on the ring sees the whole ring (diameter 2.4 m)
    targets = find_targets(roadmap, radius, config, params, np.random.default_rng(0))
    assert len(targets) == 1 and not targets.from_mean[0]
    assert targets.node_index[0] < 24  # one of the ring's nodes, already in the roadmap
    _check(targets, roadmap, radius, config)
    # With a radius a ring node cannot satisfy (but the inadmissible mean would), the cluster is split.
    targets = find_targets(roadmap, 1.5, config, params, np.random.default_rng(0))
    assert len(targets) > 1
    _check(targets, roadmap, 1.5, config)


@pytest.mark.parametrize("seed", range(5))
def test_random_clouds_respect_the_radius(seed):
    rng = np.random.default_rng(seed)
    nodes = rng.uniform(-3, 3, (rng.integers(2, 90), 3)) * rng.uniform(0.2, 1.0, 3)
    config = rm.plain_prm_config(())
    pairs = np.array(sorted(set(tuple(sorted((i, i + 1))) for i in range(len(nodes) - 1))))
    roadmap = rm.Roadmap(nodes=nodes, edges=pairs, weakness=np.ones(len(nodes)), rounds=0, added=0, lambda2=0.0)
    params = rm.RoadmapParams(nodes=len(nodes), neighbour_distance=10.0, links_per_node=4, augmentation_nodes=5,
                              max_augmentation_rounds=10)
    radius = float(rng.uniform(0.3, 3.0))
    targets = find_targets(roadmap, radius, config, params, np.random.default_rng(seed))
    _check(targets, roadmap, radius, config)


def test_a_roadmap_cut_into_spatial_blocks_keeps_the_radius(sil_roadmap, monkeypatch):
    # The memory bound of a large area: UPGMA per block of at most MAX_UPGMA_NODES nodes.
    from flightops.planning import targets as targets_module

    spec, models, config, params, roadmap = sil_roadmap
    blocks = targets_module.spatial_blocks(roadmap.nodes, np.arange(len(roadmap.nodes)), 40)
    assert all(len(b) <= 40 for b in blocks) and len(blocks) >= 4
    assert sorted(np.concatenate(blocks).tolist()) == list(range(len(roadmap.nodes)))
    monkeypatch.setattr(targets_module, "MAX_UPGMA_NODES", 40)
    blocked = find_targets(roadmap, spec.sensor_radius, config, params, np.random.default_rng(1))
    _check(blocked, roadmap, spec.sensor_radius, config)
    monkeypatch.undo()
    whole = find_targets(roadmap, spec.sensor_radius, config, params, np.random.default_rng(1))
    assert len(blocked) >= len(whole)  # blocks cannot merge across their boundaries
