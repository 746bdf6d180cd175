"""``--replay K``: fly run K of a study again, alone, with everything recorded, and write its MCAP
flight log for ``flightops review``.

Run K's numbers depend on (study, seed, K) only and a run in a batch is bit-identical to the run
alone (:mod:`flightops.sim.multi`), so the replayed row equals the study's row for K; the
command says whether it does when the study's ``runs.csv`` has that row.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_limits

from flightops.montecarlo import missions, passes
from flightops.montecarlo.missions import MissionStudy
from flightops.planning.planner import plan_document
from flightops.setpoints import format_setpoints
from flightops.sim.multi import VehicleFlight
from flightops.sim.recording import write_recording

#: a fixed start time keeps a replayed log byte-identical from one replay to the next
START_TIME_NS = 1_700_000_000_000_000_000


def replay(name: str, context, seed: int, index: int, path: str | Path) -> dict:
    """Re-fly run ``index`` and write its log to ``path``; return ``{"row", "log", ...}``.

    With the BLAS library on one thread, as the runner runs every run (see ``runner._call_batch``),
    so the replay repeats the stored row to the last bit.
    """
    with threadpool_limits(limits=1):
        return _replay(name, context, seed, index, path)


def _replay(name: str, context, seed: int, index: int, path: str | Path) -> dict:
    if isinstance(context, MissionStudy):
        run = missions.run_missions(context, seed, [index], record=True)[0]
        table = run.plan.setpoints if run.plan is not None else None
        plan_json = json.dumps(plan_document(run.plan)) if run.plan is not None else None
        extra = {"set": run.run_set.label, "sample": run.sample, "planner": run.run_set.planner,
                 "allowable_risk": run.plan.spec.planner.allowable_risk if run.plan else None}
        controller = run.run_set.controller
        uncertainty = run.run_set.uncertainty
        flight = run.flight
        row = {"run": index, **run.row}
        spec_document = run.plan.spec.document if run.plan is not None else context.spec.document
    else:
        run = passes.run_passes(context, seed, [index], record=True)[0]
        table, plan_json, flight = run.table, None, run.flight
        extra = {"obstacle": run.row["obstacle"], "design_clearance_m": run.design.clearance}
        controller = context.controller
        uncertainty = "table1"
        row = {"run": index, **run.row}
        spec_document = context.spec.document
    if flight is None:
        return {"row": row, "log": None, "reason": row.get("plan_error", "no flight")}
    mission = {"name": context.spec.name, "spec": spec_document, "study": name, "seed": seed, "run": index, **extra}
    write_log(path, mission, controller, uncertainty, context, flight, table, plan_json)
    return {"row": row, "log": str(path)}


def write_log(path, mission: dict, controller: str, uncertainty: str, context, flight: VehicleFlight, table,
              plan_json) -> Path:
    """Write ``flight`` (recorded) as a flight log (:func:`flightops.sim.recording.write_recording`), with the
    run's drawn parameters and true obstacles in the vehicle metadata."""
    sample = flight.sample
    vehicle = {"profile": context.spec.vehicle.profile, "mass_kg": sample.mass,
               "inertia_kg_m2": np.asarray(sample.inertia).tolist(),
               "drag_translational": np.asarray(sample.drag_translational).tolist(),
               "drag_rotational": np.asarray(sample.drag_rotational).tolist(),
               "disturbance_force_n": np.asarray(sample.force).tolist(),
               "disturbance_torque_nm": np.asarray(sample.torque).tolist(),
               "true_obstacles": [{"name": o.name, "top": o.top, "polygon": np.asarray(o.polygon).tolist()}
                                  for o in flight.obstacles]}
    controller_meta = {"name": controller, "rate_hz": context.control_rate_hz,
                       "physics_rate_hz": context.physics_rate_hz, "uncertainty": uncertainty}
    m = flight.metrics
    return write_recording(path, flight.recording, flight.events, float(m.first_collision[0]) if m.collided[0] else
                           np.nan, mission=mission, vehicle=vehicle, controller=controller_meta, plan_json=plan_json,
                           setpoints_csv=format_setpoints(table) if table is not None else None,
                           start_time_ns=START_TIME_NS)


def same_row(replayed: dict, stored: dict) -> bool:
    """Whether a replayed row equals the study's row (floats as the CSV stores them: repr round-trips)."""
    return all(_same(replayed.get(k), v) for k, v in stored.items())


def _same(a, b) -> bool:
    if isinstance(a, float) and isinstance(b, (int, float)) and not isinstance(b, bool):
        return float(repr(a)) == float(b) or (a != a and b != b)
    return a == b or (a in ("", None) and b in ("", None))

