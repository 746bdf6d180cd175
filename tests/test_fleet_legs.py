"""The fleet's legs from and to its homes planned by forked workers (flightops/planning/fleet_legs.py): the same plan."""

import os

import numpy as np
import pytest

from flightops.planning import fleet_legs
from flightops.planning.fleet import plan_fleet
from flightops.planning.fleet_legs import MIN_PARALLEL_LEGS, leg_durations
from flightops.world import load_mission, parse_mission
from test_fleet import MISSIONS

fork_only = pytest.mark.skipif("fork" not in __import__("multiprocessing").get_all_start_methods(),
                               reason="the parallel legs need fork")


@fork_only
def test_legs_are_planned_in_other_processes_each_once_with_progress():
    parent = os.getpid()
    seen = []
    keys = [("leg", k % 40) for k in range(80)]  # 40 distinct keys, each asked twice
    durations = leg_durations(keys, lambda key: float(os.getpid() * 1000 + key[1]), workers=2,
                              progress=lambda done, total: seen.append((done, total)))
    assert sorted(durations) == sorted(set(keys))
    pids = {int(d // 1000) for d in durations.values()}
    assert parent not in pids and len(pids) >= 1  # planned by the workers, not here
    assert all(int(d) % 1000 == key[1] for key, d in durations.items())  # each key's own leg
    assert seen[-1] == (40, 40) and [d for d, _ in seen] == list(range(1, 41))
    assert fleet_legs._JOB is None  # nothing of the job is left for the next fork


def test_few_legs_or_one_worker_are_planned_here():
    parent = os.getpid()
    few = leg_durations([k for k in range(MIN_PARALLEL_LEGS - 1)], lambda key: float(os.getpid()), workers=2)
    one = leg_durations([k for k in range(2 * MIN_PARALLEL_LEGS)], lambda key: float(os.getpid()), workers=1)
    assert {int(d) for d in few.values()} == {parent} and {int(d) for d in one.values()} == {parent}


@fork_only
def test_a_fleet_planned_with_two_workers_is_the_serial_plan():
    document = load_mission(MISSIONS / "paper_sil.yaml").document
    document["vehicles"] = 2
    spec = parse_mission(document, "paper_sil.yaml")
    serial = plan_fleet(spec, seed=3)
    calls = []
    parallel = plan_fleet(spec, seed=3, workers=2, leg_progress=lambda done, total: calls.append(total))
    assert calls and calls[0] >= MIN_PARALLEL_LEGS  # paper_sil's 16 targets, two homes: 64 legs, in workers
    timing = {"fleet_planning_s", "planning_s"}
    assert {k: v for k, v in serial.summary.items() if k not in timing} == \
        {k: v for k, v in parallel.summary.items() if k not in timing}
    for a, b in zip(serial.vehicles, parallel.vehicles):
        assert a.offset == b.offset and np.array_equal(a.targets, b.targets)
        for sa, sb in zip(a.setpoints, b.setpoints):
            assert np.array_equal(sa.position, sb.position) and np.array_equal(sa.t, sb.t)
