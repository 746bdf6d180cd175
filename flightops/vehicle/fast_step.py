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
overhead, ~2.5 µs per vehicle-step on this machine. Fused per vehicle and written on scalars
(:func:`vehicle_steps`: the state in registers, the helpers inlined), the step costs ~0.37 µs on one
core of this shared machine under load (``tools/bench_physics.py``; 1.2 µs before).

If numba is not importable the module still imports (:data:`AVAILABLE` is False) and
:class:`~flightops.sim.vehicles.VehicleBatch` uses the numpy reference.
"""

from __future__ import annotations

import contextlib
import math
import os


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
    # Before numba starts its OpenMP threads (the first time): let a thread waiting for the others sleep,
    # not spin. On a shared machine a busy core deschedules one of them and the other spins its slice
    # away: 500 vehicles' closed loop took 21 s of wall and 21 s of CPU on two threads, 3.2 s on one,
    # at load 4 on our 2 cores; passive, 3.5 s against 4.1 s on one (a user's own setting is kept).
    os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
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
    """The parallel variant of a function also compiled serially (``_jit(f.py_func)``): not cached. numba's
    cache knows a function by its name and line, not by ``parallel``, so both variants would share one
    entry and a process would run whichever another compiled first (the serial code on two threads'
    request, or OpenMP code in a forked Monte Carlo worker). Its body is a loop over blocks calling
    cached functions, so compiling it costs a few seconds, once per process that asks for threads."""
    if numba is None:
        return function
    return numba.njit(cache=False, fastmath=False, nogil=True, parallel=True)(function)


def _inline(function):
    """Compiled and inlined into its caller (numba's IR inlining; at most 30 arguments, above which Python
    passes them as ``*args``): a helper of scalars returning a tuple then costs no call, and its
    values stay in registers."""
    if numba is None:
        return function
    return numba.njit(cache=True, fastmath=False, nogil=True, inline="always")(function)


@_inline
def _derivative(state, cmd, kf, tm, sr, tau_up, tau_down, mass, jm, ji, drag_t, drag_r, force, torque):
    """eq. 3 for one vehicle (see dynamics.derivative): the state (17,) (position m, velocity m/s,
    quaternion w x y z, body rates rad/s, rotor speeds rad/s), the rotor speed commands cmd (4,) rad/s;
    tm the torque map (3, 4) and sr the rotors' spin reaction (4,) as tuples; jm, ji the inertia and its
    inverse (9,) row by row; drag_t, drag_r, force (world, N), torque (body, N·m) (3,) tuples.
    Returns the 17 derivatives (a tuple).

    The same operations in the same order as the array version this replaced, so the numbers are the
    same bit for bit (no fused multiply-add: ``fastmath`` is off).
    """
    px, py, pz, vx, vy, vz, qw, qx, qy, qz, wx, wy, wz, s0, s1, s2, s3 = state
    c0, c1, c2, c3 = cmd
    f0 = kf * s0 * s0
    f1 = kf * s1 * s1
    f2 = kf * s2 * s2
    f3 = kf * s3 * s3
    thrust = f0 + f1 + f2 + f3
    bz_x = 2.0 * (qx * qz + qw * qy)
    bz_y = 2.0 * (qy * qz - qw * qx)
    bz_z = 1.0 - 2.0 * (qx * qx + qy * qy)
    ax = (bz_x * thrust - drag_t[0] * vx + force[0]) / mass
    ay = (bz_y * thrust - drag_t[1] * vy + force[1]) / mass
    az = (bz_z * thrust - drag_t[2] * vz + force[2]) / mass - GRAVITY
    if pz <= 0.0 and az < 0.0:
        az = 0.0
    dqw = 0.5 * (-qx * wx - qy * wy - qz * wz)
    dqx = 0.5 * (qw * wx + qy * wz - qz * wy)
    dqy = 0.5 * (qw * wy - qx * wz + qz * wx)
    dqz = 0.5 * (qw * wz + qx * wy - qy * wx)
    jw0 = jm[0] * wx + jm[1] * wy + jm[2] * wz
    jw1 = jm[3] * wx + jm[4] * wy + jm[5] * wz
    jw2 = jm[6] * wx + jm[7] * wy + jm[8] * wz
    t0 = (f0 * tm[0] + f1 * tm[1] + f2 * tm[2] + f3 * tm[3] + torque[0] - drag_r[0] * wx) - (wy * jw2 - wz * jw1)
    t1 = (f0 * tm[4] + f1 * tm[5] + f2 * tm[6] + f3 * tm[7] + torque[1] - drag_r[1] * wy) - (wz * jw0 - wx * jw2)
    e0 = c0 - s0
    e1 = c1 - s1
    e2 = c2 - s2
    e3 = c3 - s3
    ds0 = e0 / (tau_up if e0 > 0.0 else tau_down)
    ds1 = e1 / (tau_up if e1 > 0.0 else tau_down)
    ds2 = e2 / (tau_up if e2 > 0.0 else tau_down)
    ds3 = e3 / (tau_up if e3 > 0.0 else tau_down)
    t2 = (f0 * tm[8] + f1 * tm[9] + f2 * tm[10] + f3 * tm[11] + torque[2] - drag_r[2] * wz) - (wx * jw1 - wy * jw0)
    t2 += sr[0] * ds0 + sr[1] * ds1 + sr[2] * ds2 + sr[3] * ds3
    dwx = ji[0] * t0 + ji[1] * t1 + ji[2] * t2
    dwy = ji[3] * t0 + ji[4] * t1 + ji[5] * t2
    dwz = ji[6] * t0 + ji[7] * t1 + ji[8] * t2
    return vx, vy, vz, ax, ay, az, dqw, dqx, dqy, dqz, dwx, dwy, dwz, ds0, ds1, ds2, ds3


_wrap = _jit(wrap_angle)


#: vehicles per call of :func:`vehicle_steps` (a block of the parallel loop); a vehicle's numbers do
#: not depend on its block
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
    # one compiled vehicle_steps for every caller: an int64 (not the literal 0), and the draws as a
    # view of any layout (one vehicle's are contiguous, a batch's not)
    start = k * 0
    gust_noise = gust_noise[:, :, :]
    for b in numba.prange((n + BLOCK - 1) // BLOCK):
        vehicle_steps(b * BLOCK, min(n, (b + 1) * BLOCK), k, start, x, speed_cmd_out, kind, gains, mix_torque, scalars,
                      att_integral, rate_integral, prev_rates, has_prev, roll, pitch, yaw, yaw_rate, yaw_absolute,
                      thrust, rotor_thrust, motors_on, crashed, crash_reason, crash_step, on_ground, torque_matrix,
                      spin_reaction, mass, inertia, inertia_inv, drag_t, drag_r, constant_force, constant_torque,
                      extra_force, extra_torque, gust, gust_noise, gust_innovation, tumble_timer, charge_used, delay,
                      delay_head)


@_inline
def _stage(x, h, k):
    """The state x + h k of an RK4 stage (17-tuples)."""
    return (x[0] + h * k[0], x[1] + h * k[1], x[2] + h * k[2], x[3] + h * k[3], x[4] + h * k[4], x[5] + h * k[5],
            x[6] + h * k[6], x[7] + h * k[7], x[8] + h * k[8], x[9] + h * k[9], x[10] + h * k[10], x[11] + h * k[11],
            x[12] + h * k[12], x[13] + h * k[13], x[14] + h * k[14], x[15] + h * k[15], x[16] + h * k[16])


@_inline
def _mix(t0, t1, t2, collective, lo, hi, mt):
    """The mixer (see attitude.InnerLoop.mix_thrusts): rotor thrusts (N) for torques t0-t2 (N·m) and the
    collective (N), roll/pitch first, then yaw; mt the (3, 4) torque-to-thrust map, row by row."""
    d0 = t0 * mt[0] + t1 * mt[4]
    d1 = t0 * mt[1] + t1 * mt[5]
    d2 = t0 * mt[2] + t1 * mt[6]
    d3 = t0 * mt[3] + t1 * mt[7]
    y0 = t2 * mt[8]
    y1 = t2 * mt[9]
    y2 = t2 * mt[10]
    y3 = t2 * mt[11]
    dmin = min(min(min(min(1e300, d0), d1), d2), d3)
    dmax = max(max(max(max(-1e300, d0), d1), d2), d3)
    spread = dmax - dmin
    room = hi - lo
    scale = room / max(spread, 1e-12) if spread > room else 1.0
    d0 = d0 * scale
    d1 = d1 * scale
    d2 = d2 * scale
    d3 = d3 * scale
    dmin = min(min(min(min(1e300, d0), d1), d2), d3)
    dmax = max(max(max(max(-1e300, d0), d1), d2), d3)
    base = min(max(collective / 4.0, lo - dmin), hi - dmax)
    l0 = base + d0
    l1 = base + d1
    l2 = base + d2
    l3 = base + d3
    limit = math.inf
    limit = _yaw_room(limit, l0, y0, lo, hi)
    limit = _yaw_room(limit, l1, y1, lo, hi)
    limit = _yaw_room(limit, l2, y2, lo, hi)
    limit = _yaw_room(limit, l3, y3, lo, hi)
    s = min(max(limit, 0.0), 1.0)
    return (min(max(l0 + s * y0, lo), hi), min(max(l1 + s * y1, lo), hi), min(max(l2 + s * y2, lo), hi),
            min(max(l3 + s * y3, lo), hi))


@_inline
def _yaw_room(limit, level, yv, lo, hi):
    """The share of the yaw demand ``yv`` a rotor at ``level`` takes within [lo, hi], folded into ``limit``."""
    if yv > 0.0:
        return min(limit, (hi - level) / yv)
    if yv < 0.0:
        return min(limit, (lo - level) / yv)
    return limit


@_inline
def _speed(f, active, kf, low_speed, speed_max):
    """A rotor's speed command (rad/s) for its thrust f (N): none while inactive, else within [low, max]."""
    if not active:
        f = 0.0
    return min(max(math.sqrt(max(f, 0.0) / kf), low_speed), speed_max)


@_inline
def _euler_quaternion(roll, pitch, yaw):
    """The quaternion (w, x, y, z) of ZYX Euler angles (rad), as dynamics.quaternion_from_euler."""
    cr, sr = math.cos(roll * 0.5), math.sin(roll * 0.5)
    cp, sp = math.cos(pitch * 0.5), math.sin(pitch * 0.5)
    cy, sy = math.cos(yaw * 0.5), math.sin(yaw * 0.5)
    return (cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy, cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy)


@_inline
def _px4_rate_setpoint(qw, qx, qy, qz, w1, x1, y1, z1, yaw_w):
    """PX4's attitude error with tilt priority (attitude.tilt_priority_error), doubled and signed: the
    rate setpoint's direction before the gains, for the attitude q and the desired attitude (w1 .. z1)."""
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
    return s * ex, s * ey, s * ez


@_jit
def vehicle_steps(first, end, k, step0, x, speed_cmd_out, kind, gains, mix_torque, scalars, att_integral, rate_integral,
                  prev_rates, has_prev, roll, pitch, yaw, yaw_rate, yaw_absolute, thrust, rotor_thrust, motors_on,
                  crashed, crash_reason, crash_step, on_ground, torque_matrix, spin_reaction, mass, inertia,
                  inertia_inv, drag_t, drag_r, constant_force, constant_torque, extra_force, extra_torque, gust,
                  gust_noise, gust_innovation, tumble_timer, charge_used, delay, delay_head):
    """:func:`advance` for the vehicles ``first`` to ``end - 1``: each one's ``k`` steps back to back, as the
    steps ``step0`` .. ``step0 + k - 1`` of the call (the index of their gust draws, of ``crash_step`` and
    of the delay line's slots: a call of several control periods passes each period's first step).

    Written on scalars: the state, the integrators and the parameters are read once into locals (the
    registers), each step's rotor map and the desired attitude (when the yaw is absolute) are not
    recomputed, and the tumble angle's arc cosine is taken only where the tilt is near the limit. A
    call takes a block of vehicles: passing 40 arrays costs about two physics steps (their
    structures copied, their reference counts), paid once per block.
    """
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
    # below this cos(tilt) the tilt may exceed the tumble angle (acos is decreasing with slope <= -1,
    # and its rounding error is far below the margin): the test is acos's, without calling it every step
    tumble_cos = math.cos(tumble_angle) + 1e-6
    att_p0, att_p1, att_p2 = gains[0, 0], gains[0, 1], gains[0, 2]
    att_i0, att_i1, att_i2 = gains[1, 0], gains[1, 1], gains[1, 2]
    ail0, ail1, ail2 = gains[2, 0], gains[2, 1], gains[2, 2]
    rate_p = (gains[3, 0], gains[3, 1], gains[3, 2])
    rate_i = (gains[4, 0], gains[4, 1], gains[4, 2])
    rate_d = (gains[5, 0], gains[5, 1], gains[5, 2])
    ril = (gains[6, 0], gains[6, 1], gains[6, 2])
    rate_max0, rate_max1, rate_max2 = gains[7, 0], gains[7, 1], gains[7, 2]
    yaw_w = gains[8, 0]
    mt = (mix_torque[0, 0], mix_torque[0, 1], mix_torque[0, 2], mix_torque[0, 3], mix_torque[1, 0], mix_torque[1, 1],
          mix_torque[1, 2], mix_torque[1, 3], mix_torque[2, 0], mix_torque[2, 1], mix_torque[2, 2], mix_torque[2, 3])
    tm = (torque_matrix[0, 0], torque_matrix[0, 1], torque_matrix[0, 2], torque_matrix[0, 3], torque_matrix[1, 0],
          torque_matrix[1, 1], torque_matrix[1, 2], torque_matrix[1, 3], torque_matrix[2, 0], torque_matrix[2, 1],
          torque_matrix[2, 2], torque_matrix[2, 3])
    sr = (spin_reaction[0], spin_reaction[1], spin_reaction[2], spin_reaction[3])
    for i in range(first, end):
        m = mass[i]
        jm = (inertia[i, 0, 0], inertia[i, 0, 1], inertia[i, 0, 2], inertia[i, 1, 0], inertia[i, 1, 1],
              inertia[i, 1, 2], inertia[i, 2, 0], inertia[i, 2, 1], inertia[i, 2, 2])
        ji = (inertia_inv[i, 0, 0], inertia_inv[i, 0, 1], inertia_inv[i, 0, 2], inertia_inv[i, 1, 0],
              inertia_inv[i, 1, 1], inertia_inv[i, 1, 2], inertia_inv[i, 2, 0], inertia_inv[i, 2, 1],
              inertia_inv[i, 2, 2])
        dtr = (drag_t[i, 0], drag_t[i, 1], drag_t[i, 2])
        drr = (drag_r[i, 0], drag_r[i, 1], drag_r[i, 2])
        slots = delay.shape[0]
        h = 0.5 * dt
        sixth = dt / 6.0
        # the state, in registers for the call
        px, py, pz, vx, vy, vz = x[i, 0], x[i, 1], x[i, 2], x[i, 3], x[i, 4], x[i, 5]
        qw, qx, qy, qz = x[i, 6], x[i, 7], x[i, 8], x[i, 9]
        wx, wy, wz = x[i, 10], x[i, 11], x[i, 12]
        s0, s1, s2, s3 = x[i, 13], x[i, 14], x[i, 15], x[i, 16]
        g0, g1, g2, g3, g4, g5 = gust[i, 0], gust[i, 1], gust[i, 2], gust[i, 3], gust[i, 4], gust[i, 5]
        ai0, ai1, ai2 = att_integral[i, 0], att_integral[i, 1], att_integral[i, 2]
        ri0, ri1, ri2 = rate_integral[i, 0], rate_integral[i, 1], rate_integral[i, 2]
        pr0, pr1, pr2 = prev_rates[i, 0], prev_rates[i, 1], prev_rates[i, 2]
        grounded = on_ground[i]
        powered = motors_on[i]
        down = crashed[i]
        timer = tumble_timer[i]
        charge = charge_used[i]
        roll_i, pitch_i, yaw_i, yaw_rate_i, thrust_i = roll[i], pitch[i], yaw[i], yaw_rate[i], thrust[i]
        absolute = yaw_absolute[i]
        if kind == KIND_PX4 and absolute:  # the desired attitude is held over the call
            w1, x1, y1, z1 = _euler_quaternion(roll_i, pitch_i, yaw_i)
        else:
            w1, x1, y1, z1 = 1.0, 0.0, 0.0, 0.0
        c0, c1, c2, c3 = speed_cmd_out[i, 0], speed_cmd_out[i, 1], speed_cmd_out[i, 2], speed_cmd_out[i, 3]
        for step in range(step0, step0 + k):
            if gust_active:
                g0 = gust_decay * g0 + gust_innovation[0] * gust_noise[i, step, 0]
                g1 = gust_decay * g1 + gust_innovation[1] * gust_noise[i, step, 1]
                g2 = gust_decay * g2 + gust_innovation[2] * gust_noise[i, step, 2]
                g3 = gust_decay * g3 + gust_innovation[3] * gust_noise[i, step, 3]
                g4 = gust_decay * g4 + gust_innovation[4] * gust_noise[i, step, 4]
                g5 = gust_decay * g5 + gust_innovation[5] * gust_noise[i, step, 5]
            force = (constant_force[i, 0] + g0 + extra_force[i, 0], constant_force[i, 1] + g1 + extra_force[i, 1],
                     constant_force[i, 2] + g2 + extra_force[i, 2])
            torque = (constant_torque[i, 0] + g3 + extra_torque[i, 0], constant_torque[i, 1] + g4 + extra_torque[i, 1],
                      constant_torque[i, 2] + g5 + extra_torque[i, 2])
            active = powered and not down
            held = has_prev or step > 0
            if kind == KIND_DIRECT:
                # ---- the rotors commanded directly (a firmware in the loop is the inner loop)
                low_speed = speed_min if active else 0.0
                c0 = _speed(rotor_thrust[i, 0], active, kf, low_speed, speed_max)
                c1 = _speed(rotor_thrust[i, 1], active, kf, low_speed, speed_max)
                c2 = _speed(rotor_thrust[i, 2], active, kf, low_speed, speed_max)
                c3 = _speed(rotor_thrust[i, 3], active, kf, low_speed, speed_max)
            else:
                # ---- inner loop: rate setpoint
                if kind == KIND_CRAZYFLIE:
                    yaw_now = math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
                    roll_now = math.atan2(2.0 * (qw * qx + qy * qz), 1.0 - 2.0 * (qx * qx + qy * qy))
                    sp = 2.0 * (qw * qy - qz * qx)
                    sp = min(max(sp, -1.0), 1.0)
                    pitch_now = math.asin(sp)
                    e0 = roll_i - roll_now
                    e1 = pitch_i - pitch_now
                    e2 = _wrap(yaw_i - yaw_now) if absolute else 0.0
                    ai0 = min(max(ai0 + e0 * dt, -ail0), ail0)
                    ai1 = min(max(ai1 + e1 * dt, -ail1), ail1)
                    ai2 = min(max(ai2 + e2 * dt, -ail2), ail2)
                    if not absolute:
                        ai2 = 0.0
                    r0 = att_p0 * e0 + att_i0 * ai0
                    r1 = att_p1 * e1 + att_i1 * ai1
                    r2 = att_p2 * e2 + att_i2 * ai2
                else:
                    if not absolute:
                        yaw_now = math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
                        w1, x1, y1, z1 = _euler_quaternion(roll_i, pitch_i, yaw_now)
                    u0, u1, u2 = _px4_rate_setpoint(qw, qx, qy, qz, w1, x1, y1, z1, yaw_w)
                    r0 = att_p0 * u0
                    r1 = att_p1 * u1
                    r2 = att_p0 * u2
                if not absolute:
                    r2 += yaw_rate_i
                r0 = min(max(r0, -rate_max0), rate_max0)
                r1 = min(max(r1, -rate_max1), rate_max1)
                r2 = min(max(r2, -rate_max2), rate_max2)
                # ---- rate PID
                integrate = not grounded
                ri0, tau0 = _rate_pid(r0, wx, ri0, pr0, held, integrate, rate_p[0], rate_i[0], rate_d[0], ril[0], dt)
                ri1, tau1 = _rate_pid(r1, wy, ri1, pr1, held, integrate, rate_p[1], rate_i[1], rate_d[1], ril[1], dt)
                ri2, tau2 = _rate_pid(r2, wz, ri2, pr2, held, integrate, rate_p[2], rate_i[2], rate_d[2], ril[2], dt)
                pr0, pr1, pr2 = wx, wy, wz
                # ---- mixer: roll/pitch first, then yaw (see attitude.InnerLoop.mix_thrusts)
                f0, f1, f2, f3 = _mix(tau0, tau1, tau2, thrust_i, thrust_lo, thrust_hi, mt)
                low_speed = speed_min if active else 0.0
                c0 = _speed(f0, active, kf, low_speed, speed_max)
                c1 = _speed(f1, active, kf, low_speed, speed_max)
                c2 = _speed(f2, active, kf, low_speed, speed_max)
                c3 = _speed(f3, active, kf, low_speed, speed_max)
            # ---- RK4 (inputs held)
            state = (px, py, pz, vx, vy, vz, qw, qx, qy, qz, wx, wy, wz, s0, s1, s2, s3)
            cmd = (c0, c1, c2, c3)
            k1 = k2 = k3 = k4 = stage_state = state
            for stage in range(4):  # a loop, not four copies of the derivative: a quarter of the code to compile
                rate = _derivative(stage_state, cmd, kf, tm, sr, tau_up, tau_down, m, jm, ji, dtr, drr, force, torque)
                if stage == 0:
                    k1 = rate
                    stage_state = _stage(state, h, rate)
                elif stage == 1:
                    k2 = rate
                    stage_state = _stage(state, h, rate)
                elif stage == 2:
                    k3 = rate
                    stage_state = _stage(state, dt, rate)
                else:
                    k4 = rate
            px = px + sixth * (k1[0] + 2.0 * (k2[0] + k3[0]) + k4[0])
            py = py + sixth * (k1[1] + 2.0 * (k2[1] + k3[1]) + k4[1])
            pz = pz + sixth * (k1[2] + 2.0 * (k2[2] + k3[2]) + k4[2])
            vx = vx + sixth * (k1[3] + 2.0 * (k2[3] + k3[3]) + k4[3])
            vy = vy + sixth * (k1[4] + 2.0 * (k2[4] + k3[4]) + k4[4])
            vz = vz + sixth * (k1[5] + 2.0 * (k2[5] + k3[5]) + k4[5])
            qw = qw + sixth * (k1[6] + 2.0 * (k2[6] + k3[6]) + k4[6])
            qx = qx + sixth * (k1[7] + 2.0 * (k2[7] + k3[7]) + k4[7])
            qy = qy + sixth * (k1[8] + 2.0 * (k2[8] + k3[8]) + k4[8])
            qz = qz + sixth * (k1[9] + 2.0 * (k2[9] + k3[9]) + k4[9])
            wx = wx + sixth * (k1[10] + 2.0 * (k2[10] + k3[10]) + k4[10])
            wy = wy + sixth * (k1[11] + 2.0 * (k2[11] + k3[11]) + k4[11])
            wz = wz + sixth * (k1[12] + 2.0 * (k2[12] + k3[12]) + k4[12])
            s0 = s0 + sixth * (k1[13] + 2.0 * (k2[13] + k3[13]) + k4[13])
            s1 = s1 + sixth * (k1[14] + 2.0 * (k2[14] + k3[14]) + k4[14])
            s2 = s2 + sixth * (k1[15] + 2.0 * (k2[15] + k3[15]) + k4[15])
            s3 = s3 + sixth * (k1[16] + 2.0 * (k2[16] + k3[16]) + k4[16])
            norm = math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
            qw, qx, qy, qz = qw / norm, qx / norm, qy / norm, qz / norm
            # ---- ground (see dynamics.ground_contact)
            contact = pz <= 0.0
            hard = False
            tipped = False
            if contact:
                hard = (not grounded) and vz < -crash_speed
                c = min(max(1.0 - 2.0 * (qx * qx + qy * qy), -1.0), 1.0)
                tipped = math.acos(c) > tip_angle
                pz = 0.0
                if vz <= 0.0:
                    vx, vy, vz = 0.0, 0.0, 0.0
                    if not tipped:
                        yw = math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
                        qw, qx, qy, qz = math.cos(yw / 2.0), 0.0, 0.0, math.sin(yw / 2.0)
                        wx, wy, wz = 0.0, 0.0, 0.0
            grounded = contact
            tipped_at_rest = tipped and contact and vz <= 0.0
            c = min(max(1.0 - 2.0 * (qx * qx + qy * qy), -1.0), 1.0)
            if c < tumble_cos and math.acos(c) > tumble_angle:
                timer = timer + dt
            else:
                timer = 0.0
            tumbled = timer > tumble_time
            total = kf * s0 * s0 + kf * s1 * s1 + kf * s2 * s2 + kf * s3 * s3
            charge = charge + (idle_current + current_per_newton * max(total, 0.0)) * dt / 3600.0
            if not down:
                reason = 0
                if hard:
                    reason = CRASH_HARD_LANDING
                elif tipped_at_rest:
                    reason = CRASH_TIPPED_OVER
                elif tumbled:
                    reason = CRASH_TUMBLED
                if reason != 0:
                    down = True
                    crash_reason[i] = reason
                    crash_step[i] = step
                    powered = False
            slot = (delay_head + step + 1) % slots
            delay[slot, i, 0] = px
            delay[slot, i, 1] = py
            delay[slot, i, 2] = pz
            delay[slot, i, 3] = vx
            delay[slot, i, 4] = vy
            delay[slot, i, 5] = vz
        x[i, 0], x[i, 1], x[i, 2], x[i, 3], x[i, 4], x[i, 5] = px, py, pz, vx, vy, vz
        x[i, 6], x[i, 7], x[i, 8], x[i, 9] = qw, qx, qy, qz
        x[i, 10], x[i, 11], x[i, 12] = wx, wy, wz
        x[i, 13], x[i, 14], x[i, 15], x[i, 16] = s0, s1, s2, s3
        if gust_active:
            gust[i, 0], gust[i, 1], gust[i, 2], gust[i, 3], gust[i, 4], gust[i, 5] = g0, g1, g2, g3, g4, g5
        speed_cmd_out[i, 0], speed_cmd_out[i, 1], speed_cmd_out[i, 2], speed_cmd_out[i, 3] = c0, c1, c2, c3
        if kind != KIND_DIRECT:
            att_integral[i, 0], att_integral[i, 1], att_integral[i, 2] = ai0, ai1, ai2
            rate_integral[i, 0], rate_integral[i, 1], rate_integral[i, 2] = ri0, ri1, ri2
            if k > 0:
                prev_rates[i, 0], prev_rates[i, 1], prev_rates[i, 2] = pr0, pr1, pr2
        on_ground[i] = grounded
        motors_on[i] = powered
        crashed[i] = down
        tumble_timer[i] = timer
        charge_used[i] = charge


@_inline
def _rate_pid(setpoint, w, integral, previous, held, integrate, kp, ki, kd, limit, dt):
    """One axis of the rate PID: (its integrator, its torque N·m) for the rate setpoint and the rate w (rad/s)."""
    err = setpoint - w
    stepv = ki * err * dt
    if not integrate:
        stepv = 0.0
    integral = min(max(integral + stepv, -limit), limit)
    prev = previous if held else w
    return integral, kp * err + integral - kd * (w - prev) / dt


#: :func:`advance` compiled without the parallel loop (the same numbers): the default of one thread.
#: It touches no threading layer, so a process that runs it may fork (the Monte Carlo runner's pool)
#: and call it from several threads at once (the protocol peers' physics threads); numba's parallel
#: layers here are either not fork-safe (GNU OpenMP) or not thread-safe (workqueue).
advance_serial = _jit(advance.py_func) if numba is not None else advance
