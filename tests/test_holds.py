"""Holds at rest points (flightops/planning/holds.py): the deconfliction's second enforcement, after offsets."""

import numpy as np
import pytest

from flightops.errors import PlanningError
from flightops.planning import deconfliction as dc
from flightops.planning import holds
from flightops.planning.trajectory import plan_trajectory

RATE = 50.0


def _trajectory(points, targets):
    points, targets = np.asarray(points, dtype=float), np.asarray(targets)
    return plan_trajectory(points, targets >= 0, 1.0, [1.0, 1.0, 1.0], 1.0, 1.0, None, targets)


def _scenario(seed):
    """Two vehicles 3 m apart visiting random targets; the first passes 0.5 m high over the second's home."""
    rng = np.random.default_rng(seed)
    homes = [[0.0, 0.0], [3.0, 0.0]]
    trajectories = []
    for k, home in enumerate(homes):
        n = int(rng.integers(2, 5))
        points = rng.uniform([-1, -1, 0.6], [4, 4, 1.6], (n, 3))
        if k == 0:
            low = [3.0 + rng.normal(0, 0.2), rng.normal(0, 0.2), 0.5]
            points = np.insert(points, int(rng.integers(n + 1)), low, axis=0)
        route = np.vstack([[home[0], home[1], 1.0], points, [home[0], home[1], 1.0]])
        targets = np.full(len(route), -1)
        targets[1:-1] = np.arange(len(route) - 2)
        trajectories.append(_trajectory(route, targets))
    return homes, trajectories


def test_a_longer_dwell_at_a_target_deconflicts_a_fleet_no_start_offset_can():
    homes, trajectories = _scenario(30)  # a seeded scan's case: offsets fail, holds do not
    flights = [holds.flight_of([t], RATE, h, 10.0) for t, h in zip(trajectories, homes)]
    with pytest.raises(PlanningError):
        dc.deconflict(flights, 0.8, 0.8, RATE, 1.0)
    rescue, made = holds.hold_rescue([[t] for t in trajectories], homes, [10.0, 10.0], [None, None], RATE)
    offsets, approach = dc.deconflict(flights, 0.8, 0.8, RATE, 1.0, rescue=rescue)
    assert approach.ok() and list(made) == [1]
    held, added = made[1]
    extra = sum(h.extra for h in added)
    assert extra > 0 and held[0].duration == pytest.approx(trajectories[1].duration + extra)
    flown = [flights[0], holds.flight_of(held, RATE, homes[1], 10.0)]
    checked = dc.check_fleet(flown, offsets, 0.8, 0.8, 2 * RATE)  # between the samples too
    assert checked.ok(), checked.describe()
    for hold in added:  # each extra dwell is at a target, where the vehicle was at rest
        assert hold.target >= 0 and held[0].segments[hold.segment].kind == "hold"


def test_a_battery_budget_bounds_the_holds():
    homes, trajectories = _scenario(30)
    flights = [holds.flight_of([t], RATE, h, 10.0) for t, h in zip(trajectories, homes)]
    rescue, made = holds.hold_rescue([[t] for t in trajectories], homes, [10.0, 10.0],
                                     [None, trajectories[1].duration + 0.1], RATE)
    with pytest.raises(PlanningError):
        dc.deconflict(flights, 0.8, 0.8, RATE, 1.0, rescue=rescue)
    assert not made


def test_extend_hold_lengthens_one_hold_and_delays_the_rest():
    trajectory = _trajectory([[0, 0, 1], [1, 0, 1], [1, 1, 1], [0, 0, 1]], [-1, 0, 1, -1])
    index = next(k for k, s in enumerate(trajectory.segments) if s.kind == "hold")
    held = holds.extend_hold(trajectory, index, 2.0)
    assert held.duration == pytest.approx(trajectory.duration + 2.0)
    start = trajectory.segments[index].t0
    t = np.linspace(0.0, trajectory.duration, 301)
    before, after = t[t <= start], t[t > start + trajectory.segments[index].duration]
    assert np.allclose(held.evaluate(before)[0], trajectory.evaluate(before)[0])
    assert np.allclose(held.evaluate(after + 2.0)[0], trajectory.evaluate(after)[0])
    assert held.waypoint_times[-1] == pytest.approx(trajectory.waypoint_times[-1] + 2.0)
    with pytest.raises(ValueError):
        holds.extend_hold(trajectory, index + 1, 1.0)  # a move is not a hold


def test_the_held_flight_checked_is_the_setpoint_table_plan_fleet_makes():
    from flightops.planning import planner as pl

    trajectory = _trajectory([[0, 0, 1], [1, 0, 1], [1, 1, 1], [0, 0, 1]], [-1, 0, 1, -1])
    index = next(k for k, s in enumerate(trajectory.segments) if s.kind == "hold")
    held = holds.extend_hold(trajectory, index, 1.5)
    t, position = holds.flight_of([held], 100.0, [0.0, 0.0], 10.0).sorties[0]
    samples = pl._samples(held, 100.0)  # what plan_fleet's tables are made of
    assert np.array_equal(t, samples[0]) and np.array_equal(position, samples[1])
