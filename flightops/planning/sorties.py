"""Battery sorties (eq. 7's T(Pi) <= T_ad): the tour split into flights that each fit a battery.

Eq. 7 bounds the mission's time by an admissible ``T_ad``; a real vehicle's bound is its
endurance on one battery. With ``vehicle.endurance`` (s) and ``vehicle.reserve`` (the share kept
in hand, default 0.2) each flight may last at most ``budget = endurance (1 - reserve)``; a mission
longer than that is flown as several *sorties*, each taking off from home and landing there.

The split is Prins' *Split* (route first, cluster second; Prins 2004, "A simple and effective
evolutionary algorithm for the vehicle routing problem"): the targets keep the order of the
optimised tour, and a dynamic programme over that order finds the cut points that minimise the
mission's time -- the sorties' flight times plus ``vehicle.swap_time`` for each -- subject to each
fitting the budget: exact for the given order, O(T k) for sorties of at most k targets.

It needs the legs' durations. The trajectory holds at every target (zero velocity, Theorem 1's
stop), so a sortie's trajectory is the concatenation of its legs (home -> first target, target
-> next target, last target -> home), each planned alone:

* a leg between consecutive targets is read off the whole tour's trajectory (the differences of
  its arrival times);
* a leg from or to home is first *estimated* (rest to rest along the roadmap's shortest path at
  the limits, :func:`rest_to_rest_time`), and planned exactly once a split uses it as a sortie's
  first or last leg; the split is repeated until every leg it uses is exact, and every sortie is
  then planned whole and checked against the budget. The cut is optimal for the estimates of the
  legs it does not use; planning every home leg exactly (2T trajectories) cost 15 s on a
  251-target scene, the estimates a few.

A target whose own round trip (home -> target, hold, -> home) exceeds the budget cannot be
visited on any battery: :func:`split_order` names it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from flightops.errors import PlanningError

#: the default share of the endurance kept in reserve
DEFAULT_RESERVE = 0.2


@dataclass(frozen=True)
class Sortie:
    """One flight of a split mission.

    index: 1-based. targets: target indices in visiting order. tour, trajectory, setpoints: as a
    whole plan's (the sortie's own waypoints, Theorem 1 trajectory and sampled setpoints).
    """

    index: int
    targets: np.ndarray
    tour: object
    trajectory: object
    setpoints: object

    @property
    def duration(self) -> float:
        return float(self.trajectory.duration)


def budget(endurance: float, reserve: float) -> float:
    """The longest flight (s) a battery allows: endurance minus the reserve."""
    return float(endurance) * (1.0 - float(reserve))


def rest_to_rest_time(length: float, max_speed: float, max_acceleration: float) -> float:
    """The shortest time (s) to move ``length`` m from rest to rest within the limits (trapezoid or triangle)."""
    if length <= 0.0:
        return 0.0
    if length >= max_speed * max_speed / max_acceleration:
        return length / max_speed + max_speed / max_acceleration
    return 2.0 * math.sqrt(length / max_acceleration)


def split_order(out_legs: np.ndarray, between_legs: np.ndarray, back_legs: np.ndarray, limit: float,
                source: str = "<mission>", overhead: float = 0.0) -> list[tuple[int, int]]:
    """Prins' Split: cut the visiting order into sorties of least total time, each <= ``limit``.

    Parameters
    ----------
    out_legs : s, shape (T,): home -> the i-th target of the order (with its hold).
    between_legs : s, shape (T-1,): the i-th target -> the next (with the next one's hold).
    back_legs : s, shape (T,): the i-th target -> home.
    limit : s, the budget of one sortie.
    overhead : s counted for every sortie (landing, battery swap, take-off: ``vehicle.swap_time``),
        so that a short extra sortie is not free.

    Returns
    -------
    list of (first, last)
        Positions in the order (inclusive) of each sortie, in flying order.

    Raises
    ------
    PlanningError
        Naming the first target (by its position in the order) whose round trip exceeds ``limit``.
    """
    out_legs = np.asarray(out_legs, dtype=float)
    back_legs = np.asarray(back_legs, dtype=float)
    between_legs = np.asarray(between_legs, dtype=float)
    count = len(out_legs)
    if count == 0:
        return []
    alone = out_legs + back_legs
    if np.any(alone > limit):
        k = int(np.argmax(alone > limit))
        raise PlanningError(f"{source}: the target visited {k + 1}. needs a flight of {alone[k]:.1f} s on its own "
                            f"(out, hold and back), more than a battery allows ({limit:.1f} s = vehicle.endurance "
                            f"less vehicle.reserve); raise vehicle.endurance or move the start closer")
    best = np.full(count + 1, math.inf)
    best[0] = 0.0
    cut = np.full(count + 1, -1, dtype=int)
    for first in range(count):
        if not math.isfinite(best[first]):
            continue
        load = out_legs[first]
        for last in range(first, count):
            if last > first:
                load += between_legs[last - 1]
            if load > limit:
                break
            total = load + back_legs[last]
            if total <= limit and best[first] + total + overhead < best[last + 1]:
                best[last + 1] = best[first] + total + overhead
                cut[last + 1] = first
    sorties = []
    end = count
    while end > 0:
        first = int(cut[end])
        sorties.append((first, end - 1))
        end = first
    return sorties[::-1]
