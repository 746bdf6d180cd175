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
4. each vehicle's own route is re-planned from its home: its chunk's order re-optimised by the
   tour stage (kept only if its trajectory is shorter in time than the chunk's order), its
   trajectory planned, and split into sorties (:func:`~flightops.planning.planner.plan_sorties`);
5. the vehicles are deconflicted by start offsets and checked (:func:`.deconfliction.deconflict`).
   The makespan reported includes the offsets.

**What is not.** This is not a multi-vehicle TSP (nor a min-max vehicle routing problem): the
targets stay in the one-vehicle tour's order and each vehicle gets a consecutive run of it, so a
partition that interleaves the tour is never tried, and the deconfliction's offsets are added
after the cut rather than planned with it. Every vehicle returns to its home (it lands there),
whatever ``planner.return_home`` says, and all vehicles fly the spec's one profile.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace

import numpy as np

from flightops.errors import PlanningError
from flightops.planning import deconfliction as dc
from flightops.planning import planner as pl
from flightops.planning.sorties import budget as sortie_budget
from flightops.planning.sorties import split_order
from flightops.planning.targets import _augmented
from flightops.planning.tour import TourPlan, shortest_paths, solve_order


@dataclass(frozen=True)
class VehiclePlan:
    """One vehicle of a fleet: index (1-based), home (x, y, z) m at its start height, targets (in
    visiting order), its sorties' trajectories and setpoint tables, and its start offset (s)."""

    index: int
    home: np.ndarray
    targets: np.ndarray
    trajectories: tuple
    setpoints: tuple
    offset: float
    gap: float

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
    """Makespan (s) and distance (m) of the one-vehicle plan ``p``: its sorties and swaps, or its one flight."""
    if p.sorties:
        gap = dc.gap_between(p.spec.vehicle.swap_time, float(p.spec.start[2]))
        span = sum(s.duration for s in p.sorties) + gap * (len(p.sorties) - 1)
        distance = sum(_path_length(s.setpoints.position) for s in p.sorties)
    else:
        span, distance = p.trajectory.duration, _path_length(p.setpoints.position)
    return {"makespan_s": float(span), "distance_m": float(distance),
            "sorties": max(1, len(p.sorties))}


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


def _vehicle_tour(p, targets, home_node: int) -> TourPlan:
    """A TourPlan from ``home_node`` over every target (source 0 the home, 1..T the targets)."""
    sources = np.concatenate([[home_node], np.asarray(targets.node_index, dtype=int)])
    all_distances, predecessors = shortest_paths(targets.roadmap.adjacency(), sources)
    distances = all_distances[:, sources]
    if not np.isfinite(distances).all():
        raise PlanningError(f"{p.spec.source}: a target cannot be reached from a fleet home on the roadmap")
    distances = 0.5 * (distances + distances.T)
    return replace(p.tour, distances=distances, sources=sources, predecessors=predecessors.astype(np.int32))


def plan_fleet(spec, seed: int | None = None, progress=None, base=None) -> FleetPlan:
    """Plan ``spec`` for its ``vehicles`` (>= 2): allocation, each vehicle's route, deconfliction.

    ``base``: the one-vehicle plan of the same spec and seed, if already made.
    Raises InputError / PlanningError before anything is written.
    """
    clock = time.perf_counter()
    p = base if base is not None else pl.plan(spec, seed=seed, progress=progress)
    spec = replace(p.spec, vehicles=spec.vehicles, fleet=spec.fleet)  # the plan's seed, this spec's fleet
    started = time.perf_counter()
    fleet = spec.fleet
    count = spec.vehicles
    # every vehicle lands at its home: its flights are round trips
    vspec = replace(spec, planner=replace(spec.planner, return_home=True))
    config = pl.roadmap_config(spec, p.inflated)
    targets, home_nodes = _join_homes(spec, p, config)
    nodes = np.asarray(targets.roadmap.nodes)
    tours = [_vehicle_tour(p, targets, h) for h in home_nodes]
    order = [int(k) + 1 for k in p.tour.result.order]
    vehicle = spec.vehicle
    gap = dc.gap_between(vehicle.swap_time, float(spec.start[2]))
    limit = sortie_budget(vehicle.endurance, vehicle.reserve) if vehicle.endurance is not None else None

    arrival = {int(t): float(at) for t, at in zip(p.tour.waypoint_targets, p.trajectory.waypoint_times) if t >= 0}
    between = np.array([arrival[b - 1] - arrival[a - 1] for a, b in zip(order[:-1], order[1:])])
    legs: dict = {}

    def leg(v: int, a: int, b: int) -> float:
        key = (home_nodes[v], a, b)
        if key not in legs:
            legs[key] = pl.route_plan(vspec, tours[v], nodes, [a, b], config, p.inflated)[1].duration
        return legs[key]

    out = [np.array([leg(v, 0, k) for k in order]) for v in range(count)]
    back = [np.array([leg(v, k, 0) for k in order]) for v in range(count)]

    def chunk_time(v: int, i: int, j: int) -> float:  # order positions i..j-1
        if i == j:
            return 0.0
        if limit is None:
            return float(out[v][i] + np.sum(between[i:j - 1]) + back[v][j - 1])
        cuts = split_order(out[v][i:j], between[i:j - 1], back[v][i:j], limit, spec.source, gap)
        flown = sum(out[v][i + a] + np.sum(between[i + a:i + b]) + back[v][i + b] for a, b in cuts)
        return float(flown + gap * (len(cuts) - 1))

    best = None
    for assignment in (list(range(count)), list(range(count))[::-1]):
        cuts, worst = _min_max_partition(len(order), assignment, chunk_time)
        if best is None or worst < best[1] - 1e-9:
            best = (assignment, worst, cuts)
    assignment, estimate, cuts = best

    rng_streams = [np.random.default_rng(s) for s in np.random.SeedSequence([p.seed, 13]).spawn(count)]
    chunk_of = {v: chunk for v, chunk in zip(assignment, cuts)}
    plans = []
    tp = spec.planner.tour
    for v in range(count):
        i, j = chunk_of[v]
        chunk = order[i:j]
        trajectories, tables, visited = _vehicle_route(vspec, p, tours[v], targets, nodes, config, chunk,
                                                      rng_streams[v], tp, v, count)
        plans.append(VehiclePlan(index=v + 1, home=_home_points(spec)[v], targets=visited,
                                 trajectories=trajectories, setpoints=tables, offset=0.0, gap=gap))

    flights = [dc.Flight(home=fleet.homes[v], sorties=tuple((s.t, s.position) for s in plans[v].setpoints), gap=gap)
               for v in range(count)]
    offsets, approach = dc.deconflict(flights, fleet.separation, fleet.vertical_separation, spec.setpoint_rate,
                                      vehicle.max_speed, source=spec.source)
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
        "start_offsets_s": [vp.offset for vp in plans],
        "targets_per_vehicle": [int(len(vp.targets)) for vp in plans],
        "sorties_per_vehicle": [len(vp.trajectories) for vp in plans],
        "separation_m": float(fleet.separation),
        "vertical_separation_m": float(fleet.vertical_separation),
        "closest_approach": approach.document(),
        "fleet_planning_s": float(time.perf_counter() - started),
        "planning_s": float(time.perf_counter() - clock),
    }
    return FleetPlan(base=p, vehicles=tuple(plans), approach=approach, summary=summary)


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


def _vehicle_route(vspec, p, tour, targets, nodes, config, chunk, rng, tp, v, count):
    """One vehicle's trajectories and setpoint tables over ``chunk`` (source indices), from its home."""
    if not chunk:
        return (), (), np.zeros(0, dtype=int)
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
        leg_plan, flown = pl.route_plan(vspec, tour, nodes, [0] + visit + [0], config, p.inflated)
        if best is None or flown.duration < best[2].duration - 1e-9:
            best = (visit, leg_plan, flown)
    visit, leg_plan, flown = best
    visited = np.array([k - 1 for k in visit], dtype=int)
    whole = replace(leg_plan, result=replace(leg_plan.result, order=visited))
    tag = {"plan_hash": p.plan_hash, "seed": str(p.seed), "fleet_vehicle": f"{v + 1}/{count}"}
    split = pl.plan_sorties(vspec, whole, flown, targets, config, p.inflated) \
        if vspec.vehicle.endurance is not None else ()
    if not split:
        return (flown,), (pl._table(vspec, pl._samples(flown, vspec.setpoint_rate), tag),), visited
    trajectories = tuple(s.trajectory for s in split)
    tables = tuple(pl._table(vspec, pl._samples(s.trajectory, vspec.setpoint_rate),
                             {**tag, "sortie": f"{s.index}/{len(split)}"}) for s in split)
    return trajectories, tables, np.concatenate([s.targets for s in split])


#: the fleet manifest's format (``NAME.fleet.json``)
FLEET_FORMAT = "flightops-fleet-manifest/1"


def vehicle_file_name(name: str, vehicle: int, sortie: int | None = None) -> str:
    """``NAME.vK.setpoints.csv`` (one flight) or ``NAME.vK.sNN.setpoints.csv`` (sortie NN), 1-based."""
    if sortie is None:
        return f"{name}.v{vehicle}.setpoints.csv"
    return f"{name}.v{vehicle}.s{sortie:02d}.setpoints.csv"


def _file_names(name: str, vp: VehiclePlan) -> list[str]:
    if len(vp.setpoints) == 1:
        return [vehicle_file_name(name, vp.index)]
    return [vehicle_file_name(name, vp.index, k) for k in range(1, len(vp.setpoints) + 1)]


def fleet_document(fp: FleetPlan) -> dict:
    """The fleet manifest (``NAME.fleet.json``, format ``FLEET_FORMAT``).

    Keys: format, mission, plan_hash, clock (what fleet time 0 is), separation_m,
    vertical_separation_m, swap_time_s, vehicles (each: index, home [x, y, z] -- z the take-off
    height --, profile, start_offset_s, targets, sorties: setpoints file, targets, duration_s),
    makespan_s, total_distance_m, one_vehicle {makespan_s, distance_m}, closest_approach (the
    check's pair, time, positions and distances).
    """
    p = fp.base
    spec = p.spec
    vehicles = []
    for vp in fp.vehicles:
        names = _file_names(spec.name, vp)
        sorties = [{"index": k + 1, "setpoints": file, "duration_s": float(traj.duration),
                    "targets": sorted(set(int(t) for t in table.target[table.target >= 0]),
                                      key=list(table.target).index)}
                   for k, (file, traj, table) in enumerate(zip(names, vp.trajectories, vp.setpoints))]
        vehicles.append({"index": vp.index, "home": [float(v) for v in vp.home], "profile": spec.vehicle.profile,
                         "start_offset_s": vp.offset, "targets": [int(t) for t in vp.targets],
                         "sorties": sorties})
    s = fp.summary
    return {"format": FLEET_FORMAT, "mission": spec.name, "plan_hash": p.plan_hash,
            "clock": "fleet time 0 is when the vehicles with start_offset_s 0 begin their setpoints; a vehicle "
                     "waits on the ground at home for its offset, then takes off",
            "separation_m": s["separation_m"], "vertical_separation_m": s["vertical_separation_m"],
            "swap_time_s": float(spec.vehicle.swap_time), "vehicles": vehicles, "makespan_s": s["makespan_s"],
            "total_distance_m": s["total_distance_m"], "one_vehicle": s["one_vehicle"],
            "closest_approach": s["closest_approach"]}


def fleet_files(fp: FleetPlan, out_dir) -> dict:
    """{kind: (path, bytes)}: every vehicle's setpoint files and the fleet manifest, in memory."""
    from pathlib import Path

    from flightops.console import to_json
    from flightops.setpoints import format_setpoints

    out_dir = Path(out_dir)
    name = fp.base.spec.name
    files = {}
    for vp in fp.vehicles:
        for k, (file, table) in enumerate(zip(_file_names(name, vp), vp.setpoints), start=1):
            files[f"vehicle{vp.index}.sortie{k}"] = (out_dir / file, format_setpoints(table).encode())
    files["fleet"] = (out_dir / f"{name}.fleet.json", (to_json(fleet_document(fp), indent=1) + "\n").encode())
    return files
