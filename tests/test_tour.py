"""Tour stage (eq. 13, Alg. 7): shortest paths, the GA and local search, the waypoint path."""

import itertools
from pathlib import Path

import networkx as nx
import numpy as np
import pytest

from flightops.planning import risk
from flightops.planning import roadmap as rm
from flightops.planning import tour
from flightops.planning.targets import find_targets
from flightops.world import load_mission

MISSIONS = Path(__file__).resolve().parent.parent / "missions"


@pytest.fixture(scope="module")
def lab():
    spec = load_mission(MISSIONS / "crazyflie_lab.yaml")
    models = risk.fit_obstacles(spec)
    config = rm.risk_aware_config(models, spec.planner.allowable_risk, spec.planner.risk_lambda)
    params = rm.RoadmapParams.from_planner(spec.planner)
    roadmap = rm.build_roadmap(config, spec.workspace.lower, spec.workspace.upper, spec.start, params,
                               np.random.default_rng(0), spec.source)
    targets = find_targets(roadmap, spec.sensor_radius, config, params, np.random.default_rng(1))
    return spec, targets


def _brute_force(distances, return_home):
    n = distances.shape[0] - 1
    return min(tour.tour_cost(distances, np.array(p), return_home) for p in itertools.permutations(range(n)))


def _random_instance(rng, n):
    points = rng.uniform(0.0, 10.0, (n + 1, 3))
    return np.linalg.norm(points[:, None] - points[None], axis=2)


@pytest.mark.parametrize("return_home", [True, False])
@pytest.mark.parametrize("seed", range(6))
def test_ga_with_local_search_finds_the_brute_force_optimum(seed, return_home):
    rng = np.random.default_rng(100 + seed)
    n = int(rng.integers(3, 9))  # 3..8 targets
    distances = _random_instance(rng, n)
    result = tour.solve_order(distances, np.random.default_rng(seed), return_home=return_home)
    assert sorted(result.order.tolist()) == list(range(n))
    assert result.cost == pytest.approx(_brute_force(distances, return_home), rel=1e-12)
    assert result.cost <= result.ga_cost + 1e-9


def test_the_ga_alone_converges_on_eight_targets():
    rng = np.random.default_rng(7)
    distances = _random_instance(rng, 8)
    result = tour.solve_order(distances, np.random.default_rng(3), local=False, generations=400,
                              stall_generations=200)
    assert result.cost == pytest.approx(_brute_force(distances, True), rel=1e-12)
    history = result.history
    assert np.all(np.diff(history) <= 1e-12) and history[0] > history[-1]  # elitism: never worse


def test_crossover_and_mutation_keep_permutations():
    rng = np.random.default_rng(4)
    parents = np.argsort(rng.random((2, 500, 9)), axis=2) + 1
    children = tour._ordered_crossover(parents[0], parents[1], rng)
    mutated = tour._mutate(children, 0.7, rng)
    for rows in (children, mutated):
        assert np.all(np.sort(rows, axis=1) == np.arange(1, 10))
    assert np.any(mutated != children)


def test_ordered_crossover_matches_the_textbook_example():
    # Slice [3, 6) of p1 kept; p2's other genes fill from after the slice, cyclically.
    p1 = np.array([[1, 2, 3, 4, 5, 6, 7, 8, 9]])
    p2 = np.array([[9, 3, 7, 8, 2, 6, 5, 1, 4]])

    class FixedCut:
        def integers(self, low, high, size):
            return np.array([[3, 6]])

    child = tour._ordered_crossover(p1, p2, FixedCut())
    assert child.tolist() == [[7, 8, 2, 4, 5, 6, 1, 9, 3]]


def test_shortest_paths_agree_with_networkx(lab):
    spec, targets = lab
    graph_nodes = targets.roadmap.nodes
    adjacency = targets.roadmap.adjacency()
    graph = nx.Graph()
    for (i, j), length in zip(targets.roadmap.edges, targets.roadmap.lengths):
        graph.add_edge(int(i), int(j), weight=float(length))
    sources = np.concatenate([[0], targets.node_index])
    distances, predecessors = tour.shortest_paths(adjacency, sources)
    for row, source in enumerate(sources):
        expected = nx.single_source_dijkstra_path_length(graph, int(source))
        for target in sources:
            assert distances[row, target] == pytest.approx(expected[int(target)], rel=1e-12)
            path = tour.path_nodes(predecessors[row], int(source), int(target))
            length = sum(np.linalg.norm(graph_nodes[a] - graph_nodes[b]) for a, b in zip(path[:-1], path[1:]))
            assert length == pytest.approx(expected[int(target)], rel=1e-12)


@pytest.mark.parametrize("return_home", [True, False])
def test_the_waypoint_path_follows_roadmap_links_and_stops_at_each_target_once(lab, return_home):
    spec, targets = lab
    plan = tour.plan_tour(targets.roadmap.adjacency(), 0, targets.node_index, targets.roadmap.nodes,
                          np.random.default_rng(5), return_home=return_home)
    nodes = plan.waypoint_nodes
    assert nodes[0] == 0 and (nodes[-1] == 0) == return_home
    edges = {tuple(e) for e in targets.roadmap.edges.tolist()}
    assert all(tuple(sorted((int(a), int(b)))) in edges for a, b in zip(nodes[:-1], nodes[1:]))
    held = plan.waypoint_targets[plan.waypoint_targets >= 0]
    assert held.tolist() == plan.result.order.tolist()
    assert np.allclose(plan.waypoints[plan.waypoint_targets >= 0], targets.points[held])
    length = np.sum(np.linalg.norm(np.diff(plan.waypoints, axis=0), axis=1))
    assert length == pytest.approx(plan.result.cost, rel=1e-9)


def test_without_the_ga_the_search_starts_from_the_nearest_neighbour_tour():
    rng = np.random.default_rng(21)
    distances = _random_instance(rng, 60)
    greedy, greedy_cost = tour.nearest_neighbour_order(distances)
    assert sorted(greedy.tolist()) == list(range(1, 61))
    assert greedy_cost == pytest.approx(tour.tour_cost(distances, greedy - 1, True))
    searched = tour.solve_order(distances, np.random.default_rng(2), ga=False)
    with_ga = tour.solve_order(distances, np.random.default_rng(2), ga=True)
    assert searched.method == "search" and searched.generations == 0 and searched.ga_cost == greedy_cost
    assert with_ga.method == "ga+search" and with_ga.generations > 0
    assert searched.cost < greedy_cost and searched.cost == pytest.approx(with_ga.cost, rel=0.01)
    with pytest.raises(ValueError):
        tour.solve_order(distances, np.random.default_rng(2), ga=False, local=False)


@pytest.mark.parametrize("value, ok", [(True, True), (False, True), ("auto", True), ("yes", False), (1, False)])
def test_the_ga_choice_is_validated(value, ok):
    from flightops.errors import InputError
    from flightops.world import parse_mission

    document = load_mission(MISSIONS / "paper_sil.yaml").document
    document["planner"]["tour"] = {"ga": value}
    if ok:
        assert parse_mission(document, "m.yaml").planner.tour.ga == value
    else:
        with pytest.raises(InputError, match="planner.tour.ga"):
            parse_mission(document, "m.yaml")
    document["planner"]["tour"] = {"ga": False, "local_search": False}
    with pytest.raises(InputError, match="planner.tour"):
        parse_mission(document, "m.yaml")


def test_auto_runs_the_ga_at_the_papers_scale_only():
    from flightops.planning.planner import GA_AUTO_TARGETS, run_ga
    from flightops.world import TourParams

    assert run_ga(TourParams(ga="auto"), GA_AUTO_TARGETS) and not run_ga(TourParams(ga="auto"), GA_AUTO_TARGETS + 1)
    assert run_ga(TourParams(ga=True), 10_000) and not run_ga(TourParams(ga=False), 5)
