"""The fleet's separation rule and its independent check: every pair of vehicles at every sample.

The rule: two vehicles conflict at a time when their centres are closer than their pair's
separation ``s`` horizontally *and* less than their pair's vertical separation ``v`` apart
vertically. Both may be one number for every pair or a symmetric (V, V) matrix of the pairs'.

Shared by the planner (``flightops.planning.deconfliction``: the plan's check) and the fleet
executor (``flightops.fly.fleet_landing``: the check of a landing plan made in flight), so that both
are checked by the same brute-force code and neither imports the other. It knows nothing of how
the tracks were made.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Approach:
    """The closest approach of a fleet (:func:`closest_approach`): the pair nearest to breaking its rule.

    pair: the two vehicles (0-based); time: s on the fleet clock; positions: m, shape (2, 3);
    horizontal, vertical: m, their distances there. ``horizontal`` is the smallest horizontal
    distance among the samples where the two are vertically closer than ``vertical_separation``
    (inf if there is none: then ``pair`` is the pair closest in 3D). required: m, that pair's
    separation; with pairs of different separations the pair reported is the one with the least
    ``horizontal - required``; ``required_vertical`` is that pair's vertical separation. min_distance: m,
    the smallest 3D distance of any pair at any sample.
    conflicts: samples (pair x time) that break the rule.
    """

    pair: tuple[int, int]
    time: float
    positions: np.ndarray
    horizontal: float
    vertical: float
    min_distance: float
    conflicts: int
    required: float = 0.0
    required_vertical: float = 0.0

    def ok(self, separation: float | None = None) -> bool:
        """Whether the closest pair keeps ``separation`` (default: its own separation, ``required``)."""
        return not self.horizontal < (self.required if separation is None else separation)

    def describe(self) -> str:
        a, b = self.pair
        pa, pb = (", ".join(f"{v:.2f}" for v in p) for p in self.positions)
        return (f"vehicles {a + 1} and {b + 1} at t = {self.time:.2f} s: {self.horizontal:.3f} m apart horizontally, "
                f"{self.vertical:.3f} m vertically, at ({pa}) and ({pb})")

    def document(self) -> dict:
        a, b = self.pair
        return {"vehicles": [a + 1, b + 1], "time_s": float(self.time), "positions": self.positions.tolist(),
                "horizontal_m": None if math.isinf(self.horizontal) else float(self.horizontal),
                "vertical_m": float(self.vertical), "separation_m": float(self.required),
                "vertical_separation_m": float(self.required_vertical),
                "min_distance_3d_m": float(self.min_distance), "conflicting_samples": int(self.conflicts)}


def pair_separations(separation, count: int) -> np.ndarray:
    """``separation`` (m: one number, or a (count, count) matrix) as the (count, count) matrix of the pairs'."""
    matrix = np.asarray(separation, dtype=float)
    if matrix.ndim == 0:
        return np.full((count, count), float(matrix))
    if matrix.shape != (count, count):
        raise ValueError(f"separation: expected a number or a ({count}, {count}) matrix, got shape {matrix.shape}")
    return matrix


def closest_approach(times: np.ndarray, tracks: np.ndarray, separation, vertical_separation: float) -> Approach:
    """The check: every pair of vehicles at every sample, brute force.

    times: s, shape (S,); tracks: m, shape (V, S, 3), every vehicle's position at each time (V >= 2);
    separation, vertical_separation: m, each one number or a (V, V) matrix of the pairs'.
    """
    tracks = np.asarray(tracks, dtype=float)
    count = tracks.shape[0]
    if count < 2:
        raise ValueError("closest_approach needs at least two vehicles")
    pairs = pair_separations(separation, count)
    verticals = pair_separations(vertical_separation, count)
    best = None  # (slack or inf, 3D distance), pair, sample
    nearest = math.inf
    conflicts = 0
    for a in range(count):
        for b in range(a + 1, count):
            need = float(pairs[a, b])
            d = tracks[a] - tracks[b]
            horizontal = np.hypot(d[:, 0], d[:, 1])
            vertical = np.abs(d[:, 2])
            nearest = min(nearest, float(np.min(np.sqrt(horizontal ** 2 + vertical ** 2))))
            close = vertical < verticals[a, b]
            conflicts += int(np.count_nonzero(close & (horizontal < need)))
            if close.any():
                masked = np.where(close, horizontal, np.inf)
                k = int(np.argmin(masked))
                key = (float(masked[k]) - need, 0.0)
            else:
                k = int(np.argmin(horizontal ** 2 + vertical ** 2))
                key = (math.inf, float(np.hypot(horizontal[k], vertical[k])))
            if best is None or key < best[0]:
                best = (key, (a, b), k)
    (_, _), (a, b), k = best
    d = tracks[a, k] - tracks[b, k]
    horizontal = float(np.hypot(d[0], d[1]))
    vertical = float(abs(d[2]))
    if not vertical < verticals[a, b]:
        horizontal_report = math.inf
    else:
        horizontal_report = horizontal
    return Approach(pair=(a, b), time=float(times[k]), positions=np.array([tracks[a, k], tracks[b, k]]),
                    horizontal=horizontal_report, vertical=vertical, min_distance=nearest, conflicts=conflicts,
                    required=float(pairs[a, b]), required_vertical=float(verticals[a, b]))
