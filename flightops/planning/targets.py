"""Sub-domains and target points (Alg. 6): UPGMA clustering of the roadmap under the sensor radius.

The roadmap's nodes are clustered by UPGMA (``scipy.cluster.hierarchy.linkage(method="average")``)
and the dendrogram is cut **top-down**: a cluster is kept if it has a valid target within R_s
of every one of its nodes, otherwise it is replaced by its two children. Singletons always have
one (the node itself), so the cut exists, and every kept cluster satisfies the coverage property
by construction: each node of a sub-domain lies within R_s of its target (3-D distance, the
sensor's sphere). A cut at one height of the dendrogram, as the paper's "UPGMA(N, R_s)"
suggests, does not guarantee this: average linkage bounds the mean pairwise distance between
merged clusters, not the distance from a cluster's mean to its farthest node.

A roadmap of more than ``MAX_UPGMA_NODES`` nodes is first cut into spatial blocks (median splits
along the longest axis) that are clustered separately: UPGMA's O(N^2) distance matrix would not
fit in memory for a large area, and no sub-domain across a block boundary is lost that the
coverage guarantee needs (each block's sub-domains still satisfy it).

The target of a cluster is its mean (Alg. 6), if the mean is a valid roadmap node (outside the
obstacles, risk <= P_adm: the roadmap's node validity) and can join the roadmap by Alg. 4's link
rules. Otherwise it is the cluster's node nearest to the mean among those that are themselves
within R_s of every node of the cluster; such a node is already in the (connected) roadmap. If
no node of the cluster has that property, the replacement would break the R_s guarantee, so the
cluster is split instead.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.cluster.hierarchy import linkage

from flightops.planning.roadmap import Roadmap, RoadmapConfig, RoadmapParams, links_for_points


#: UPGMA needs all pairwise distances (O(N^2) memory: 117 MB at 5400 nodes, 3.6 GB at 30000), so a
#: larger roadmap is first cut at the median of its longest axis into blocks of at most this many
#: nodes, each clustered on its own; the R_s guarantee holds per sub-domain whatever the blocks.
MAX_UPGMA_NODES = 6000


@dataclass(frozen=True)
class Targets:
    """The sub-domains and their targets, and the roadmap augmented with the targets (Alg. 6).

    points: target points, m, shape (T, 3). node_index: each target's index in ``roadmap.nodes``.
    labels: each original roadmap node's sub-domain, shape (N,). from_mean: whether the target is
    the cluster mean (True) or a cluster node that replaced it (False). roadmap: the augmented
    roadmap G_aug, whose extra nodes are the mean targets (and the coverage targets).
    for_coverage: whether each target was added to meet ``sensor.min_coverage``
    (:func:`with_coverage_targets`); such targets have no sub-domain of their own.
    """

    points: np.ndarray
    node_index: np.ndarray
    labels: np.ndarray
    from_mean: np.ndarray
    roadmap: Roadmap
    for_coverage: np.ndarray  # bool (T,): added by the coverage check, not Alg. 6

    def __len__(self) -> int:
        return int(self.points.shape[0])


def _frozen(values, dtype=float) -> np.ndarray:
    array = np.array(values, dtype=dtype)
    array.flags.writeable = False
    return array


def cluster_members(linkage_matrix: np.ndarray, n: int) -> list[np.ndarray]:
    """The leaves below every node of a scipy linkage matrix (index ``n + k`` is merge ``k``)."""
    members: list[np.ndarray] = [np.array([i]) for i in range(n)]
    for left, right, _, _ in linkage_matrix:
        members.append(np.concatenate([members[int(left)], members[int(right)]]))
    return members


def find_targets(roadmap: Roadmap, sensor_radius: float, config: RoadmapConfig, params: RoadmapParams,
                 rng: np.random.Generator) -> Targets:
    """Alg. 6: UPGMA sub-domains whose every node lies within ``sensor_radius`` of its target.

    Parameters
    ----------
    roadmap : the connected roadmap (Alg. 5).
    sensor_radius : R_s, m (> 0).
    config, params : the roadmap's validity tests and link parameters (targets join by Alg. 4).
    rng : for Alg. 4's random choice of link candidates.

    Returns
    -------
    Targets
    """
    nodes = np.asarray(roadmap.nodes)
    n = len(nodes)
    chosen: list[tuple[np.ndarray, np.ndarray, bool, np.ndarray]] = []  # (members, target, from_mean, links)
    for block in spatial_blocks(nodes, np.arange(n), MAX_UPGMA_NODES):
        chosen.extend(_cut_dendrogram(nodes, block, sensor_radius, config, params, rng))
    # Order the sub-domains by their smallest node index, so the output does not depend on the
    # dendrogram's internal numbering.
    chosen.sort(key=lambda item: int(item[0][0]))
    labels = np.empty(n, dtype=int)
    points = []
    node_index = []
    from_mean = []
    extra_nodes = []
    extra_edges = []
    for label, (group, target, is_mean, links) in enumerate(chosen):
        labels[group] = label
        points.append(target)
        from_mean.append(is_mean)
        if is_mean:
            index = n + len(extra_nodes)
            extra_nodes.append(target)
            extra_edges.extend((int(j), index) for j in links)
            node_index.append(index)
        else:
            node_index.append(int(links))
    augmented = _augmented(roadmap, extra_nodes, extra_edges)
    return Targets(points=_frozen(np.array(points).reshape(-1, 3)), node_index=_frozen(node_index, int),
                   labels=_frozen(labels, int), from_mean=_frozen(from_mean, bool), roadmap=augmented,
                   for_coverage=_frozen(np.zeros(len(points), bool), bool))


def spatial_blocks(nodes: np.ndarray, index: np.ndarray, limit: int) -> list[np.ndarray]:
    """``index`` cut at the median of its longest axis, recursively, into blocks of at most ``limit`` nodes."""
    if len(index) <= limit:
        return [index]
    points = nodes[index]
    axis = int(np.argmax(np.ptp(points, axis=0)))
    order = index[np.argsort(points[:, axis], kind="stable")]
    half = len(order) // 2
    return spatial_blocks(nodes, np.sort(order[:half]), limit) + spatial_blocks(nodes, np.sort(order[half:]), limit)


def _cut_dendrogram(nodes, block, sensor_radius, config, params, rng):
    """The top-down cut of one block's UPGMA dendrogram -> [(members, target, from_mean, links)]."""
    count = len(block)
    if count == 1:
        return [(block.copy(), *_target_for(nodes, block, sensor_radius, config, params, rng))]
    merges = linkage(nodes[block], method="average")
    members = cluster_members(merges, count)
    children = {count + k: (int(row[0]), int(row[1])) for k, row in enumerate(merges)}
    stack = [2 * count - 2]
    chosen = []
    while stack:
        cluster = stack.pop()
        group = np.sort(block[members[cluster]])
        found = _target_for(nodes, group, sensor_radius, config, params, rng)
        if found is None:
            left, right = children[cluster]
            stack.extend([right, left])  # left first: a deterministic depth-first order
            continue
        chosen.append((group, *found))
    return chosen


def _target_for(nodes, group, sensor_radius, config, params, rng):
    """A target for the cluster ``group`` -> (point, from_mean, links or node index), or None to split."""
    points = nodes[group]
    mean = points.mean(axis=0)
    if len(group) == 1:
        return points[0], False, np.int64(group[0])
    if np.max(np.linalg.norm(points - mean, axis=1)) > sensor_radius:
        return None
    if bool(np.asarray(config.node_valid(mean[None]))[0]):
        links = links_for_points(config, nodes, mean[None], params, rng)[0]
        if len(links):
            return mean, True, links
    # Replace the mean by the cluster's node nearest to it that still sees every node within R_s.
    spread = np.max(np.linalg.norm(points[:, None, :] - points[None, :, :], axis=2), axis=1)
    eligible = np.flatnonzero(spread <= sensor_radius)
    if len(eligible) == 0:
        return None
    best = eligible[np.argmin(np.linalg.norm(points[eligible] - mean, axis=1))]
    return points[best], False, np.int64(group[best])


def with_coverage_targets(targets: Targets, points: list[np.ndarray], links: list[np.ndarray]) -> Targets:
    """``targets`` with extra targets at ``points`` (m), each a new roadmap node linked to ``links``.

    ``links[i]`` are the node indices (in the roadmap as it is with the earlier extra points
    already added) point ``i`` links to by Alg. 4.
    """
    base = len(targets.roadmap.nodes)
    extra_edges = [(int(j), base + i) for i, joined in enumerate(links) for j in joined]
    augmented = _augmented(targets.roadmap, points, extra_edges)
    return Targets(points=_frozen(np.vstack([targets.points] + [np.asarray(p)[None] for p in points]).reshape(-1, 3)),
                   node_index=_frozen(np.concatenate([targets.node_index, base + np.arange(len(points))]), int),
                   labels=targets.labels, from_mean=_frozen(np.concatenate([targets.from_mean,
                                                                            np.zeros(len(points), bool)]), bool),
                   roadmap=augmented, for_coverage=_frozen(np.concatenate([targets.for_coverage, np.ones(len(points), bool)]), bool))


def _augmented(roadmap: Roadmap, extra_nodes: list, extra_edges: list) -> Roadmap:
    """``roadmap`` with nodes appended (m, each shape (3,)) and edges (index pairs) added."""
    nodes = np.vstack([roadmap.nodes] + [np.asarray(p, dtype=float).reshape(1, 3) for p in extra_nodes])
    edges = np.asarray(roadmap.edges, dtype=int).reshape(-1, 2)
    if extra_edges:
        edges = np.vstack([edges, np.array(extra_edges, dtype=int)])
    weakness = np.concatenate([roadmap.weakness, np.full(len(extra_nodes), np.nan)])
    return Roadmap(nodes=_frozen(nodes), edges=_frozen(edges, int), weakness=_frozen(weakness),
                   rounds=roadmap.rounds, added=roadmap.added, lambda2=roadmap.lambda2,
                   samples_drawn=roadmap.samples_drawn, links_tested=roadmap.links_tested)
