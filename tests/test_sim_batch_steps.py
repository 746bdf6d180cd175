"""The compiled step's multi-step call and its threads change no number.

``VehicleBatch.advance(k)`` is k calls of ``step()`` in one compiled call (gusts, crash checks and
the delay line inside), and the vehicles are a parallel loop: the states, the delayed noisy
measurements, the crashes and their events must be bit for bit those of single steps, of one thread
and of each vehicle flown alone.
"""

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from flightops.sim.randomness import vehicle_rng, vehicle_rngs
from flightops.sim.uncertainty import UncertaintyModel
from flightops.sim.vehicles import VehicleBatch
from flightops.vehicle import dynamics as dyn
from flightops.vehicle import fast_step
from flightops.vehicle.profiles import PROFILES
from flightops.vehicle.sensors import SensorModel

pytestmark = pytest.mark.skipif(not fast_step.AVAILABLE, reason="numba is not installed")

PROFILE = PROFILES["paper"]
N = 20
TICKS = 110  # x 7 steps: past a block of draws (randomness.CHUNK = 512 steps)
SUBSTEPS = 7


def commands():
    """Attitude commands (TICKS, N) wild enough that some vehicles tumble or land hard."""
    rng = np.random.default_rng(2)
    roll = rng.normal(0.0, 0.5, (TICKS, N))
    pitch = rng.normal(0.0, 0.5, (TICKS, N))
    yaw = rng.normal(0.0, 1.0, (TICKS, N))
    thrust = PROFILE.weight * rng.uniform(0.0, 1.7, (TICKS, N))
    return roll, pitch, yaw, thrust


def fly(rngs, rows, threads=1, multi=True):
    sensor = SensorModel(0.01, 0.02, 0.011)  # a 5-step delay line
    n = len(rngs)
    batch = VehicleBatch(PROFILE, rngs, dyn.hover_state(PROFILE, [0.0, 0.0, 0.5], n), 500.0,
                         UncertaintyModel.table1(), sensor=sensor, engine="compiled", threads=threads)
    roll, pitch, yaw, thrust = (c[:, rows] for c in commands())
    measured = []
    for k in range(TICKS):
        batch.set_attitude(roll[k], pitch[k], yaw[k], 0.0, True, thrust[k], mask=~batch.crashed)
        if multi:
            batch.advance(SUBSTEPS)
        else:
            for _ in range(SUBSTEPS):
                batch.step()
        measured.append(np.concatenate(batch.measure(), axis=1))
    return batch, np.array(measured)


def same(a, b, rows=slice(None)):
    (ba, ma), (bb, mb) = a, b
    assert np.array_equal(ba.x[rows], bb.x)
    assert np.array_equal(ma[:, rows], mb)
    assert np.array_equal(ba.crash_reason[rows], bb.crash_reason)
    assert np.array_equal(ba.charge_used[rows], bb.charge_used)


def test_advance_is_single_steps_bit_for_bit():
    multi = fly(vehicle_rngs(11, N), slice(None))
    single = fly(vehicle_rngs(11, N), slice(None), multi=False)
    same(multi, single)
    assert multi[0].events == single[0].events
    assert multi[0].t == single[0].t and multi[0].steps == TICKS * SUBSTEPS
    assert 0 < multi[0].crashed.sum() < N  # the crash bookkeeping inside the call was exercised


def compare_threads() -> None:
    """Two threads against one (run in a fresh process: see the test)."""
    two = fly(vehicle_rngs(11, N), slice(None), threads=2)
    one = fly(vehicle_rngs(11, N), slice(None), threads=1)
    same(two, one)
    assert two[0].events == one[0].events


def test_threads_change_no_number():
    """In a process of its own: numba's parallel layer here (GNU OpenMP) makes a later fork unsafe, and
    the Monte Carlo runner's tests fork."""
    root = Path(__file__).resolve().parents[1]
    done = subprocess.run([sys.executable, "-c", "from tests.test_sim_batch_steps import compare_threads; "
                           "compare_threads()"], cwd=root, capture_output=True, text=True,
                          env={**os.environ, "PYTHONPATH": str(root)})
    assert done.returncode == 0, done.stderr[-2000:]


def test_batch_size_changes_no_number():
    one = fly(vehicle_rngs(11, N), slice(None))
    for i in (0, int(np.flatnonzero(one[0].crashed)[0]), N - 1):
        alone = fly([vehicle_rng(11, i)], [i])
        same(one, alone, rows=[i])
        assert [(e.t, e.kind) for e in one[0].events if e.vehicle == i] == [(e.t, e.kind) for e in alone[0].events]
