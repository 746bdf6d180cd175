"""A fleet's separation in space and time: every vehicle's flight on one clock, the check, the offsets.

The rule (``fleet.separation`` s, ``fleet.vertical_separation`` v): two vehicles conflict at a
time when their centres are closer than ``s`` horizontally *and* less than ``v`` apart
vertically. Each pair may have its own ``s`` (a fleet of different vehicles: the sum of the two
bodies' radii plus a margin); every function here takes ``separation`` as one number or as a
symmetric (V, V) matrix of the pairs' separations. A vehicle may pass closer than ``s`` only at least ``v`` below or above the other
(below a Crazyflie the downwash reaches about 0.5 m). The rule is the same for both, so it is
symmetric: "a vehicle below another must be at least v below".

**One clock.** Fleet time 0 is when the vehicles that start at once begin their setpoint files.
Each vehicle's whole day is put on that clock (:func:`vehicle_track`): on the ground at its home
(z = 0) until its take-off, the take-off straight up to its first setpoint, each sortie's
setpoints, the landing straight down, the battery swap on the ground, and so on; after its last
landing it stays on the ground at home. The take-off and landing are timed as the executor flies
them by default (``flightops/fly/preflight.py``: up at 0.5 m/s, down at 0.3 m/s, at least 2 s
each, and 1 s settling before the setpoints begin), written here from those figures because
planning imports nothing from ``fly``. A vehicle's *start offset* delays all of that: it waits
on the ground at home (flightops.fly.fleet holds its take-off until then).

**The check** (:func:`closest_approach`) knows nothing of the planner: it takes the vehicles'
positions sampled on one time grid and compares every pair at every sample (brute force, one
numpy array per pair). It reports the pair, time and place of the closest approach: the
smallest horizontal distance among the samples where the two are vertically closer than ``v``.
Between two samples the relative position moves at most ``v_rel dt`` (v_rel the largest relative
speed), so :func:`deconflict` asks for ``s + v_rel dt / 2`` (and ``v`` likewise) at the samples.

**Enforcement** (:func:`deconflict`), simplest robust first: priority order, vehicle 1 starts at
0; each next vehicle gets the smallest start offset (a multiple of ``step``) at which it keeps
the rule with every vehicle before it (the pairs among those are kept already, so a candidate is
compared with them only). A vehicle on the ground at its home is a fixed point while it waits,
between its sorties and after its last landing, so before trying offsets one by one
:mod:`.ground_conflicts` marks every offset at which the later vehicle would stand at its home
while an earlier one passes over it, or would pass over an earlier one's home while that one
stands there; those are skipped (exactly: each fails the check), and when none is left the fleet
is refused at once (after the rescue below, if one is given), saying which route passes over which
home, when, and why no delay helps (a home within ``s`` of another's is one such case). Otherwise the error names the pair, the time
and the place of the closest approach at the best offset tried, and the offsets ruled out and why.
``prune=False`` is the plain search, the reference the pruned one is tested against.

What keeps the ground case rare is upstream: each fleet vehicle's route keeps out of the column
above every other vehicle's home (:mod:`.home_columns`, in :func:`~flightops.planning.fleet.plan_fleet`),
so a vehicle standing at its home is never flown over within the rule. When a vehicle fits no
offset, a ``rescue`` may be asked for: in a fleet plan, holds at its rest points
(:mod:`.holds`: it dwells longer at a target before a conflict). Not built: altitude layers and
replanning a later vehicle's route around the earlier ones' flights in time.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from flightops.errors import PlanningError
from flightops.planning import ground_conflicts as gc
from flightops.separation import Approach, closest_approach, pair_separations  # noqa: F401 (the check)

#: the executor's defaults (flightops/fly/preflight.py, executor.py), written from them
TAKEOFF_SPEED = 0.5  # m/s
LANDING_SPEED = 0.3  # m/s
MIN_MOVE_TIME = 2.0  # s, the shortest take-off or landing
TAKEOFF_SETTLE = 1.0  # s at the first setpoint before the setpoints begin


def takeoff_time(height: float) -> float:
    """s from leaving the ground to the first setpoint's time (the climb and the settling)."""
    return max(MIN_MOVE_TIME, float(height) / TAKEOFF_SPEED) + TAKEOFF_SETTLE


def landing_time(height: float) -> float:
    """s from the last setpoint to the ground."""
    return max(MIN_MOVE_TIME, float(height) / LANDING_SPEED)


@dataclass(frozen=True)
class Flight:
    """One vehicle's flights for the clock: home (x, y) m, and each sortie's (t s, position m (n, 3)).

    ``gap`` s: from one sortie's last setpoint to the next one's first (``vehicle.swap_time``, at
    least a landing and a take-off).
    """

    home: np.ndarray
    sorties: tuple
    gap: float

    def span(self) -> float:
        """s from the first sortie's first setpoint to the last one's last."""
        return float(sum(t[-1] for t, _ in self.sorties) + self.gap * (len(self.sorties) - 1))

    def first_height(self) -> float:
        return float(self.sorties[0][1][0, 2]) if self.sorties else 0.0


#: s a turnaround takes beyond :func:`landing_time` and :func:`takeoff_time` (the executor's defaults, written from
#: them): the landing's tail (its 0.5 s speed ramp and the 5 cm below the ground it aims at, 0.67 s), its landed
#: detection (still for 0.3 s), the next flight's preflight before it arms (1.0 s of state), and 0.23 s of room.
#: Without it a sortie after a short swap began 1.1 s late (the crazyflie lab: 6.1 s flown against a 5.0 s gap).
TURNAROUND = 2.2


def gap_between(swap_time: float, height: float) -> float:
    """The time between two sorties (s, from one's last setpoint to the next one's first): the swap time, but never
    less than a landing, its detection, the next preflight and a take-off (:data:`TURNAROUND`)."""
    return max(float(swap_time), landing_time(height) + TURNAROUND + takeoff_time(height))


def track_knots(flight: Flight, offset: float):
    """The knots ``(kt s (K,), kp m (K, 3))`` of the vehicle's track with its start delayed by ``offset`` s, or None
    if it does not fly: ground -> first setpoint (take-off), the setpoints, last setpoint -> the ground below it
    (landing), per sortie; :func:`vehicle_track` is linear between them and on the ground at home outside them."""
    ground = np.array([flight.home[0], flight.home[1], 0.0])
    knots_t, knots_p = [], []
    begin = float(offset)
    for t, pos in flight.sorties:
        t = np.asarray(t, dtype=float)
        pos = np.asarray(pos, dtype=float)
        first, last = pos[0], pos[-1]
        up = takeoff_time(first[2])
        knots_t += [[begin - up], [begin - TAKEOFF_SETTLE]]
        knots_p += [[first * [1, 1, 0] + ground * [0, 0, 1]], [first]]
        knots_t.append(begin + t)
        knots_p.append(pos)
        end = begin + t[-1]
        knots_t.append([end + landing_time(last[2])])
        knots_p.append([np.array([last[0], last[1], 0.0])])
        begin = end + flight.gap
    if not knots_t:
        return None
    kt = np.concatenate([np.atleast_1d(np.asarray(k, dtype=float)) for k in knots_t])
    kp = np.vstack([np.atleast_2d(np.asarray(k, dtype=float)) for k in knots_p])
    return kt, kp


def vehicle_track(flight: Flight, offset: float, times: np.ndarray) -> np.ndarray:
    """Where the vehicle is (m, shape (len(times), 3)) at each fleet time, with its start delayed by ``offset`` s.

    Linear between the knots (:func:`track_knots`); on the ground at home outside its flights.
    """
    ground = np.array([flight.home[0], flight.home[1], 0.0])
    knots = track_knots(flight, offset)
    if knots is None:
        return np.broadcast_to(ground, (len(times), 3)).copy()
    kt, kp = knots
    out = np.empty((len(times), 3))
    for axis in range(3):
        out[:, axis] = np.interp(times, kt, kp[:, axis], left=ground[axis], right=kp[-1, axis])
    return out


def fleet_clock(flights, offsets, rate_hz: float) -> np.ndarray:
    """The sample times (s) covering every vehicle from its first take-off to its last landing."""
    first = min(float(o) - takeoff_time(f.first_height()) for f, o in zip(flights, offsets)) - 1.0
    last = max(float(o) + f.span() + landing_time(10.0) for f, o in zip(flights, offsets)) + 1.0
    step = 1.0 / float(rate_hz)
    return first + np.arange(int(math.ceil((last - first) / step)) + 1) * step


def check_fleet(flights, offsets, separation, vertical_separation: float, rate_hz: float) -> Approach:
    """The check over the whole fleet with these start offsets, on a clock at ``rate_hz`` (``separation``: m,
    one number or the pairs' matrix)."""
    times = fleet_clock(flights, offsets, rate_hz)
    tracks = np.stack([vehicle_track(f, o, times) for f, o in zip(flights, offsets)])
    return closest_approach(times, tracks, separation, vertical_separation)


def sampled_separations(separation, vertical_separation, rate_hz: float, max_speed: float):
    """The pairs' (V, V) separations and vertical separations (m, matrices) as the samples on a clock at ``rate_hz``
    must keep them: grown by ``max_speed / rate_hz`` (2 v_max dt / 2: what the distance may lose between samples)."""
    margin = max_speed * (1.0 / rate_hz)
    return np.asarray(separation, dtype=float) + margin, np.asarray(vertical_separation, dtype=float) + margin


def deconflict(flights, separation, vertical_separation: float, rate_hz: float, max_speed: float,
               step: float = 0.5, source: str = "<mission>", prune: bool = True,
               rescue=None) -> tuple[list[float], Approach]:
    """Start offsets (s) that keep the rule, in priority order, and the check's closest approach.

    separation: m, one number or the pairs' (V, V) matrix; max_speed: m/s, the fastest vehicle's limit.
    ``prune``: skip the offsets :mod:`.ground_conflicts` proves hopeless (a vehicle on the ground in the way)
    and compare each candidate with the earlier vehicles only; False is the plain search (every offset,
    the whole fleet's check each time), kept as the reference: both give the same offsets.
    ``rescue``: the second enforcement, asked when a vehicle fits no offset (:func:`.holds.hold_rescue`):
    ``rescue(k, flights, tracks, times, offsets_to_try, need_h, need_v)`` returns ``(offset, flight)`` (vehicle
    ``k``'s flight changed, e.g. with longer holds) that keeps the rule with the earlier ones, or None.
    Raises PlanningError naming the pair, the time and the place when a vehicle fits no offset.
    """
    flights = list(flights)
    count = len(flights)
    pairs = pair_separations(separation, count)
    verticals = pair_separations(vertical_separation, count)
    need_h, need_v = sampled_separations(pairs, verticals, rate_hz, max_speed)
    horizon = sum(f.span() + takeoff_time(f.first_height()) + landing_time(f.first_height()) + f.gap
                  for f in flights) + step
    longest = [0.0] + [horizon] * (count - 1)
    times = fleet_clock(flights, longest, rate_hz)
    if rescue is not None:  # room for what a rescue may add to a day (the same grid, longer)
        times = times[0] + np.arange(len(times) + int(math.ceil(getattr(rescue, "most", 0.0) * rate_hz))) * (
            1.0 / float(rate_hz))
    candidates = np.arange(0.0, horizon + step, step)
    offsets = [0.0]
    tracks = [vehicle_track(flights[0], 0.0, times)]
    for k in range(1, count):
        chosen, least_bad = None, None
        hopeless, causes = (_hopeless(flights, offsets, tracks, k, times, candidates, need_h, need_v) if prune
                            else (np.zeros(len(candidates), bool), []))
        for offset in candidates[~hopeless]:
            candidate = vehicle_track(flights[k], float(offset), times)
            approach = (_against_earlier(times, tracks, candidate, need_h, need_v) if prune else
                        closest_approach(times, np.stack(tracks + [candidate]), need_h[:k + 1, :k + 1],
                                         need_v[:k + 1, :k + 1]))
            if approach.ok():
                chosen = float(offset)
                break
            if least_bad is None or approach.horizontal - approach.required > least_bad.horizontal - least_bad.required:
                least_bad = approach
        if chosen is None and rescue is not None:  # never before take-off: a hold cannot move the waiting
            waiting = np.zeros(len(candidates), dtype=bool)
            for _, cause, marked in causes:
                if not cause.moving and cause.kind == "before its take-off":
                    waiting |= marked
            found = rescue(k, flights, tracks, times, candidates[~waiting], need_h, need_v)
            if found is not None:
                chosen, flights[k] = float(found[0]), found[1]
        if chosen is None and hopeless.all():
            _refuse_hopeless(source, k, causes, candidates, pairs, verticals)
        if chosen is None:
            a, b = least_bad.pair
            raise PlanningError(
                f"{source}: the fleet cannot be deconflicted by delaying vehicle {k + 1}'s start: closest, "
                f"{least_bad.describe()} (their separation {pairs[a, b]:g} m, vertical separation "
                f"{verticals[a, b]:g} m){_ruled_out(causes, candidates, '; no other start offset can help: ')}; move "
                "their homes apart (fleet.homes, or vehicles[k].home) or lower the separations")
        offsets.append(chosen)
        tracks.append(vehicle_track(flights[k], chosen, times))
    final = check_fleet(flights, offsets, pairs, verticals, rate_hz)
    if not final.ok():  # cannot happen unless the search above is wrong: never hand it out
        raise PlanningError(f"{source}: the deconflicted fleet fails its check ({final.describe()}); "
                            "report this as a bug")
    return offsets, final


def first_conflict(times, tracks, candidate, need_h, need_v) -> int | None:
    """The first sample at which a candidate track (vehicle ``len(tracks)``) breaks the rule with an earlier
    vehicle's track (the arithmetic of :func:`closest_approach`), or None."""
    k = len(tracks)
    first = None
    for j, track in enumerate(tracks):
        d = track - candidate
        bad = np.flatnonzero((np.abs(d[:, 2]) < need_v[j, k]) & (np.hypot(d[:, 0], d[:, 1]) < need_h[j, k]))
        if len(bad) and (first is None or bad[0] < first):
            first = int(bad[0])
    return first


def _against_earlier(times, tracks, candidate, need_h, need_v) -> Approach:
    """The check of a candidate track (the vehicle ``k = len(tracks)``) against each earlier vehicle's: the pairs
    among the earlier ones keep the rule already. When it fails, the Approach is the one the whole fleet's check
    would report (the pair with the least slack, the first on a tie); ``min_distance`` and ``conflicts`` are the
    candidate's pairs' only."""
    k = len(tracks)
    best = None
    for j, track in enumerate(tracks):
        found = closest_approach(times, np.stack([track, candidate]), float(need_h[j, k]), float(need_v[j, k]))
        found = replace(found, pair=(j, k))
        key = (found.horizontal - found.required, 0.0) if math.isfinite(found.horizontal) else \
            (math.inf, float(np.linalg.norm(found.positions[0] - found.positions[1])))
        if best is None or key < best[0]:
            best = (key, found)
    return best[1]


def _hopeless(flights, offsets, tracks, k, times, candidates, need_h, need_v):
    """Per candidate offset of vehicle ``k``, whether a vehicle standing on the ground rules it out
    (:mod:`.ground_conflicts`, cases A and B), and the causes that do: (the offsets it rules out first, the
    cause, all the offsets it rules out), one per run."""
    own = track_knots(flights[k], 0.0)
    mine = gc.spells(own, flights[k].home)
    hopeless = np.zeros(len(candidates), dtype=bool)
    causes = []
    for j, track in enumerate(tracks):
        h, v = float(need_h[j, k]), float(need_v[j, k])
        for spell in mine:  # A: j passes over k's ground point while k stands on it
            close = gc.near_point(track, spell.point, h, v)
            for run in gc.runs(close):
                marked = gc.blocked(candidates, times, run, spell.start, spell.end)
                if marked.any():
                    i = run[0] + int(np.argmin(np.hypot(*(track[run[0]:run[1] + 1, :2] - spell.point[:2]).T)))
                    causes.append((marked & ~hopeless, _cause(k, j, False, times[i], track[i], spell), marked))
                    hopeless |= marked
        for spell in gc.spells(track_knots(flights[j], offsets[j]), flights[j].home):  # B: k over j's ground point
            standing = np.all(track == spell.point, axis=1) & (times > spell.start) & (times < spell.end)
            intervals = gc.path_intervals(own, flights[k].home, spell.point, h, v)
            for run in gc.runs(standing):
                for start, end in intervals:
                    marked = gc.blocked(candidates, times, run, start, end)
                    if marked.any():
                        first, last = max(start, times[0] - candidates[-1]), min(end, times[-1])
                        at = np.linspace(first, last, 41)[1:-1]
                        path = vehicle_track(flights[k], 0.0, at)
                        i = int(np.argmin(np.hypot(*(path[:, :2] - spell.point[:2]).T)))
                        causes.append((marked & ~hopeless, _cause(k, j, True, at[i], path[i], spell), marked))
                        hopeless |= marked
    return hopeless, causes


def _cause(later, earlier, moving, time, flying, spell) -> gc.Cause:
    d = flying - spell.point
    return gc.Cause(later=later, earlier=earlier, moving=moving, time=float(time), flying=np.asarray(flying),
                    standing=spell.point, horizontal=float(np.hypot(d[0], d[1])), vertical=float(abs(d[2])),
                    kind=spell.kind)


def _ruled_out(causes, candidates, lead: str) -> str:
    """The offsets each cause rules out, in words ('' without any): ``lead`` then 'at offsets a to b s, why; ...'."""
    parts = [f"at offsets {candidates[m][0]:g} to {candidates[m][-1]:g} s, {cause.describe()}"
             for m, cause, _ in causes if m.any()]
    return f"{lead}{'; '.join(parts)}" if parts else ""


def _refuse_hopeless(source, k, causes, candidates, pairs, verticals) -> None:
    """Raise the PlanningError of a vehicle no start offset can help: each cause, with the offsets it rules out."""
    worst = min((c for m, c, _ in causes if m.any()), key=lambda c: c.horizontal - pairs[c.earlier, c.later])
    a, b = worst.earlier, worst.later
    positions = np.array([worst.flying, worst.standing] if not worst.moving else [worst.standing, worst.flying])
    raise PlanningError(
        f"{source}: the fleet cannot be deconflicted by delaying vehicle {k + 1}'s start: no start offset from "
        f"{candidates[0]:g} to {candidates[-1]:g} s can help, because at each one vehicle {k + 1} would meet a "
        f"vehicle standing on the ground at its home{_ruled_out(causes, candidates, ': ')}. Closest, vehicles "
        f"{a + 1} and {b + 1}: {worst.horizontal:.3f} m apart horizontally, {worst.vertical:.3f} m vertically, at "
        f"({', '.join(f'{c:.2f}' for c in positions[0])}) and ({', '.join(f'{c:.2f}' for c in positions[1])}) "
        f"(their separation {pairs[a, b]:g} m, vertical separation {verticals[a, b]:g} m); move the homes apart "
        "or away from the other vehicles' routes (fleet.homes, or vehicles[k].home), or lower the separations")


@dataclass(frozen=True)
class PathApproach:
    """Where two vehicles' *paths* come nearest to breaking the rule, whatever the time (:func:`paths_apart`).

    pair: 0-based; positions: m, shape (2, 3), a point of each path; horizontal, vertical: m, their
    distances; required: m, the pair's separation.
    """

    pair: tuple[int, int]
    positions: np.ndarray
    horizontal: float
    vertical: float
    required: float

    def describe(self) -> str:
        a, b = self.pair
        pa, pb = (", ".join(f"{v:.2f}" for v in p) for p in self.positions)
        return (f"vehicles {a + 1} and {b + 1}'s paths come {self.horizontal:.3f} m apart horizontally and "
                f"{self.vertical:.3f} m vertically, at ({pa}) and ({pb}) (their separation {self.required:g} m)")


def path_points(home, routes, height: float, step: float) -> np.ndarray:
    """Every point (m, shape (n, 3)) of a vehicle's flown path, ``step`` m apart at most: the column from the
    ground at ``home`` (x, y) to ``height``, and each route's polyline (``routes``: each (M, 3) waypoints)."""
    column = np.linspace(0.0, float(height), max(2, int(math.ceil(float(height) / step)) + 1))
    parts = [np.column_stack([np.full_like(column, home[0]), np.full_like(column, home[1]), column])]
    for waypoints in routes:
        waypoints = np.asarray(waypoints, dtype=float)
        for p0, p1 in zip(waypoints[:-1], waypoints[1:]):
            pieces = max(1, int(math.ceil(np.linalg.norm(p1 - p0) / step)))
            parts.append(p0 + np.linspace(0.0, 1.0, pieces + 1)[:, None] * (p1 - p0))
        parts.append(waypoints[-1:])
    return np.vstack(parts)


def paths_apart(points, separation, vertical_separation: float, step: float) -> PathApproach | None:
    """The timing-free check: whether every pair of vehicles' paths keeps the rule at *any* two times.

    points: per vehicle, its path's points (m, (n, 3), ``step`` m apart at most: :func:`path_points`);
    separation: m, one number or the pairs' matrix. A point of a path lies within ``step / 2`` of a
    sample, so the samples are asked for the separations plus ``step``. Returns None when every pair
    keeps them, else the pair nearest to breaking its rule (the least horizontal distance less its
    separation, among points vertically closer than ``vertical_separation + step``). A k-d tree per
    pair (scipy) finds the horizontally close points.
    """
    from scipy.spatial import cKDTree

    count = len(points)
    pairs = pair_separations(separation, count)
    verticals = pair_separations(vertical_separation, count)
    worst = None
    for a in range(count):
        for b in range(a + 1, count):
            pa, pb = np.asarray(points[a], dtype=float), np.asarray(points[b], dtype=float)
            near = cKDTree(pa[:, :2]).sparse_distance_matrix(cKDTree(pb[:, :2]), float(pairs[a, b]) + step,
                                                             output_type="ndarray")
            if not len(near):
                continue
            i, j, horizontal = near["i"], near["j"], near["v"]
            vertical = np.abs(pa[i, 2] - pb[j, 2])
            close = vertical < verticals[a, b] + step
            if not close.any():
                continue
            k = int(np.argmin(np.where(close, horizontal, np.inf)))
            slack = float(horizontal[k]) - float(pairs[a, b])
            if worst is None or slack < worst[0]:
                worst = (slack, PathApproach(pair=(a, b), positions=np.array([pa[i[k]], pb[j[k]]]),
                                             horizontal=float(horizontal[k]), vertical=float(vertical[k]),
                                             required=float(pairs[a, b])))
    return None if worst is None else worst[1]
