"""Physics steps of N vehicles (gusts, inner loop, rotors, RK4, ground, crash checks, battery, delay line), compiled with numba.

This is the same step as the numpy reference of :mod:`flightops.vehicle.attitude` (inner loop,
mixer) and :mod:`flightops.vehicle.dynamics` (eq. 3, RK4, ground contact), written as one loop
over the vehicles so that a batch of hundreds costs no more Python than one vehicle and each
vehicle's arithmetic never depends on the batch size (a batch run gives exactly a single run's
numbers). ``tests/test_vehicle_dynamics.py`` checks it against the numpy reference step by step.

:func:`advance` runs ``k`` steps per call with the setpoints held (the physics steps between two
outer-loop ticks), each vehicle's steps back to back, the gusts' first-order update, the crash
bookkeeping and the delay line's writes inside, from gust draws taken in blocks beforehand (the
same numbers in the same order as step by step). The loop over vehicles is ``numba.prange``: the
vehicles are independent, so the numbers do not depend on the thread count either
(``tests/test_sim_batch_steps.py``).

Why numba, and not numpy alone: the numpy step runs ~60 array operations per RK4 stage, each a
pass over the batch with its own temporaries; at N = 500 that is memory traffic and interpreter
overhead, ~2.5 µs per vehicle-step on this machine. Fused per vehicle, the step costs ~0.6 µs on
one thread (``tools/bench_physics.py``).

If numba is not importable the module still imports (:data:`AVAILABLE` is False) and
:class:`~flightops.sim.vehicles.VehicleBatch` uses the numpy reference.
"""

from __future__ import annotations

import contextlib
import math

import numpy as np

from flightops.angles import wrap_angle

try:
    import numba

    AVAILABLE = True
except ImportError:  # pragma: no cover - numba is a dependency; this keeps the numpy path usable
    numba = None
    AVAILABLE = False

GRAVITY = 9.81  # must equal flightops.vehicle.profiles.GRAVITY (checked in the tests)
KIND_PX4 = 0
KIND_CRAZYFLIE = 1
KIND_DIRECT = 2  # no inner loop: each rotor's thrust is given (rotor_thrust)


@contextlib.contextmanager
def threads(count: int):
    """Run the compiled loops inside on ``count`` threads (numba's setting is per calling thread;
    restored after), the vehicles handed out one block at a time (a shared machine may stall a thread)."""
    if numba is None or count <= 1:
        yield
        return
    before = numba.get_num_threads()
    numba.set_num_threads(max(1, min(int(count), numba.config.NUMBA_NUM_THREADS)))
    try:
        with numba.parallel_chunksize(1):
            yield
    finally:
        numba.set_num_threads(before)


def _jit(function):
    if numba is None:
        return function
    return numba.njit(cache=True, fastmath=False, nogil=True)(function)


def _jit_parallel(function):
    if numba is None:
        return function
    return numba.njit(cache=True, fastmath=False, nogil=True, parallel=True)(function)


@_jit
def _derivative(x, speed_cmd, kf, torque_matrix, spin_reaction, tau_up, tau_down, mass, inertia, inertia_inv, drag_t,
                drag_r, force, torque, dx):
    """eq. 3 for one vehicle: x (17,), speed_cmd (4,), force/torque (3,) -> dx (17,) (see dynamics.derivative)."""
    vx, vy, vz = x[3], x[4], x[5]
    qw, qx, qy, qz = x[6], x[7], x[8], x[9]
    wx, wy, wz = x[10], x[11], x[12]
    f0 = kf * x[13] * x[13]
    f1 = kf * x[14] * x[14]
    f2 = kf * x[15] * x[15]
    f3 = kf * x[16] * x[16]
    thrust = f0 + f1 + f2 + f3
    dx[0] = vx
    dx[1] = vy
    dx[2] = vz
    bz_x = 2.0 * (qx * qz + qw * qy)
    bz_y = 2.0 * (qy * qz - qw * qx)
    bz_z = 1.0 - 2.0 * (qx * qx + qy * qy)
    ax = (bz_x * thrust - drag_t[0] * vx + force[0]) / mass
    ay = (bz_y * thrust - drag_t[1] * vy + force[1]) / mass
    az = (bz_z * thrust - drag_t[2] * vz + force[2]) / mass - GRAVITY
    if x[2] <= 0.0 and az < 0.0:
        az = 0.0
    dx[3] = ax
    dx[4] = ay
    dx[5] = az
    dx[6] = 0.5 * (-qx * wx - qy * wy - qz * wz)
    dx[7] = 0.5 * (qw * wx + qy * wz - qz * wy)
    dx[8] = 0.5 * (qw * wy - qx * wz + qz * wx)
    dx[9] = 0.5 * (qw * wz + qx * wy - qy * wx)
    jw0 = inertia[0, 0] * wx + inertia[0, 1] * wy + inertia[0, 2] * wz
    jw1 = inertia[1, 0] * wx + inertia[1, 1] * wy + inertia[1, 2] * wz
    jw2 = inertia[2, 0] * wx + inertia[2, 1] * wy + inertia[2, 2] * wz
    t0 = (f0 * torque_matrix[0, 0] + f1 * torque_matrix[0, 1] + f2 * torque_matrix[0, 2] + f3 * torque_matrix[0, 3]
          + torque[0] - drag_r[0] * wx) - (wy * jw2 - wz * jw1)
    t1 = (f0 * torque_matrix[1, 0] + f1 * torque_matrix[1, 1] + f2 * torque_matrix[1, 2] + f3 * torque_matrix[1, 3]
          + torque[1] - drag_r[1] * wy) - (wz * jw0 - wx * jw2)
    for r in range(4):
        err = speed_cmd[r] - x[13 + r]
        dx[13 + r] = err / (tau_up if err > 0.0 else tau_down)
    t2 = (f0 * torque_matrix[2, 0] + f1 * torque_matrix[2, 1] + f2 * torque_matrix[2, 2] + f3 * torque_matrix[2, 3]
          + torque[2] - drag_r[2] * wz) - (wx * jw1 - wy * jw0)
    t2 += (spin_reaction[0] * dx[13] + spin_reaction[1] * dx[14] + spin_reaction[2] * dx[15]
           + spin_reaction[3] * dx[16])
    dx[10] = inertia_inv[0, 0] * t0 + inertia_inv[0, 1] * t1 + inertia_inv[0, 2] * t2
    dx[11] = inertia_inv[1, 0] * t0 + inertia_inv[1, 1] * t1 + inertia_inv[1, 2] * t2
    dx[12] = inertia_inv[2, 0] * t0 + inertia_inv[2, 1] * t1 + inertia_inv[2, 2] * t2


_wrap = _jit(wrap_angle)


#: vehicles per block of the parallel loop: each block allocates its scratch once; a vehicle's
#: numbers do not depend on its block (the scratch is written before it is read, every step)
BLOCK = 16
#: the order of :func:`advance`'s ``scalars``
SCALARS = ("thrust_lo", "thrust_hi", "kf", "speed_min", "speed_max", "tau_up", "tau_down", "dt", "crash_speed",
           "tip_angle", "tumble_angle", "tumble_time", "idle_current", "current_per_newton", "gust_decay",
           "gust_active")
CRASH_HARD_LANDING = 1  # the codes of flightops.sim.vehicles.CrashReason
CRASH_TIPPED_OVER = 2
CRASH_TUMBLED = 3


@_jit_parallel
def advance(k, x, speed_cmd_out, kind, gains, mix_torque, scalars, att_integral, rate_integral, prev_rates, has_prev,
            roll, pitch, yaw, yaw_rate, yaw_absolute, thrust, rotor_thrust, motors_on, crashed, crash_reason,
            crash_step, on_ground, torque_matrix, spin_reaction, mass, inertia, inertia_inv, drag_t, drag_r,
            constant_force, constant_torque, extra_force, extra_torque, gust, gust_noise, gust_innovation,
            tumble_timer, charge_used, delay, delay_head):
    """Advance N vehicles ``k`` physics steps in place, the setpoints held: per step and vehicle the gusts'
    first-order update, the inner loop, RK4, ground, crash checks, battery, and the delay line.

    The vehicles are independent (a parallel loop over them, ``numba.prange``); each one's arithmetic is
    the same whatever the batch size, the thread count or its place in the batch, so a single run and a
    batch run give the same numbers bit for bit, on any number of threads.

    x (N, 17); gains (9, 3) and mix_torque (3, 4) of :class:`~flightops.vehicle.attitude.InnerLoop`;
    scalars (16,) in the order of :data:`SCALARS`; att_integral, rate_integral, prev_rates (N, 3) the
    inner loop's integrators (has_prev: prev_rates holds a sample before the first step); roll, pitch,
    yaw, yaw_rate, thrust (N,) and yaw_absolute (N,) bool the held setpoints, rotor_thrust (N, 4) with
    ``kind`` KIND_DIRECT; motors_on, crashed, on_ground (N,) bool, crash_reason (N,) int updated (a
    vehicle's first crash: its :data:`CRASH_HARD_LANDING` ... code, and crash_step (N,) the step of
    this call it happened in, from 0; a crash stops its motors from the next step); the physical
    parameters as :class:`~flightops.vehicle.dynamics.BatchParameters`; the force (world, N) and torque
    (body, N·m) each step are constant + gust + extra (N, 3) each; gust (N, 6) the gusts' state,
    advanced by ``gust = decay * gust + innovation * gust_noise[:, s]`` (gust_noise (N, k, 6) standard
    normal, gust_innovation (6,)) when gust_active; tumble_timer, charge_used (N,) updated; delay
    (L, N, 6) the delay line's ring buffer, step s's position and velocity written to slot
    (delay_head + s + 1) % L.
    """
    n = x.shape[0]
    thrust_lo = scalars[0]
    thrust_hi = scalars[1]
    kf = scalars[2]
    speed_min = scalars[3]
    speed_max = scalars[4]
    tau_up = scalars[5]
    tau_down = scalars[6]
    dt = scalars[7]
    crash_speed = scalars[8]
    tip_angle = scalars[9]
    tumble_angle = scalars[10]
    tumble_time = scalars[11]
    idle_current = scalars[12]
    current_per_newton = scalars[13]
    gust_decay = scalars[14]
    gust_active = scalars[15] != 0.0
    att_p = gains[0]
    att_i = gains[1]
    att_i_limit = gains[2]
    rate_p = gains[3]
    rate_i = gains[4]
    rate_d = gains[5]
    rate_i_limit = gains[6]
    rate_max = gains[7]
    slots = delay.shape[0]
    blocks = (n + BLOCK - 1) // BLOCK
    for b in numba.prange(blocks):
        k1 = np.empty(17)
        k2 = np.empty(17)
        k3 = np.empty(17)
        k4 = np.empty(17)
        tmp = np.empty(17)
        rate_sp = np.empty(3)
        tau = np.empty(3)
        delta = np.empty(4)
        level = np.empty(4)
        yawmix = np.empty(4)
        cmd = np.empty(4)
        force = np.empty(3)
        torque = np.empty(3)
        for i in range(b * BLOCK, min(n, (b + 1) * BLOCK)):
            xi = x[i]
            m = mass[i]
            J = inertia[i]
            Ji = inertia_inv[i]
            dtr = drag_t[i]
            drr = drag_r[i]
            fo = force
            to = torque
            for step in range(k):
                if gust_active:
                    for e in range(6):
                        gust[i, e] = gust_decay * gust[i, e] + gust_innovation[e] * gust_noise[i, step, e]
                for e in range(3):
                    force[e] = constant_force[i, e] + gust[i, e] + extra_force[i, e]
                    torque[e] = constant_torque[i, e] + gust[i, 3 + e] + extra_torque[i, e]
                active = motors_on[i] and not crashed[i]
                held = has_prev or step > 0
                if kind == KIND_DIRECT:
                    # ---- the rotors commanded directly (a firmware in the loop is the inner loop)
                    low_speed = speed_min if active else 0.0
                    for r in range(4):
                        f = rotor_thrust[i, r] if active else 0.0
                        cmd[r] = min(max(math.sqrt(max(f, 0.0) / kf), low_speed), speed_max)
                        speed_cmd_out[i, r] = cmd[r]
                else:
                    qw, qx, qy, qz = xi[6], xi[7], xi[8], xi[9]
                    # ---- inner loop: rate setpoint
                    yaw_now = math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
                    if kind == KIND_CRAZYFLIE:
                        roll_now = math.atan2(2.0 * (qw * qx + qy * qz), 1.0 - 2.0 * (qx * qx + qy * qy))
                        sp = 2.0 * (qw * qy - qz * qx)
                        sp = min(max(sp, -1.0), 1.0)
                        pitch_now = math.asin(sp)
                        e0 = roll[i] - roll_now
                        e1 = pitch[i] - pitch_now
                        e2 = _wrap(yaw[i] - yaw_now) if yaw_absolute[i] else 0.0
                        v = att_integral[i, 0] + e0 * dt
                        att_integral[i, 0] = min(max(v, -att_i_limit[0]), att_i_limit[0])
                        v = att_integral[i, 1] + e1 * dt
                        att_integral[i, 1] = min(max(v, -att_i_limit[1]), att_i_limit[1])
                        v = att_integral[i, 2] + e2 * dt
                        att_integral[i, 2] = min(max(v, -att_i_limit[2]), att_i_limit[2])
                        if not yaw_absolute[i]:
                            att_integral[i, 2] = 0.0
                        rate_sp[0] = att_p[0] * e0 + att_i[0] * att_integral[i, 0]
                        rate_sp[1] = att_p[1] * e1 + att_i[1] * att_integral[i, 1]
                        rate_sp[2] = att_p[2] * e2 + att_i[2] * att_integral[i, 2]
                    else:
                        yd = yaw[i] if yaw_absolute[i] else yaw_now
                        cr, sr = math.cos(roll[i] * 0.5), math.sin(roll[i] * 0.5)
                        cp, spp = math.cos(pitch[i] * 0.5), math.sin(pitch[i] * 0.5)
                        cy, sy = math.cos(yd * 0.5), math.sin(yd * 0.5)
                        w1 = cr * cp * cy + sr * spp * sy
                        x1 = sr * cp * cy - cr * spp * sy
                        y1 = cr * spp * cy + sr * cp * sy
                        z1 = cr * cp * sy - sr * spp * cy
                        # PX4 tilt priority (see attitude.tilt_priority_error)
                        ez0 = 2.0 * (qx * qz + qw * qy)
                        ez1 = 2.0 * (qy * qz - qw * qx)
                        ez2 = 1.0 - 2.0 * (qx * qx + qy * qy)
                        ed0 = 2.0 * (x1 * z1 + w1 * y1)
                        ed1 = 2.0 * (y1 * z1 - w1 * x1)
                        ed2 = 1.0 - 2.0 * (x1 * x1 + y1 * y1)
                        aw = 1.0 + (ez0 * ed0 + ez1 * ed1 + ez2 * ed2)
                        ax = ez1 * ed2 - ez2 * ed1
                        ay = ez2 * ed0 - ez0 * ed2
                        az = ez0 * ed1 - ez1 * ed0
                        an = math.sqrt(aw * aw + ax * ax + ay * ay + az * az)
                        if an < 1e-6:
                            rw, rx, ry, rz = w1, x1, y1, z1
                        else:
                            aw, ax, ay, az = aw / an, ax / an, ay / an, az / an
                            rw = aw * qw - ax * qx - ay * qy - az * qz
                            rx = aw * qx + ax * qw + ay * qz - az * qy
                            ry = aw * qy - ax * qz + ay * qw + az * qx
                            rz = aw * qz + ax * qy - ay * qx + az * qw
                        # mix = conj(red) (x) qd
                        mw = rw * w1 + rx * x1 + ry * y1 + rz * z1
                        mz = rw * z1 + (-rx) * y1 - (-ry) * x1 - rz * w1
                        if mw < 0.0:
                            mw, mz = -mw, -mz
                        mw = min(max(mw, -1.0), 1.0)
                        mz = min(max(mz, -1.0), 1.0)
                        yaw_w = gains[8, 0]
                        pw = math.cos(yaw_w * math.acos(mw))
                        pz = math.sin(yaw_w * math.asin(mz))
                        # target = red (x) (pw, 0, 0, pz)
                        tw = rw * pw - rz * pz
                        tx = rx * pw + ry * pz
                        ty = ry * pw - rx * pz
                        tz = rw * pz + rz * pw
                        # qe = conj(q) (x) target
                        w0, x0, y0, z0 = qw, -qx, -qy, -qz
                        ew = w0 * tw - x0 * tx - y0 * ty - z0 * tz
                        ex = w0 * tx + x0 * tw + y0 * tz - z0 * ty
                        ey = w0 * ty - x0 * tz + y0 * tw + z0 * tx
                        ez = w0 * tz + x0 * ty - y0 * tx + z0 * tw
                        s = -2.0 if ew < 0.0 else 2.0
                        rate_sp[0] = att_p[0] * (s * ex)
                        rate_sp[1] = att_p[1] * (s * ey)
                        rate_sp[2] = att_p[0] * (s * ez)
                    if not yaw_absolute[i]:
                        rate_sp[2] += yaw_rate[i]
                    for a in range(3):
                        rate_sp[a] = min(max(rate_sp[a], -rate_max[a]), rate_max[a])
                    # ---- rate PID
                    integrate = not on_ground[i]
                    for a in range(3):
                        w = xi[10 + a]
                        err = rate_sp[a] - w
                        stepv = rate_i[a] * err * dt
                        if not integrate:
                            stepv = 0.0
                        v = rate_integral[i, a] + stepv
                        rate_integral[i, a] = min(max(v, -rate_i_limit[a]), rate_i_limit[a])
                        prev = prev_rates[i, a] if held else w
                        tau[a] = rate_p[a] * err + rate_integral[i, a] - rate_d[a] * (w - prev) / dt
                        prev_rates[i, a] = w
                    # ---- mixer: roll/pitch first, then yaw (see attitude.InnerLoop.mix_thrusts)
                    lo, hi = thrust_lo, thrust_hi
                    dmin, dmax = 1e300, -1e300
                    for r in range(4):
                        delta[r] = tau[0] * mix_torque[0, r] + tau[1] * mix_torque[1, r]
                        yawmix[r] = tau[2] * mix_torque[2, r]
                        dmin = min(dmin, delta[r])
                        dmax = max(dmax, delta[r])
                    spread = dmax - dmin
                    room = hi - lo
                    scale = room / max(spread, 1e-12) if spread > room else 1.0
                    dmin, dmax = 1e300, -1e300
                    for r in range(4):
                        delta[r] = delta[r] * scale
                        dmin = min(dmin, delta[r])
                        dmax = max(dmax, delta[r])
                    base = min(max(thrust[i] / 4.0, lo - dmin), hi - dmax)
                    limit = math.inf
                    for r in range(4):
                        level[r] = base + delta[r]
                        yv = yawmix[r]
                        if yv > 0.0:
                            limit = min(limit, (hi - level[r]) / yv)
                        elif yv < 0.0:
                            limit = min(limit, (lo - level[r]) / yv)
                    s = min(max(limit, 0.0), 1.0)
                    low_speed = speed_min if active else 0.0
                    for r in range(4):
                        f = min(max(level[r] + s * yawmix[r], lo), hi)
                        if not active:
                            f = 0.0
                        spd = math.sqrt(max(f, 0.0) / kf)
                        cmd[r] = min(max(spd, low_speed), speed_max)
                        speed_cmd_out[i, r] = cmd[r]
                # ---- RK4 (inputs held)
                _derivative(xi, cmd, kf, torque_matrix, spin_reaction, tau_up, tau_down, m, J, Ji, dtr, drr, fo, to, k1)
                for j in range(17):
                    tmp[j] = xi[j] + (0.5 * dt) * k1[j]
                _derivative(tmp, cmd, kf, torque_matrix, spin_reaction, tau_up, tau_down, m, J, Ji, dtr, drr, fo, to,
                            k2)
                for j in range(17):
                    tmp[j] = xi[j] + (0.5 * dt) * k2[j]
                _derivative(tmp, cmd, kf, torque_matrix, spin_reaction, tau_up, tau_down, m, J, Ji, dtr, drr, fo, to,
                            k3)
                for j in range(17):
                    tmp[j] = xi[j] + dt * k3[j]
                _derivative(tmp, cmd, kf, torque_matrix, spin_reaction, tau_up, tau_down, m, J, Ji, dtr, drr, fo, to,
                            k4)
                for j in range(17):
                    xi[j] = xi[j] + (dt / 6.0) * (k1[j] + 2.0 * (k2[j] + k3[j]) + k4[j])
                norm = math.sqrt(xi[6] * xi[6] + xi[7] * xi[7] + xi[8] * xi[8] + xi[9] * xi[9])
                for j in range(6, 10):
                    xi[j] = xi[j] / norm
                # ---- ground (see dynamics.ground_contact)
                contact = xi[2] <= 0.0
                hard = False
                tipped = False
                if contact:
                    vzi = xi[5]
                    hard = (not on_ground[i]) and vzi < -crash_speed
                    c = min(max(1.0 - 2.0 * (xi[7] * xi[7] + xi[8] * xi[8]), -1.0), 1.0)
                    tipped = math.acos(c) > tip_angle
                    xi[2] = 0.0
                    if vzi <= 0.0:
                        xi[3] = 0.0
                        xi[4] = 0.0
                        xi[5] = 0.0
                        if not tipped:
                            qw, qx, qy, qz = xi[6], xi[7], xi[8], xi[9]
                            yw = math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
                            xi[6] = math.cos(yw / 2.0)
                            xi[7] = 0.0
                            xi[8] = 0.0
                            xi[9] = math.sin(yw / 2.0)
                            xi[10] = 0.0
                            xi[11] = 0.0
                            xi[12] = 0.0
                on_ground[i] = contact
                tipped_at_rest = tipped and contact and xi[5] <= 0.0
                c = min(max(1.0 - 2.0 * (xi[7] * xi[7] + xi[8] * xi[8]), -1.0), 1.0)
                if math.acos(c) > tumble_angle:
                    tumble_timer[i] = tumble_timer[i] + dt
                else:
                    tumble_timer[i] = 0.0
                tumbled = tumble_timer[i] > tumble_time
                total = kf * xi[13] * xi[13] + kf * xi[14] * xi[14] + kf * xi[15] * xi[15] + kf * xi[16] * xi[16]
                charge_used[i] = charge_used[i] + (idle_current + current_per_newton * max(total, 0.0)) * dt / 3600.0
                if not crashed[i]:
                    reason = 0
                    if hard:
                        reason = CRASH_HARD_LANDING
                    elif tipped_at_rest:
                        reason = CRASH_TIPPED_OVER
                    elif tumbled:
                        reason = CRASH_TUMBLED
                    if reason != 0:
                        crashed[i] = True
                        crash_reason[i] = reason
                        crash_step[i] = step
                        motors_on[i] = False
                slot = (delay_head + step + 1) % slots
                for e in range(6):
                    delay[slot, i, e] = xi[e]


#: :func:`advance` compiled without the parallel loop (the same numbers): the default of one thread.
#: It touches no threading layer, so a process that runs it may fork (the Monte Carlo runner's pool)
#: and call it from several threads at once (the protocol peers' physics threads); numba's parallel
#: layers here are either not fork-safe (GNU OpenMP) or not thread-safe (workqueue).
advance_serial = _jit(advance.py_func) if numba is not None else advance
