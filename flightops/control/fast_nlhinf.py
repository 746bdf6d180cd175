"""The NLH∞ outer loop of :class:`~flightops.control.nlhinf.NLHinfBatch`, compiled with numba, vehicle by vehicle.

One loop step of eq. 25-29 as :meth:`NLHinfBatch.update <flightops.control.nlhinf.NLHinfBatch.update>`
computes it with numpy (the reference, ``engine="numpy"``): the conditional integration and the reset
of the estimator's copy of the integral, the exact discrete estimator (summed in
:func:`~flightops.vehicle.dynamics.row_times_matrix`'s order), the feed-forward of eq. 28, the spin
detection, the envelope release, the yaw bound, :func:`~flightops.control.command.force_to_attitude`'s
saturation, the spin compensator's filter and the anti-windup, written on scalars for one vehicle at
a time. A vehicle's numbers therefore never depend on the batch (single run == batch run, bit for bit),
and the closed-loop kernel (:mod:`flightops.sim.fast_loop`) runs the same function between physics steps.

**Against the numpy reference**: the same operations in the same order, so the results agree to the
last bit wherever the reference uses only ``+ - * /``, ``sqrt``, ``hypot`` (the C library's in both)
and the floored modulo. They may differ in the last bit where numpy calls its own vectorised
transcendentals (``cos``, ``sin``, ``arcsin``, ``arctan2``: on a CPU with AVX-512 numpy takes them from
SVML, which rounds differently from the C library that numba calls, and on one without it from
elsewhere again), and in the spin compensator's complex arithmetic (numpy's complex multiply and sum
are vectorised, with fused multiply-adds). ``tests/test_fast_nlhinf.py`` bounds the difference.

**Spin filters built on demand.** The compensator's discretised filter of a spin rate is computed in
Python (scipy) the first time that rate is met (:meth:`SpinCompensator.filter
<flightops.control.spin.SpinCompensator.filter>`), as the numpy engine does. A vehicle whose filter is
not built yet is left untouched by the compiled step (nothing of its step is committed) and reports
the grid index it needs in ``need``; the caller builds it and runs the step again for those vehicles
(:meth:`NLHinfBatch.update <flightops.control.nlhinf.NLHinfBatch.update>`).
"""

from __future__ import annotations

import math

import numpy as np

from flightops.vehicle.fast_step import _inline, _jit, _wrap

#: the layout of the ``design`` vector (floats) the compiled step reads
DESIGN = ("dt", "integral_limit", "mass", "drag_x", "drag_y", "drag_z", "weight", "release", "release_off",
          "release_back", "low_thrust", "tan_tilt", "low_thrust_mission", "tan_tilt_mission", "thrust_max",
          "thrust_max_squared", "yaw_lead", "spin_rate", "spin_filter", "compensate", "rate_limit", "rate_step",
          "rate_keys")


@_inline
def force_to_attitude(f0, f1, f2, yaw, low_thrust, tan_tilt, thrust_max, thrust_max_squared):
    """:func:`flightops.control.command.force_to_attitude` for one vehicle: (thrust N, roll rad, pitch rad,
    the saturated force (3 values, N), which axes were cut (3 bools)); ``low_thrust`` is
    ``thrust_min cos(max_tilt)`` and ``tan_tilt`` ``tan(max_tilt)``, as numpy computes them."""
    fz = min(max(f2, low_thrust), thrust_max)
    sat2 = fz != f2
    horizontal = math.hypot(f0, f1)
    allowed = fz * tan_tilt
    allowed = min(allowed, math.sqrt(max(thrust_max_squared - fz * fz, 0.0)))
    cut = horizontal > allowed
    scale = allowed / max(horizontal, 1e-12) if cut else 1.0
    g0 = f0 * scale
    g1 = f1 * scale
    thrust = math.sqrt(g0 * g0 + g1 * g1 + fz * fz)
    c, s = math.cos(yaw), math.sin(yaw)
    fx = c * g0 + s * g1
    fy = -s * g0 + c * g1
    roll = math.asin(min(max(-fy / max(thrust, 1e-12), -1.0), 1.0))
    pitch = math.atan2(fx, fz)
    return thrust, roll, pitch, g0, g1, fz, cut, cut, sat2


@_jit
def outer_block(rows, first, end, started, has_yaw, use_yaw, position, velocity, pos_d, vel_d, acc_d, yaw_d,
                yaw_meas, design, control_index, phi, gu, gy0, gy1, gj, fb, integral, xhat, drive_in, u_applied,
                saturated, excess, released, spin_rate, yaw_rate, prev_yaw, prev_y, prev_acc, comp_state,
                comp_active, tab_phi, tab_gamma, tab_c, tab_d, tab_steady, tab_have, out_thrust, out_roll,
                out_pitch, out_yaw, out_force, out_error, out_estimate, need):
    """One NLH∞ loop step for the vehicles ``rows[first:end]`` (see the module docstring).

    started : the loop has run before (``previous_y``, ``previous_acc`` hold the last step's);
    has_yaw : ``prev_yaw`` holds a measured heading; use_yaw : ``yaw_meas`` (N,) rad is given this step.
    position, velocity, pos_d, vel_d, acc_d (N, 3) and yaw_d (N,): the measurements and setpoints.
    design (len(DESIGN),); control_index (3,) int; phi (3, ns, ns), gu (3, ns), gy0, gy1 (3, ns, 3),
    gj (3, ns), fb (3, ns): the discretised estimator and the state feedback F per axis.
    The loop's state (updated): integral, drive_in (its ``input``), u_applied, excess (N, 3),
    saturated (N, 3) bool, xhat (N, 3, ns), released (N,) bool, spin_rate, yaw_rate, prev_yaw (N,),
    prev_y (N, 3, 3), prev_acc (N, 3), comp_state (N, order) complex, comp_active (N,) bool.
    The spin filters on the grid (K = 2 rate_keys + 1 points): tab_phi (K, order, order), tab_gamma,
    tab_c, tab_steady (K, order) complex, tab_d (K,) complex, tab_have (K,) bool.
    Out: out_thrust, out_roll, out_pitch, out_yaw (N,), out_force (N, 3), out_error, out_estimate (N, 9);
    need (N,) int: -1, or the grid index of the spin filter a vehicle needs (its step not taken).
    """
    dt = design[0]
    integral_limit = design[1]
    mass = design[2]
    weight = design[6]
    release = design[7] != 0.0
    release_off = design[8]
    release_back = design[9]
    low_thrust = design[10]
    tan_tilt = design[11]
    low_thrust_mission = design[12]
    tan_tilt_mission = design[13]
    thrust_max = design[14]
    thrust_max_squared = design[15]
    yaw_lead = design[16]
    spin_threshold = design[17]
    spin_filter = design[18]
    compensate = design[19] != 0.0
    rate_limit = design[20]
    rate_step = design[21]
    rate_keys = int(design[22])
    ns = xhat.shape[2]
    order = comp_state.shape[1]
    new = np.empty(ns)  # an axis's new estimate
    spun = np.empty(order, dtype=np.complex128)  # the compensator's new state
    e_p = np.empty(3)
    e_v = np.empty(3)
    u = np.empty(3)
    drive = np.empty(3)
    # (no helper below takes an array: inlined, each array argument would cost a pair of atomic
    # reference-count updates per vehicle, more than the arithmetic)
    for r in range(first, end):
        i = rows[r]
        # ---- spin detection, tentative: a vehicle whose spin filter is not built yet is left as it was
        sr = spin_rate[i]
        yr = yaw_rate[i]
        ym = 0.0
        spinning = False
        if use_yaw:
            ym = yaw_meas[i]
            if has_yaw:
                signed = _wrap(ym - prev_yaw[i]) / dt
                sr = sr + (abs(signed) - sr) * spin_filter
                yr = yr + (signed - yr) * spin_filter
            spinning = sr > spin_threshold
        key = rate_keys
        if compensate and spinning:
            if yr == yr:  # NaN (a vehicle gone wrong): the r = 0 filter rather than an index out of range
                key = round(min(max(yr, -rate_limit), rate_limit) / rate_step) + rate_keys
            if not tab_have[key]:
                need[i] = key
                continue
        need[i] = -1
        if use_yaw:
            spin_rate[i] = sr
            yaw_rate[i] = yr
            prev_yaw[i] = ym
        # ---- per axis: errors, conditional integration (the estimator's copy of the integral reset
        # with it), the estimator of eq. 29 over one period, the robust term u = F x̂
        for a in range(3):
            ep = position[i, a] - pos_d[i, a]
            ev = velocity[i, a] - vel_d[i, a]
            e_p[a] = ep
            e_v[a] = ev
            held = integral[i, a]
            raw = held + ep * dt
            frozen = saturated[i, a] and (fb[a, 0] * ep * excess[i, a] > 0.0)
            kept = min(max(held if frozen else raw, -integral_limit), integral_limit)
            cut = raw - kept
            integral[i, a] = kept
            if started:
                y00 = prev_y[i, a, 0] - cut
                y01 = prev_y[i, a, 1]
                y02 = prev_y[i, a, 2]
                xhat[i, a, 0] = xhat[i, a, 0] - cut
                jerk = (acc_d[i, a] - prev_acc[i, a]) / dt
            else:
                y00, y01, y02 = kept, ep, ev
                jerk = 0.0
            prev_y[i, a, 0] = kept
            prev_y[i, a, 1] = ep
            prev_y[i, a, 2] = ev
            d_in = drive_in[i, a]
            for row in range(ns):  # summed in row_times_matrix's order (see NLHinfBatch.update)
                acc = xhat[i, a, 0] * phi[a, row, 0]
                for j in range(1, ns):
                    acc = acc + xhat[i, a, j] * phi[a, row, j]
                acc = acc + d_in * gu[a, row]
                acc = acc + (y00 * gy0[a, row, 0] + y01 * gy0[a, row, 1] + y02 * gy0[a, row, 2])
                acc = acc + (kept * gy1[a, row, 0] + ep * gy1[a, row, 1] + ev * gy1[a, row, 2])
                new[row] = acc + jerk * gj[a, row]
            feedback = new[0] * fb[a, 0]
            for j in range(1, ns):
                feedback = feedback + new[j] * fb[a, j]
            for j in range(ns):
                xhat[i, a, j] = new[j]
            k = control_index[a]
            if k >= 0:  # u is a state: F gives its rate, held over the next period
                u[a] = new[k]
                drive[a] = feedback
            else:
                u[a] = feedback
                drive[a] = 0.0
        e_p0, e_p1, e_p2 = e_p[0], e_p[1], e_p[2]
        u0, u1, u2 = u[0], u[1], u[2]
        prev_acc[i, 0] = acc_d[i, 0]
        prev_acc[i, 1] = acc_d[i, 1]
        prev_acc[i, 2] = acc_d[i, 2]
        # ---- eq. 28: feed-forward of the nominal model plus the robust term
        ff0 = mass * acc_d[i, 0] + design[3] * velocity[i, 0]
        ff1 = mass * acc_d[i, 1] + design[4] * velocity[i, 1]
        ff2 = mass * acc_d[i, 2] + design[5] * velocity[i, 2]
        ff2 = ff2 + weight
        f0 = ff0 + mass * u0
        f1 = ff1 + mass * u1
        f2 = ff2 + mass * u2
        # ---- the envelope, released for a vehicle far off its setpoint (not a spinning one)
        low, tan_t = low_thrust, tan_tilt
        if release:
            off = math.hypot(e_p0, e_p1)
            opened = (released[i] or off > release_off) and not (off < release_back) and not spinning
            released[i] = opened
            if opened:
                low, tan_t = low_thrust_mission, tan_tilt_mission
        yaw_cmd = yaw_d[i]
        if use_yaw:
            error = _wrap(yaw_cmd - ym)
            if not abs(error) <= yaw_lead:
                yaw_cmd = ym + min(max(error, -yaw_lead), yaw_lead)
        thrust, roll, pitch, g0, g1, g2, s0, s1, s2 = force_to_attitude(f0, f1, f2, yaw_cmd, low, tan_t, thrust_max,
                                                                        thrust_max_squared)
        ua0 = (g0 - ff0) / mass
        ua1 = (g1 - ff1) / mass
        ua2 = (g2 - ff2) / mass
        saturated[i, 0], saturated[i, 1], saturated[i, 2] = s0, s1, s2
        x0 = f0 - g0
        x1 = f1 - g1
        x2 = f2 - g2
        excess[i, 0], excess[i, 1], excess[i, 2] = x0, x1, x2
        u_applied[i, 0], u_applied[i, 1], u_applied[i, 2] = ua0, ua1, ua2
        # ---- the spin compensator on the horizontal force (its state zeroed for a vehicle not spinning)
        if compensate:
            if not spinning:
                comp_active[i] = False
                for j in range(order):
                    comp_state[i, j] = 0.0
            else:
                fc = complex(g0, g1)
                if not comp_active[i]:
                    for j in range(order):
                        comp_state[i, j] = tab_steady[key, j] * fc
                    comp_active[i] = True
                out = tab_c[key, 0] * comp_state[i, 0]
                for j in range(1, order):
                    out = out + tab_c[key, j] * comp_state[i, j]
                out = out + tab_d[key] * fc
                for row in range(order):  # x <- Phi x + Gamma f
                    acc = tab_phi[key, row, 0] * comp_state[i, 0]
                    for j in range(1, order):
                        acc = acc + tab_phi[key, row, j] * comp_state[i, j]
                    spun[row] = acc + tab_gamma[key, row] * fc
                for j in range(order):
                    comp_state[i, j] = spun[j]
                thrust, roll, pitch, g0, g1, g2, _, _, _ = force_to_attitude(
                    out.real, out.imag, g2, yaw_cmd, low_thrust_mission, tan_tilt_mission, thrust_max,
                    thrust_max_squared)
        # ---- anti-windup: the estimator carries the applied u; its rate stops only into a limit
        for a in range(3):
            k = control_index[a]
            applied = u_applied[i, a]
            if k >= 0:  # the estimator carries the applied u, and its rate starts from there
                xhat[i, a, k] = applied
                drive_in[i, a] = 0.0 if (saturated[i, a] and drive[a] * excess[i, a] > 0.0) else drive[a]
            else:
                drive_in[i, a] = applied
        out_thrust[i] = thrust
        out_roll[i] = roll
        out_pitch[i] = pitch
        out_yaw[i] = yaw_cmd
        out_force[i, 0], out_force[i, 1], out_force[i, 2] = g0, g1, g2
        out_error[i, 0], out_error[i, 1], out_error[i, 2] = integral[i, 0], integral[i, 1], integral[i, 2]
        out_error[i, 3], out_error[i, 4], out_error[i, 5] = e_p0, e_p1, e_p2
        out_error[i, 6], out_error[i, 7], out_error[i, 8] = e_v[0], e_v[1], e_v[2]
        for j in range(3):
            for a in range(3):
                out_estimate[i, 3 * j + a] = xhat[i, a, j]


@_jit
def outer_step(rows, started, has_yaw, use_yaw, position, velocity, pos_d, vel_d, acc_d, yaw_d, yaw_meas, design,
               control_index, phi, gu, gy0, gy1, gj, fb, integral, xhat, drive_in, u_applied, saturated, excess,
               released, spin_rate, yaw_rate, prev_yaw, prev_y, prev_acc, comp_state, comp_active, tab_phi, tab_gamma,
               tab_c, tab_d, tab_steady, tab_have, out_thrust, out_roll, out_pitch, out_yaw, out_force, out_error,
               out_estimate, need):
    """:func:`outer_block` for all of ``rows`` (the arguments are its own)."""
    first = rows.shape[0] * 0  # an int64, not the literal 0: one compiled outer_block for both callers
    outer_block(rows, first, rows.shape[0], started, has_yaw, use_yaw, position, velocity, pos_d, vel_d, acc_d, yaw_d,
                yaw_meas, design, control_index, phi, gu, gy0, gy1, gj, fb, integral, xhat, drive_in, u_applied,
                saturated, excess, released, spin_rate, yaw_rate, prev_yaw, prev_y, prev_acc, comp_state,
                comp_active, tab_phi, tab_gamma, tab_c, tab_d, tab_steady, tab_have, out_thrust, out_roll,
                out_pitch, out_yaw, out_force, out_error, out_estimate, need)
