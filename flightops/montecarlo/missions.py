"""Plan-and-fly runs, the common body of the ``robustness``, ``success``, ``coverage`` and
``controllers`` studies (Section V-A, Figs. 4-9).

A study of this kind has one or more *sets* (:class:`RunSet`: a planner configuration, an
allowable risk, a controller, an uncertainty model) and ``runs`` samples per set. Run index
``k`` is sample ``j = k // len(sets)`` of set ``k % len(sets)`` (sample-major, so an interrupted
study has about as many runs of every set). Sample ``j`` draws from the run generator of index
``j`` (not ``k``), split into a planner stream and a vehicle stream: every set flies the same
Table I vehicle, disturbances, noise and true obstacles, and plans with the same planner seed
(common random numbers: the comparison between sets is not blurred by different draws).

Per run: a full plan (:func:`flightops.planning.planner.plan`, a new roadmap from the sample's
planner seed) of the spec as the set configures it, then a closed-loop flight of its setpoints
(:func:`flightops.sim.multi.fly_tables`) against true obstacles drawn from the spec's uncertain
boundary points (eq. 2, Table I's sigma_obs). The planner knows only the priors, as a real
mission would: the obstacle boundaries are perturbed in the world each sample flies in, not in
what the planner is told (perturbing both would double the uncertainty between the two).

Planner configurations (``RunSet.planner``):

- ``spec``: the spec's own planner section;
- ``risk-aware``: risk at the nodes and along the links (``risk_aware_links: true``);
- ``paper``: the paper's, risk at the nodes only (``risk_aware_links: false``);
- ``plain-prm``: a plain PRM, uniform nodes outside the obstacles and collision-free links, no
  risk: ``risk_lambda: 0`` with ``risk_aware_links: false``, which is exactly
  :func:`flightops.planning.roadmap.plain_prm_config` (risk 0 outside every fitted ellipse and
  infinite inside, so every point outside is admissible; ``tests/test_montecarlo_studies.py``
  checks that the two build the same roadmap), with the same tour, trajectory and controller.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Callable

import numpy as np

from flightops.errors import FlightopsError
from flightops.flightlog.plan_geometry import ObstacleShape
from flightops.montecarlo.runner import run_generator
from flightops.planning import risk as risk_model
from flightops.planning.planner import Plan, plan
from flightops.review.metrics import coverage_efficiency
from flightops.control.mission_design import MissionDesignInputs, mission_design
from flightops.sim.multi import VehicleFlight, fly_tables
from flightops.sim.uncertainty import UncertaintyModel
from flightops.vehicle.profiles import get_profile
from flightops.world import MissionSpec

PLANNERS = ("spec", "risk-aware", "paper", "plain-prm")
#: share of a run's cost that is planning (for the progress bar only)
PLAN_WEIGHT = 0.3

COLUMNS = (
    "set", "sample", "planner_seed", "planned", "plan_error",
    "targets", "waypoints", "plan_distance_m", "plan_duration_s", "ga_generations", "ga_cost_m", "ga_history",
    "flown", "ise_x", "ise_y", "ise_z", "iadu_force_x", "iadu_force_y", "iadu_force_z", "iadu_force",
    "iadu_roll", "iadu_pitch", "iadu_thrust", "rms_error_m", "max_error_m", "peak_tilt_deg", "peak_roll_deg",
    "peak_pitch_deg", "peak_true_roll_deg", "peak_true_pitch_deg", "collided", "first_collision_s", "crashed", "crash_reason", "targets_reached",
    "all_reached", "success", "distance_m", "flight_time_s", "coverage_efficiency", "mass_kg",
    "disturbance_force_n",
)
FLIGHT_COLUMNS = COLUMNS[COLUMNS.index("flown") + 1:]


@dataclass(frozen=True)
class RunSet:
    """One configuration of runs.

    label : how figures and tables name it; planner : one of :data:`PLANNERS`;
    allowable_risk : P_adm (None: the spec's); controller : "nlhinf" or "pid";
    uncertainty : "table1" or "none" (the latter also means the true obstacles are the priors);
    latency : the position source's latency the vehicles fly with, s (None: the profile's); the
    controller is designed for the profile's own latency either way, so a set with another one
    measures what latency the design did not expect does to the flight.
    """

    label: str
    planner: str = "spec"
    allowable_risk: float | None = None
    controller: str = "nlhinf"
    uncertainty: str = "table1"
    latency: float | None = None


@dataclass(frozen=True)
class MissionStudy:
    """What every run of a plan-and-fly study needs (the runner's context).

    name : the study's name (it seeds the run generators); spec : the mission;
    sets : the configurations; physics_rate_hz, control_rate_hz : Hz.
    """

    name: str
    spec: MissionSpec
    sets: tuple[RunSet, ...]
    physics_rate_hz: float = 500.0
    control_rate_hz: float = 100.0

    def locate(self, index: int) -> tuple[int, int]:
        """(set index, sample) of run ``index``."""
        return index % len(self.sets), index // len(self.sets)

    def total_runs(self, samples: int) -> int:
        return samples * len(self.sets)


def with_planner(spec: MissionSpec, **changes) -> MissionSpec:
    """``spec`` with planner fields replaced, in the dataclass and in the echoed document alike."""
    if not changes:
        return spec
    document = {k: (dict(v) if isinstance(v, dict) else v) for k, v in spec.document.items()}
    document["planner"] = dict(document.get("planner", {}))
    document["planner"].update(changes)
    return replace(spec, planner=replace(spec.planner, **changes), document=document)


def planner_spec(spec: MissionSpec, run_set: RunSet) -> MissionSpec:
    """The spec a set plans with (see the module docstring for the configurations)."""
    changes: dict = {}
    if run_set.allowable_risk is not None:
        changes["allowable_risk"] = float(run_set.allowable_risk)
    if run_set.planner == "risk-aware":
        changes["risk_aware_links"] = True
    elif run_set.planner == "paper":
        changes["risk_aware_links"] = False
    elif run_set.planner == "plain-prm":
        changes.update(risk_aware_links=False, risk_lambda=0.0)
    elif run_set.planner != "spec":
        raise ValueError(f"unknown planner {run_set.planner!r}: expected one of {PLANNERS}")
    return with_planner(spec, **changes)


def sample_streams(study: str, seed: int, sample: int) -> tuple[int, np.random.Generator]:
    """(planner seed, vehicle generator) of sample ``sample``: from its run generator alone."""
    planner_rng, vehicle_rng = run_generator(study, seed, sample).spawn(2)
    return int(planner_rng.integers(0, 2**31 - 1)), vehicle_rng


def obstacle_shapes(spec: MissionSpec) -> tuple[ObstacleShape, ...]:
    """The spec's fitted obstacles (eq. 8-9) as shapes with ``contains`` (the free space of Fig. 9)."""
    return tuple(ObstacleShape(m.name, np.asarray(m.ellipse_center), np.asarray(m.semi_axes), float(m.angle),
                               float(m.top), float(m.sigma)) for m in risk_model.fit_obstacles(spec))


def coverage_of(spec: MissionSpec, shapes, centres: np.ndarray):
    """Fig. 9's coverage of R_s spheres at ``centres`` (m, (k, 3)) over the spec's free workspace.

    The free space is the workspace box minus the *fitted* obstacles (the same for every set and
    run, so efficiencies compare); see :func:`flightops.review.metrics.coverage_efficiency`.
    """
    return coverage_efficiency(spec.workspace.lower, spec.workspace.upper, centres, spec.sensor_radius, shapes)


@dataclass(frozen=True)
class MissionRun:
    """One run's plan and flight (for a replay): the plan or None, the flight or None, the row."""

    index: int
    run_set: RunSet
    sample: int
    plan: Plan | None
    flight: VehicleFlight | None
    row: dict


def run_missions(context: MissionStudy, seed: int, indices: list[int], report: Callable[[float], None] | None = None,
                 record: bool = False) -> list[MissionRun]:
    """Plan and fly runs ``indices`` (see the module docstring); flights of a kind share one batch."""
    report = report or (lambda done: None)
    spec = context.spec
    profile = get_profile(spec.vehicle.profile, f"{spec.source}: vehicle.profile")
    plans: dict[tuple, Plan | str] = {}
    entries = []
    for j, index in enumerate(indices):
        set_index, sample = context.locate(index)
        run_set = context.sets[set_index]
        planner_seed, vehicle_rng = sample_streams(context.name, seed, sample)
        pspec = planner_spec(spec, run_set)
        key = (run_set.planner, pspec.planner.allowable_risk, planner_seed)
        if key not in plans:
            try:
                plans[key] = plan(pspec, seed=planner_seed)
            except FlightopsError as exc:  # no plan for this sample: a failed run, not a failed study
                plans[key] = f"{type(exc).__name__}: {exc}"
        entries.append((index, run_set, sample, planner_seed, vehicle_rng, plans[key]))
        report(PLAN_WEIGHT * (j + 1))
    groups: dict[tuple, list[int]] = {}
    for e, entry in enumerate(entries):
        if isinstance(entry[5], str):
            continue
        groups.setdefault((entry[1].controller, entry[1].uncertainty, entry[1].latency), []).append(e)
    flights: dict[int, VehicleFlight] = {}
    flown_before = 0
    # one NLH∞ design for every group, made for the profile's own latency (RunSet.latency)
    design = (mission_design(profile, context.control_rate_hz, MissionDesignInputs.of_spec(spec))
              if any(controller == "nlhinf" for controller, _, _ in groups) else None)
    for (controller, uncertainty, latency), members in groups.items():
        def progress(fraction, base=flown_before, size=len(members)):
            report(PLAN_WEIGHT * len(indices) + (1 - PLAN_WEIGHT) * (base + fraction * size))

        flown = profile if latency is None else replace(profile, sensor=replace(
            profile.sensor, latency=latency, source_latency=min(profile.sensor.source_latency, latency)))
        result = fly_tables([entries[e][5].setpoints for e in members], flown, [entries[e][4] for e in members],
                            controller=controller, uncertainty=UncertaintyModel.named(uncertainty),
                            design=design if controller == "nlhinf" else None,
                            physics_rate_hz=context.physics_rate_hz, control_rate_hz=context.control_rate_hz,
                            obstacles=spec.obstacles, arrival_distance=spec.arrival_distance, dwell=spec.dwell_time,
                            max_tilt=spec.vehicle.max_tilt, record=record, progress=progress)
        flights.update(zip(members, result))
        flown_before += len(members)
    report(float(len(indices)))
    shapes = obstacle_shapes(spec)
    out = []
    for e, (index, run_set, sample, planner_seed, _, planned) in enumerate(entries):
        flight = flights.get(e)
        row = _row(spec, shapes, run_set, sample, planner_seed, planned, flight)
        out.append(MissionRun(index=index, run_set=run_set, sample=sample,
                              plan=None if isinstance(planned, str) else planned, flight=flight, row=row))
    return out


def batch(context: MissionStudy, seed: int, indices: list[int], report: Callable[[float], None]) -> list[dict]:
    """The runner's batch function for every plan-and-fly study."""
    return [r.row for r in run_missions(context, seed, indices, report)]


def _row(spec: MissionSpec, shapes, run_set: RunSet, sample: int, planner_seed: int, planned, flight) -> dict:
    row = {"set": run_set.label, "sample": sample, "planner_seed": planner_seed}
    if isinstance(planned, str):
        row.update(planned=False, plan_error=planned.replace("\n", " "), targets="", waypoints="",
                   plan_distance_m="", plan_duration_s="", ga_generations="", ga_cost_m="", ga_history="", flown=False)
        row.update(dict.fromkeys(FLIGHT_COLUMNS, ""))
        row.update(success=False, all_reached=False)
        return row
    s = planned.summary
    history = np.asarray(planned.tour.result.history, dtype=float)
    row.update(planned=True, plan_error="", targets=int(s["targets"]), waypoints=int(s["waypoints"]),
               plan_distance_m=float(s["distance_m"]), plan_duration_s=float(s["duration_s"]),
               ga_generations=int(s["ga_generations"]), ga_cost_m=float(s["ga_cost_m"]),
               ga_history=" ".join(f"{v:.7g}" for v in history), flown=True)
    m = flight.metrics
    reached = flight.targets_reached
    cover = coverage_of(spec, shapes, flight.targets[reached])
    collided = bool(m.collided[0])
    crashed = bool(m.crashed[0])
    all_reached = bool(reached.all()) if len(reached) else True
    first = float(m.first_collision[0])
    row.update(
        ise_x=float(m.ise[0, 0]), ise_y=float(m.ise[0, 1]), ise_z=float(m.ise[0, 2]),
        iadu_force_x=float(m.iadu_force[0, 0]), iadu_force_y=float(m.iadu_force[0, 1]),
        iadu_force_z=float(m.iadu_force[0, 2]), iadu_force=float(m.iadu_force[0].sum()),
        iadu_roll=float(m.iadu_roll[0]), iadu_pitch=float(m.iadu_pitch[0]), iadu_thrust=float(m.iadu_thrust[0]),
        rms_error_m=float(m.rms_error[0]), max_error_m=float(m.max_error[0]),
        peak_tilt_deg=math.degrees(float(m.peak_tilt[0])), peak_roll_deg=math.degrees(float(m.peak_roll_command[0])),
        peak_pitch_deg=math.degrees(float(m.peak_pitch_command[0])),
        peak_true_roll_deg=math.degrees(float(m.peak_roll[0])), peak_true_pitch_deg=math.degrees(float(m.peak_pitch[0])),
        collided=collided,
        first_collision_s=first if math.isfinite(first) else "", crashed=crashed, crash_reason=int(m.crash_reason[0]),
        targets_reached=int(reached.sum()), all_reached=all_reached,
        success=(not collided) and (not crashed) and all_reached, distance_m=float(m.distance[0]),
        flight_time_s=float(m.flight_time), coverage_efficiency=float(cover.efficiency),
        mass_kg=float(flight.sample.mass), disturbance_force_n=float(np.linalg.norm(flight.sample.force)),
    )
    return row
