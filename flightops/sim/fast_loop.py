"""The closed loop's control period in one compiled call: physics, measurement, NLH∞ outer loop, hold.

:func:`~flightops.sim.closed_loop.fly_batch` flies N vehicles with the outer loop at the control rate
and the physics (inner loop, RK4, gusts, crashes, delay line) at the physics rate. With both in numba
(:mod:`flightops.vehicle.fast_step`, :mod:`flightops.control.fast_nlhinf`), what is left between two
control ticks is Python's handing over of arrays; :func:`control_period` takes that away too: per block
of vehicles it advances the physics over the last hold, takes the (delayed, noisy) measurement, the
heading, runs the outer loop and holds its attitude command for the next period, the steps that
``VehicleBatch.advance``, ``VehicleBatch.measure``, ``NLHinfBatch.update`` and
``VehicleBatch.set_attitude`` take one after the other, in their order and with their arithmetic (the
same functions: a vehicle's numbers are those of the separate calls, and never depend on the batch).
What stays in Python per tick is what needs the whole batch or the mission: the setpoints, collision
checks against the true obstacles, the metrics and the recording.

:class:`CompiledLoop` drives it: the random draws (the same streams, in the same order), the clock and
the crash events of :class:`~flightops.sim.vehicles.VehicleBatch`, and the spin filters the outer
loop builds on demand (a vehicle that asks for one is stepped again by :func:`outer_and_hold`, its
outer-loop step not taken the first time: see :mod:`flightops.control.fast_nlhinf`).
"""

from __future__ import annotations

import math

import numpy as np

from flightops.control.command import AttitudeBatch
from flightops.control.fast_nlhinf import outer_block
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


def control_period(k, x, speed_cmd_out, kind, gains, mix_torque, scalars, att_integral, rate_integral, prev_rates,
                   has_prev, roll, pitch, yaw, yaw_rate, yaw_absolute, thrust, rotor_thrust, motors_on, crashed,
                   crash_reason, crash_step, on_ground, torque_matrix, spin_reaction, mass, inertia, inertia_inv,
                   drag_t, drag_r, constant_force, constant_torque, extra_force, extra_torque, gust, gust_noise,
                   gust_innovation, tumble_timer, charge_used, delay, delay_head, slot, noise, position_sigma,
                   velocity_sigma, position, velocity, heading, rows, started, has_yaw, pos_d, vel_d, acc_d, yaw_d,
                   design, control_index, phi, gu, gy0, gy1, gj, fb, integral, xhat, drive_in, u_applied, saturated,
                   excess, released, spin_rate, spin_yaw_rate, prev_yaw, prev_y, prev_acc, comp_state, comp_active,
                   tab_phi, tab_gamma, tab_c, tab_d, tab_steady, tab_have, out_thrust, out_roll, out_pitch, out_yaw,
                   out_force, out_error, out_estimate, need):
    """One control period of N vehicles, per block of vehicles: ``k`` physics steps of the held command
    (:func:`flightops.vehicle.fast_step.advance`'s arguments, ``k`` to ``delay_head``; none when k = 0),
    the measurement from the delay line's ``slot`` (its oldest sample after the steps) with the unit
    ``noise`` (N, 6) (skipped when k = 0: ``position``, ``velocity`` (N, 3) then hold it), the heading
    (N,), the outer loop (:func:`flightops.control.fast_nlhinf.outer_block`'s arguments from ``rows`` (all
    vehicles, in order) to ``need``; ``spin_yaw_rate`` is its ``yaw_rate``), and the new command held.
    """
    n = x.shape[0]
    for b in numba.prange((n + BLOCK - 1) // BLOCK):
        first = b * BLOCK
        end = min(n, first + BLOCK)
        if k > 0:
            vehicle_steps(first, end, k, x, speed_cmd_out, kind, gains, mix_torque, scalars, att_integral,
                          rate_integral, prev_rates, has_prev, roll, pitch, yaw, yaw_rate, yaw_absolute, thrust,
                          rotor_thrust, motors_on, crashed, crash_reason, crash_step, on_ground, torque_matrix,
                          spin_reaction, mass, inertia, inertia_inv, drag_t, drag_r, constant_force, constant_torque,
                          extra_force, extra_torque, gust, gust_noise, gust_innovation, tumble_timer, charge_used,
                          delay, delay_head)
            measure_block(first, end, delay, slot, noise, position_sigma, velocity_sigma, position, velocity)
        heading_block(rows, first, end, x, heading)
        outer_block(rows, first, end, started, has_yaw, True, position, velocity, pos_d, vel_d, acc_d, yaw_d, heading,
                    design, control_index, phi, gu, gy0, gy1, gj, fb, integral, xhat, drive_in, u_applied, saturated,
                    excess, released, spin_rate, spin_yaw_rate, prev_yaw, prev_y, prev_acc, comp_state, comp_active,
                    tab_phi, tab_gamma, tab_c, tab_d, tab_steady, tab_have, out_thrust, out_roll, out_pitch, out_yaw,
                    out_force, out_error, out_estimate, need)
        hold_block(rows, first, end, need, crashed, motors_on, out_roll, out_pitch, out_yaw, out_thrust, roll, pitch,
                   yaw, yaw_rate, yaw_absolute, thrust)


@_jit
def outer_and_hold(rows, started, has_yaw, x, position, velocity, heading, pos_d, vel_d, acc_d, yaw_d, design,
                   control_index, phi, gu, gy0, gy1, gj, fb, integral, xhat, drive_in, u_applied, saturated, excess,
                   released, spin_rate, spin_yaw_rate, prev_yaw, prev_y, prev_acc, comp_state, comp_active, tab_phi,
                   tab_gamma, tab_c, tab_d, tab_steady, tab_have, out_thrust, out_roll, out_pitch, out_yaw, out_force,
                   out_error, out_estimate, need, crashed, motors_on, roll, pitch, yaw, yaw_rate, yaw_absolute, thrust):
    """The outer loop and the hold of :func:`control_period` again, for the vehicles ``rows`` only (those
    whose spin filter has just been built; their physics and measurement are done)."""
    outer_block(rows, 0, rows.shape[0], started, has_yaw, True, position, velocity, pos_d, vel_d, acc_d, yaw_d,
                heading, design, control_index, phi, gu, gy0, gy1, gj, fb, integral, xhat, drive_in, u_applied,
                saturated, excess, released, spin_rate, spin_yaw_rate, prev_yaw, prev_y, prev_acc, comp_state,
                comp_active, tab_phi, tab_gamma, tab_c, tab_d, tab_steady, tab_have, out_thrust, out_roll, out_pitch,
                out_yaw, out_force, out_error, out_estimate, need)
    hold_block(rows, 0, rows.shape[0], need, crashed, motors_on, out_roll, out_pitch, out_yaw, out_thrust, roll,
               pitch, yaw, yaw_rate, yaw_absolute, thrust)


#: :func:`control_period` with the vehicles' blocks on numba's threads (``threads`` > 1), and without
#: (the default; see :data:`flightops.vehicle.fast_step.advance_serial`)
control_period_parallel = _jit_parallel(control_period)
control_period_serial = _jit(control_period)


class CompiledLoop:
    """A :class:`~flightops.sim.vehicles.VehicleBatch` flown by an NLH∞ outer loop
    (:class:`~flightops.control.nlhinf.NLHinfBatch`), both compiled, one :meth:`period` per control tick.

    ``start(position, velocity)``: the first measurement (N, 3) (taken by the caller). ``period(steps,
    ...)``: ``steps`` physics steps of the command held (0 on the first tick), then the outer loop's
    step for the setpoints (pos_d, vel_d, acc_d (N, 3) m, m/s, m/s², yaw_d (N,) rad) and its command
    held; returns (command, error (N, 9), estimate (N, 9)) as ``NLHinfBatch.update`` does.
    ``position`` and ``velocity`` (N, 3) hold the measurement the outer loop used.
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
        self._still_noise = np.zeros((n, 6))

    def start(self, position: np.ndarray, velocity: np.ndarray) -> None:
        self.position[:] = position
        self.velocity[:] = velocity

    def period(self, steps: int, pos_d, vel_d, acc_d, yaw_d) -> tuple[AttitudeBatch, np.ndarray, np.ndarray]:
        batch, outer = self.batch, self.outer
        n = batch.n
        if steps:
            gust_noise = batch.gust_noise.take_exactly(steps)
            noise = batch.measurement_noise.next()
            slots = batch.delay.steps + 1
            slot = ((batch.delay.head + steps) % slots + 1) % slots  # DelayLine.delayed after the steps
        else:
            gust_noise = batch.gust_noise.buffer[:, :1]  # not read: the layout of a view, as take_exactly's
            noise, slot = self._still_noise, 0
        sensor = batch.sensor
        out = (np.empty(n), np.empty(n), np.empty(n), np.empty(n), np.empty((n, 3)), np.empty((n, 9)),
               np.empty((n, 9)), np.empty(n, dtype=np.int64))
        inputs = [np.ascontiguousarray(v, dtype=float) for v in (pos_d, vel_d, acc_d, yaw_d)]
        state = outer.compiled_arguments()
        before = batch.crashed.copy()
        kernel = control_period_parallel if batch.threads > 1 else control_period_serial
        with fast_step.threads(batch.threads):
            kernel(*batch.compiled_arguments(steps, gust_noise), slot, noise, sensor.position_sigma,
                   sensor.velocity_sigma, self.position, self.velocity, self.heading, self.rows, outer._started,
                   outer._has_yaw, *inputs, *state, *out)
        if steps:
            batch.compiled_done(steps, before)
        batch.direct_rotors = False
        need = out[-1]
        rows = outer.build_spin_filters(need)
        while rows.size:
            outer_and_hold(rows, outer._started, outer._has_yaw, batch.x, self.position, self.velocity, self.heading,
                           *inputs, *outer.compiled_arguments(), *out, batch.crashed, batch.motors_on, batch.roll,
                           batch.pitch, batch.yaw, batch.yaw_rate, batch.yaw_absolute, batch.thrust)
            rows = outer.build_spin_filters(need)
        outer.compiled_done(True)
        thrust, roll, pitch, yaw, force, error, estimate, _ = out
        return AttitudeBatch(thrust, roll, pitch, yaw, force, outer.saturated.copy()), error, estimate
