"""Home keep-outs: the column above every *other* vehicle's home that a fleet vehicle's route keeps out of.

A vehicle stands on the ground at its home (z = 0) before its start, between its sorties and after its
last landing (:mod:`.deconfliction`), and the separation rule holds then too. So a route that passes
within the pair's separation ``s`` of another vehicle's home, lower than the pair's vertical separation
``v``, conflicts with that vehicle whenever it is on the ground -- and as it is on the ground both before
and after its flight, usually at every start offset (the 4x paper_sil fleet of four: vehicle 3 flew
0.22 m from vehicle 4's home at 0.65 m height). Each vehicle's routes are therefore planned out of the
column ``{horizontal distance to the home < s + margin, z < v + margin}`` of every other home, the
margin being the deconfliction's sampling margin (``max_speed / rate``) plus :data:`KEEP_OUT_ALLOWANCE`
for the setpoints' chords. Three places, per vehicle, in :func:`~flightops.planning.fleet.plan_fleet`:

- the roadmap's shortest paths: an edge whose segment enters a column is left out of that vehicle's
  graph (its searches see it as missing: infinite cost);
- the shortcut pass: a shortcut is a valid link only if it also stays out (:func:`confined`);
- the trajectory: a point of the curve inside a column is not clear, so the trajectory stage's clearance
  repair makes that segment straight along its (column-free) link, as it does for an obstacle.

A target inside another vehicle's home column can be reached by that home's own vehicle only (every edge
into it enters the column): the allocation gives it to that vehicle or refuses, naming the target and the
home.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

#: m, added to the columns' radius and height beyond the sampling margin: the setpoints' chords and the
#: trajectory stage's clearance step (0.01 m) between its checks of the curve
KEEP_OUT_ALLOWANCE = 0.02


@dataclass(frozen=True)
class Columns:
    """The keep-out columns of one vehicle: centres (x, y) m (C, 2), radii m (C,), tops m (C,), owners (the 0-based
    vehicle whose home each one is, (C,))."""

    centres: np.ndarray
    radii: np.ndarray
    tops: np.ndarray
    owners: tuple

    def key(self) -> bytes:
        """What a route planned under these columns depends on (for sharing legs)."""
        return np.concatenate([self.centres.ravel(), self.radii, self.tops]).tobytes()

    def containing(self, points) -> np.ndarray:
        """Per point (m, (N, 3)) and column, whether the column contains it: (N, C) bool."""
        p = np.atleast_2d(np.asarray(points, dtype=float))
        d = np.hypot(p[:, None, 0] - self.centres[None, :, 0], p[:, None, 1] - self.centres[None, :, 1])
        return (d < self.radii[None, :]) & (p[:, None, 2] < self.tops[None, :])

    def inside(self, points) -> np.ndarray:
        """Per point (m, (N, 3)), whether it is inside any column: (N,) bool."""
        return self.containing(points).any(axis=1)

    def crossing(self, a, b) -> np.ndarray:
        """Per segment ``a[k] -> b[k]`` (m, (E, 3) each), whether any point of it is inside a column: (E,) bool.

        Exact: the part of the segment below a column's top (linear in the segment's parameter), then the
        nearest horizontal approach to the centre over that part (quadratic).
        """
        a = np.atleast_2d(np.asarray(a, dtype=float))
        b = np.atleast_2d(np.asarray(b, dtype=float))
        d = b - a
        out = np.zeros(len(a), dtype=bool)
        for centre, radius, top in zip(self.centres, self.radii, self.tops):
            lo, hi = np.zeros(len(a)), np.ones(len(a))
            rising, falling = d[:, 2] > 0, d[:, 2] < 0
            with np.errstate(divide="ignore", invalid="ignore"):
                cross = (top - a[:, 2]) / d[:, 2]
            hi = np.where(rising, np.minimum(hi, cross), hi)
            lo = np.where(falling, np.maximum(lo, cross), lo)
            level = ~rising & ~falling
            below = np.where(level, a[:, 2] < top, lo < hi)
            r0 = a[:, :2] - centre
            dd = np.einsum("ij,ij->i", d[:, :2], d[:, :2])
            with np.errstate(divide="ignore", invalid="ignore"):
                s = np.where(dd > 0, -np.einsum("ij,ij->i", r0, d[:, :2]) / dd, lo)
            s = np.clip(s, lo, hi)
            nearest = np.hypot(r0[:, 0] + s * d[:, 0], r0[:, 1] + s * d[:, 1])
            out |= below & (nearest < radius)
        return out


def keep_outs(homes, need_h: np.ndarray, need_v: np.ndarray) -> list[Columns]:
    """Per vehicle, the columns of every other vehicle's home.

    homes: m, (V, 2); need_h, need_v: m, (V, V), the pairs' separations grown by the deconfliction's sampling
    margin (:func:`~flightops.planning.deconfliction.sampled_separations`); :data:`KEEP_OUT_ALLOWANCE` is added.
    A home within another's column gets no column against it: the two stand on the ground within the rule of
    each other, which no route can help, and :func:`~flightops.planning.deconfliction.deconflict` refuses them,
    naming the pair.
    """
    homes = np.asarray(homes, dtype=float).reshape(-1, 2)
    out = []
    for v in range(len(homes)):  # a home inside another's column: no route helps; the deconfliction says so
        others = [u for u in range(len(homes)) if u != v
                  and np.hypot(*(homes[u] - homes[v])) >= need_h[u, v] + KEEP_OUT_ALLOWANCE]
        out.append(Columns(centres=homes[others].reshape(-1, 2),
                           radii=np.array([need_h[u, v] for u in others], dtype=float) + KEEP_OUT_ALLOWANCE,
                           tops=np.array([need_v[u, v] for u in others], dtype=float) + KEEP_OUT_ALLOWANCE,
                           owners=tuple(others)))
    return out


def confined(config, columns: Columns | None):
    """A roadmap configuration whose links also keep out of ``columns`` (None: ``config`` itself)."""
    if columns is None or not len(columns.owners):
        return config
    rule = config.link_valid
    return replace(config, link_valid=lambda a, b: np.asarray(rule(a, b), dtype=bool) & ~columns.crossing(a, b))


def clear_of(is_clear, columns: Columns | None):
    """A trajectory clearance check that also refuses points inside ``columns`` (None: ``is_clear`` itself)."""
    if columns is None or not len(columns.owners):
        return is_clear
    return lambda points: np.asarray(is_clear(points), dtype=bool) & ~columns.inside(points)
