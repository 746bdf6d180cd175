"""The visiting order of the targets (eq. 13, Alg. 7) and its waypoint path.

1. Shortest paths between the start and every target over the augmented roadmap
   (``scipy.sparse.csgraph.dijkstra`` with predecessors), giving the cost matrix ``J^C_ij``.
2. The order: a genetic algorithm as in the paper (permutation encoding, tournament selection,
   ordered crossover, swap or inversion mutation, elitism), seeded, recording the best cost per
   generation (Fig. 4).
3. Its result improved by local search (:mod:`~flightops.planning.route_search`, compiled):
   2-opt and Or-opt over neighbour lists with don't-look bits to a local optimum, then iterated
   (a local double-bridge "kick" followed by local search, kept when it is shorter); up to 12
   targets it is solved exactly instead (Held-Karp). The local search is our addition: the GA
   alone ends 7 % above LKH at 30 targets and 79 % above at 100 (``tools/bench_tour.py``), and its
   cost grows with the targets as O(P T G); the search is within 1 % of LKH at 100 and 500 targets in milliseconds
   to a few hundred (``tools/bench_tour.py`` measures it against LKH and fast-tsp).

The start is fixed first. With ``return_home`` the tour closes back at the start; without it
the tour ends at its last target, which we model as a closed tour through an extra "free end"
point at zero distance from every target (and a prohibitive one from the start), so one
search serves both.
"""

from __future__ import annotations

from dataclasses import dataclass
import numpy as np
from scipy.sparse.csgraph import dijkstra

from flightops.errors import PlanningError
from flightops.planning.route_search import improve_route

#: the iterated local search's default budget: kicks per target, and kicks in a row without
#: improvement per target (measured on random 3-D instances of 30-1000 targets: 20 T stalls end
#: within 0.4 % of a 200 T search, at most a few hundred ms at 500 targets)
KICKS_PER_TARGET = 100
STALL_KICKS_PER_TARGET = 20


@dataclass(frozen=True)
class TourResult:
    """The visiting order and how it was found.

    order: target indices in visiting order, shape (T,). cost: its length (m), including the way
    back with ``return_home``. history: the GA's best cost per generation (Fig. 4), shape (G,).
    ga_cost: the GA's best before local search. generations: GA generations run. kicks: kicks of
    the iterated local search.
    """

    order: np.ndarray
    cost: float
    history: np.ndarray
    ga_cost: float
    generations: int
    kicks: int = 0
    method: str = "ga+search"


@dataclass(frozen=True)
class TourPlan:
    """The tour over the roadmap (Alg. 7).

    result: the order. distances: shortest-path lengths, m, shape (T+1, T+1), index 0 the start.
    waypoints: positions along the tour, m, shape (M, 3); waypoint_nodes: their roadmap node
    indices, shape (M,); waypoint_targets: the target index held at each waypoint (-1 if none).
    sources: the roadmap nodes of the start and the targets, shape (T+1,); predecessors:
    Dijkstra's predecessors from each source, shape (T+1, N) (for :func:`route_nodes`).
    """

    result: TourResult
    distances: np.ndarray
    waypoints: np.ndarray
    waypoint_nodes: np.ndarray
    waypoint_targets: np.ndarray
    sources: np.ndarray | None = None
    predecessors: np.ndarray | None = None


def _frozen(values, dtype=float) -> np.ndarray:
    array = np.array(values, dtype=dtype)
    array.flags.writeable = False
    return array


def shortest_paths(adjacency, sources: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Dijkstra from each source over the length-weighted adjacency -> (distances, predecessors).

    distances: m, shape (S, N); predecessors: node index or -9999, shape (S, N).
    """
    distances, predecessors = dijkstra(adjacency, directed=False, indices=np.asarray(sources, dtype=int),
                                       return_predecessors=True)
    return distances, predecessors


def path_nodes(predecessors_row: np.ndarray, source: int, target: int) -> list[int]:
    """The node sequence ``source .. target`` from one row of Dijkstra's predecessors."""
    path = [int(target)]
    while path[-1] != source:
        previous = int(predecessors_row[path[-1]])
        if previous < 0:
            raise PlanningError(f"no path on the roadmap from node {source} to node {target}")
        path.append(previous)
    return path[::-1]


# --------------------------------------------------------------------------------------------
# The GA (Alg. 7)


def tour_cost(distances: np.ndarray, order: np.ndarray, return_home: bool) -> float:
    """Length (m) of visiting targets ``order`` (0-based target indices) from the start (index 0)."""
    seq = np.concatenate([[0], np.asarray(order, dtype=int) + 1])
    cost = float(np.sum(distances[seq[:-1], seq[1:]]))
    if return_home:
        cost += float(distances[seq[-1], 0])
    return cost


def _population_costs(distances: np.ndarray, population: np.ndarray, return_home: bool) -> np.ndarray:
    """Tour lengths of every row (a permutation of 1..T), shape (P,)."""
    cost = distances[0, population[:, 0]] + distances[population[:, :-1], population[:, 1:]].sum(axis=1)
    if return_home:
        cost = cost + distances[population[:, -1], 0]
    return cost


def _ordered_crossover(p1: np.ndarray, p2: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """OX1 for every row at once: a slice of ``p1`` kept in place, the rest in ``p2``'s order.

    The genes of ``p2`` not in the slice, read cyclically from just after the slice, fill the
    free positions, also read cyclically from just after the slice.
    """
    count, n = p1.shape
    cut = np.sort(rng.integers(0, n + 1, size=(count, 2)), axis=1)
    a, b = cut[:, :1], cut[:, 1:]
    pos = np.arange(n)[None, :]
    in_slice = (pos >= a) & (pos < b)
    rows = np.broadcast_to(np.arange(count)[:, None], (count, n))
    taken = np.zeros((count, int(p1.max()) + 1), dtype=bool)
    taken[rows[in_slice], p1[in_slice]] = True
    rotated = (b + pos) % n
    p2_rot = np.take_along_axis(p2, rotated, axis=1)
    keep = ~taken[rows, p2_rot]
    genes = np.take_along_axis(p2_rot, np.argsort(~keep, axis=1, kind="stable"), axis=1)
    free = ~np.take_along_axis(in_slice, rotated, axis=1)
    slots = np.take_along_axis(rotated, np.argsort(~free, axis=1, kind="stable"), axis=1)
    fill = pos < (n - (b - a))
    child = p1.copy()
    child[rows[fill], slots[fill]] = genes[fill]
    return child


def _mutate(population: np.ndarray, rate: float, rng: np.random.Generator) -> np.ndarray:
    """Each row mutated with probability ``rate``: half of them by a swap, half by an inversion."""
    count, n = population.shape
    mutate = rng.random(count) < rate
    invert = rng.random(count) < 0.5
    ij = np.sort(rng.integers(0, n, size=(count, 2)), axis=1)
    i, j = ij[:, :1], ij[:, 1:]
    pos = np.arange(n)[None, :]
    reversed_index = np.where((pos >= i) & (pos <= j), i + j - pos, pos)
    swapped_index = np.where(pos == i, j, np.where(pos == j, i, pos))
    index = np.where(invert[:, None], reversed_index, swapped_index)
    index = np.where(mutate[:, None], index, pos)
    return np.take_along_axis(population, index, axis=1)


def genetic_order(distances: np.ndarray, rng: np.random.Generator, return_home: bool = True, population: int = 60,
                  generations: int = 300, mutation_rate: float = 0.3, elite: int = 2, stall_generations: int = 80,
                  tournament: int = 3) -> tuple[np.ndarray, float, np.ndarray]:
    """Alg. 7's GA -> (best permutation of 1..T, its cost in m, best cost per generation).

    Permutation encoding of the targets (the start is fixed first); a random initial population;
    per generation the ``elite`` best tours survive unchanged and the rest are children of
    tournament-selected parents by ordered crossover, mutated with probability
    ``mutation_rate``. Stops after ``generations`` or ``stall_generations`` without improvement.
    """
    n = distances.shape[0] - 1
    if n <= 1:
        order = np.arange(1, n + 1)
        cost = float(_population_costs(distances, order[None], return_home)[0]) if n == 1 else 0.0
        return order, cost, np.array([cost])
    pop = np.argsort(rng.random((population, n)), axis=1) + 1
    costs = _population_costs(distances, pop, return_home)
    history = []
    best_cost = np.inf
    stall = 0
    for _ in range(generations):
        ranking = np.argsort(costs, kind="stable")
        if costs[ranking[0]] < best_cost - 1e-12:
            best_cost = float(costs[ranking[0]])
            stall = 0
        else:
            stall += 1
        history.append(best_cost)
        if stall >= stall_generations:
            break
        children = population - elite
        entrants = rng.integers(0, population, size=(2, children, tournament))
        winners = np.take_along_axis(entrants, np.argmin(costs[entrants], axis=2)[..., None], axis=2)[..., 0]
        kids = _mutate(_ordered_crossover(pop[winners[0]], pop[winners[1]], rng), mutation_rate, rng)
        pop = np.vstack([pop[ranking[:elite]], kids])
        costs = _population_costs(distances, pop, return_home)
    best = int(np.argmin(costs))
    return pop[best].copy(), float(costs[best]), np.array(history)


# --------------------------------------------------------------------------------------------
# Local search on a route with both ends fixed: [start, targets..., end]. With return_home the
# end is a copy of the start; without, it is a "free end" at zero distance from every target,
# so the last target is free. One search then serves both.


def _route_matrix(distances: np.ndarray, return_home: bool) -> np.ndarray:
    n = distances.shape[0]
    out = np.zeros((n + 1, n + 1))
    out[:n, :n] = distances
    if return_home:
        out[n, :n] = distances[0]
        out[:n, n] = distances[:, 0]
    return out


def nearest_neighbour_order(distances: np.ndarray, return_home: bool = True) -> tuple[np.ndarray, float]:
    """The greedy tour from the start, always to the nearest unvisited target -> (permutation of 1..T, cost)."""
    n = distances.shape[0] - 1
    left = np.ones(n + 1, dtype=bool)
    left[0] = False
    order = []
    here = 0
    for _ in range(n):
        row = np.where(left, distances[here], np.inf)
        here = int(np.argmin(row))
        left[here] = False
        order.append(here)
    order = np.array(order, dtype=int)
    return order, float(_population_costs(distances, order[None], return_home)[0]) if n else 0.0


def solve_order(distances: np.ndarray, rng: np.random.Generator, *, return_home: bool = True, population: int = 60,
                generations: int = 300, mutation_rate: float = 0.3, elite: int = 2, stall_generations: int = 80,
                local: bool = True, ga: bool = True, max_kicks: int | None = None,
                stall_kicks: int | None = None) -> TourResult:
    """Eq. 13: the order of the targets that minimises the tour length from the start.

    Parameters
    ----------
    distances : ndarray, shape (T+1, T+1), m
        Symmetric shortest-path lengths; index 0 is the start, 1..T the targets.
    rng : numpy Generator
    return_home : whether the tour ends back at the start.
    population, generations, mutation_rate, elite, stall_generations : the GA's parameters.
    local : polish the start with 2-opt / Or-opt and the kicks
        (:func:`~flightops.planning.route_search.improve_route`).
    ga : start from the GA's best (Alg. 7); otherwise from the nearest-neighbour tour (``local``
        must then be on). ``history``, ``ga_cost`` and ``generations`` describe the start either
        way (the nearest-neighbour start has a one-entry history and 0 generations).
    max_kicks, stall_kicks : the iterated local search stops after ``max_kicks`` kicks (default
        ``KICKS_PER_TARGET T``) or ``stall_kicks`` in a row that found nothing shorter (default
        ``max(200, STALL_KICKS_PER_TARGET T)``; ``tools/bench_tour.py`` measures the result
        against LKH).

    Returns
    -------
    TourResult
    """
    distances = np.asarray(distances, dtype=float)
    targets = distances.shape[0] - 1
    if targets == 0:
        return TourResult(order=_frozen([], int), cost=0.0, history=_frozen([0.0]), ga_cost=0.0, generations=0)
    if ga:
        genes, ga_cost, history = genetic_order(distances, rng, return_home, population=population,
                                                generations=generations, mutation_rate=mutation_rate, elite=elite,
                                                stall_generations=stall_generations)
    else:
        if not local:
            raise ValueError("ga=False needs local=True: the nearest-neighbour tour alone is not a plan")
        genes, ga_cost = nearest_neighbour_order(distances, return_home)
        history = np.array([ga_cost])
    order = genes
    kicks = 0
    if local and targets >= 2:
        matrix = _route_matrix(distances, return_home)
        route = np.concatenate([[0], genes, [targets + 1]])
        if max_kicks is None:
            max_kicks = KICKS_PER_TARGET * targets
        if stall_kicks is None:
            stall_kicks = max(200, STALL_KICKS_PER_TARGET * targets)
        best_route, kicks = improve_route(matrix, route, rng, max_kicks, stall_kicks)
        order = best_route[1:-1]
    order = np.asarray(order, dtype=int) - 1
    return TourResult(order=_frozen(order, int), cost=tour_cost(distances, order, return_home),
                      history=_frozen(history), ga_cost=float(ga_cost), generations=len(history) if ga else 0,
                      kicks=kicks, method=("ga+search" if local else "ga") if ga else "search")


def plan_tour(adjacency, start_node: int, target_nodes: np.ndarray, nodes: np.ndarray, rng: np.random.Generator, *,
              return_home: bool = True, **ga) -> TourPlan:
    """Alg. 7: shortest paths, the visiting order, and the waypoint path along the roadmap.

    Parameters
    ----------
    adjacency : sparse (N, N), link lengths in m (the augmented roadmap).
    start_node : the start's node index.
    target_nodes : int, shape (T,), each target's node index.
    nodes : m, shape (N, 3), node positions.
    rng : numpy Generator.
    return_home : the tour ends back at the start.
    **ga : passed to :func:`solve_order`.

    Returns
    -------
    TourPlan
        The waypoints are the node positions along the shortest paths start -> targets (in order)
        [-> start]; consecutive repeats are dropped; ``waypoint_targets`` marks where each target
        is reached on its own turn (the stops).

    Raises
    ------
    PlanningError
        If a target cannot be reached on the roadmap.
    """
    target_nodes = np.asarray(target_nodes, dtype=int)
    sources = np.concatenate([[start_node], target_nodes])
    all_distances, predecessors = shortest_paths(adjacency, sources)
    distances = all_distances[:, sources]
    if not np.isfinite(distances).all():
        bad = int(np.flatnonzero(~np.isfinite(distances[0]))[0])
        raise PlanningError(f"target {bad - 1} at node {sources[bad]} cannot be reached from the start on the roadmap")
    distances = 0.5 * (distances + distances.T)  # exactly symmetric (Dijkstra's sums differ in the last bit)
    result = solve_order(distances, rng, return_home=return_home, **ga)
    visit = [0] + [int(k) + 1 for k in result.order] + ([0] if return_home else [])
    waypoint_nodes, route_targets = route_nodes(predecessors, sources, visit)
    return TourPlan(result=result, distances=_frozen(distances), waypoints=_frozen(nodes[waypoint_nodes]),
                    waypoint_nodes=_frozen(waypoint_nodes, int), waypoint_targets=_frozen(route_targets, int),
                    sources=_frozen(sources, int), predecessors=_frozen(predecessors.astype(np.int32), np.int32))


def route_nodes(predecessors: np.ndarray, sources: np.ndarray, visit: list[int]) -> tuple[np.ndarray, np.ndarray]:
    """The roadmap nodes along the shortest paths through ``visit`` (indices into ``sources``).

    Returns (nodes, held): consecutive repeats dropped; ``held`` is the target index (source
    index - 1) held at each node where the visit reaches a target on its own turn, else -1.
    """
    nodes = [int(sources[visit[0]])]
    held = [-1]
    for a, b in zip(visit[:-1], visit[1:]):
        path = path_nodes(predecessors[a], int(sources[a]), int(sources[b]))
        for node in path[1:]:
            if node != nodes[-1]:
                nodes.append(node)
                held.append(-1)
        if b > 0:
            held[-1] = b - 1
    return np.array(nodes, dtype=int), np.array(held, dtype=int)
