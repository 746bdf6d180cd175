"""The compiled closed loop: the NLH∞ outer loop (control/fast_nlhinf.py) against its numpy reference, and
a control period in one call (sim/fast_loop.py) against the same period as separate calls.

The compiled outer loop has the reference's operations in their order: its estimate and error are the
reference's bit for bit; its commands differ only where numpy's own transcendental functions (SVML on
an AVX-512 CPU) and its vectorised complex arithmetic round differently from the C library's. The one
compiled call per period must give exactly what the separate calls give (the same functions).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from flightops.control.mission_design import MissionDesignInputs, mission_design
from flightops.control.nlhinf import NLHinfBatch, default_limits
from flightops.sim import closed_loop, fast_loop
from flightops.sim.closed_loop import CollisionChecker, fly
from flightops.sim.obstacles import true_obstacles
from flightops.sim.randomness import ChunkedNormal, vehicle_rng, vehicle_rngs
from flightops.sim.trajectories import waypoint_tour
from flightops.sim.uncertainty import UncertaintyModel
from flightops.vehicle import fast_step
from flightops.vehicle.profiles import PROFILES
from flightops.world import load_mission
from tests.test_closed_loop import ROOT

pytestmark = pytest.mark.skipif(not fast_step.AVAILABLE, reason="numba is not installed")
PAPER = PROFILES["paper"]


def outer_loops(n):
    design = mission_design(PAPER, 100.0, MissionDesignInputs(2.0, 0.3))
    limits = default_limits(PAPER, np.radians(25.0))
    return {engine: NLHinfBatch(PAPER, n, 100.0, design, limits, engine=engine) for engine in ("numpy", "compiled")}


def open_loop_inputs(n, steps, seed=3):
    """Measurements and setpoints fed to both engines: noise, pushes that saturate and release the envelope,
    accelerations that jump, headings that spin (40 % of the vehicles, up to 8 rad/s) or hold."""
    rng = np.random.default_rng(seed)
    spin = rng.uniform(-8.0, 8.0, n) * (rng.uniform(size=n) < 0.4)
    drift = 0.002 * (np.arange(n) % 5 == 0)[:, None]
    position = rng.normal(0.0, 0.3, (n, 3))
    for k in range(steps):
        position = position + rng.normal(0.0, 0.05, (n, 3)) + drift * k
        velocity = rng.normal(0.0, 0.5, (n, 3))
        acc = rng.normal(0.0, 1.0, (n, 3)) * (k % 50 < 10)
        heading = np.angle(np.exp(1j * (spin * k * 0.01 + rng.normal(0.0, 0.01, n))))
        yield position, velocity, np.zeros((n, 3)), np.zeros((n, 3)), acc, np.full(n, 0.3), heading


def test_compiled_outer_loop_is_the_numpy_one():
    n = 30
    loops = outer_loops(n)
    start = np.random.default_rng(4).normal(0.0, 0.3, (n, 3))
    for loop in loops.values():
        loop.reset(0.0, start, start, np.zeros((n, 3)), np.zeros((n, 3)))
    worst = 0.0
    for inputs in open_loop_inputs(n, 600):
        (ref, ref_error, ref_estimate), (cmd, error, estimate) = (loop.update(*inputs) for loop in loops.values())
        assert np.array_equal(error, ref_error) and np.array_equal(estimate, ref_estimate)  # no transcendental
        assert np.array_equal(cmd.saturated, ref.saturated) and np.array_equal(cmd.yaw, ref.yaw)
        for name in ("thrust", "roll", "pitch", "force"):
            a, b = getattr(cmd, name), getattr(ref, name)
            worst = max(worst, float(np.max(np.abs(a - b) / np.maximum(np.abs(b), 1e-3))))
    assert worst < 1e-9  # last-bit differences of cos/sin/arcsin/arctan2 and the compensator's complex sums
    compiled, reference = loops["compiled"], loops["numpy"]
    assert compiled.released.any() and np.array_equal(compiled.released, reference.released)
    assert compiled.spin_compensator.active.sum() > n // 4  # spinning vehicles were compensated
    assert np.array_equal(compiled.spin_compensator.active, reference.spin_compensator.active)


def test_compiled_outer_loop_alone_is_the_batch_bit_for_bit():
    n = 12
    batch = outer_loops(n)["compiled"]
    alone = [outer_loops(1)["compiled"] for _ in range(n)]
    for inputs in open_loop_inputs(n, 300, seed=8):
        cmd, error, _ = batch.update(*inputs)
        for i, loop in enumerate(alone):
            one, one_error, _ = loop.update(*(v[i:i + 1] for v in inputs))
            assert one.thrust[0] == cmd.thrust[i] and one.roll[0] == cmd.roll[i] and one.pitch[0] == cmd.pitch[i]
            assert np.array_equal(one.force[0], cmd.force[i]) and np.array_equal(one_error[0], error[i])


def test_take_exactly_is_the_draws_in_order_across_a_refill():
    a = ChunkedNormal(vehicle_rngs(3, 4), 6, chunk=8)
    b = ChunkedNormal(vehicle_rngs(3, 4), 6, chunk=8)
    for m in (5, 5, 7, 1, 8):  # straddles the refills
        block = a.take_exactly(m)
        assert block.shape == (4, m, 6) and not block.flags.c_contiguous  # laid out as a view (one array type)
        assert np.array_equal(block, np.stack([b.next().copy() for _ in range(m)], axis=1))


def tour():
    return waypoint_tour(np.array([[0, 0, 1.5], [1.5, 0, 1.5], [1.5, 1.5, 2.0]]), max_speed=1.0,
                         max_acceleration=1.0, hold=1.0, vehicle="paper", mission="paper_sil")


def compiled_heading(batch):
    heading = np.empty(batch.n)
    fast_loop.heading_block(np.arange(batch.n), 0, batch.n, batch.x, heading)
    return heading


def test_a_period_in_one_call_is_the_separate_calls_bit_for_bit(monkeypatch):
    """Table I vehicles (two beyond their yaw authority, test_yaw_lead's), a lead-in, a delay line: the
    fused call against advance, measure, update, set_attitude one after the other (with its heading)."""
    table = tour().truncated(6.0)

    def seeds():  # 38 Table I vehicles and 2 that spin
        return vehicle_rngs(21, 38) + [vehicle_rng(2024, 11), vehicle_rng(2024, 19)]

    profile = replace(PAPER, sensor=replace(PAPER.sensor, latency=0.012))  # a 6-step delay line
    loops = []
    init = NLHinfBatch.__init__

    def kept(self, *args, **kwargs):
        init(self, *args, **kwargs)
        loops.append(self)

    monkeypatch.setattr(NLHinfBatch, "__init__", kept)
    fused = fly(table, profile, "nlhinf", rngs=seeds(), uncertainty=UncertaintyModel.table1(), lead_in=1.0)
    assert loops[-1].spin_compensator.active.any()  # a vehicle spins: its force goes through the compensator
    monkeypatch.setattr(closed_loop, "CompiledLoop", closed_loop.StepwiseLoop)
    monkeypatch.setattr(closed_loop, "heading", compiled_heading)
    apart = fly(table, profile, "nlhinf", rngs=seeds(), uncertainty=UncertaintyModel.table1(), lead_in=1.0)
    for name in ("position", "quaternion", "measured_position", "command_thrust", "command_roll", "command_force",
                 "estimate", "battery_voltage"):
        assert np.array_equal(getattr(fused, name), getattr(apart, name), equal_nan=True), name
    assert fused.events == apart.events
    assert np.degrees(np.abs(fused.command_roll)).max() > 5.0  # it flew


def test_a_vehicle_alone_is_the_batch_in_the_compiled_loop():
    table = tour().truncated(5.0)
    batch = fly(table, PAPER, "nlhinf", n=6, seed=9, uncertainty=UncertaintyModel.table1(), lead_in=0.5)
    for i in (0, 5):
        alone = fly(table, PAPER, "nlhinf", rngs=[vehicle_rng(9, i)], uncertainty=UncertaintyModel.table1(),
                    lead_in=0.5)
        assert np.array_equal(alone.position[0], batch.position[i])
        assert np.array_equal(alone.command_force[0], batch.command_force[i])


def test_compiled_contacts_are_the_exact_collision_test(monkeypatch):
    """Points near paper_sil's true obstacles (drawn per vehicle): the compiled ellipse test gives the
    answers of obstacles.collisions (clearance by risk._ellipse_distance) for every point."""
    spec = load_mission(ROOT / "missions" / "paper_sil.yaml")
    n = 200
    sets = [true_obstacles(spec.obstacles, vehicle_rng(5, i)) for i in range(n)]
    checker = CollisionChecker(sets, PAPER.body_radius)
    rng = np.random.default_rng(1)
    hits = 0
    for _ in range(30):
        positions = np.empty((n, 3))
        for i in range(n):
            o = sets[i][rng.integers(len(sets[i]))]
            positions[i, :2] = o.polygon[rng.integers(len(o.polygon))] + rng.normal(0.0, 0.3, 2)
            positions[i, 2] = rng.uniform(0.0, 1.2 * o.top)
        compiled = checker.check(positions)
        with monkeypatch.context() as m:
            m.setattr(fast_step, "AVAILABLE", False)
            reference = checker.check(positions)
        assert np.array_equal(compiled, reference)
        hits += compiled.sum()
    assert 0.2 * 30 * n < hits < 0.9 * 30 * n  # both answers were met


def test_many_ticks_per_call_are_one_tick_per_call(monkeypatch):
    """fly_tables (no recording) flies up to TICKS_PER_CALL ticks per compiled call, the collision test and
    the metrics inside: the same flights and figures as one tick per call, bit for bit, but the peaks of
    the tilt, roll and pitch flown (numpy's arccos, arctan2, arcsin against the C library's: 1e-14).
    Tables of different lengths (a call ends where a vehicle's flight does), a tour through the column of
    paper_sil (collisions counted), Table I vehicles."""
    from flightops.sim.multi import fly_tables

    spec = load_mission(ROOT / "missions" / "paper_sil.yaml")
    through = waypoint_tour(np.array([[-3.0, 1.5, 1.5], [1.0, 1.5, 1.5], [1.0, -3.0, 1.5]]), max_speed=1.5,
                            max_acceleration=1.5, hold=0.5, vehicle="paper", mission="paper_sil")
    tables = [through.truncated(float(d)) for d in np.linspace(3.0, through.duration, 12)]

    def flights():
        return fly_tables(tables, PAPER, vehicle_rngs(4, len(tables)), uncertainty=UncertaintyModel.table1(),
                          obstacles=spec.obstacles, max_acceleration=1.5, arrival_distance=0.3, dwell=1.0, lead_in=1.0)

    many = flights()
    monkeypatch.setattr(closed_loop, "TICKS_PER_CALL", 1)
    one = flights()
    for a, b in zip(many, one):
        for name in ("ise", "iadu_force", "iadu_roll", "iadu_thrust", "rms_error", "max_error", "peak_roll_command",
                     "collided", "first_collision", "collision_steps", "distance", "crashed"):
            assert np.array_equal(getattr(a.metrics, name), getattr(b.metrics, name), equal_nan=True), name
        assert a.metrics.flight_time == b.metrics.flight_time
        assert np.array_equal(a.targets_reached, b.targets_reached) and a.events == b.events
        for name in ("peak_tilt", "peak_roll", "peak_pitch"):
            assert np.allclose(getattr(a.metrics, name), getattr(b.metrics, name), rtol=1e-14, atol=0.0)
    assert sum(bool(f.metrics.collided[0]) for f in many) >= 6  # the column was flown through


def test_crashes_inside_a_call_of_many_ticks_are_those_of_one_tick_per_call(monkeypatch):
    """A dive through the ground (hard landings mid-period, mid-call): the same events at the same physics
    steps, and the same figures, with many ticks per call and with one."""
    from flightops.sim.multi import fly_tables

    dive = waypoint_tour(np.array([[0, 0, 4.0], [0.5, 0, -3.0], [1.0, 0, 2.0]]), max_speed=6.0,
                         max_acceleration=9.0, hold=0.3, vehicle="paper")
    tables = [dive.truncated(float(d)) for d in np.linspace(2.0, dive.duration, 6)]

    def flights():
        return fly_tables(tables, PAPER, vehicle_rngs(3, len(tables)), uncertainty=UncertaintyModel.table1(),
                          max_acceleration=9.0, lead_in=0.5)

    many = flights()
    monkeypatch.setattr(closed_loop, "TICKS_PER_CALL", 1)
    one = flights()
    assert all(f.metrics.crashed[0] for f in many)
    events = [e for f in many for e in f.events]
    assert events and any(round(e.t * 500) % 5 for e in events)  # at physics steps inside a period (500 Hz, 100 Hz)
    for a, b in zip(many, one):
        assert a.events == b.events
        assert np.array_equal(a.metrics.ise, b.metrics.ise) and np.array_equal(a.metrics.distance, b.metrics.distance)


def test_the_parallel_variants_are_not_cached():
    """numba's cache knows a function by its name and line, not by ``parallel``: cached, the serial and the
    parallel variant of one function would share an entry, and a process would run whichever was compiled
    first (the serial code when two threads were asked for; OpenMP code in a forked Monte Carlo worker)."""
    for serial, parallel in ((fast_step.advance_serial, fast_step.advance),
                             (fast_loop.control_periods_serial, fast_loop.control_periods_parallel)):
        assert parallel.targetoptions.get("parallel") and not serial.targetoptions.get("parallel")
        assert type(parallel._cache).__name__ == "NullCache"  # not cached
        assert serial.py_func is parallel.py_func  # the one body both compile


def compare_threads_in_the_loop() -> None:
    """The compiled closed loop on two threads against one (run in a fresh process: see the test)."""
    from flightops.sim.multi import fly_tables

    spec = load_mission(ROOT / "missions" / "paper_sil.yaml")
    table = tour().truncated(4.0)

    def flights(threads):
        return fly_tables([table] * 40, PAPER, vehicle_rngs(6, 40), uncertainty=UncertaintyModel.table1(),
                          obstacles=spec.obstacles, max_acceleration=1.0, lead_in=0.5, threads=threads)

    for a, b in zip(flights(2), flights(1)):
        assert np.array_equal(a.metrics.ise, b.metrics.ise) and np.array_equal(a.metrics.max_error, b.metrics.max_error)
        assert np.array_equal(a.metrics.peak_tilt, b.metrics.peak_tilt) and a.events == b.events


def test_threads_change_no_number_in_the_compiled_loop():
    """In a process of its own (numba's OpenMP layer makes a later fork unsafe, and the runner's tests fork)."""
    import os
    import subprocess
    import sys

    done = subprocess.run([sys.executable, "-c", "from tests.test_fast_loop import compare_threads_in_the_loop; "
                           "compare_threads_in_the_loop()"], cwd=ROOT, capture_output=True, text=True,
                          env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert done.returncode == 0, done.stderr[-2000:]
