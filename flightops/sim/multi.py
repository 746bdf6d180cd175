"""Many setpoint tables flown in one batch: each vehicle its own table, as if it flew alone.

:func:`~flightops.sim.closed_loop.fly` flies *one* table with N vehicles. A Monte Carlo study
has one plan, hence one table, per run; flying the runs one at a time would waste the batch
simulator (its compiled loop pays Python once per call for the whole batch: a batch of 500 flies
paper_sil at ~1 M vehicle-steps/s, ``tools/bench_physics.py``). :func:`fly_tables` flies N tables
together through the same loop as ``fly``,
:func:`~flightops.sim.closed_loop.fly_batch`, which

- pads the tables to the longest: after its own end a vehicle holds its last setpoint at
  rest (what :meth:`SetpointTable.at` gives past the end), and keeps flying, but
- takes each vehicle's figures at its own last control step and stops its recording there, so
  what the others do later changes nothing;
- first hovers every vehicle ``lead_in`` s at its own first setpoint.

What differs from ``fly``: the targets (below). The NLH∞ design is the same
(:func:`~flightops.control.mission_design.mission_design`: for the mission's acceleration limit,
which every plan of it respects), so one design serves the batch and a run's controller does not
depend on the other runs of its batch.

Vehicle i's randomness comes only from ``rngs[i]`` (parameters, gusts, noise, true obstacles),
every operation of the loop is row by row, and the setpoints are evaluated exactly as
:meth:`SetpointTable.at` evaluates them (:func:`~flightops.sim.closed_loop.setpoints_at`): so
vehicle i's figures in a batch are bit for bit those of the same table and generator flown alone,
here or by ``fly`` (``tests/test_montecarlo_batch.py`` checks both).

Targets reached (eq. 4) are found after the flight by
:func:`flightops.review.metrics.target_visits` on the true positions at the control rate, the
review's own definition, so a replayed run's log reviews to the same count (``fly`` counts them
with the streaming accumulator, a lower bound of this: see :mod:`flightops.sim.metrics`).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Callable, Sequence

import numpy as np

from flightops.control.mission_design import MissionDesignInputs, mission_design
from flightops.control.nlhinf import NLHinfDesign
from flightops.control.pid import PIDGains
from flightops.review.metrics import target_visits
from flightops.setpoints import SetpointTable
from flightops.sim.closed_loop import LEAD_IN, SetpointArrays, control_steps, fly_batch, setpoints_at
from flightops.sim.metrics import SimMetrics, target_positions
from flightops.sim.obstacles import TrueObstacle
from flightops.sim.recording import Recording
from flightops.sim.uncertainty import UncertaintyModel, VehicleSample
from flightops.sim.vehicles import SimEvent
from flightops.vehicle.profiles import VehicleProfile

#: what this module offers (setpoints_at, SetpointArrays, control_steps and Recording live in the loop's
#: modules and are here for the callers that found them here)
__all__ = ["Recording", "SetpointArrays", "VehicleFlight", "control_steps", "fly_tables", "setpoints_at"]


@dataclass(frozen=True)
class VehicleFlight:
    """One vehicle's flight of its own table.

    metrics : its :class:`SimMetrics` (one row; ``flight_time`` its own; no targets: see
        ``targets_reached``).
    target_ids (K,), targets (K, 3) m : its table's targets (``sim.metrics.target_positions``).
    targets_reached (K,) bool : eq. 4 by ``review.metrics.target_visits``.
    obstacles : its true obstacles; sample : its drawn parameters and constant disturbances.
    events : what happened to it up to its end (vehicle index 0 = itself).
    recording : its trajectories if recorded, else None.
    """

    metrics: SimMetrics
    target_ids: np.ndarray
    targets: np.ndarray
    targets_reached: np.ndarray
    obstacles: tuple[TrueObstacle, ...]
    sample: VehicleSample
    events: tuple[SimEvent, ...]
    recording: Recording | None


def fly_tables(tables: Sequence[SetpointTable], profile: VehicleProfile, rngs: Sequence[np.random.Generator],
               controller: str = "nlhinf", uncertainty: UncertaintyModel | None = None,
               physics_rate_hz: float = 500.0, control_rate_hz: float = 100.0, obstacles=None,
               arrival_distance: float = 0.3, dwell: float = 1.0, max_tilt: float | None = None,
               record: bool = False, settle_time: float = 0.0, design: NLHinfDesign | None = None,
               gains: PIDGains | None = None, max_acceleration: float | None = None, lead_in: float = LEAD_IN,
               progress: Callable[[float], None] | None = None, threads: int = 1) -> list[VehicleFlight]:
    """Fly table i with vehicle i (generator ``rngs[i]``), all in one batch.

    :func:`~flightops.sim.closed_loop.fly_batch`, with its parameters, but for ``design``
    (default :func:`~flightops.control.mission_design.mission_design` for ``max_acceleration``, m/s^2,
    the mission's limit, which is then required) and
    ``record`` (each vehicle's :class:`Recording`, for a flight log). ``threads``: of the compiled loop
    (a speed setting, the numbers do not depend on it; not in a forked worker: see ``VehicleBatch``).

    Returns
    -------
    list of VehicleFlight, in the order of ``tables``.
    """
    n = len(tables)
    if n == 0:
        return []
    if controller == "nlhinf" and design is None:
        if max_acceleration is None:
            raise ValueError("fly_tables needs a design or max_acceleration for the NLH-inf loop (see mission_design)")
        design = mission_design(profile, control_rate_hz, MissionDesignInputs(max_acceleration, arrival_distance))
    flight = fly_batch(tables, profile, rngs, controller, uncertainty, physics_rate_hz, control_rate_hz, obstacles,
                       arrival_distance, dwell, max_tilt, record, settle_time, design, gains, lead_in=lead_in,
                       keep_positions=True, progress=progress, threads=threads)
    dt_c = 1.0 / control_rate_hz
    out = []
    for i, table in enumerate(tables):
        steps = int(flight.ends[i])
        ids, targets = target_positions(table)
        times = np.arange(steps) * dt_c
        visits = target_visits(times, flight.positions[i, :steps], targets, arrival_distance, dwell) if len(ids) else []
        reached = np.array([v.reached for v in visits], dtype=bool)
        end_time = (steps - 1) * dt_c
        events = tuple(replace(e, vehicle=0) for e in flight.events if e.vehicle == i and e.t <= end_time + 1e-12)
        out.append(VehicleFlight(metrics=flight.vehicle_metrics(i), target_ids=ids, targets=targets,
                                 targets_reached=reached, obstacles=tuple(flight.obstacles[i]),
                                 sample=flight.samples[i], events=events,
                                 recording=flight.recorder.vehicle(i, steps) if record else None))
    return out
