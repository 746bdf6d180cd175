"""The compiled local search of the visiting order, against exact and planted optima."""

import itertools

import numpy as np
import pytest

from flightops.planning import route_search
from flightops.planning.tour import _route_matrix


def _cost(matrix, route):
    return float(np.sum(matrix[route[:-1], route[1:]]))


def _instance(seed, targets, return_home=True):
    rng = np.random.default_rng(seed)
    points = rng.uniform(0.0, 10.0, (targets + 1, 3))
    distances = np.linalg.norm(points[:, None] - points[None], axis=2)
    matrix = _route_matrix(distances, return_home)
    route = np.concatenate([[0], rng.permutation(np.arange(1, targets + 1)), [targets + 1]])
    return matrix, route


@pytest.mark.parametrize("return_home", [True, False])
@pytest.mark.parametrize("seed", range(4))
def test_held_karp_matches_brute_force(seed, return_home):
    matrix, route = _instance(seed, 7, return_home)
    exact, kicks = route_search.improve_route(matrix, route, np.random.default_rng(seed), 0, 0)
    inner = route[1:-1]
    brute = min(_cost(matrix, np.concatenate([[route[0]], p, [route[-1]]])) for p in itertools.permutations(inner))
    assert kicks == 0 and exact[0] == route[0] and exact[-1] == route[-1]
    assert sorted(exact.tolist()) == sorted(route.tolist())
    assert _cost(matrix, exact) == pytest.approx(brute, rel=1e-12)


@pytest.mark.parametrize("return_home", [True, False])
@pytest.mark.parametrize("seed", range(3))
def test_the_search_finds_the_exact_optimum_on_fifteen_targets(seed, return_home):
    matrix, route = _instance(50 + seed, 15, return_home)
    exact, _ = route_search.improve_route(matrix, route, np.random.default_rng(0), 0, 0, exact_inner=15)
    found, kicks = route_search.improve_route(matrix, route, np.random.default_rng(seed), 3000, 600, exact_inner=0)
    assert kicks > 0
    assert found[0] == route[0] and found[-1] == route[-1] and sorted(found.tolist()) == sorted(route.tolist())
    assert _cost(matrix, found) == pytest.approx(_cost(matrix, exact), rel=1e-9)


def test_the_search_recovers_a_planted_optimum_on_400_targets():
    # Points on a circle: the shortest closed tour is the circle's order (a convex polygon's
    # perimeter is the shortest closed curve through its vertices), whatever order they start in.
    rng = np.random.default_rng(11)
    count = 401
    angle = np.sort(rng.uniform(0.0, 2 * np.pi, count))
    points = np.column_stack([10 * np.cos(angle), 10 * np.sin(angle), np.zeros(count)])
    distances = np.linalg.norm(points[:, None] - points[None], axis=2)
    polygon = float(np.sum(np.linalg.norm(np.diff(np.vstack([points, points[:1]]), axis=0), axis=1)))
    matrix = _route_matrix(distances, True)
    route = np.concatenate([[0], rng.permutation(np.arange(1, count)), [count]])
    found, _ = route_search.improve_route(matrix, route, np.random.default_rng(1), 40000, 8000)
    assert _cost(matrix, found) == pytest.approx(polygon, rel=1e-9)
    assert _cost(matrix, route) > 10 * polygon  # the start was far from it


def test_a_longer_search_is_never_worse_and_seeds_repeat():
    matrix, route = _instance(3, 200)
    short, _ = route_search.improve_route(matrix, route, np.random.default_rng(2), 200, 10**6)
    longer, _ = route_search.improve_route(matrix, route, np.random.default_rng(2), 20000, 10**6)
    again, _ = route_search.improve_route(matrix, route, np.random.default_rng(2), 20000, 10**6)
    assert _cost(matrix, longer) <= _cost(matrix, short) + 1e-9 < _cost(matrix, route)
    assert np.array_equal(longer, again)


def test_neighbour_lists_are_the_nearest_in_order():
    matrix, _ = _instance(5, 40)
    neighbours = route_search.neighbour_lists(matrix, 6)
    for city, row in enumerate(neighbours):
        others = np.argsort(np.where(np.arange(len(matrix)) == city, np.inf, matrix[city]), kind="stable")[:6]
        assert np.allclose(matrix[city, row], matrix[city, others])
