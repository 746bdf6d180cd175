"""The start offsets no delay can save: a later vehicle against an earlier one standing on the ground.

A vehicle on the ground at its home is a fixed point while it waits for its start, between its
sorties and after its last landing (:func:`~flightops.planning.deconfliction.vehicle_track`). So,
for a later vehicle ``k`` and an earlier vehicle ``j`` whose start offset is already fixed, two
things decide offsets of ``k`` without evaluating them one by one:

A. ``j`` passes within the pair's (margin-grown) separations of ``k``'s ground point at some fleet
   samples; every offset at which ``k`` stands on that point at one of those samples fails;
B. ``k``'s own path (on its own clock, offset 0) passes within them of ``j``'s ground point during
   some intervals; every offset that puts such an interval over a sample where ``j`` stands on
   that point fails.

Both are "a grid sample ``t_i`` of a fixed run of samples, with ``t_i - offset`` inside an open
interval of the later vehicle's own clock", answered for all offsets at once (:func:`blocked`).
The pruning is *exact on the safe side*: an offset is only marked when the brute-force check of
:func:`~flightops.planning.deconfliction.deconflict` would find a conflict there (the intervals
are shrunk by :data:`TIME_EPS` and the separations by :data:`LENGTH_EPS` against rounding), so the
search that skips the marked offsets returns the same offsets as the plain search wherever that
succeeds, and when every offset is marked the fleet is refused at once, saying why.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

#: s, how far an own-clock interval is shrunk before it marks an offset (rounding of ``t - offset``)
TIME_EPS = 1e-6
#: m, how far the separations are shrunk for the continuous path test (rounding of the interpolation)
LENGTH_EPS = 1e-6


@dataclass(frozen=True)
class Spell:
    """An interval (start, end) s, open, possibly infinite, when a vehicle stands still at ``point`` (m, (3,)) on
    the ground; ``kind`` says which ("before its take-off", "between its sorties", "after its landing")."""

    start: float
    end: float
    point: np.ndarray
    kind: str


@dataclass(frozen=True)
class Cause:
    """Why some offsets fail whatever else happens (for the refusal's message).

    later, earlier: 0-based vehicles; moving: True when it is the later vehicle's path over the earlier one's
    home (B), False when the earlier one's path passes over the later one's home (A); time: s, fleet time (A) or
    the later vehicle's own time from its first setpoint (B); flying: m (3,), the passing vehicle's position;
    standing: m (3,), the grounded one's; horizontal, vertical: m; kind: the grounded vehicle's spell.
    """

    later: int
    earlier: int
    moving: bool
    time: float
    flying: np.ndarray
    standing: np.ndarray
    horizontal: float
    vertical: float
    kind: str

    def describe(self) -> str:
        fly, stand = (self.later, self.earlier) if self.moving else (self.earlier, self.later)
        when = (f"{self.time:.2f} s after its first setpoint" if self.moving else f"at t = {self.time:.2f} s")
        x, y = self.standing[:2]
        return (f"vehicle {fly + 1}'s route passes {self.horizontal:.2f} m from vehicle {stand + 1}'s home "
                f"({x:.2f}, {y:.2f}) at {self.flying[2]:.2f} m height {when}, when vehicle {stand + 1} is on the "
                f"ground there ({self.kind})")


def spells(knots, home) -> list[Spell]:
    """The ground spells of a vehicle from its track's knots ``(kt s (K,), kp m (K, 3))`` (None: no flight)."""
    ground = np.array([float(home[0]), float(home[1]), 0.0])
    if knots is None:
        return [Spell(-math.inf, math.inf, ground, "all day: it does not fly")]
    kt, kp = knots
    out = [Spell(-math.inf, float(kt[0]), ground, "before its take-off")]
    for i in range(len(kt) - 1):
        if kt[i + 1] > kt[i] and kp[i, 2] == 0.0 and np.array_equal(kp[i], kp[i + 1]):
            out.append(Spell(float(kt[i]), float(kt[i + 1]), kp[i].copy(), "between its sorties"))
    out.append(Spell(float(kt[-1]), math.inf, kp[-1].copy(), "after its landing"))
    return out


def runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """The runs ``(first, last)`` of consecutive True samples."""
    padded = np.concatenate([[False], np.asarray(mask, dtype=bool), [False]])
    edges = np.flatnonzero(np.diff(padded.astype(np.int8)))
    return [(int(a), int(b) - 1) for a, b in zip(edges[::2], edges[1::2])]


def blocked(offsets: np.ndarray, times: np.ndarray, run: tuple[int, int], start: float, end: float) -> np.ndarray:
    """Per offset, whether some sample ``times[i]``, ``run[0] <= i <= run[1]``, has ``times[i] - offset`` in the
    open interval (start, end) shrunk by :data:`TIME_EPS` (``times``: the uniform fleet clock)."""
    first, dt = float(times[0]), float(times[1] - times[0]) if len(times) > 1 else 1.0
    with np.errstate(invalid="ignore"):
        lo = np.floor((offsets + (start + TIME_EPS) - first) / dt) + 1.0
        hi = np.ceil((offsets + (end - TIME_EPS) - first) / dt) - 1.0
    lo = np.maximum(np.nan_to_num(lo, nan=-np.inf), run[0])
    hi = np.minimum(np.nan_to_num(hi, nan=np.inf), run[1])
    ok = lo <= hi
    if ok.any():  # check the end points against the real clock: never mark on a rounding of the index
        i_lo = np.clip(lo, 0, len(times) - 1).astype(int)
        i_hi = np.clip(hi, 0, len(times) - 1).astype(int)
        ok &= (times[i_lo] - offsets > start + TIME_EPS / 2) & (times[i_hi] - offsets < end - TIME_EPS / 2)
    return ok


def near_point(track: np.ndarray, point: np.ndarray, need_h: float, need_v: float) -> np.ndarray:
    """Per sample, whether ``track`` (m, (S, 3)) breaks the rule against a vehicle standing at ``point``, with the
    arithmetic of :func:`flightops.separation.closest_approach`."""
    d = track - point
    return (np.abs(d[:, 2]) < need_v) & (np.hypot(d[:, 0], d[:, 1]) < need_h)


def path_intervals(knots, home, point: np.ndarray, need_h: float, need_v: float) -> list[tuple[float, float]]:
    """The open intervals of a vehicle's own time (s) when its track (``knots``, linear between them, on the ground
    at ``home`` before and at the last knot after) is within ``need_h`` horizontally and ``need_v`` vertically of
    ``point``, exactly for the piecewise-linear track, with the separations shrunk by :data:`LENGTH_EPS`."""
    radius, half = need_h - LENGTH_EPS, need_v - LENGTH_EPS
    ground = np.array([float(home[0]), float(home[1]), 0.0])

    def inside(p) -> bool:
        d = p - point
        return bool(abs(d[2]) < half and math.hypot(d[0], d[1]) < radius)

    if knots is None:
        return [(-math.inf, math.inf)] if inside(ground) else []
    kt, kp = knots
    r0 = kp[:-1] - point
    d = kp[1:] - kp[:-1]
    a = d[:, 0] ** 2 + d[:, 1] ** 2
    b = 2.0 * (r0[:, 0] * d[:, 0] + r0[:, 1] * d[:, 1])
    c = r0[:, 0] ** 2 + r0[:, 1] ** 2 - radius ** 2
    lo, hi = np.zeros(len(d)), np.ones(len(d))
    disc = b * b - 4.0 * a * c
    moving = a > 1e-18
    with np.errstate(invalid="ignore", divide="ignore"):
        root = np.sqrt(np.maximum(disc, 0.0))
        s1, s2 = (-b - root) / (2.0 * a), (-b + root) / (2.0 * a)
    lo = np.where(moving, np.maximum(lo, s1), lo)
    hi = np.where(moving, np.minimum(hi, s2), hi)
    empty = np.where(moving, disc <= 0.0, c >= 0.0)
    climbing = np.abs(d[:, 2]) > 1e-18
    with np.errstate(invalid="ignore", divide="ignore"):
        z1, z2 = (-half - r0[:, 2]) / d[:, 2], (half - r0[:, 2]) / d[:, 2]
    lo = np.where(climbing, np.maximum(lo, np.minimum(z1, z2)), lo)
    hi = np.where(climbing, np.minimum(hi, np.maximum(z1, z2)), hi)
    empty |= ~climbing & (np.abs(r0[:, 2]) >= half)
    empty |= ~(lo < hi) | ~(kt[1:] > kt[:-1])
    span = kt[1:] - kt[:-1]
    pieces = [(float(kt[i] + lo[i] * span[i]), float(kt[i] + hi[i] * span[i])) for i in np.flatnonzero(~empty)]
    if inside(ground):
        pieces.insert(0, (-math.inf, float(kt[0])))
    if inside(kp[-1]):
        pieces.append((float(kt[-1]), math.inf))
    merged: list[list[float]] = []
    for start, end in pieces:  # touching pieces (at a knot) are one interval: do not shrink a gap into them
        if merged and start <= merged[-1][1]:
            merged[-1][1] = max(merged[-1][1], end)
        else:
            merged.append([start, end])
    return [(s, e) for s, e in merged]
