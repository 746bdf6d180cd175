"""Holds at rest points: the deconfliction's second enforcement, after start offsets.

When no start offset lets a vehicle keep the rule with the vehicles before it
(:func:`~flightops.planning.deconfliction.deconflict`), it may still pass if it waits *during* its flight:
it already stops at every target (Theorem 1's rest points, a hold of ``arrival.dwell``), and dwelling
longer at one of them before a conflict lets the other vehicle pass while it stands in the air out of
its way. :func:`hold_rescue` makes the ``rescue`` the deconfliction asks for; greedy and simple:

for each start offset to try (ascending; at most :data:`MAX_OFFSETS` of them; never one at which the
vehicle would wait on the ground under another's route, which no hold can move), find the first sample
at which it breaks the rule with an earlier vehicle, and lengthen the last target hold before that time
by the least multiple of ``step`` (up to :data:`MAX_EXTRA` s) that makes the first conflict come later
or vanish; repeat (at most :data:`MAX_HOLDS` times). A sortie stays within its battery budget (a hold
that would take it over is not tried). The held flight is the held trajectory sampled as the setpoint
table will be, so what is checked is what is flown; the fleet's check at the end covers it all.

The holds are applied to the vehicle's trajectories (:func:`extend_hold`: the hold segment lengthened,
everything after it later), so its setpoint tables and exports are re-made from them.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from flightops.planning import deconfliction as dc
from flightops.planning.trajectory import Segment, Trajectory

#: start offsets tried with holds, per vehicle
MAX_OFFSETS = 8
#: holds added per vehicle and offset
MAX_HOLDS = 6
#: s, the longest extra dwell at one target
MAX_EXTRA = 30.0


@dataclass(frozen=True)
class Hold:
    """An extra dwell: vehicle (0-based), sortie (0-based), the hold segment's index in that sortie's
    trajectory, its target, where (m, (3,)), from when (s, the sortie's own time) and how long (s)."""

    vehicle: int
    sortie: int
    segment: int
    target: int
    position: np.ndarray
    start: float
    extra: float

    def document(self) -> dict:
        return {"vehicle": self.vehicle + 1, "sortie": self.sortie + 1, "target": int(self.target),
                "position": [float(c) for c in self.position], "from_s": float(self.start),
                "extra_s": float(self.extra)}


def extend_hold(trajectory: Trajectory, segment: int, extra: float) -> Trajectory:
    """``trajectory`` with its hold segment ``segment`` ``extra`` s longer and every later segment later."""
    held = trajectory.segments[segment]
    if held.kind != "hold":
        raise ValueError(f"segment {segment} is a {held.kind}, not a hold")
    end = held.t0 + held.duration
    segments = tuple(
        s if k < segment else
        Segment(s.t0, s.duration + extra, s.coeffs, s.kind, s.target, s.waypoint) if k == segment else
        Segment(s.t0 + extra, s.duration, s.coeffs, s.kind, s.target, s.waypoint)
        for k, s in enumerate(trajectory.segments))
    times = np.where(np.asarray(trajectory.waypoint_times) >= end - 1e-12,
                     np.asarray(trajectory.waypoint_times) + extra, trajectory.waypoint_times)
    return replace(trajectory, segments=segments, waypoint_times=times)


def flight_of(trajectories, rate_hz: float, home, gap: float) -> dc.Flight:
    """The deconfliction's Flight of a vehicle's sortie trajectories, sampled as its setpoint tables are."""
    sorties = []
    for trajectory in trajectories:
        t, position = trajectory.sample(rate_hz)[:2]
        sorties.append((t, position))
    return dc.Flight(home=np.asarray(home, dtype=float)[:2], sorties=tuple(sorties), gap=float(gap))


def _sortie_starts(trajectories, gap: float) -> list[float]:
    """s, each sortie's first setpoint on the vehicle's own clock (its first sortie's at 0)."""
    starts, at = [], 0.0
    for trajectory in trajectories:
        starts.append(at)
        at += trajectory.duration + gap
    return starts


def _last_hold_before(trajectories, gap: float, own_time: float):
    """The (sortie, segment) of the last target hold that ends before ``own_time`` (s, own clock), or None."""
    best = None
    for sortie, (start, trajectory) in enumerate(zip(_sortie_starts(trajectories, gap), trajectories)):
        for index, s in enumerate(trajectory.segments):
            if s.kind == "hold" and s.target >= 0 and start + s.t0 + s.duration <= own_time:
                best = (sortie, index)
    return best


def hold_rescue(trajectories, homes, gaps, budgets, rate_hz: float, step: float = 0.5):
    """The ``rescue`` for :func:`~flightops.planning.deconfliction.deconflict` and what it holds.

    trajectories: per vehicle, its sorties' Trajectory tuple; homes: m, (V, 2); gaps: s per vehicle;
    budgets: s per vehicle (the longest sortie) or None. Returns ``(rescue, made)``: ``made[k]`` is
    ``(trajectories, holds)`` for each vehicle the rescue changed (its trajectories with the holds).
    """
    made: dict[int, tuple] = {}

    def rescue(k, flights, tracks, times, offsets, need_h, need_v):
        for offset in offsets[:MAX_OFFSETS]:
            current, holds = tuple(trajectories[k]), []
            flight = flight_of(current, rate_hz, homes[k], gaps[k])
            first = dc.first_conflict(times, tracks, dc.vehicle_track(flight, float(offset), times), need_h, need_v)
            while first is not None and len(holds) < MAX_HOLDS:
                where = _last_hold_before(current, gaps[k], float(times[first]) - float(offset))
                if where is None:
                    break
                sortie, segment = where
                progress = None
                for extra in np.arange(1, int(MAX_EXTRA / step) + 1) * step:
                    if budgets[k] is not None and current[sortie].duration + extra > budgets[k]:
                        break
                    trial = list(current)
                    trial[sortie] = extend_hold(current[sortie], segment, float(extra))
                    trial_flight = flight_of(trial, rate_hz, homes[k], gaps[k])
                    again = dc.first_conflict(times, tracks, dc.vehicle_track(trial_flight, float(offset), times),
                                              need_h, need_v)
                    if again is None or again > first:
                        progress = (tuple(trial), trial_flight, again, float(extra))
                        break
                if progress is None:
                    break
                s = current[sortie].segments[segment]
                holds.append(Hold(vehicle=k, sortie=sortie, segment=segment, target=int(s.target),
                                  position=np.asarray(s.coeffs)[:, 0].copy(), start=float(s.t0 + s.duration),
                                  extra=progress[3]))
                current, flight, first = progress[0], progress[1], progress[2]
            if first is None and holds:
                made[k] = (current, tuple(holds))
                return float(offset), flight
        return None

    rescue.most = MAX_HOLDS * MAX_EXTRA  # s a rescued vehicle's day may grow by: the search's clock covers it
    return rescue, made
