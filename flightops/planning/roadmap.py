"""The roadmap: weighted node sampling, neighbour links and connectivity augmentation (Alg. 3-5).

Written as OMPL writes its planners: the roadmap code knows no obstacles (the planner hands it the
configuration-space obstacles, grown for the vehicle's body; see :mod:`~flightops.planning.risk`). It is given a
*sampler* (draws candidate points in a box), a *node validity* test and a *link validity* test
(:class:`RoadmapConfig`). Three configurations of the one function :func:`build_roadmap` give

* :func:`risk_aware_config` -- ours (default): nodes with risk <= P_adm (Alg. 3), and links whose
  largest risk *along the segment* is <= P_adm (the paper's Section V-A future work), so a link
  between two safe nodes cannot graze an obstacle;
* :func:`paper_config` -- the paper: nodes with risk <= P_adm, links that do not meet a fitted
  ellipse (eq. 11);
* :func:`plain_prm_config` -- a plain PRM, the Monte Carlo baseline of Figs. 8-9: nodes outside
  the obstacles, collision-free links, no risk.

Connectivity criterion (Lemma 1, Alg. 5), and where we differ from the paper
---------------------------------------------------------------------------
Alg. 5 loops "while lambda_2(L_G) < 1" with the adjacency weighted by link lengths (Alg. 4), so
the test depends on the units (metres or millimetres) and, with unit weights, on the graph's size:
the algebraic connectivity of a well-connected random geometric graph shrinks as it grows, so
"lambda_2 >= 1" may never be met and the loop never ends. What Lemma 1 actually provides is
that lambda_2 > 0 if and only if the graph is connected, which is what the later stages need (a
path between every pair of nodes). So the criterion here is **connectedness**, decided exactly
by ``scipy.sparse.csgraph.connected_components`` (no eigenvalue tolerance), plus an optional
threshold ``min_lambda2`` on the algebraic connectivity of the *unweighted* Laplacian (0, off, by
default; a bottleneck measure independent of units). lambda_2 itself is computed sparsely by
:func:`algebraic_connectivity` and reported.

The weakest node, when the graph is disconnected: the paper takes ``argmin W`` over all nodes,
but a node with few successful links in the largest component does not help join the pieces:
augmenting around it only thickens a part that is already connected. We therefore pick among
the nodes *outside the largest component* the one nearest to the largest component (the edge of
the gap), preferring nodes not yet augmented around, with W as the tie-break; the ball's radius
is half the gap (the paper's ``D_min / 2``, which for an isolated node is the same thing), at
least ``D_nei / 4`` and at most ``D_nei`` (so new nodes can link back). When the graph is
connected but below ``min_lambda2``, the paper's rule (argmin W, ``D_min / 2``) is used.

The loop is bounded: after ``max_augmentation_rounds`` rounds a :class:`PlanningError` says that
the free space looks disconnected and where (the components' sizes, bounding boxes, and the
nearest points between the two largest).

W (Alg. 4) is read as ``deg_i / max(l_i, L_PRM)``: the share of the ``L_PRM`` links a node should
make that it made, so a node with few eligible neighbours counts as weak too (the printed
``sum(A[i,:] >= 0)`` counts every entry of the row and must mean ``> 0``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from flightops.errors import InputError, PlanningError
from flightops.planning import risk as risk_model

#: draws ``n`` candidate points (m, shape (n, 3)) in the box ``[lower, upper]``.
Sampler = Callable[[np.random.Generator, int, np.ndarray, np.ndarray], np.ndarray]
#: whether each point (m, shape (N, 3)) may be a node.
NodeValidity = Callable[[np.ndarray], np.ndarray]
#: whether each segment ``a[k] -> b[k]`` (m, shapes (E, 3)) may be a link.
LinkValidity = Callable[[np.ndarray, np.ndarray], np.ndarray]


def uniform_sampler(rng: np.random.Generator, n: int, lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
    """Uniform samples (m, shape (n, 3)) in the box ``[lower, upper]`` (Alg. 3's random point)."""
    return rng.uniform(lower, upper, size=(n, 3))


@dataclass(frozen=True)
class RoadmapConfig:
    """What a roadmap is built from (OMPL style): a sampler and the validity of nodes and links.

    ``node_rule`` says in words what a valid node is (used in messages about the start).
    """

    name: str
    sampler: Sampler
    node_valid: NodeValidity
    link_valid: LinkValidity
    node_rule: str


def _body_text(models) -> str:
    """How the obstacles were grown for the vehicle's body, for the node rule ('' for a point vehicle)."""
    grown = max((float(m.inflation) for m in models), default=0.0)
    return f" (obstacles grown by the vehicle's radius plus the safety margin, {grown:g} m)" if grown > 0 else ""


def risk_aware_config(models, allowable_risk: float, lam: float) -> RoadmapConfig:
    """Ours: risk <= P_adm at the nodes (Alg. 3) and along every link (exact segment maximum)."""
    models = tuple(models)
    return RoadmapConfig(
        name="risk-aware PRM (risk-aware links)",
        sampler=uniform_sampler,
        node_valid=lambda p: risk_model.risk_within(models, p, lam, allowable_risk),
        link_valid=lambda a, b: risk_model.segment_risk_within(models, a, b, lam, allowable_risk),
        node_rule=f"a point outside every obstacle{_body_text(models)} whose risk is <= allowable_risk "
                  f"{allowable_risk:g} (Alg. 3)",
    )


def paper_config(models, allowable_risk: float, lam: float) -> RoadmapConfig:
    """The paper's risk-aware PRM: risk <= P_adm at the nodes, links that miss the ellipses (eq. 11)."""
    models = tuple(models)
    return RoadmapConfig(
        name="risk-aware PRM (paper: risk at nodes only)",
        sampler=uniform_sampler,
        node_valid=lambda p: risk_model.risk_within(models, p, lam, allowable_risk),
        link_valid=lambda a, b: ~risk_model.segment_hits(models, a, b),
        node_rule=f"a point outside every obstacle{_body_text(models)} whose risk is <= allowable_risk "
                  f"{allowable_risk:g} (Alg. 3)",
    )


def plain_prm_config(models) -> RoadmapConfig:
    """A plain PRM (the Figs. 8-9 baseline): uniform nodes outside the obstacles, collision-free links."""
    models = tuple(models)
    return RoadmapConfig(
        name="plain PRM (collision only)",
        sampler=uniform_sampler,
        node_valid=lambda p: ~risk_model.inside_any(models, p),
        link_valid=lambda a, b: ~risk_model.segment_hits(models, a, b),
        node_rule=f"a point outside every obstacle{_body_text(models)}",
    )


@dataclass(frozen=True)
class RoadmapParams:
    """Alg. 3-5's parameters (from the spec's ``planner`` section)."""

    nodes: int  # n_PRM^nodes
    neighbour_distance: float  # D_nei, m
    links_per_node: int  # L_PRM
    augmentation_nodes: int  # n_aug
    max_augmentation_rounds: int
    min_lambda2: float = 0.0  # optional bottleneck threshold (unweighted Laplacian); 0 = off

    @classmethod
    def from_planner(cls, planner) -> "RoadmapParams":
        return cls(nodes=planner.nodes, neighbour_distance=planner.neighbour_distance,
                   links_per_node=planner.links_per_node, augmentation_nodes=planner.augmentation_nodes,
                   max_augmentation_rounds=planner.max_augmentation_rounds)


@dataclass(frozen=True)
class Roadmap:
    """A connected roadmap.

    nodes: m, shape (N, 3); node 0 is the start p0. edges: int, shape (E, 2), ``i < j``.
    weakness: Alg. 4's W per node, shape (N,). rounds: augmentation rounds of Alg. 5 run;
    added: nodes Alg. 5 added; lambda2: algebraic connectivity of the unweighted Laplacian if it
    was needed (``min_lambda2 > 0``), else None (see :meth:`algebraic_connectivity`).
    """

    nodes: np.ndarray
    edges: np.ndarray
    weakness: np.ndarray
    rounds: int
    added: int
    lambda2: float | None
    samples_drawn: int = 0
    links_tested: int = 0

    def algebraic_connectivity(self) -> float:
        """lambda_2 of the unweighted Laplacian (eq. 12), computed now if it was not needed before."""
        if self.lambda2 is not None:
            return self.lambda2
        return algebraic_connectivity(len(self.nodes), self.edges)

    @property
    def lengths(self) -> np.ndarray:
        """Link lengths (m), shape (E,)."""
        return np.linalg.norm(self.nodes[self.edges[:, 1]] - self.nodes[self.edges[:, 0]], axis=1)

    def adjacency(self, keep: np.ndarray | None = None) -> sp.csr_matrix:
        """Symmetric sparse adjacency weighted by link length (m), shape (N, N); ``keep``: bool (E,), the links to
        include (default all; a fleet vehicle leaves out those entering another vehicle's home column)."""
        if keep is None:
            return _adjacency(len(self.nodes), self.edges, self.lengths)
        keep = np.asarray(keep, dtype=bool)
        return _adjacency(len(self.nodes), self.edges[keep].reshape(-1, 2), self.lengths[keep])


def _adjacency(n: int, edges: np.ndarray, weights: np.ndarray | None = None) -> sp.csr_matrix:
    if weights is None:
        weights = np.ones(len(edges))
    rows = np.concatenate([edges[:, 0], edges[:, 1]])
    cols = np.concatenate([edges[:, 1], edges[:, 0]])
    data = np.concatenate([weights, weights])
    return sp.csr_matrix((data, (rows, cols)), shape=(n, n))


def algebraic_connectivity(n: int, edges: np.ndarray) -> float:
    """lambda_2 of the unweighted graph Laplacian (eq. 12), computed sparsely.

    0 for a disconnected graph (decided by connected components, exactly). Otherwise the two
    eigenvalues nearest a small negative shift, by ARPACK in shift-invert mode on the sparse
    Laplacian (``L - sigma I`` is positive definite, so its LU factorisation exists); a dense
    solver only for tiny graphs where ARPACK cannot ask for 2 eigenvalues.
    """
    edges = np.asarray(edges, dtype=int).reshape(-1, 2)
    if n < 2:
        return 0.0
    adjacency = _adjacency(n, edges)
    count, _ = connected_components(adjacency, directed=False)
    if count > 1:
        return 0.0
    laplacian = sp.csgraph.laplacian(adjacency.astype(float)).tocsc()
    if n < 8:
        return float(np.linalg.eigvalsh(laplacian.toarray())[1])
    from scipy.sparse.linalg import eigsh

    # A fixed start vector: ARPACK's default is random, and the plan files must be reproducible.
    values = eigsh(laplacian, k=2, sigma=-1e-3, which="LM", return_eigenvectors=False, v0=np.linspace(1.0, 2.0, n))
    return float(np.sort(values)[1])


class _Linker:
    """Alg. 4 incrementally: each new node tries at most L_PRM random neighbours within D_nei."""

    def __init__(self, config: RoadmapConfig, params: RoadmapParams, rng: np.random.Generator):
        self.config = config
        self.params = params
        self.rng = rng
        self.tested = np.empty(0, dtype=np.int64)  # keys i * BIG + j of the pairs already tested
        self.edges = np.empty((0, 2), dtype=np.int64)
        self.links_tested = 0

    def candidates(self, nodes: np.ndarray, first_new: int) -> np.ndarray:
        """Undirected candidate pairs (i < j) chosen by the nodes ``first_new..``, untested, shape (K, 2)."""
        r = self.params.neighbour_distance
        if first_new == 0:
            pairs = cKDTree(nodes).query_pairs(r, output_type="ndarray").astype(np.int64)
            src = np.concatenate([pairs[:, 0], pairs[:, 1]])
            dst = np.concatenate([pairs[:, 1], pairs[:, 0]])
        else:
            near = cKDTree(nodes[first_new:]).sparse_distance_matrix(cKDTree(nodes), r, output_type="ndarray")
            src = near["i"].astype(np.int64) + first_new
            dst = near["j"].astype(np.int64)
            keep = src != dst
            src, dst = src[keep], dst[keep]
        if src.size == 0:
            return np.empty((0, 2), dtype=np.int64)
        # At most L_PRM random candidates per node: order each node's neighbours by a random key
        # (node index + a uniform draw in [0, 1) sorts by node, then randomly within a node).
        order = np.argsort(src + self.rng.random(src.size), kind="stable")
        src, dst = src[order], dst[order]
        starts = np.flatnonzero(np.r_[True, src[1:] != src[:-1]])
        first_of = np.repeat(starts, np.diff(np.r_[starts, src.size]))
        chosen = (np.arange(src.size) - first_of) < self.params.links_per_node
        lo = np.minimum(src[chosen], dst[chosen])
        hi = np.maximum(src[chosen], dst[chosen])
        keys = np.unique(lo * _BIG + hi)
        keys = keys[~np.isin(keys, self.tested, assume_unique=True)]
        return np.column_stack([keys // _BIG, keys % _BIG])

    def link(self, nodes: np.ndarray, first_new: int) -> None:
        pairs = self.candidates(nodes, first_new)
        if len(pairs):
            valid = np.asarray(self.config.link_valid(nodes[pairs[:, 0]], nodes[pairs[:, 1]]), dtype=bool)
            self.links_tested += len(pairs)
            self.tested = np.union1d(self.tested, pairs[:, 0] * _BIG + pairs[:, 1])
            self.edges = np.concatenate([self.edges, pairs[valid]])


_BIG = np.int64(1) << 31


def _sample_valid(config: RoadmapConfig, rng: np.random.Generator, count: int, lower: np.ndarray,
                  upper: np.ndarray, ball: tuple[np.ndarray, float] | None = None,
                  max_draws: int | None = None) -> tuple[np.ndarray, int]:
    """Alg. 3: rejection sampling until ``count`` valid points (or the draw budget) -> (points, draws)."""
    if max_draws is None:
        max_draws = 200 * count + 1000
    found: list[np.ndarray] = []
    have = 0
    draws = 0
    while have < count and draws < max_draws:
        batch = min(max(2 * (count - have), 64), max_draws - draws)
        if ball is None:
            points = config.sampler(rng, batch, lower, upper)
        else:
            centre, radius = ball
            box_lo = np.maximum(lower, centre - radius)
            box_hi = np.minimum(upper, centre + radius)
            points = config.sampler(rng, batch, box_lo, box_hi)
            points = points[np.linalg.norm(points - centre, axis=1) <= radius]
        draws += batch
        if len(points):
            points = points[np.asarray(config.node_valid(points), dtype=bool)]
            found.append(points)
            have += len(points)
    points = np.concatenate(found)[:count] if found else np.empty((0, 3))
    return points, draws


def check_start(config: RoadmapConfig, start: np.ndarray, source: str) -> None:
    """Raise :class:`InputError` on field ``start`` unless the start may be a roadmap node."""
    if not bool(np.asarray(config.node_valid(np.asarray(start, dtype=float).reshape(1, 3)))[0]):
        raise InputError(source, "start", config.node_rule, [round(float(v), 3) for v in start])


def build_roadmap(config: RoadmapConfig, lower: np.ndarray, upper: np.ndarray, start: np.ndarray,
                  params: RoadmapParams, rng: np.random.Generator, source: str = "<mission>") -> Roadmap:
    """Alg. 3-5: sample nodes, link neighbours, augment until the roadmap is connected.

    Parameters
    ----------
    config : RoadmapConfig
        Sampler and validity tests.
    lower, upper : ndarray, shape (3,), m
        The workspace box (eq. 1).
    start : ndarray, shape (3,), m
        The start p0; it becomes node 0.
    params : RoadmapParams
    rng : numpy Generator
        Every random draw (samples, link choices) comes from it.
    source : str
        The spec file, for the message about an inadmissible start.

    Returns
    -------
    Roadmap

    Raises
    ------
    InputError
        On field ``start`` if the start is not a valid node.
    PlanningError
        If the roadmap is still disconnected after ``max_augmentation_rounds`` rounds (the
        message says where), or if no valid node can be sampled at all.
    """
    lower = np.asarray(lower, dtype=float)
    upper = np.asarray(upper, dtype=float)
    start = np.asarray(start, dtype=float).reshape(3)
    check_start(config, start, source)
    sampled, draws = _sample_valid(config, rng, params.nodes, lower, upper)
    if len(sampled) < max(2, params.nodes // 10):
        raise PlanningError(f"{source}: obstacles: only {len(sampled)} of {draws} random points of the workspace are "
                            f"admissible nodes "
                            f"({config.node_rule}): the workspace is almost all obstacle or risk")
    nodes = np.vstack([start, sampled])
    linker = _Linker(config, params, rng)
    linker.link(nodes, 0)
    augmented = np.zeros(len(nodes), dtype=int)
    rounds = 0
    added = 0
    r_nei = params.neighbour_distance
    while True:
        adjacency = _adjacency(len(nodes), linker.edges)
        count, labels = connected_components(adjacency, directed=False)
        weakness = _weakness(nodes, linker.edges, params)
        lambda2 = None
        if count == 1 and params.min_lambda2 > 0.0:
            lambda2 = algebraic_connectivity(len(nodes), linker.edges)
        if count == 1 and (lambda2 is None or lambda2 >= params.min_lambda2):
            break
        if count == 1 and rounds >= params.max_augmentation_rounds:
            break  # connected, the optional bottleneck threshold not met: keep it (connectedness is what counts)
        if rounds >= params.max_augmentation_rounds:
            raise PlanningError(f"{source}: obstacles: {_disconnected_message(nodes, labels, rounds)}")
        if count > 1:
            weak, radius = _weak_node_between_components(nodes, labels, weakness, augmented)
        else:
            weak, radius = _weak_node_paper(nodes, weakness, augmented)
        radius = float(np.clip(radius, 0.25 * r_nei, r_nei))
        augmented[weak] += 1
        new, more = _sample_valid(config, rng, params.augmentation_nodes, lower, upper, ball=(nodes[weak], radius),
                                  max_draws=200 * params.augmentation_nodes)
        draws += more
        rounds += 1
        if len(new):
            first_new = len(nodes)
            nodes = np.vstack([nodes, new])
            augmented = np.concatenate([augmented, np.zeros(len(new), dtype=int)])
            added += len(new)
            linker.link(nodes, first_new)
    edges = np.sort(linker.edges, axis=1)
    edges = edges[np.lexsort((edges[:, 1], edges[:, 0]))]
    return Roadmap(nodes=_frozen(nodes), edges=_frozen(edges, int), weakness=_frozen(weakness), rounds=rounds,
                   added=added, lambda2=lambda2, samples_drawn=int(draws), links_tested=linker.links_tested)


def _frozen(values, dtype=float) -> np.ndarray:
    array = np.array(values, dtype=dtype)
    array.flags.writeable = False
    return array


def _weakness(nodes: np.ndarray, edges: np.ndarray, params: RoadmapParams) -> np.ndarray:
    """Alg. 4's W: links made over max(eligible neighbours, L_PRM), per node."""
    eligible = cKDTree(nodes).query_ball_point(nodes, params.neighbour_distance, return_length=True) - 1
    degree = np.bincount(edges.ravel(), minlength=len(nodes)) if len(edges) else np.zeros(len(nodes))
    return degree / np.maximum(eligible, params.links_per_node)


def _weak_node_between_components(nodes, labels, weakness, augmented) -> tuple[int, float]:
    """The node outside the largest component nearest to it (fewest augmentations first; W breaks ties)."""
    sizes = np.bincount(labels)
    largest = int(np.argmax(sizes))
    outside = np.flatnonzero(labels != largest)
    gap, _ = cKDTree(nodes[labels == largest]).query(nodes[outside])
    order = np.lexsort((weakness[outside], gap, augmented[outside]))
    pick = order[0]
    return int(outside[pick]), 0.5 * float(gap[pick])


def _weak_node_paper(nodes, weakness, augmented) -> tuple[int, float]:
    """Alg. 5 as printed: argmin W (fewest augmentations first), ball radius D_min / 2."""
    order = np.lexsort((weakness, augmented))
    weak = int(order[0])
    distance, _ = cKDTree(nodes).query(nodes[weak], k=2)
    return weak, 0.5 * float(distance[1])


def _box_text(points: np.ndarray) -> str:
    lo, hi = points.min(axis=0), points.max(axis=0)
    return "x {:.2f}..{:.2f}, y {:.2f}..{:.2f}, z {:.2f}..{:.2f} m".format(lo[0], hi[0], lo[1], hi[1], lo[2], hi[2])


def _disconnected_message(nodes: np.ndarray, labels: np.ndarray, rounds: int) -> str:
    sizes = np.bincount(labels)
    order = np.argsort(-sizes, kind="stable")
    first, second = nodes[labels == order[0]], nodes[labels == order[1]]
    distance, index = cKDTree(first).query(second)
    k = int(np.argmin(distance))
    near_a, near_b = first[index[k]], second[k]
    shown = ", ".join(str(int(s)) for s in sizes[order[:6]]) + (", ..." if len(sizes) > 6 else "")
    return (f"the free space looks disconnected: after {rounds} augmentation rounds (Alg. 5) the roadmap still "
            f"has {len(sizes)} separate parts of {shown} nodes; the largest spans {_box_text(first)}, "
            f"the next spans {_box_text(second)}; they come closest between "
            f"({near_a[0]:.2f}, {near_a[1]:.2f}, {near_a[2]:.2f}) and ({near_b[0]:.2f}, {near_b[1]:.2f}, "
            f"{near_b[2]:.2f}) m ({distance[k]:.2f} m apart). Move or shrink the obstacles there, raise "
            f"planner.allowable_risk or planner.max_augmentation_rounds")


def links_for_points(config: RoadmapConfig, nodes: np.ndarray, points: np.ndarray, params: RoadmapParams,
                     rng: np.random.Generator) -> list[np.ndarray]:
    """Alg. 4 for extra points (targets): the nodes each point validly links to.

    Each point tries at most ``L_PRM`` random nodes within ``D_nei``. Returns, per point, the
    indices (into ``nodes``) of its valid links.
    """
    points = np.atleast_2d(np.asarray(points, dtype=float))
    tree = cKDTree(nodes)
    result = []
    for point in points:
        near = np.asarray(tree.query_ball_point(point, params.neighbour_distance), dtype=int)
        near = near[np.linalg.norm(nodes[near] - point, axis=1) > 0.0] if len(near) else near
        if len(near) > params.links_per_node:
            near = np.sort(rng.permutation(near)[: params.links_per_node])
        if len(near) == 0:
            result.append(near)
            continue
        valid = np.asarray(config.link_valid(np.repeat(point[None], len(near), axis=0), nodes[near]), dtype=bool)
        result.append(near[valid])
    return result
