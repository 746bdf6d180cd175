"""Coverage of the space, not of the roadmap: the share of the free volume the held targets see.

Alg. 6 puts every roadmap *node* within R_s of a target, which covers the space only as well as
the nodes sample it: on the paper's scene 96 % of the free volume is within R_s of a target, on a
2x tiled scene with 150 nodes 79.5 %, with R_s = 1 m 46 %. So every plan measures its coverage on
a grid of its own, independent of the roadmap:

* the **free volume** is the workspace box outside the configuration-space obstacles (the fits
  grown for the vehicle's body, below their tops): what a sensor at a target is asked to see;
* a cell is **covered** when a held target lies within R_s of its centre (the paper's spherical
  sensor; no occlusion, as in the paper);
* the grid is regular, at ``R_s / 5`` (coarser if that would exceed ``MAX_CELLS`` cells), with
  the cells' centres inside the box; the share is covered cells over free cells.

:func:`extend_coverage` adds targets until a share is met (``sensor.min_coverage``): greedy set
cover, each round choosing among candidate points -- the uncovered cells that are valid roadmap
nodes, or, for those that are not (inside the risk band around an obstacle), valid points drawn
within R_s / 2 of them -- the one that sees the most uncovered cells and links to the roadmap by
Alg. 4's rules. It fails with a :class:`~flightops.errors.PlanningError` naming the uncovered
region when no candidate can join the roadmap.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from flightops.errors import PlanningError
from flightops.planning import risk as risk_model

#: the largest grid the coverage check builds (cells); the spacing grows to stay below it
MAX_CELLS = 400_000
#: candidate points tried per round of :func:`extend_coverage`
CANDIDATES = 64
#: at most this many targets are added before giving up
MAX_ADDED = 2000


@dataclass(frozen=True)
class CoverageGrid:
    """The free cells of the workspace: centres (m, shape (C, 3)) and the grid spacing (m)."""

    cells: np.ndarray
    spacing: float


@dataclass(frozen=True)
class Coverage:
    """How much of the free volume the targets see.

    share: covered free cells / free cells (1.0 with no free cells). spacing: the grid's, m.
    free_cells, covered_cells: counts. uncovered: the uncovered cells' centres, m, shape (U, 3).
    """

    share: float
    spacing: float
    free_cells: int
    covered_cells: int
    uncovered: np.ndarray

    def summary(self) -> dict:
        return {"share": float(self.share), "grid_spacing_m": float(self.spacing), "free_cells": int(self.free_cells),
                "covered_cells": int(self.covered_cells)}


def free_grid(lower: np.ndarray, upper: np.ndarray, inflated, sensor_radius: float,
              max_cells: int = MAX_CELLS) -> CoverageGrid:
    """The regular grid's cells inside the box ``[lower, upper]`` and outside every grown obstacle."""
    lower, upper = np.asarray(lower, dtype=float), np.asarray(upper, dtype=float)
    extent = upper - lower
    spacing = sensor_radius / 5.0
    volume = float(np.prod(np.maximum(extent, 1e-9)))
    if volume / spacing**3 > max_cells:
        spacing = (volume / max_cells) ** (1.0 / 3.0)
    axes = []
    for lo, size in zip(lower, extent):
        count = max(1, int(math.floor(size / spacing)))
        axes.append(lo + (np.arange(count) + 0.5) * (size / count))  # cell centres, evenly inside
    cells = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    cells = cells[~risk_model.inside_any(tuple(inflated), cells)]
    return CoverageGrid(cells=cells, spacing=float(spacing))


def measure(grid: CoverageGrid, targets: np.ndarray, sensor_radius: float) -> Coverage:
    """The share of ``grid``'s cells within ``sensor_radius`` of a target (m, shape (T, 3))."""
    covered = _covered(grid.cells, targets, sensor_radius)
    free = len(grid.cells)
    count = int(covered.sum())
    share = count / free if free else 1.0
    return Coverage(share=share, spacing=grid.spacing, free_cells=free, covered_cells=count,
                    uncovered=grid.cells[~covered])


def _covered(cells: np.ndarray, targets: np.ndarray, radius: float) -> np.ndarray:
    targets = np.asarray(targets, dtype=float).reshape(-1, 3)
    if not len(cells) or not len(targets):
        return np.zeros(len(cells), dtype=bool)
    distance, _ = cKDTree(targets).query(cells, distance_upper_bound=radius * (1.0 + 1e-12))
    return np.isfinite(distance)


def region_text(points: np.ndarray) -> str:
    """The box around ``points`` (m) for a message: 'x -1.0..2.0, y ..., z ... m (N cells)'."""
    lo, hi = points.min(axis=0), points.max(axis=0)
    return (f"x {lo[0]:.1f}..{hi[0]:.1f}, y {lo[1]:.1f}..{hi[1]:.1f}, z {lo[2]:.1f}..{hi[2]:.1f} m "
            f"({len(points)} cells)")


def extend_coverage(grid: CoverageGrid, targets: np.ndarray, sensor_radius: float, min_share: float, node_valid,
                    joins, rng: np.random.Generator, source: str = "<mission>") -> list[np.ndarray]:
    """New targets (m, each shape (3,)) that lift the covered share of ``grid`` to ``min_share``.

    Parameters
    ----------
    grid, targets, sensor_radius : what :func:`measure` takes.
    min_share : the share to reach, in (0, 1].
    node_valid : the roadmap's node validity test (points (N, 3) -> bool (N,)).
    joins : ``joins(point) -> bool``: whether a point can link to the roadmap (Alg. 4); the
        caller adds it to the roadmap when it returns True.
    rng : for the candidates drawn near cells that are not valid nodes.

    Raises
    ------
    PlanningError
        When no candidate near the uncovered cells can join the roadmap, naming the region.
    """
    cells = grid.cells
    covered = _covered(cells, targets, sensor_radius)
    need = math.ceil(min_share * len(cells) - 1e-9)
    added: list[np.ndarray] = []
    tree = cKDTree(cells) if len(cells) else None
    refused = np.zeros(len(cells), dtype=bool)  # cells no candidate near could serve
    while covered.sum() < need:
        if len(added) >= MAX_ADDED:
            raise PlanningError(f"{source}: sensor.min_coverage {min_share:g} not reached after adding {MAX_ADDED} "
                                f"targets (covered {covered.mean():.3f}); raise planner.nodes or sensor.radius")
        open_cells = np.flatnonzero(~covered & ~refused)
        if not len(open_cells):
            left = cells[~covered]
            raise PlanningError(f"{source}: sensor.min_coverage {min_share:g} cannot be met: covered "
                                f"{covered.mean():.3f}; no admissible target that joins the roadmap sees "
                                f"{region_text(left)}. Lower sensor.min_coverage, or planner.allowable_risk / "
                                f"planner.safety_margin if the region lies in an obstacle's risk band")
        chosen = rng.choice(open_cells, size=min(CANDIDATES, len(open_cells)), replace=False)
        candidates = cells[chosen]
        valid = np.asarray(node_valid(candidates), dtype=bool)
        if not valid.all():  # cells in the risk band: try valid points nearby instead
            jitter = rng.normal(0.0, sensor_radius / 4.0, (int((~valid).sum()), 3))
            moved = candidates[~valid] + np.clip(jitter, -sensor_radius / 2.0, sensor_radius / 2.0)
            candidates[~valid] = moved
            valid = np.asarray(node_valid(candidates), dtype=bool)
        gains = np.zeros(len(candidates), dtype=int)
        for k in np.flatnonzero(valid):
            seen = tree.query_ball_point(candidates[k], sensor_radius)
            gains[k] = int(np.count_nonzero(~covered[seen])) if seen else 0
        order = np.argsort(-gains, kind="stable")
        placed = False
        for k in order:
            if gains[k] <= 0:
                break
            if joins(candidates[k]):
                point = candidates[k].copy()
                added.append(point)
                covered[tree.query_ball_point(point, sensor_radius)] = True
                placed = True
                break
        if not placed:
            refused[chosen] = True
    return added
