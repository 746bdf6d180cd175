"""The closed loop's control periods in one compiled call: physics, measurement, NLH∞ outer loop, hold, tally.

:func:`~flightops.sim.closed_loop.fly_batch` flies N vehicles with the outer loop at the control rate
and the physics (inner loop, RK4, gusts, crashes, delay line) at the physics rate. With both in numba
(:mod:`flightops.vehicle.fast_step`, :mod:`flightops.control.fast_nlhinf`), what is left between two
control ticks is Python's handing over of arrays; :func:`control_periods` takes that away too: per block
of vehicles it advances the physics over the last hold, takes the (delayed, noisy) measurement and the
heading, runs the outer loop and holds its command, the steps that ``VehicleBatch.advance``,
``VehicleBatch.measure``, ``NLHinfBatch.update`` and ``VehicleBatch.set_attitude`` take one after the
other, in their order and with their arithmetic (a vehicle's numbers are those of the separate calls,
and never depend on the batch); and where nothing but the figures is kept per tick, it does for up to
``closed_loop.TICKS_PER_CALL`` ticks what ``fly_batch`` does at each: the collision test against the
true obstacles, the metrics (:func:`flightops.sim.metrics.accumulate_block`) and the true positions.

:class:`CompiledLoop` drives it: the random draws (the same streams, in the same order), the clock and
the crash events of :class:`~flightops.sim.vehicles.VehicleBatch`.
"""

from __future__ import annotations

import math

import numpy as np

from flightops.control.command import AttitudeBatch
from flightops.control.fast_nlhinf import outer_block
from flightops.sim.metrics import accumulate_block
from flightops.sim.obstacles import contacts
from flightops.vehicle import fast_step
from flightops.vehicle.fast_step import BLOCK, _jit, _jit_parallel, numba, vehicle_steps


@_jit
def measure_block(first, end, delay, slot, noise, position_sigma, velocity_sigma, position, velocity):
    """:func:`flightops.vehicle.sensors.measure` of the delay line's ``slot`` for vehicles first..end-1."""
    for i in range(first, end):
        for e in range(3):
            position[i, e] = delay[slot, i, e] + position_sigma * noise[i, e]
            velocity[i, e] = delay[slot, i, 3 + e] + velocity_sigma * noise[i, 3 + e]


@_jit
def heading_block(rows, first, end, x, heading):
    """The yaw (rad) of the true attitude (``closed_loop.heading``) of vehicles ``rows[first:end]``."""
    for r in range(first, end):
        i = rows[r]
        qw, qx, qy, qz = x[i, 6], x[i, 7], x[i, 8], x[i, 9]
        heading[i] = math.atan2(2 * (qw * qz + qx * qy), 1 - 2 * (qy * qy + qz * qz))


@_jit
def hold_block(rows, first, end, need, crashed, motors_on, out_roll, out_pitch, out_yaw, out_thrust, roll, pitch, yaw,
               yaw_rate, yaw_absolute, thrust):
    """``VehicleBatch.set_attitude`` of the outer loop's command (absolute yaw) for the vehicles
    ``rows[first:end]`` that have not crashed and whose outer-loop step was taken."""
    for r in range(first, end):
        i = rows[r]
        if need[i] >= 0 or crashed[i]:
            continue
        roll[i] = out_roll[i]
        pitch[i] = out_pitch[i]
        yaw[i] = out_yaw[i]
        yaw_rate[i] = 0.0
        yaw_absolute[i] = True
        thrust[i] = out_thrust[i]
        motors_on[i] = True


def control_periods(periods, k, x, speed_cmd_out, kind, gains, mix_torque, scalars, att_integral, rate_integral,
                    prev_rates, has_prev, roll, pitch, yaw, yaw_rate, yaw_absolute, thrust, rotor_thrust, motors_on,
                    crashed, crash_reason, crash_step, on_ground, torque_matrix, spin_reaction, mass, inertia,
                    inertia_inv, drag_t, drag_r, constant_force, constant_torque, extra_force, extra_torque, gust,
                    gust_noise, gust_innovation, tumble_timer, charge_used, delay, delay_head, noise, position_sigma,
                    velocity_sigma, position, velocity, heading, rows, started, has_yaw, pos_d, vel_d, acc_d, yaw_d,
                    design, control_index, phi, gu, gy0, gy1, gj, fb, integral, xhat, drive_in, u_applied,
                    saturated, excess, released, spin_rate, spin_yaw_rate, prev_yaw, prev_y, prev_acc, comp_state,
                    comp_active, tab_phi, tab_gamma, tab_c, tab_d, tab_steady, tab_have, out_thrust, out_roll,
                    out_pitch, out_yaw, out_force, out_error, out_estimate, need, boxes, ellipses, radius, checked,
                    hit, tally, dt_c, metrics, flown, tick0):
    """``periods`` control periods of N vehicles, per block of vehicles; in each period:

    - ``k`` physics steps of the held command (:func:`flightops.vehicle.fast_step.advance`'s arguments,
      ``k`` to ``delay_head``; gust_noise (N, periods k, 6)), then the measurement from the delay line's
      oldest sample and the unit ``noise`` (N, periods, 6) into ``position``, ``velocity`` (N, 3); none
      of this when k = 0 (the first tick without a lead-in: ``position`` and ``velocity`` hold it);
    - the heading (N,), the outer loop (:func:`flightops.control.fast_nlhinf.outer_block`'s arguments from
      ``rows`` (all vehicles, in order) to ``need``, the setpoints (periods, N, ...); ``spin_yaw_rate`` is
      its ``yaw_rate``; every spin filter built: no step is skipped) and its command held;
    - if ``tally``, what :func:`~flightops.sim.closed_loop.fly_batch` does at a tick: the collision test of
      the true state (:func:`flightops.sim.obstacles.contacts`: boxes, ellipses, radius; ``checked``: there
      are obstacles, all fitted; hit (N,) scratch), the metrics (the arguments of
      :func:`flightops.sim.metrics.accumulate_block` from ``dt`` on, as the tuple ``metrics``, at
      (tick0 + p) dt_c s; its ``started`` is the first period's) and the true positions (``flown``
      (N, T, 3), its column tick0 + p; none if it has no columns).
    """
    n = x.shape[0]
    slots = delay.shape[0]
    (dt, sq, iadu_force, iadu_rpt, max_error, peak_tilt, peak_roll, peak_pitch, peak_true_roll, peak_true_pitch,
     collided, first_collision, collision_steps, targets, enter, reached, arrival, dwell_less, distance,
     started_metrics, previous_force, previous_rpt, previous_position) = metrics
    hit_pending = np.zeros((1, 1), dtype=np.bool_)  # not written: every obstacle is fitted (CompiledLoop.periods)
    measured = n >= 0  # the heading is given: True, but not the literal (one compiled outer_block for all callers)
    gust_noise = gust_noise[:, :, :]  # a view of any layout, as fast_step.advance passes it (one vehicle_steps)
    for b in numba.prange((n + BLOCK - 1) // BLOCK):
        first = b * BLOCK
        end = min(n, first + BLOCK)
        for p in range(periods):
            if k > 0:
                vehicle_steps(first, end, k, p * k, x, speed_cmd_out, kind, gains, mix_torque, scalars, att_integral,
                              rate_integral, prev_rates, has_prev, roll, pitch, yaw, yaw_rate, yaw_absolute, thrust,
                              rotor_thrust, motors_on, crashed, crash_reason, crash_step, on_ground, torque_matrix,
                              spin_reaction, mass, inertia, inertia_inv, drag_t, drag_r, constant_force,
                              constant_torque, extra_force, extra_torque, gust, gust_noise, gust_innovation,
                              tumble_timer, charge_used, delay, delay_head)
                slot = ((delay_head + (p + 1) * k) % slots + 1) % slots  # DelayLine.delayed after the steps
                measure_block(first, end, delay, slot, noise[:, p], position_sigma, velocity_sigma, position,
                              velocity)
            heading_block(rows, first, end, x, heading)
            begun = started or p > 0  # (not in the call's arguments: numba takes no control flow there)
            headed = has_yaw or p > 0
            summed = started_metrics or p > 0
            outer_block(rows, first, end, begun, headed, measured, position, velocity, pos_d[p],
                        vel_d[p], acc_d[p], yaw_d[p], heading, design, control_index, phi, gu, gy0, gy1, gj, fb,
                        integral, xhat, drive_in, u_applied, saturated, excess, released, spin_rate, spin_yaw_rate,
                        prev_yaw, prev_y, prev_acc, comp_state, comp_active, tab_phi, tab_gamma, tab_c, tab_d,
                        tab_steady, tab_have, out_thrust, out_roll, out_pitch, out_yaw, out_force, out_error,
                        out_estimate, need)
            hold_block(rows, first, end, need, crashed, motors_on, out_roll, out_pitch, out_yaw, out_thrust, roll,
                       pitch, yaw, yaw_rate, yaw_absolute, thrust)
            if not tally:
                continue
            if checked:
                contacts(first, end, x, boxes, ellipses, radius, hit, hit_pending, False)
            accumulate_block(first, end, (tick0 + p) * dt_c, x, pos_d[p], out_force, out_roll, out_pitch, out_thrust,
                             hit, checked, dt, sq, iadu_force, iadu_rpt, max_error, peak_tilt, peak_roll, peak_pitch,
                             peak_true_roll, peak_true_pitch, collided, first_collision, collision_steps, targets,
                             enter, reached, arrival, dwell_less, distance, summed, previous_force, previous_rpt,
                             previous_position)
            if flown.shape[1]:
                for i in range(first, end):
                    flown[i, tick0 + p, 0] = x[i, 0]
                    flown[i, tick0 + p, 1] = x[i, 1]
                    flown[i, tick0 + p, 2] = x[i, 2]


#: :func:`control_periods` with the vehicles' blocks on numba's threads (``threads`` > 1), and without
#: (the default; see :data:`flightops.vehicle.fast_step.advance_serial`)
control_periods_parallel = _jit_parallel(control_periods)
control_periods_serial = _jit(control_periods)


class CompiledLoop:
    """A :class:`~flightops.sim.vehicles.VehicleBatch` flown by an NLH∞ outer loop
    (:class:`~flightops.control.nlhinf.NLHinfBatch`), both compiled (:func:`control_periods`).

    ``start(position, velocity)``: the first measurement (N, 3) (taken by the caller). ``period(steps,
    ...)``: ``steps`` physics steps of the command held (0 on the first tick), then the outer loop's
    step for the setpoints (pos_d, vel_d, acc_d (N, 3) m, m/s, m/s², yaw_d (N,) rad) and its command
    held; returns (command, error (N, 9), estimate (N, 9)) as ``NLHinfBatch.update`` does.
    ``position`` and ``velocity`` (N, 3) hold the measurement the outer loop used. :meth:`periods`:
    several ticks in one call with fly_batch's collision test, metrics and true positions.

    Every spin filter is built first (about 0.3 s of scipy once per process, then copied): a step in
    the compiled call is never left undone for one (as :meth:`NLHinfBatch.update` may leave one).
    """

    def __init__(self, batch, outer):
        if not (fast_step.AVAILABLE and batch.engine == "compiled" and outer.engine == "compiled"):
            raise ValueError("CompiledLoop needs numba and the compiled engines of the batch and the outer loop")
        self.batch, self.outer = batch, outer
        n = batch.n
        self.rows = np.arange(n)
        self.position = np.zeros((n, 3))
        self.velocity = np.zeros((n, 3))
        self.heading = np.zeros(n)
        comp = outer.spin_compensator
        if comp is not None:
            comp.build(np.flatnonzero(~comp.grid[-1]))

    def start(self, position: np.ndarray, velocity: np.ndarray) -> None:
        self.position[:] = position
        self.velocity[:] = velocity

    def period(self, steps: int, pos_d, vel_d, acc_d, yaw_d) -> tuple[AttitudeBatch, np.ndarray, np.ndarray]:
        out = self._call(1, steps, (pos_d[None], vel_d[None], acc_d[None], np.asarray(yaw_d)[None]))
        thrust, roll, pitch, yaw, force, error, estimate, _ = out
        return AttitudeBatch(thrust, roll, pitch, yaw, force, self.outer.saturated.copy()), error, estimate

    def periods(self, count: int, steps: int, pos_d, vel_d, acc_d, yaw_d, checker, metrics, flown, tick0: int,
                dt_c: float) -> None:
        """``count`` periods of ``steps`` > 0 physics steps, each with what ``fly_batch`` does at its tick:
        the setpoints (count, N, ...), the collision ``checker`` (every obstacle fitted:
        ``checker.compiled``), the :class:`~flightops.sim.metrics.MetricsAccumulator` and the true positions
        ``flown`` (N, T, 3, or None) from tick ``tick0`` on, at ``dt_c`` s per tick."""
        self._call(count, steps, (pos_d, vel_d, acc_d, yaw_d), checker, metrics, flown, tick0, dt_c)
        metrics.steps += count

    def _call(self, count, steps, setpoints, checker=None, metrics=None, flown=None, tick0=0, dt_c=0.0):
        batch, outer = self.batch, self.outer
        n = batch.n
        # the draws copied out (C order whatever the batch: one compiled kernel for one vehicle and many)
        if steps:
            gust_noise = np.ascontiguousarray(batch.gust_noise.take_exactly(count * steps))
            noise = np.ascontiguousarray(batch.measurement_noise.take_exactly(count))
        else:  # not read
            gust_noise, noise = np.zeros((n, 1, 6)), np.zeros((n, 1, 6))
        tally = metrics is not None
        if not tally:  # placeholders of the right types, not read
            checker, metrics, flown = self._idle_tally()
        sensor = batch.sensor
        out = (np.empty(n), np.empty(n), np.empty(n), np.empty(n), np.empty((n, 3)), np.empty((n, 9)),
               np.empty((n, 9)), np.empty(n, dtype=np.int64))
        inputs = [np.ascontiguousarray(v, dtype=float) for v in setpoints]
        before = batch.crashed.copy()
        kernel = control_periods_parallel if batch.threads > 1 else control_periods_serial
        with fast_step.threads(batch.threads):
            kernel(count, *batch.compiled_arguments(steps, gust_noise), noise, sensor.position_sigma,
                   sensor.velocity_sigma, self.position, self.velocity, self.heading, self.rows, outer._started,
                   outer._has_yaw, *inputs, *outer.compiled_arguments(), *out, checker.boxes, checker.ellipses,
                   checker.radius, checker.active, np.zeros(n, dtype=bool), tally, dt_c,
                   metrics.compiled_arguments(), np.zeros((n, 0, 3)) if flown is None else flown, tick0)
        if (out[-1] >= 0).any():
            raise RuntimeError("a spin filter was missing in the compiled loop")  # built in __init__: never
        if steps:
            batch.compiled_done(count * steps, before)
        batch.direct_rotors = False
        outer.compiled_done(True)
        return out

    def _idle_tally(self):
        """A collision checker, metrics and true positions of the types :func:`control_periods` takes."""
        if not hasattr(self, "_idle"):
            from flightops.sim.closed_loop import CollisionChecker
            from flightops.sim.metrics import MetricsAccumulator

            n = self.batch.n
            self._idle = (CollisionChecker([() for _ in range(n)], 0.0),
                          MetricsAccumulator(n, 1.0, np.zeros(0, dtype=int), np.zeros((0, 3)), 0.0, 0.0, False), None)
        return self._idle
