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
from flightops.planning import risk as risk_model
from flightops.planning import roadmap as rm
from flightops.planning.shortcut import shortcut_indices
from flightops.planning.targets import Targets, find_targets
from flightops.planning.tour import TourPlan, plan_tour
from flightops.planning.trajectory import Trajectory, plan_trajectory
from flightops.setpoints import SetpointMeta, SetpointTable
from flightops.world import MissionSpec

PLAN_FORMAT = "flightops-plan/1"
STAGES = ("risk", "roadmap", "targets", "tour", "trajectory", "setpoints")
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
    streams = [np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(3)]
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

    begin("tour")
    tp = spec.planner.tour
    tour = plan_tour(targets.roadmap.adjacency(), 0, targets.node_index, targets.roadmap.nodes, streams[2],
                     return_home=spec.planner.return_home, population=tp.population, generations=tp.generations,
                     mutation_rate=tp.mutation_rate, elite=tp.elite, stall_generations=tp.stall_generations,
                     local=tp.local_search)
    roadmap_waypoints = tour.waypoints
    if spec.planner.shortcut_path:
        tour = shortcut_tour(tour, config.link_valid)
    end("tour")

    begin("trajectory")
    trajectory = plan_trajectory(tour.waypoints, tour.waypoint_targets >= 0, spec.hold_time,
                                 spec.trajectory.effort_weight, spec.vehicle.max_speed, spec.vehicle.max_acceleration,
                                 clearance_check(spec, inflated), tour.waypoint_targets)
    end("trajectory")

    begin("setpoints")
    t, pos, vel, acc, held = trajectory.sample(spec.setpoint_rate)
    samples = (t, pos, vel, acc, np.zeros(len(t)), held)
    summary = _summary(spec, models, roadmap, targets, tour, roadmap_waypoints, trajectory, pos, vel, acc)
    partial = Plan(spec=spec, seed=seed, models=models, inflated=inflated, config_name=config.name, roadmap=roadmap,
                   targets=targets, tour=tour, roadmap_waypoints=roadmap_waypoints, trajectory=trajectory,
                   setpoints=None, timings={}, summary=summary, plan_hash="")
    digest = plan_hash(plan_document(partial))
    meta = SetpointMeta(mission=spec.name, vehicle=spec.vehicle.profile, rate_hz=spec.setpoint_rate,
                        workspace_center=tuple(float(v) for v in spec.workspace.center),
                        workspace_half_extents=tuple(float(v) for v in spec.workspace.half_extents),
                        max_speed=spec.vehicle.max_speed, max_acceleration=spec.vehicle.max_acceleration,
                        max_tilt_deg=round(math.degrees(spec.vehicle.max_tilt), 6),
                        extra={"plan_hash": digest, "seed": str(seed)})
    for array in samples:
        array.flags.writeable = False
    table = SetpointTable(*samples, meta=meta)
    end("setpoints")
    return Plan(spec=spec, seed=seed, models=models, inflated=inflated, config_name=config.name, roadmap=roadmap,
                targets=targets, tour=tour, roadmap_waypoints=roadmap_waypoints, trajectory=trajectory,
                setpoints=table, timings=dict(timings), summary=summary, plan_hash=digest)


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


def body_clearance(spec: MissionSpec, models, points: np.ndarray) -> np.ndarray:
    """Clearance (m) of the vehicle's body at each centre position (N, 3): distance to the fit minus the radius.

    0 means the body touches a fitted ellipse, negative that it overlaps it; ``inf`` above every
    obstacle's top (the simulator's collision rule: horizontal distance, below the top).
    """
    points = np.atleast_2d(np.asarray(points, dtype=float))
    if not len(models):
        return np.full(len(points), np.inf)
    return risk_model.clearance(tuple(models), points) - spec.vehicle.radius


def _summary(spec, models, roadmap, targets, tour, roadmap_waypoints, trajectory, pos, vel, acc) -> dict:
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
    ga_history, repaired_waypoints, limit_stops, timings, summary. ``plan_hash`` and ``timings``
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
        "repaired_waypoints": list(p.trajectory.repaired_waypoints),
        "limit_stops": list(p.trajectory.limit_stops),
        "timings": dict(p.timings),
        "summary": p.summary,
    }
    return json.loads(to_json(doc))  # plain JSON types: numpy values to numbers, inf to null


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
