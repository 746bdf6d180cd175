"""Alg. 1: a mission spec to a plan -- risk, roadmap, targets, tour, trajectory, setpoints.

:func:`plan` runs the stages in order, each in its own module:

1. :mod:`~flightops.planning.risk` -- the obstacles' fitted ellipses (eq. 8-9, Alg. 2), and
   the configuration-space obstacles every later stage plans against: each fit grown by the
   vehicle's radius plus ``planner.safety_margin`` (see the risk module's notes);
2. :mod:`~flightops.planning.roadmap` -- a connected roadmap (Alg. 3-5), configured by
   ``planner.risk_aware_links`` (ours, default) or the paper's node-only risk;
3. :mod:`~flightops.planning.targets` -- sub-domains and targets (Alg. 6);
4. :mod:`~flightops.planning.tour` -- the visiting order and its waypoints (eq. 13, Alg. 7),
   then (``planner.shortcut_path``, ours, default) :mod:`~flightops.planning.shortcut` drops the
   waypoints the roadmap's link rule lets the path skip;
5. :mod:`~flightops.planning.trajectory` -- the Theorem 1 trajectory, kept within the limits
   and clear of the (configuration-space) obstacles;
6. the setpoints: the trajectory sampled at ``setpoints.rate_hz`` (:meth:`Trajectory.sample`).

The summary's ``min_clearance_m`` is the clearance of the vehicle's *body*: the smallest
horizontal distance from a setpoint to a fitted ellipse (below its top) minus the vehicle's
radius, so 0 means touching; by construction it is at least ``planner.safety_margin``.

Every random draw comes from the planner seed, split into one independent stream per stage
(``numpy.random.SeedSequence.spawn``), so the same spec and seed give the same plan, bit for bit.

The yaw setpoint is held at 0 (facing east). Facing the direction of travel would need a yaw
trajectory of its own (rate limits, and no direction at all while holding at a target or
climbing vertically), and nothing in the mission needs it: the paper's sensor covers a sphere.
"""

from __future__ import annotations

import hashlib
import json
import math
import time
from dataclasses import dataclass, replace
from typing import Callable

import numpy as np

from flightops.console import to_json
from flightops.errors import PlanningError
from flightops.planning import risk as risk_model
from flightops.planning import roadmap as rm
from flightops.planning.shortcut import shortcut_indices
from flightops.planning import coverage, home_columns
from flightops.planning.coverage import Coverage
from flightops.planning.targets import Targets, find_targets, with_coverage_targets
from flightops.planning.sorties import Sortie, rest_to_rest_time, split_order
from flightops.planning.sorties import budget as sortie_budget
from flightops.planning.tour import TourPlan, plan_tour, route_nodes
from flightops.planning.trajectory import Trajectory, plan_trajectory
from flightops.setpoints import SetpointMeta, SetpointTable
from flightops.world import MissionSpec

PLAN_FORMAT = "flightops-plan/1"
STAGES = ("risk", "roadmap", "targets", "coverage", "tour", "trajectory", "sorties", "setpoints")
#: relative slack on P_adm when checking trajectory samples (a sample on a link whose peak risk
#: equals P_adm must not fail on rounding)
RISK_TOLERANCE = 1e-9


@dataclass(frozen=True)
class Plan:
    """Everything a plan file holds, and the objects it came from.

    Attributes
    ----------
    spec : the mission (with the seed used).
    seed : the planner seed.
    models : the fitted obstacles.
    inflated : the configuration-space obstacles the stages planned against (``models`` grown by
        the vehicle's radius plus the safety margin, tops raised by the margin).
    config_name : which roadmap configuration built the roadmap.
    roadmap : the connected roadmap (Alg. 5), node 0 the start.
    targets : sub-domains, targets and the augmented roadmap (Alg. 6).
    tour : the visiting order and waypoints (Alg. 7), after shortcutting if it is on.
    roadmap_waypoints : shape (M0, 3), m: the tour's waypoints along the roadmap, before
        shortcutting (the same as ``tour.waypoints`` with ``planner.shortcut_path: false``).
    trajectory : the Theorem 1 trajectory.
    setpoints : the sampled setpoint table.
    timings : seconds per stage (``STAGES``).
    summary : the figures of the plan (targets, waypoints, distance, duration, clearance, ...).
    plan_hash : sha256 of the canonical plan JSON without ``timings`` (see :func:`plan_document`).
    coverage : the share of the free volume the targets see, and the cells they miss
        (:func:`cover`).
    sorties : the battery sorties (:class:`~flightops.planning.sorties.Sortie`) when
        ``vehicle.endurance`` is set and one flight does not fit it; () otherwise.
    """

    spec: MissionSpec
    seed: int
    models: tuple
    inflated: tuple
    config_name: str
    roadmap: rm.Roadmap
    targets: Targets
    tour: TourPlan
    roadmap_waypoints: np.ndarray
    trajectory: Trajectory
    setpoints: SetpointTable
    timings: dict
    summary: dict
    plan_hash: str
    coverage: Coverage | None = None
    sorties: tuple = ()


def inflation_distance(spec: MissionSpec) -> float:
    """How far (m) the planner grows each fitted obstacle: the vehicle's radius plus the safety margin."""
    return float(spec.vehicle.radius + spec.planner.safety_margin)


def configuration_space(spec: MissionSpec, models) -> tuple:
    """The fitted obstacles grown into configuration-space obstacles for the vehicle's centre."""
    return risk_model.inflate_obstacles(tuple(models), inflation_distance(spec), spec.planner.safety_margin)


def roadmap_config(spec: MissionSpec, models) -> rm.RoadmapConfig:
    """The roadmap configuration the spec asks for (risk-aware links on, or the paper's).

    ``models`` are the obstacles to plan against: the configuration-space ones in :func:`plan`.
    """
    p = spec.planner
    if p.risk_aware_links:
        return rm.risk_aware_config(models, p.allowable_risk, p.risk_lambda)
    return rm.paper_config(models, p.allowable_risk, p.risk_lambda)


def clearance_check(spec: MissionSpec, models) -> Callable[[np.ndarray], np.ndarray]:
    """The trajectory's ``is_clear``: inside the workspace box, and the rule the roadmap's links obey.

    The box (eq. 1) bounds the free space: a free-velocity cubic can swing outside it near a wall,
    and the setpoint reader rejects a position outside it. With risk-aware links a point must
    also have a risk <= P_adm (so the curve stays in the region the links keep to, and never
    inside an obstacle); otherwise (the paper) be outside every obstacle. ``models`` are the
    configuration-space obstacles in :func:`plan`, so a clear point is a clear vehicle body.
    """
    p = spec.planner
    models = tuple(models)
    workspace = spec.workspace
    if p.risk_aware_links:
        bound = p.allowable_risk * (1.0 + RISK_TOLERANCE)
        return lambda points: workspace.contains(points) & risk_model.risk_within(models, points, p.risk_lambda, bound)
    return lambda points: workspace.contains(points) & ~risk_model.inside_any(models, points)


def plan(spec: MissionSpec, seed: int | None = None, progress: Callable[[str], None] | None = None) -> Plan:
    """Alg. 1: plan the coverage mission of ``spec``.

    Parameters
    ----------
    spec : MissionSpec
    seed : int, optional
        Overrides ``spec.planner.seed``.
    progress : callable, optional
        Called with each stage's name (``STAGES``) as it begins.

    Returns
    -------
    Plan

    Raises
    ------
    InputError
        A fit that is not an ellipse (``obstacles[i].points``), a start that is not an admissible
        node (``start``).
    PlanningError
        The free space looks disconnected, or a target cannot be reached.
    """
    if seed is not None:
        spec = spec.with_seed(seed)
    seed = spec.planner.seed
    streams = [np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(4)]
    timings: dict[str, float] = {}
    clock = [time.perf_counter()]

    def begin(stage: str) -> None:
        if progress is not None:
            progress(stage)
        clock[0] = time.perf_counter()

    def end(stage: str) -> None:
        timings[stage] = time.perf_counter() - clock[0]

    begin("risk")
    models = risk_model.fit_obstacles(spec)
    inflated = configuration_space(spec, models)
    end("risk")

    begin("roadmap")
    config = roadmap_config(spec, inflated)
    params = rm.RoadmapParams.from_planner(spec.planner)
    roadmap = rm.build_roadmap(config, spec.workspace.lower, spec.workspace.upper, spec.start, params, streams[0],
                               spec.source)
    end("roadmap")

    begin("targets")
    targets = find_targets(roadmap, spec.sensor_radius, config, params, streams[1])
    end("targets")

    begin("coverage")
    targets, seen = cover(spec, inflated, config, params, targets, streams[3])
    end("coverage")

    begin("tour")
    tp = spec.planner.tour
    tour = plan_tour(targets.roadmap.adjacency(), 0, targets.node_index, targets.roadmap.nodes, streams[2],
                     return_home=spec.planner.return_home, population=tp.population, generations=tp.generations,
                     mutation_rate=tp.mutation_rate, elite=tp.elite, stall_generations=tp.stall_generations,
                     local=tp.local_search, ga=run_ga(tp, len(targets)))
    roadmap_waypoints = tour.waypoints
    if spec.planner.shortcut_path:
        tour = shortcut_tour(tour, config.link_valid)
    end("tour")

    begin("trajectory")
    trajectory = plan_trajectory(tour.waypoints, tour.waypoint_targets >= 0, spec.hold_time,
                                 spec.trajectory.effort_weight, spec.vehicle.max_speed, spec.vehicle.max_acceleration,
                                 clearance_check(spec, inflated), tour.waypoint_targets)
    end("trajectory")

    begin("sorties")
    split = plan_sorties(spec, tour, trajectory, targets, config, inflated) if spec.vehicle.endurance is not None else ()
    end("sorties")

    begin("setpoints")
    samples = _samples(trajectory, spec.setpoint_rate)
    _, pos, vel, acc, _, _ = samples
    summary = _summary(spec, models, roadmap, targets, tour, roadmap_waypoints, trajectory, pos, vel, acc, seen)
    summary.update(_sortie_summary(spec, trajectory, split))
    partial = Plan(spec=spec, seed=seed, models=models, inflated=inflated, config_name=config.name, roadmap=roadmap,
                   targets=targets, tour=tour, roadmap_waypoints=roadmap_waypoints, trajectory=trajectory,
                   setpoints=None, timings={}, summary=summary, plan_hash="", coverage=seen)
    digest = plan_hash(plan_document(partial))
    table = _table(spec, samples, {"plan_hash": digest, "seed": str(seed)})
    sorties = tuple(replace(s, setpoints=_table(spec, _samples(s.trajectory, spec.setpoint_rate),
                                                {"plan_hash": digest, "seed": str(seed),
                                                 "sortie": f"{s.index}/{len(split)}"}))
                    for s in split)
    end("setpoints")
    return Plan(spec=spec, seed=seed, models=models, inflated=inflated, config_name=config.name, roadmap=roadmap,
                targets=targets, tour=tour, roadmap_waypoints=roadmap_waypoints, trajectory=trajectory,
                setpoints=table, timings=dict(timings), summary=summary, plan_hash=digest, coverage=seen,
                sorties=sorties)


def _samples(trajectory: Trajectory, rate: float) -> tuple:
    t, pos, vel, acc, held = trajectory.sample(rate)
    return t, pos, vel, acc, np.zeros(len(t)), held


def _table(spec: MissionSpec, samples: tuple, extra: dict) -> SetpointTable:
    """The setpoint table of sampled ``(t, position, velocity, acceleration, yaw, target)``, read-only."""
    meta = SetpointMeta(mission=spec.name, vehicle=spec.vehicle.profile, rate_hz=spec.setpoint_rate,
                        workspace_center=tuple(float(v) for v in spec.workspace.center),
                        workspace_half_extents=tuple(float(v) for v in spec.workspace.half_extents),
                        max_speed=spec.vehicle.max_speed, max_acceleration=spec.vehicle.max_acceleration,
                        max_tilt_deg=round(math.degrees(spec.vehicle.max_tilt), 6),
                        arrival_distance=spec.arrival_distance,
                        home_geo=None if spec.home_geo is None else (spec.home_geo.latitude, spec.home_geo.longitude,
                                                                     spec.home_geo.altitude),
                        extra=extra)
    for array in samples:
        array.flags.writeable = False
    return SetpointTable(*samples, meta=meta)


def route_plan(spec: MissionSpec, tour: TourPlan, nodes: np.ndarray, visit: list[int], config: rm.RoadmapConfig,
               inflated, keep_out=None) -> tuple[TourPlan, Trajectory]:
    """The waypoints and Theorem 1 trajectory through ``visit`` (indices into ``tour.sources``: 0 the start).

    The same steps as the whole tour's: the shortest paths' nodes, shortcut if the spec says so,
    the trajectory within the limits and clear of the obstacles. ``keep_out``: a fleet vehicle's
    :class:`~flightops.planning.home_columns.Columns` (the other homes' columns), kept out of by the
    shortcuts and the trajectory too (the tour's shortest paths must already avoid them); None for none.
    """
    config = home_columns.confined(config, keep_out)
    waypoint_nodes, held = route_nodes(tour.predecessors, tour.sources, visit)
    order = np.array([k - 1 for k in visit[1:] if k > 0], dtype=int)
    result = replace(tour.result, order=order, cost=float(np.sum(tour.distances[visit[:-1], visit[1:]])),
                     history=tour.result.history[-1:], generations=0, kicks=0)
    leg = replace(tour, result=result, waypoints=nodes[waypoint_nodes], waypoint_nodes=waypoint_nodes,
                  waypoint_targets=held)
    if spec.planner.shortcut_path:
        leg = shortcut_tour(leg, config.link_valid)
    clear = home_columns.clear_of(clearance_check(spec, inflated), keep_out)
    trajectory = plan_trajectory(leg.waypoints, leg.waypoint_targets >= 0, spec.hold_time,
                                 spec.trajectory.effort_weight, spec.vehicle.max_speed, spec.vehicle.max_acceleration,
                                 clear, leg.waypoint_targets)
    return leg, trajectory


def plan_sorties(spec: MissionSpec, tour: TourPlan, trajectory: Trajectory, targets: Targets,
                 config: rm.RoadmapConfig, inflated, keep_out=None) -> tuple[Sortie, ...]:
    """The tour split into battery sorties (:mod:`~flightops.planning.sorties`); () if one flight fits.

    Every sortie starts at the start and ends there (whatever ``planner.return_home`` says: the
    battery is swapped at home). ``keep_out``: as :func:`route_plan`'s.
    """
    limit = sortie_budget(spec.vehicle.endurance, spec.vehicle.reserve)
    nodes = np.asarray(targets.roadmap.nodes)
    order = [int(k) + 1 for k in tour.result.order]  # source indices
    if not order or (spec.planner.return_home and trajectory.duration <= limit):
        return ()
    vehicle = spec.vehicle
    exact: dict[tuple[int, int], float] = {}

    def model(a: int, b: int) -> float:
        move = rest_to_rest_time(float(tour.distances[a, b]), vehicle.max_speed, vehicle.max_acceleration)
        return move + (spec.hold_time if b > 0 else 0.0)

    # consecutive targets: the whole tour's arrival times (the hold at the next one included)
    arrival = {int(t): float(time) for t, time in zip(tour.waypoint_targets, trajectory.waypoint_times) if t >= 0}
    between = np.array([arrival[b - 1] - arrival[a - 1] for a, b in zip(order[:-1], order[1:])])
    modelled = np.array([model(a, b) for a, b in zip(order[:-1], order[1:])])
    ratios = between[modelled > 0] / modelled[modelled > 0]
    scale = [float(np.percentile(ratios, 90)) if len(ratios) else 1.0]  # how far the model falls short

    def leg(a: int, b: int) -> float:
        if (a, b) not in exact:
            exact[(a, b)] = route_plan(spec, tour, nodes, [a, b], config, inflated, keep_out)[1].duration
            scale[0] = max(scale[0], exact[(a, b)] / max(model(a, b), 1e-9))
        return exact[(a, b)]

    def estimate(a: int, b: int) -> float:
        """The exact duration if planned, else the model scaled by how far the model fell short so far."""
        if (a, b) in exact:
            return exact[(a, b)]
        return model(a, b) * scale[0]

    if not spec.planner.return_home and leg(0, order[0]) + float(np.sum(between)) + leg(order[-1], 0) <= limit:
        return ()
    for _ in range(4 * len(order) + 4):
        alone = [(k, estimate(0, k) + estimate(k, 0)) for k in order]
        unsure = [k for k, total in alone if total > limit and not ((0, k) in exact and (k, 0) in exact)]
        if unsure:  # a target that looks too far: plan its legs before refusing it
            for k in unsure:
                leg(0, k), leg(k, 0)
            continue
        out_legs = np.array([estimate(0, k) for k in order])
        back_legs = np.array([estimate(k, 0) for k in order])
        cuts = split_order(out_legs, between, back_legs, limit, spec.source, vehicle.swap_time)
        missing = [(a, b) for first, last in cuts for a, b in ((0, order[first]), (order[last], 0))
                   if (a, b) not in exact]
        if missing:
            for a, b in missing:
                leg(a, b)
            continue
        sorties = []
        for index, (first, last) in enumerate(cuts, start=1):
            leg_plan, flown = route_plan(spec, tour, nodes, [0] + order[first:last + 1] + [0], config, inflated,
                                         keep_out)
            sorties.append(Sortie(index=index, targets=leg_plan.result.order, tour=leg_plan, trajectory=flown,
                                  setpoints=None))
        over = [s for s in sorties if s.duration > limit * (1.0 + 1e-9)]
        if not over:
            return tuple(sorties)
        for s in over:  # the whole tour's legs did not add up here: plan this sortie's own legs
            first, last = cuts[s.index - 1]
            for j in range(first, last):
                between[j] = leg(order[j], order[j + 1])
    raise PlanningError(f"{spec.source}: the battery sorties did not settle; report this as a bug")


def _sortie_summary(spec: MissionSpec, trajectory: Trajectory, split: tuple) -> dict:
    if spec.vehicle.endurance is None:
        return {}
    limit = sortie_budget(spec.vehicle.endurance, spec.vehicle.reserve)
    durations = [s.duration for s in split] if split else [float(trajectory.duration)]
    return {"sortie_budget_s": float(limit), "sorties": len(durations),
            "sortie_durations_s": [round(d, 6) for d in durations], "mission_flight_time_s": float(sum(durations))}


#: with ``planner.tour.ga: auto`` the paper's GA runs first up to this many targets (the paper's
#: scale, where it costs tens of ms and Fig. 4 shows its convergence); above, the search starts
#: from the nearest-neighbour tour: the GA's cost grows as population x targets x generations
#: (0.3 s at 100 targets, 0.9 s at 500 on a loaded 2-core machine) and its best is then 1.8x (100
#: targets) to 4.3x (500) the search's result (``tools/bench_tour.py``), so it only delays the search.
GA_AUTO_TARGETS = 60


def run_ga(params, targets: int) -> bool:
    """Whether the tour stage runs the GA (``planner.tour.ga``: true, false or auto)."""
    return targets <= GA_AUTO_TARGETS if params.ga == "auto" else bool(params.ga)


def cover(spec: MissionSpec, inflated, config: rm.RoadmapConfig, params: rm.RoadmapParams, targets: Targets,
          rng: np.random.Generator) -> tuple[Targets, Coverage]:
    """The coverage of the free volume (:mod:`~flightops.planning.coverage`), raised to ``sensor.min_coverage``.

    Without ``min_coverage`` the targets are measured only. With it, targets are added (each a
    new roadmap node linked by Alg. 4) until the share is met, or a PlanningError names the
    region that cannot be seen.
    """
    grid = coverage.free_grid(spec.workspace.lower, spec.workspace.upper, inflated, spec.sensor_radius)
    if spec.min_coverage is not None:
        nodes = [np.asarray(targets.roadmap.nodes)]
        links: list[np.ndarray] = []

        def joins(point: np.ndarray) -> bool:
            current = np.vstack(nodes)
            joined = rm.links_for_points(config, current, point[None], params, rng)[0]
            if not len(joined):
                return False
            nodes.append(point[None])
            links.append(joined)
            return True

        added = coverage.extend_coverage(grid, targets.points, spec.sensor_radius, spec.min_coverage,
                                         config.node_valid, joins, rng, spec.source)
        if added:
            targets = with_coverage_targets(targets, added, links)
    return targets, coverage.measure(grid, targets.points, spec.sensor_radius)


def shortcut_tour(tour: TourPlan, link_valid) -> TourPlan:
    """The tour with the waypoints :func:`~flightops.planning.shortcut.shortcut_indices` drops removed.

    The start, every held target and the last waypoint stay; ``waypoint_nodes`` and
    ``waypoint_targets`` follow the kept waypoints.
    """
    keep = shortcut_indices(tour.waypoints, tour.waypoint_targets >= 0, link_valid)

    def frozen(values):
        array = np.array(values)
        array.flags.writeable = False
        return array

    return replace(tour, waypoints=frozen(tour.waypoints[keep]), waypoint_nodes=frozen(tour.waypoint_nodes[keep]),
                   waypoint_targets=frozen(tour.waypoint_targets[keep]))


def _summary(spec, models, roadmap, targets, tour, roadmap_waypoints, trajectory, pos, vel, acc, seen) -> dict:
    nearest = risk_model.min_clearance(tuple(models), pos)
    waypoints = tour.waypoints
    return {
        "targets": len(targets),
        "waypoints": int(len(waypoints)),
        "roadmap_waypoints": int(len(roadmap_waypoints)),
        "distance_m": float(np.sum(np.linalg.norm(np.diff(pos, axis=0), axis=1))),
        "path_length_m": float(np.sum(np.linalg.norm(np.diff(waypoints, axis=0), axis=1))),
        "roadmap_path_length_m": float(np.sum(np.linalg.norm(np.diff(roadmap_waypoints, axis=0), axis=1))),
        "tour_cost_m": float(tour.result.cost),
        "duration_s": float(trajectory.duration),
        "min_clearance_m": float(nearest - spec.vehicle.radius) if math.isfinite(nearest) else None,
        "vehicle_radius_m": float(spec.vehicle.radius),
        "safety_margin_m": float(spec.planner.safety_margin),
        "max_speed_mps": float(np.linalg.norm(vel, axis=1).max()),
        "max_acceleration_mps2": float(np.linalg.norm(acc, axis=1).max()),
        "roadmap_nodes": int(len(roadmap.nodes)),
        "roadmap_edges": int(len(roadmap.edges)),
        "augmentation_rounds": int(roadmap.rounds),
        "augmentation_nodes": int(roadmap.added),
        # 10 significant digits: an iterative eigensolver's last bits may depend on the BLAS build,
        # and the summary is part of the plan hash.
        "algebraic_connectivity": float(f"{roadmap.algebraic_connectivity():.10g}"),
        "targets_from_mean": int(np.sum(targets.from_mean)),
        # the share of the free volume within R_s of a held target, on a grid of its own (coverage.py)
        "coverage": round(float(seen.share), 6),
        "coverage_grid_m": round(float(seen.spacing), 6),
        "coverage_targets_added": int(np.sum(targets.for_coverage)),
        "tour_method": tour.result.method,
        "ga_generations": int(tour.result.generations),
        "ga_cost_m": float(tour.result.ga_cost),
        "repaired_waypoints": len(trajectory.repaired_waypoints),
        "limit_stops": len(trajectory.limit_stops),
    }


def plan_document(p: Plan) -> dict:
    """The plan as the JSON object of ``NAME.plan.json`` (format ``flightops-plan/1``).

    Keys: format, name, seed, plan_hash, spec (the spec echo), workspace, start, obstacles (the
    fit, with eq. 8's theta in coordinates centred on ``centre``, and ``inflation``: the grown,
    configuration-space obstacle the stages planned against, see :func:`_inflation_document`),
    roadmap (nodes, edges, the base node count before the targets joined, clusters = each base
    node's sub-domain), targets, target_nodes, tour, waypoints (after shortcutting),
    roadmap_waypoints (before it), waypoint_targets, segments, limits, sensor_radius, arrival,
    ga_history, coverage (share, grid spacing, cell counts, up to ``UNCOVERED_LISTED`` uncovered
    cells, the indices of the targets added to meet ``sensor.min_coverage``), repaired_waypoints,
    limit_stops, timings, summary. ``plan_hash`` and ``timings``
    are left out of the hash (the timings differ from run to run, everything else does not).
    """
    spec = p.spec
    segments = [{"t0": s.t0, "duration": s.duration, "kind": s.kind, "target": int(s.target),
                 "coeffs": np.asarray(s.coeffs)} for s in p.trajectory.segments]
    doc = {
        "format": PLAN_FORMAT,
        "name": spec.name,
        "seed": int(p.seed),
        "plan_hash": p.plan_hash,
        "planner": p.config_name,
        "spec": spec.document,
        "workspace": {"center": spec.workspace.center.tolist(), "half_extents": spec.workspace.half_extents.tolist()},
        "start": spec.start.tolist(),
        "obstacles": [{"name": m.name, "centre": m.centre.tolist(), "theta": m.theta.tolist(), "top": m.top,
                       "sigma": m.sigma, "ellipse": {"center": m.ellipse_center.tolist(),
                                                     "semi_axes": m.semi_axes.tolist(), "angle": m.angle},
                       "inflation": _inflation_document(spec, m, g)}
                      for m, g in zip(p.models, p.inflated)],
        "roadmap": {"nodes": p.targets.roadmap.nodes, "edges": p.targets.roadmap.edges,
                    "base_nodes": int(len(p.roadmap.nodes)), "clusters": p.targets.labels},
        "targets": p.targets.points,
        "target_nodes": p.targets.node_index,
        "tour": p.tour.result.order,
        "waypoints": p.tour.waypoints,
        "roadmap_waypoints": p.roadmap_waypoints,
        "waypoint_targets": p.tour.waypoint_targets,
        "segments": segments,
        "limits": {"max_speed": spec.vehicle.max_speed, "max_acceleration": spec.vehicle.max_acceleration},
        "sensor_radius": spec.sensor_radius,
        "arrival": {"distance": spec.arrival_distance, "dwell": spec.dwell_time, "hold_margin": spec.hold_margin},
        "return_home": spec.planner.return_home,
        "ga_history": p.tour.result.history,
        "coverage": _coverage_document(p.coverage, p.targets),
        "sorties": [{"index": s.index, "targets": s.targets, "duration_s": s.duration,
                     "waypoints": s.tour.waypoints, "waypoint_targets": s.tour.waypoint_targets} for s in p.sorties],
        "repaired_waypoints": list(p.trajectory.repaired_waypoints),
        "limit_stops": list(p.trajectory.limit_stops),
        "timings": dict(p.timings),
        "summary": p.summary,
    }
    return json.loads(to_json(doc))  # plain JSON types: numpy values to numbers, inf to null


#: at most this many uncovered cells are listed in the plan file (evenly chosen)
UNCOVERED_LISTED = 2000


def _coverage_document(seen: Coverage | None, targets: Targets) -> dict | None:
    """``coverage``: the figures, the coverage targets, and (up to ``UNCOVERED_LISTED``) uncovered cells."""
    if seen is None:
        return None
    uncovered = seen.uncovered
    if len(uncovered) > UNCOVERED_LISTED:
        uncovered = uncovered[np.linspace(0, len(uncovered) - 1, UNCOVERED_LISTED).astype(int)]
    return {**seen.summary(), "uncovered_cells": int(len(seen.uncovered)), "uncovered_listed": uncovered,
            "targets_added": np.flatnonzero(targets.for_coverage)}


def _inflation_document(spec: MissionSpec, fitted, grown) -> dict:
    """The configuration-space obstacle of one fitted obstacle, for ``obstacles[i].inflation``.

    radius, margin: m, the vehicle's radius and the safety margin; distance: their sum, the
    clearance planned for; growth: how much each semi-axis grew (>= distance: the grown ellipse
    contains the fit's offset curve at ``distance``); top: the grown obstacle's top; theta:
    eq. 8 of the grown ellipse, centred on the same ``centre``; ellipse: the grown ellipse.
    """
    return {"radius": float(spec.vehicle.radius), "margin": float(spec.planner.safety_margin),
            "distance": float(grown.inflation), "growth": float(grown.semi_axes[0] - fitted.semi_axes[0]),
            "top": float(grown.top), "theta": grown.theta.tolist(),
            "ellipse": {"center": grown.ellipse_center.tolist(), "semi_axes": grown.semi_axes.tolist(),
                        "angle": grown.angle}}


def plan_hash(document: dict) -> str:
    """sha256 (hex) of the canonical JSON of a plan document, without ``plan_hash`` and ``timings``."""
    body = {k: v for k, v in document.items() if k not in ("plan_hash", "timings")}
    text = json.dumps(body, sort_keys=True, separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()
