"""Landing a whole fleet from where it holds, deconflicted (Ctrl-C, or the fleet rule's "land all").

Landing every held vehicle straight down at once assumes the hold kept their *horizontal* separations.
A vertical one does not: a vehicle held above another's column (or above one that came down under its
path) lands on top of it. Found flying two x500s: one had come down under the other's path, the other,
held 0.5 m above that path, was landed straight down and touched down 0.81 m from it (two x500 radii
are 0.82 m).

:func:`plan_landing` makes a landing plan from the vehicles' positions and checks it:

- **the order**: vehicles already landing first (they come straight down), then the held ones from the
  lowest up; the higher ones hold while a lower one near them comes down;
- **the spot**: a vehicle lands where it holds if its column keeps every pair's separation (``s``) from
  where every vehicle before it in the order comes down (or stands on the ground); otherwise it first
  moves level, at its height, to the nearest spot that does (rings around it), by a level move that keeps
  ``s`` from every vehicle vertically closer than ``v`` at that height;
- **the waits**: a vehicle waits until each vehicle before it whose move or column comes within ``s``
  plus a margin of its own is on the ground (the fleet waits for it to be *down*, not for a planned
  time, so a slow landing only makes the wait longer);
- **the check**: every vehicle's track of the plan on one clock (held where it is until its turn, the
  level move, the descent at the landing speed, then on the ground) is checked by the plan's own
  brute-force pairwise check (:func:`flightops.separation.closest_approach`). A pair already closer than
  its rule when the landing begins is asked not to come closer than it is. A plan that fails the check
  with its waits is made fully sequential (each vehicle waits for every one before it) and checked again;
  if that fails too the plan is handed out with ``ok`` False and the fleet says so in its log.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from flightops.separation import Approach, closest_approach, pair_separations

#: m added to a pair's separation where a spot or a move is chosen (the vehicles' tracking error)
MARGIN = 0.1
#: s a vehicle is counted on the ground after its planned touchdown (its landing detection and disarm)
SETTLE = 2.0
#: s between the check's samples
CHECK_STEP = 0.02

AIR, LANDING, GROUND = "air", "landing", "ground"


@dataclass(frozen=True)
class LandingPlan:
    """A fleet's landing (:func:`plan_landing`). Per vehicle (0-based): ``spots`` (x, y) m where it comes down
    (None for one on the ground or landing already: it is not told), ``waits`` the vehicles that must be down
    before it goes; ``order`` the order of the plan; ``approach`` the check's closest approach, ``ok`` whether
    it keeps the rule; ``sequential`` whether the waits had to be made fully sequential."""

    spots: tuple
    waits: tuple
    order: tuple
    approach: Approach | None
    ok: bool
    sequential: bool

    def document(self) -> dict:
        return {"order": [k + 1 for k in self.order], "ok": self.ok, "sequential": self.sequential,
                "spots": [None if s is None else [float(s[0]), float(s[1])] for s in self.spots],
                "waits_for": [[j + 1 for j in w] for w in self.waits],
                "closest_approach": None if self.approach is None else self.approach.document()}


def _segment_points(a, b, count: int = 24) -> np.ndarray:
    return np.asarray(a, dtype=float)[:2] + np.linspace(0.0, 1.0, count)[:, None] * (
        np.asarray(b, dtype=float)[:2] - np.asarray(a, dtype=float)[:2])


def _least_distance(points_a: np.ndarray, points_b: np.ndarray) -> float:
    d = points_a[:, None, :] - points_b[None, :, :]
    return float(np.sqrt(np.min(np.sum(d * d, axis=-1))))


def _candidates(xy: np.ndarray, reach: float) -> np.ndarray:
    """The spots tried, nearest first: where it is, then rings 5 cm apart out to ``reach`` m, 32 points each."""
    rings = [xy[None, :]]
    angles = np.linspace(0.0, 2.0 * math.pi, 32, endpoint=False)
    for r in np.arange(0.05, reach + 1e-9, 0.05):
        rings.append(xy + r * np.column_stack([np.cos(angles), np.sin(angles)]))
    return np.vstack(rings)


def plan_landing(positions, states, separation, vertical_separation, move_speed: float,
                 landing_speed: float) -> LandingPlan:
    """The fleet's landing plan (module docstring).

    positions: m, (V, 3), where each vehicle is; states: per vehicle ``"air"`` (held: landed by the plan),
    ``"landing"`` (coming straight down already) or ``"ground"`` (stays where it is); separation,
    vertical_separation: m, one number or the pairs' (V, V) matrices; move_speed: m/s, the level move's peak
    speed; landing_speed: m/s, the descent's.
    """
    p = np.asarray(positions, dtype=float)
    count = len(p)
    s = pair_separations(separation, count)
    v = pair_separations(vertical_separation, count)
    landing = [k for k in range(count) if states[k] == LANDING]
    air = sorted((k for k in range(count) if states[k] == AIR), key=lambda k: (p[k, 2], k))
    order = landing + air
    final = {k: p[k, :2] for k in range(count) if states[k] != AIR}  # where each comes down (known so far)
    spots: list = [None] * count
    moves: dict[int, np.ndarray] = {k: _segment_points(p[k], p[k], 2) for k in range(count)}
    for k in air:
        others_final = [j for j in final if j != k]
        held = [j for j in air if j != k and j not in final]  # still holding where they are as k moves
        reach = 3.0 * float(max(s[k, j] for j in range(count) if j != k)) + 1.0
        best, best_slack = None, -math.inf
        for q in _candidates(p[k, :2], reach):
            slack = min((float(np.hypot(*(q - final[j]))) - s[k, j] - MARGIN for j in others_final), default=math.inf)
            if slack < best_slack:
                continue
            path = _segment_points(p[k], q)
            for j in held + others_final:
                at = p[j] if j in held else np.array([final[j][0], final[j][1], 0.0])
                if abs(at[2] - p[k, 2]) < v[k, j]:
                    slack = min(slack, _least_distance(path, at[None, :2]) - s[k, j] - MARGIN)
            if slack > best_slack:
                best, best_slack = q, slack
            if slack >= 0.0:
                break
        spots[k] = best
        final[k] = best
        moves[k] = _segment_points(p[k], best)
    waits = []
    for n, k in enumerate(order):
        if states[k] != AIR:
            waits.append(())
            continue
        waits.append(tuple(j for j in order[:n] if _least_distance(moves[k], moves[j]) < s[k, j] + MARGIN + 0.5))
    waits_by = {k: w for k, w in zip(order, waits)}
    plan = _checked(p, states, s, v, order, spots, waits_by, move_speed, landing_speed)
    sequential = False
    if plan is not None and not plan.ok():
        waits_by = {k: (tuple(order[:n]) if states[k] == AIR else ()) for n, k in enumerate(order)}
        plan = _checked(p, states, s, v, order, spots, waits_by, move_speed, landing_speed)
        sequential = True
    return LandingPlan(tuple(spots), tuple(waits_by.get(k, ()) for k in range(count)), tuple(order), plan,
                       plan is None or plan.ok(), sequential)


def _checked(p, states, s, v, order, spots, waits, move_speed, landing_speed) -> Approach | None:
    """The plan's tracks on one clock, checked pair by pair (None: fewer than two vehicles)."""
    count = len(p)
    if count < 2:
        return None
    starts, knots = {}, {}
    for k in order:
        begin = max((starts[j][1] for j in waits[k]), default=0.0)
        if states[k] == AIR:
            goal = np.array([spots[k][0], spots[k][1], p[k, 2]])
            distance = float(np.linalg.norm(goal - p[k]))
            move = max(1.0, 1.875 * distance / move_speed) if distance > 1e-9 else 0.0
        else:
            goal, move = p[k], 0.0
        descent = max(0.0, p[k, 2]) / landing_speed + 0.5
        end = begin + move + descent
        starts[k] = (begin, end + SETTLE)
        ground = np.array([goal[0], goal[1], 0.0])
        knots[k] = ([begin, begin + move, end], [p[k], goal, ground])
    horizon = max(e for _, e in starts.values()) + 1.0
    times = np.arange(0.0, horizon + CHECK_STEP, CHECK_STEP)
    tracks = np.empty((count, len(times), 3))
    for k in range(count):
        if k not in knots:
            tracks[k] = p[k]
            continue
        kt, kp = knots[k]
        kp = np.array(kp)
        for axis in range(3):
            tracks[k, :, axis] = np.interp(times, kt, kp[:, axis])
    need = s.copy()
    for a in range(count):  # a pair already breaking its rule must only not come closer than it is
        for b in range(a + 1, count):
            d = p[a] - p[b]
            horizontal = float(np.hypot(d[0], d[1]))
            if abs(d[2]) < v[a, b] and horizontal < s[a, b]:
                need[a, b] = need[b, a] = max(0.0, horizontal - 0.02)
    return closest_approach(times, tracks, need, v)
