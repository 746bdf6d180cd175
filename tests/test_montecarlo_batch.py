"""Batch == single: a run flown inside a batch is bit-identical to the same run alone."""

from dataclasses import replace

import numpy as np
import pytest

from flightops.montecarlo import missions, passes, studies
from flightops.montecarlo.runner import run_study
from flightops.planning.planner import plan
from flightops.sim.closed_loop import fly
from flightops.control.mission_design import MissionDesignInputs, mission_design
from flightops.sim.multi import fly_tables, setpoints_at
from flightops.sim.randomness import vehicle_rng
from flightops.sim.trajectories import waypoint_tour
from flightops.sim.uncertainty import UncertaintyModel
from flightops.vehicle.profiles import get_profile
from tests import montecarlo_missions as mm

PAPER = get_profile("paper")
FIELDS = ("ise", "iadu_force", "iadu_roll", "iadu_pitch", "iadu_thrust", "rms_error", "max_error", "peak_tilt",
          "peak_roll_command", "peak_pitch_command", "collided", "first_collision", "collision_steps", "distance",
          "crashed", "crash_reason")


def tours():
    """Three tables of different lengths (the batch pads to the longest)."""
    a = waypoint_tour([[0, 0, 1.5], [0.8, 0.2, 1.5]], max_speed=2.0, max_acceleration=3.0, hold=0.4)
    b = waypoint_tour([[0.5, 0.5, 1.0], [0.5, -0.3, 1.3], [0.1, 0.0, 1.2]], max_speed=2.0, max_acceleration=3.0,
                      hold=0.3)
    c = waypoint_tour([[-0.5, 0, 1.2], [-0.5, 0.5, 1.2]], max_speed=2.0, max_acceleration=3.0, hold=0.2, yaw=0.7)
    return [a, b, c]


def quick_risk(spec):
    """The risk study with short passes (tests only)."""
    return replace(studies.make_context("risk", spec, studies.StudyOptions()), hold=0.3, pass_length=1.2)


def same_metrics(m1, m2):
    for name in FIELDS:
        a, b = getattr(m1, name), getattr(m2, name)
        assert np.array_equal(a, b, equal_nan=True), name
    assert m1.flight_time == m2.flight_time


def test_setpoints_at_is_table_at_bit_for_bit(tmp_path):
    table = plan(mm.load(tmp_path), seed=3).setpoints
    times = np.concatenate([[-0.5, 0.0], np.arange(1, int(table.duration * 100) + 30) * 0.01, [0.0137, 1.23456]])
    arrays = setpoints_at(table, times)
    for i, t in enumerate(times):
        sp = table.at(float(t))
        assert np.array_equal(sp.position, arrays.position[i])
        assert np.array_equal(sp.velocity, arrays.velocity[i])
        assert np.array_equal(sp.acceleration, arrays.acceleration[i])
        assert sp.yaw == arrays.yaw[i] and sp.target == arrays.target[i]


def test_one_table_flies_exactly_as_closed_loop_fly(tmp_path):
    spec = mm.load(tmp_path)
    table = tours()[0]
    design = mission_design(PAPER, 100.0, MissionDesignInputs(3.0, 0.3))
    kwargs = dict(uncertainty=UncertaintyModel.table1(), obstacles=spec.obstacles, arrival_distance=0.3, dwell=0.3,
                  design=design)
    reference = fly(table, PAPER, "nlhinf", rngs=[vehicle_rng(7, 0)], record=True, **kwargs)
    mine = fly_tables([table], PAPER, [vehicle_rng(7, 0)], record=True, **kwargs)[0]
    same_metrics(reference.metrics, mine.metrics)
    assert np.array_equal(reference.position[0], mine.recording.position)
    assert np.array_equal(reference.command_thrust[0], mine.recording.command_thrust)
    assert np.array_equal(reference.metrics.targets_reached[0], mine.targets_reached)
    assert mine.targets_reached.all()  # a short tour without obstacles in the way: every target held


@pytest.mark.parametrize("controller, count", [("nlhinf", 3), ("pid", 2)])
def test_a_vehicle_in_a_batch_of_different_tables_equals_it_alone(tmp_path, controller, count):
    spec = mm.load(tmp_path)
    tables = tours()[3 - count:]
    rngs = lambda: [vehicle_rng(11, i) for i in range(count)]  # noqa: E731 - fresh generators each time
    kwargs = dict(controller=controller, uncertainty=UncertaintyModel.table1(), obstacles=spec.obstacles,
                  arrival_distance=0.3, dwell=0.3, max_acceleration=3.0)
    together = fly_tables(tables, PAPER, rngs(), **kwargs)
    assert len({t.duration for t in tables}) == count
    for i, table in enumerate(tables):
        alone = fly_tables([table], PAPER, [rngs()[i]], **kwargs)[0]
        same_metrics(alone.metrics, together[i].metrics)
        assert np.array_equal(alone.targets_reached, together[i].targets_reached)
        assert alone.sample.mass == together[i].sample.mass
        # each vehicle's figures end with its own table
        assert together[i].metrics.flight_time == pytest.approx(table.duration + 0.01, abs=1e-9)
        assert all(e.t <= table.duration + 1e-9 for e in together[i].events)
    assert together[0].metrics.ise[0, 0] != together[1].metrics.ise[0, 0]


def test_study_rows_in_a_batch_equal_the_runs_alone(tmp_path):
    spec = mm.load(tmp_path)
    context = studies.make_context("robustness", spec, studies.StudyOptions())
    batch = missions.batch(context, 5, [0, 1], lambda done: None)
    assert missions.batch(context, 5, [1], lambda done: None) == [batch[1]]
    assert batch[0]["planner_seed"] != batch[1]["planner_seed"] and batch[1]["flown"] is True
    risk = quick_risk(spec)
    rows = passes.batch(risk, 2, [3, 4, 5], lambda done: None)
    assert passes.batch(risk, 2, [4], lambda done: None) == [rows[1]]
    assert len({r["design_clearance_m"] for r in rows}) == 3


def test_the_runner_gives_the_same_rows_whatever_the_batching(tmp_path):
    spec = mm.load(tmp_path)
    context = quick_risk(spec)
    study = studies.study("risk")
    serial = run_study(study, context, 4, 1, tmp_path / "a", workers=1, max_batch=3)
    pooled = run_study(study, context, 4, 1, tmp_path / "b", workers=2, max_batch=4)
    assert serial == pooled and [r["run"] for r in serial] == [0, 1, 2, 3]
