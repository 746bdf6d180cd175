"""A fleet plan: the targets of one plan shared among ``vehicles`` so that the mission ends soonest.

**What is optimised.** The makespan: the time until the last vehicle's last setpoint, fleet
time 0 being when the first vehicles begin their setpoints (:mod:`.deconfliction`). The method
is *route first, cut second*, as the battery sorties (:mod:`.sorties`):

1. the one-vehicle plan (:func:`~flightops.planning.planner.plan`): roadmap, targets and the
   optimised tour (the visiting order on the Dijkstra distances);
2. each vehicle's home joins the roadmap (a node at the spec's start height above it, linked to
   every node within ``planner.neighbour_distance`` its link rule allows);
3. the tour's order is cut into ``N`` consecutive chunks, one per vehicle (in the vehicles' order
   or the reverse, whichever is better), by a dynamic programme that minimises the largest
   chunk's time: home -> first target, the chunk's targets, last target -> home -- the legs
   between targets read off the tour's trajectory, the legs from and to home planned as the
   trajectory stage plans them -- and, with ``vehicle.endurance``, the chunk split into battery
   sorties (:func:`~flightops.planning.sorties.split_order`) with ``vehicle.swap_time`` between
   them. Exact min-max for the given order and leg times: O(N T^2) chunk times;
4. each vehicle's own route is re-planned from its home, out of the column above every other vehicle's
   home (:mod:`.home_columns`: within the pair's separation of it and lower than the pair's vertical
   separation, plus the sampling margin): its roadmap without the links that enter one, its shortcuts
   and trajectory clear of them too (the legs of step 3 likewise). A target inside another vehicle's
   home column is reached by that vehicle only: the cut gives it to that vehicle or the plan is refused,
   naming the target. Its chunk's order is re-optimised by the tour stage (kept only if its
   trajectory is shorter in time than the chunk's order), its trajectory planned, and split into sorties (:func:`~flightops.planning.planner.plan_sorties`);
5. the vehicles are deconflicted by start offsets and checked (:func:`.deconfliction.deconflict`; offsets a
   vehicle standing on the ground rules out are skipped, and a fleet none can help is refused at once);
   a vehicle no offset fits may still pass by dwelling longer at some of its targets (:mod:`.holds`, the
   second enforcement: its trajectories and tables are re-made with the holds, ``summary["holds"]``).
   The makespan reported includes the offsets.

**Vehicles of their own.** With a list of vehicles (``vehicles: [{home, profile, ...}]``) each vehicle has
its own profile, speed and acceleration limits, endurance, reserve and swap time
(``spec.fleet.members``). The shared one-vehicle plan (:func:`shared_spec`) is vehicle 1's -- its
profile and limits, from the spec's start -- planned for the fleet's largest body radius, so that the
roadmap, the targets and every route on it keep each vehicle's body clear; it is also the
comparison (``one_vehicle``). Every time the allocation uses is the vehicle's own: the legs between
targets are read off the tour's trajectory planned with *that vehicle's* limits (one trajectory per
distinct pair of limits), the legs from and to its home are planned with them, its chunk is split
by its own endurance and swap time, and its route is re-planned with them. Each pair's separation is
its own (``spec.fleet.separations``).

**What is not.** This is not a multi-vehicle TSP (nor a min-max vehicle routing problem): the
targets stay in the one-vehicle tour's order and each vehicle gets a consecutive run of it, so a
partition that interleaves the tour is never tried, the chunks go to the vehicles in their order
or its reverse only (a fast vehicle is not moved to the longest stretch of the tour; the cut gives
it a longer chunk instead), and the deconfliction's offsets are added after the cut rather than
planned with it. Every vehicle returns to its home (it lands there), whatever
``planner.return_home`` says.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace

import numpy as np

from flightops.errors import PlanningError
from flightops.planning import deconfliction as dc
from flightops.planning import holds
from flightops.planning import home_columns as hc
from flightops.planning import planner as pl
from flightops.planning.fleet_legs import leg_durations
from flightops.planning.sorties import budget as sortie_budget
from flightops.planning.sorties import split_order
from flightops.planning.targets import _augmented
from flightops.planning.tour import TourPlan, shortest_paths, solve_order
from flightops.planning.trajectory import plan_trajectory


@dataclass(frozen=True)
class VehiclePlan:
    """One vehicle of a fleet: index (1-based), home (x, y, z) m at its start height, targets (in
    visiting order), its sorties' trajectories and setpoint tables, its start offset (s), the time
    between its sorties (s), its profile and limits (``world.VehicleLimits``) and its sorties' routes
    (each ``(waypoints (M, 3) m, waypoint_targets (M,))``, the waypoint path its trajectory flies)."""

    index: int
    home: np.ndarray
    targets: np.ndarray
    trajectories: tuple
    setpoints: tuple
    offset: float
    gap: float
    vehicle: object = None
    routes: tuple = ()

    @property
    def budget(self) -> float | None:
        """s, the longest sortie its battery allows (endurance less the reserve), or None without an endurance."""
        v = self.vehicle
        return None if v is None or v.endurance is None else sortie_budget(v.endurance, v.reserve)

    @property
    def flight_time(self) -> float:
        return float(sum(t.duration for t in self.trajectories))

    @property
    def span(self) -> float:
        """s from its first setpoint to its last (sorties and the swaps between them)."""
        if not self.trajectories:
            return 0.0
        return self.flight_time + self.gap * (len(self.trajectories) - 1)

    @property
    def distance(self) -> float:
        return float(sum(_path_length(s.position) for s in self.setpoints))


@dataclass(frozen=True)
class FleetPlan:
    """The fleet: the one-vehicle plan it shares, its vehicles, the check, and the figures."""

    base: object  # the one-vehicle Plan
    vehicles: tuple[VehiclePlan, ...]
    approach: dc.Approach
    summary: dict


def _path_length(position: np.ndarray) -> float:
    return float(np.sum(np.linalg.norm(np.diff(np.asarray(position), axis=0), axis=1)))


def one_vehicle_figures(p) -> dict:
    """Makespan (s) and distance (m) of the one-vehicle plan ``p``: its sorties and swaps, or its one flight.

    With a list of vehicles ``p`` is vehicle 1's (:func:`shared_spec`): ``profile`` says which flew it.
    """
    if p.sorties:
        gap = dc.gap_between(p.spec.vehicle.swap_time, float(p.spec.start[2]))
        span = sum(s.duration for s in p.sorties) + gap * (len(p.sorties) - 1)
        distance = sum(_path_length(s.setpoints.position) for s in p.sorties)
    else:
        span, distance = p.trajectory.duration, _path_length(p.setpoints.position)
    return {"makespan_s": float(span), "distance_m": float(distance),
            "sorties": max(1, len(p.sorties)), "profile": p.spec.vehicle.profile,
            "flown_by": "vehicle 1's profile and limits, from the spec's start, on the same targets"}


def shared_spec(spec):
    """The spec of the one-vehicle plan a fleet shares (roadmap, targets, tour; and the comparison).

    ``vehicles: N``: the spec itself. A list of vehicles: vehicle 1's profile and limits, planned for the
    largest body radius of the fleet (``vehicle.radius`` grows the obstacles), so that the shared roadmap
    keeps every vehicle's body clear.
    """
    if spec.fleet is None or not spec.fleet.members:
        return spec
    members = spec.fleet.members
    vehicle = replace(members[0], radius=max(float(m.radius) for m in members))
    return spec if vehicle == spec.vehicle else replace(spec, vehicle=vehicle)


def _home_points(spec) -> np.ndarray:
    homes = np.asarray(spec.fleet.homes, dtype=float)
    return np.column_stack([homes, np.full(len(homes), float(spec.start[2]))])


def _join_homes(spec, p, config):
    """The targets with each home as a roadmap node -> (targets, home node per vehicle)."""
    nodes = np.asarray(p.targets.roadmap.nodes)
    points = _home_points(spec)
    extra, edges, home_nodes = [], [], []
    distance = spec.planner.neighbour_distance
    for k, point in enumerate(points):
        if np.allclose(point, spec.start):
            home_nodes.append(0)
            continue
        where = f"{spec.source}: fleet.homes[{k}] ({point[0]:g}, {point[1]:g}) at the start height {point[2]:g} m"
        if not bool(np.asarray(config.node_valid(point[None]))[0]):
            raise PlanningError(f"{where} is not an admissible node ({config.node_rule}); move it")
        near = np.flatnonzero((np.linalg.norm(nodes - point, axis=1) <= distance)
                              & (np.linalg.norm(nodes - point, axis=1) > 0))
        valid = near[np.asarray(config.link_valid(np.repeat(point[None], len(near), axis=0), nodes[near]), bool)] \
            if len(near) else near
        if not len(valid):
            raise PlanningError(f"{where} links to no roadmap node within planner.neighbour_distance; move it")
        index = len(nodes) + len(extra)
        extra.append(point)
        edges += [(int(j), index) for j in valid]
        home_nodes.append(index)
    if not extra:
        return p.targets, home_nodes
    return replace(p.targets, roadmap=_augmented(p.targets.roadmap, extra, edges)), home_nodes


def _vehicle_tour(p, targets, home_node: int, columns: hc.Columns) -> TourPlan:
    """A TourPlan from ``home_node`` over every target (source 0 the home, 1..T the targets), on the roadmap
    without the links that enter ``columns`` (the other homes'): a target only reached through them is at an
    infinite distance (:func:`_check_reachable`)."""
    sources = np.concatenate([[home_node], np.asarray(targets.node_index, dtype=int)])
    roadmap = targets.roadmap
    nodes, edges = np.asarray(roadmap.nodes), np.asarray(roadmap.edges, dtype=int).reshape(-1, 2)
    keep = ~columns.crossing(nodes[edges[:, 0]], nodes[edges[:, 1]])
    all_distances, predecessors = shortest_paths(roadmap.adjacency(keep), sources)
    distances = all_distances[:, sources]
    distances = 0.5 * (distances + distances.T)
    return replace(p.tour, distances=distances, sources=sources, predecessors=predecessors.astype(np.int32))


def _check_reachable(spec, p, tours, columns) -> None:
    """Raise the PlanningError of a target no vehicle reaches from its home on the roadmap, naming the homes whose
    keep-out columns (:mod:`.home_columns`) are in the way, if any."""
    points = np.asarray(p.targets.points)
    for k in range(len(points)):
        if any(np.isfinite(t.distances[0, k + 1]) for t in tours):
            continue
        where = ", ".join(f"{c:.2f}" for c in points[k])
        inside = sorted({columns[v].owners[c] for v in range(len(columns))
                         for c in np.flatnonzero(columns[v].containing(points[k][None])[0])})
        if len(inside) == 1:
            u = inside[0]
            raise PlanningError(
                f"{spec.source}: target {k} ({where}) is inside the keep-out column above vehicle {u + 1}'s home "
                f"(within the separation of it and lower than the vertical separation) and vehicle {u + 1} cannot "
                "reach it on the roadmap; move the home (fleet.homes, or vehicles[k].home) or the target's region")
        owners = " and ".join(str(u + 1) for u in inside)
        why = (f"; it lies in the keep-out columns above the homes of vehicles {owners} (within the pair's "
               "separation of each and lower than its vertical separation), and a vehicle may enter only its own "
               "home's column") if inside else (
            " without entering another vehicle's home keep-out column (within the pair's separation of the home "
            "and lower than its vertical separation)")
        raise PlanningError(f"{spec.source}: target {k} ({where}) cannot be reached from any fleet home on the "
                            f"roadmap{why}; move the homes apart or away from it (fleet.homes, or vehicles[k].home)")


def plan_fleet(spec, seed: int | None = None, progress=None, base=None, workers: int = 1,
               leg_progress=None) -> FleetPlan:
    """Plan ``spec`` for its ``vehicles`` (>= 2): allocation, each vehicle's route, deconfliction.

    ``base``: the one-vehicle plan of ``shared_spec(spec)`` with the same seed, if already made.
    ``workers``: processes planning the legs from and to the homes (:mod:`.fleet_legs`; the plan is the
    same whatever the number); ``leg_progress(done, total)`` is called as they finish.
    Raises InputError / PlanningError before anything is written.
    """
    clock = time.perf_counter()
    p = base if base is not None else pl.plan(shared_spec(spec), seed=seed, progress=progress)
    fleet = spec.fleet
    members = fleet.members or (spec.vehicle,) * spec.vehicles
    if p.spec.vehicle.radius < max(m.radius for m in members) - 1e-12:
        raise ValueError("plan_fleet: the shared plan was made for a smaller body than the fleet's largest; "
                         "plan shared_spec(spec)")
    spec = replace(p.spec, vehicles=spec.vehicles, fleet=fleet)  # the plan's seed, this spec's fleet
    started = time.perf_counter()
    count = spec.vehicles
    height = float(spec.start[2])
    # every vehicle lands at its home: its flights are round trips; each flies its own limits
    vspecs = [replace(spec, vehicle=m, planner=replace(spec.planner, return_home=True)) for m in members]
    gaps = [dc.gap_between(m.swap_time, height) for m in members]
    limits = [sortie_budget(m.endurance, m.reserve) if m.endurance is not None else None for m in members]
    config = pl.roadmap_config(spec, p.inflated)
    targets, home_nodes = _join_homes(spec, p, config)
    nodes = np.asarray(targets.roadmap.nodes)
    separations = fleet.separations if fleet.separations is not None else fleet.separation
    columns = hc.keep_outs(fleet.homes, *dc.sampled_separations(
        dc.pair_separations(separations, count), dc.pair_separations(fleet.verticals(), count), spec.setpoint_rate,
        max(m.max_speed for m in members)))
    tours = [_vehicle_tour(p, targets, h, c) for h, c in zip(home_nodes, columns)]
    _check_reachable(spec, p, tours, columns)
    order = [int(k) + 1 for k in p.tour.result.order]
    between = _between_times(spec, p, members, order)

    def key(v: int, a: int, b: int) -> tuple:  # vehicles of one home, keep-outs and limits share their legs
        return home_nodes[v], columns[v].key(), _limits_key(members[v]), a, b

    planner_of = {}
    for v in range(count):
        planner_of.setdefault(key(v, 0, 0)[:3], v)

    def plan_leg(k: tuple) -> float:
        v = planner_of[k[:3]]
        if not np.isfinite(tours[v].distances[k[3], k[4]]):  # a target only others may reach (a home's column)
            return math.inf
        return pl.route_plan(vspecs[v], tours[v], nodes, [k[3], k[4]], config, p.inflated, columns[v])[1].duration

    wanted = [key(v, *ends) for v in range(count) for t in order for ends in ((0, t), (t, 0))]
    legs = leg_durations(wanted, plan_leg, workers, leg_progress)
    out = [np.array([legs[key(v, 0, t)] for t in order]) for v in range(count)]
    back = [np.array([legs[key(v, t, 0)] for t in order]) for v in range(count)]
    chunks: dict = {}

    def chunk_time(v: int, i: int, j: int) -> float:  # order positions i..j-1, flown by vehicle v
        if i == j:
            return 0.0
        if (v, i, j) not in chunks:
            inner = between[v]
            if not np.all(np.isfinite(out[v][i:j])):  # a target in another vehicle's home column
                chunks[v, i, j] = math.inf
            elif limits[v] is None:
                chunks[v, i, j] = float(out[v][i] + np.sum(inner[i:j - 1]) + back[v][j - 1])
            elif np.any(out[v][i:j] + back[v][i:j] > limits[v]):  # a target beyond this vehicle's battery
                chunks[v, i, j] = math.inf
            else:
                cuts = split_order(out[v][i:j], inner[i:j - 1], back[v][i:j], limits[v],
                                   f"{spec.source}: vehicle {v + 1}", gaps[v])
                flown = sum(out[v][i + a] + np.sum(inner[i + a:i + b]) + back[v][i + b] for a, b in cuts)
                chunks[v, i, j] = float(flown + gaps[v] * (len(cuts) - 1))
        return chunks[v, i, j]

    best = None
    for assignment in (list(range(count)), list(range(count))[::-1]):
        cuts, worst = _min_max_partition(len(order), assignment, chunk_time)
        if best is None or worst < best[1] - 1e-9:
            best = (assignment, worst, cuts)
    assignment, estimate, cuts = best
    if not math.isfinite(estimate):
        _unreachable(spec, p, order, out, back, limits)
    idle = [{"vehicle": v + 1, "why": _idle_why(out[v], back[v], limits[v])}
            for v, (i, j) in zip(assignment, cuts) if i == j]

    rng_streams = [np.random.default_rng(s) for s in np.random.SeedSequence([p.seed, 13]).spawn(count)]
    chunk_of = {v: chunk for v, chunk in zip(assignment, cuts)}
    plans = []
    tp = spec.planner.tour
    homes = _home_points(spec)
    for v in range(count):
        i, j = chunk_of[v]
        trajectories, tables, visited, routes = _vehicle_route(vspecs[v], p, tours[v], targets, nodes, config,
                                                               order[i:j], rng_streams[v], tp, v, count, columns[v])
        plans.append(VehiclePlan(index=v + 1, home=homes[v], targets=visited, trajectories=trajectories,
                                 setpoints=tables, offset=0.0, gap=gaps[v], vehicle=members[v], routes=routes))

    flights = [dc.Flight(home=fleet.homes[v], sorties=tuple((s.t, s.position) for s in plans[v].setpoints),
                         gap=gaps[v]) for v in range(count)]
    rescue, held = holds.hold_rescue([vp.trajectories for vp in plans], fleet.homes, gaps, limits,
                                     spec.setpoint_rate)
    offsets, approach = dc.deconflict(flights, separations, fleet.verticals(), spec.setpoint_rate,
                                      max(m.max_speed for m in members), source=spec.source, rescue=rescue)
    for v, (trajectories, _) in held.items():  # the holds' tables, sampled as the deconfliction checked them
        tables = tuple(pl._table(vspecs[v], pl._samples(t, spec.setpoint_rate), dict(table.meta.extra))
                       for t, table in zip(trajectories, plans[v].setpoints))
        plans[v] = replace(plans[v], trajectories=tuple(trajectories), setpoints=tables)
    plans = [replace(vp, offset=float(o)) for vp, o in zip(plans, offsets)]
    makespan = max(vp.offset + vp.span for vp in plans)
    single = one_vehicle_figures(p)
    summary = {
        "vehicles": count,
        "makespan_s": float(makespan),
        "makespan_estimate_s": float(estimate),
        "total_distance_m": float(sum(vp.distance for vp in plans)),
        "one_vehicle": single,
        "speedup": float(single["makespan_s"] / makespan) if makespan > 0 else None,
        "profiles": [vp.vehicle.profile for vp in plans],
        "start_offsets_s": [vp.offset for vp in plans],
        "holds": [h.document() for v in sorted(held) for h in held[v][1]],
        "targets_per_vehicle": [int(len(vp.targets)) for vp in plans],
        "sorties_per_vehicle": [len(vp.trajectories) for vp in plans],
        "idle_vehicles": sorted(idle, key=lambda x: x["vehicle"]),
        "sortie_durations_s": [[float(t.duration) for t in vp.trajectories] for vp in plans],
        "sortie_budgets_s": [vp.budget for vp in plans],
        "distance_per_vehicle_m": [vp.distance for vp in plans],
        "separation_m": float(fleet.separation),
        "pair_separations_m": _pair_matrix(fleet, count),
        "vertical_separation_m": float(fleet.vertical_separation),
        "pair_vertical_separations_m": np.asarray(dc.pair_separations(fleet.verticals(), count)).tolist(),
        "closest_approach": approach.document(),
        "fleet_planning_s": float(time.perf_counter() - started),
        "planning_s": float(time.perf_counter() - clock),
    }
    return FleetPlan(base=p, vehicles=tuple(plans), approach=approach, summary=summary)


def _unreachable(spec, p, order, out, back, limits) -> None:
    """Raise the PlanningError of a fleet whose batteries or homes' keep-out columns cannot share the targets: the
    target no vehicle reaches on one battery, if there is one, else the cut's own limit, else the columns'."""
    for position, k in enumerate(order):
        alone = [out[v][position] + back[v][position] for v in range(len(limits))]
        if all(lim is not None and a > lim for a, lim in zip(alone, limits)):
            v = int(np.argmin(np.array(alone) - np.array(limits)))
            point = ", ".join(f"{c:.2f}" for c in np.asarray(p.targets.points)[k - 1])
            raise PlanningError(f"{spec.source}: target {k - 1} ({point}) is beyond every vehicle's battery: the "
                                f"nearest round trip, vehicle {v + 1}'s, needs {alone[v]:.1f} s, more than its "
                                f"{limits[v]:.1f} s (endurance less reserve); raise an endurance or move a home closer")
    only = {k: [v for v in range(len(limits)) if np.isfinite(out[v][position])] for position, k in enumerate(order)}
    if any(len(vs) < len(limits) for vs in only.values()):
        held = [(k, vs) for k, vs in only.items() if len(vs) < len(limits)][:3]
        text = "; ".join(f"target {k - 1} ({', '.join(f'{c:.2f}' for c in np.asarray(p.targets.points)[k - 1])}) "
                         f"only by vehicle{'s' if len(vs) > 1 else ''} {', '.join(str(v + 1) for v in vs)}"
                         for k, vs in held)
        raise PlanningError(f"{spec.source}: the targets in the tour's order cannot be cut into one consecutive run "
                            "per vehicle: some can be reached only by some vehicles, the others' routes being kept "
                            "out of the column above each other vehicle's home (within the pair's separation of the "
                            f"home, lower than its vertical separation): {text}; move the homes (fleet.homes, or "
                            "vehicles[k].home) away from those targets")
    raise PlanningError(f"{spec.source}: the vehicles' batteries cannot share the targets in the tour's order (each "
                        "vehicle a consecutive run of it): a target only a short-endurance vehicle's home is near "
                        "lies between targets only another vehicle reaches; raise the endurances or move the homes")


def _idle_why(out, back, limit) -> str:
    """Why a vehicle got no targets, from its legs (s) from and to its home and its sortie budget (s or None)."""
    if not np.isfinite(out).any():
        return "its home reaches no target without entering another vehicle's home keep-out column"
    if limit is not None and bool(np.all(out + back > limit)):
        return "its battery reaches no target"
    return "the fleet ends soonest without it"


def _limits_key(vehicle) -> tuple:
    """What a leg's trajectory depends on beyond the route: the speed and acceleration limits."""
    return float(vehicle.max_speed), float(vehicle.max_acceleration)


def _between_times(spec, p, members, order) -> list[np.ndarray]:
    """Per vehicle, s from each target of the tour's ``order`` to the next one (its hold at the next included),
    read off the whole tour's trajectory planned with that vehicle's limits.

    Every target is a stop, so each target-to-target piece of the trajectory is what a route through
    those two targets flies; one trajectory per distinct pair of limits (the shared plan's own for its
    vehicle's).
    """
    clear = pl.clearance_check(spec, p.inflated)
    by_limits: dict = {_limits_key(p.spec.vehicle): p.trajectory}
    out = []
    for m in members:
        key = _limits_key(m)
        if key not in by_limits:
            by_limits[key] = plan_trajectory(p.tour.waypoints, p.tour.waypoint_targets >= 0, spec.hold_time,
                                             spec.trajectory.effort_weight, m.max_speed, m.max_acceleration, clear,
                                             p.tour.waypoint_targets)
        flown = by_limits[key]
        arrival = {int(t): float(at) for t, at in zip(p.tour.waypoint_targets, flown.waypoint_times) if t >= 0}
        out.append(np.array([arrival[b - 1] - arrival[a - 1] for a, b in zip(order[:-1], order[1:])]))
    return out


def _pair_matrix(fleet, count: int) -> list[list[float]]:
    return [[0.0 if a == b else fleet.pair_separation(a, b) for b in range(count)] for a in range(count)]


def _min_max_partition(count: int, assignment: list[int], chunk_time) -> tuple[list[tuple[int, int]], float]:
    """Cut positions 0..count into len(assignment) consecutive (possibly empty) chunks, the k-th flown by
    ``assignment[k]``, minimising the largest ``chunk_time(vehicle, i, j)`` -> (chunks, that time).

    A dynamic programme over (chunks used, positions covered); exact for the given chunk times.
    """
    n = len(assignment)
    best = np.full((n + 1, count + 1), math.inf)
    cut = np.zeros((n + 1, count + 1), dtype=int)
    best[0, 0] = 0.0
    for k in range(1, n + 1):
        v = assignment[k - 1]
        for j in range(count + 1):
            for i in range(j + 1):
                if not math.isfinite(best[k - 1, i]):
                    continue
                value = max(best[k - 1, i], chunk_time(v, i, j))
                if value < best[k, j]:
                    best[k, j], cut[k, j] = value, i
    chunks, j = [], count
    for k in range(n, 0, -1):
        i = int(cut[k, j])
        chunks.append((i, j))
        j = i
    return chunks[::-1], float(best[n, count])


def _vehicle_route(vspec, p, tour, targets, nodes, config, chunk, rng, tp, v, count, columns):
    """One vehicle's trajectories and setpoint tables over ``chunk`` (source indices), from its home, out of the
    other homes' keep-out ``columns``."""
    if not chunk:
        return (), (), np.zeros(0, dtype=int), ()
    candidates = [list(chunk)]
    if len(chunk) > 2:
        sub = [0] + list(chunk)
        result = solve_order(tour.distances[np.ix_(sub, sub)], rng, return_home=True, population=tp.population,
                             generations=tp.generations, mutation_rate=tp.mutation_rate, elite=tp.elite,
                             stall_generations=tp.stall_generations, local=tp.local_search,
                             ga=pl.run_ga(tp, len(chunk)))
        reordered = [sub[int(k) + 1] for k in result.order]
        if reordered != candidates[0]:
            candidates.append(reordered)
    best = None
    for visit in candidates:
        leg_plan, flown = pl.route_plan(vspec, tour, nodes, [0] + visit + [0], config, p.inflated, columns)
        if best is None or flown.duration < best[2].duration - 1e-9:
            best = (visit, leg_plan, flown)
    visit, leg_plan, flown = best
    visited = np.array([k - 1 for k in visit], dtype=int)
    whole = replace(leg_plan, result=replace(leg_plan.result, order=visited))
    tag = {"plan_hash": p.plan_hash, "seed": str(p.seed), "fleet_vehicle": f"{v + 1}/{count}"}
    split = pl.plan_sorties(vspec, whole, flown, targets, config, p.inflated, columns) \
        if vspec.vehicle.endurance is not None else ()
    if not split:
        return ((flown,), (pl._table(vspec, pl._samples(flown, vspec.setpoint_rate), tag),), visited,
                ((leg_plan.waypoints, leg_plan.waypoint_targets),))
    trajectories = tuple(s.trajectory for s in split)
    tables = tuple(pl._table(vspec, pl._samples(s.trajectory, vspec.setpoint_rate),
                             {**tag, "sortie": f"{s.index}/{len(split)}"}) for s in split)
    routes = tuple((s.tour.waypoints, s.tour.waypoint_targets) for s in split)
    return trajectories, tables, np.concatenate([s.targets for s in split]), routes
