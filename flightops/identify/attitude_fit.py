"""The inner loop's attitude response: commanded roll/pitch -> measured roll/pitch, on the profile's own model.

What is fitted, and why this and not a free first-order lag: the ground outer loop is designed on
the profile's linear inner-loop model (:func:`flightops.control.inner_model.horizontal_model`: the
onboard attitude P, the rate PID, the motors' lag, the rigid body), so the fit that helps the
design is the one that makes *that* model match the flight. Its gains are the firmware's own
settings, which can be read off the vehicle: they are kept. What the profile can get wrong is the
physics they act on, so one scale ``c`` multiplies the roll/pitch block of the inertia (Ixx, Iyy,
Ixy; Izz is left: a coverage flight does not excite yaw). It stands for whatever makes the loop
slower or faster than the profile says (a heavier frame, weaker or slower motors); it is an
*effective* inertia, exact only when inertia is what differs.

With it, a pure delay ``d`` (s): the time from the command's log time to its first effect on the
vehicle (the uplink, the firmware's queue; on the in-process simulator 0), beyond the
sample-and-hold, which the model runs explicitly (:mod:`flightops.identify.delayed_response`).
And per log a constant offset on each axis (rad): a level-trim or IMU-mounting error shows as a
constant difference between the commanded and the measured attitude.

Model (:func:`attitude_model`): the profile's per-axis model without its hold, both axes coupled
through the full roll/pitch inertia (the design's model keeps only the diagonal)::

    [roll, pitch]_model(t) = start + G_c * ([roll, pitch]_cmd(t - d) - start) + offset_log

started at rest at the segment's first measured attitude (``start``); the first ``START_S``
seconds of each segment (the start's transient) are not fitted.

Differences from a textbook output-error fit, and why:

- **Band-pass 1-4 Hz** (``BAND_HZ``, both the measured and the modelled attitude, zero phase).
  A slowly varying torque (Table I's gusts: 0.0125 N·m, 2 s) tilts a soft attitude loop by
  degrees, and the outer loop answers it, so the command is correlated with that output
  disturbance: fitted over the whole band, it read the inertia 6 % low and invented a 26 ms delay.
  The inner loop's own dynamics (its -3 dB bandwidth is 0.9-1.5 Hz on the shipped profiles) live in
  the band kept.
- **The linear range only**: samples within ``LINEAR_MARGIN_S`` of a command tilted beyond
  ``LINEAR_TILT_DEG`` are left out. A torque-limited vehicle commanded 25 deg held 20 deg for half
  a second; the linear model cannot say that, and a fit that tried read the inertia 13 % low.
- **Start on a grid, then a local fit.** A delay fit has local minima; the output has a kink
  wherever the delay crosses a whole sample, where a gradient method stalls; a longer delay
  mimics a slower loop. So a coarse grid over (c, d) (whole-sample delays, as shifts of one
  response per c), then ``scipy.optimize.least_squares`` on (log c, d) from the best three. The
  offsets are solved inside the residual (their means: variable projection).

Confidence intervals: the block bootstrap of :mod:`flightops.identify.bootstrap`, each draw a
Gauss-Newton step from the optimum with the draw's block weights (the linearised bootstrap; a full
refit per draw would cost 400 fits). They are statistical only: on the simulator the linear model
reads the nonlinear 500 Hz loop about 0.6 % light, more than the interval's half width on a clean
flight.
"""

from __future__ import annotations

from dataclasses import dataclass, fields, replace

import numpy as np
from scipy.optimize import least_squares
from scipy.signal import butter, sosfiltfilt

from flightops.control.inner_model import horizontal_model
from flightops.identify.delayed_response import delayed_response
from flightops.vehicle.profiles import GRAVITY, VehicleProfile

#: s at the start of each segment left out of the fit (the model starts at rest)
START_S = 0.5
#: s: the largest command delay considered
DELAY_MAX = 0.2
#: the inertia scales considered
SCALE_RANGE = (0.25, 4.0)
#: deg: commands tilted beyond this are outside the linear model's range (the outer loop's design
#: envelope is 15 deg; at a saturated 25 deg a torque-limited vehicle held 20 deg)
LINEAR_TILT_DEG = 15.0
LINEAR_MARGIN_S = 1.0
#: Hz: the band fitted (both the measured and the modelled attitude are band-passed to it)
BAND_HZ = (1.0, 4.0)


@dataclass(frozen=True)
class AttitudeFit:
    """The fitted attitude response.

    inertia_scale: c (the roll/pitch inertia is c x the profile's); delay: d, s; offsets (logs, 2)
    rad (roll, pitch); *_draws: the bootstrap values (draws,); rms: residual RMS over the fitted
    samples, rad; predicted: per segment (N, 2) the model's roll and pitch, rad; fitted: per
    segment (N,) bool, the samples fitted.
    """

    inertia_scale: float
    delay: float
    offsets: np.ndarray
    inertia_scale_draws: np.ndarray
    delay_draws: np.ndarray
    rms: float
    predicted: tuple[np.ndarray, ...]
    fitted: tuple[np.ndarray, ...]


def scaled_inertia(profile: VehicleProfile, scale: float) -> np.ndarray:
    """The profile's inertia (3, 3) kg·m^2 with its roll/pitch block (xx, yy, xy) times ``scale``."""
    inertia = np.array(profile.inertia, dtype=float)
    inertia[:2, :2] *= scale
    return inertia


_SWAP = [1, 0, 2]


def _pitch_as_roll(profile: VehicleProfile) -> VehicleProfile:
    """``profile`` with its body x and y swapped (inertia, rotational drag, every inner-loop gain): its
    roll axis is the original's pitch axis."""
    gains = profile.inner
    swapped = {f.name: np.asarray(getattr(gains, f.name))[_SWAP] for f in fields(gains) if f.name != "kind"}
    inertia = np.asarray(profile.inertia)[np.ix_(_SWAP, _SWAP)]
    return replace(profile, inertia=inertia, drag_rotational=np.asarray(profile.drag_rotational)[_SWAP],
                   inner=replace(gains, **swapped))


def attitude_model(profile: VehicleProfile, scale: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(A, B, C) of [roll_d, pitch_d] -> [roll, pitch] (rad -> rad, DC gain the identity).

    Per axis the profile's horizontal model (:func:`~flightops.control.inner_model.horizontal_model`,
    pitch as the roll of the profile with x and y swapped: inertia, gains) with its hold state removed (the fit holds the logged
    command itself; the model's input there is the held acceleration command ``h`` m/s^2,
    theta_d = h / g, its output ``g theta``). The two axes are then coupled as the rigid body
    couples them: ``w_dot = (J^-1)_xy,xy (tau - K_eta w)`` with the full roll/pitch block of the
    inverse inertia, where the design's model keeps only its diagonal (``1 / (J^-1)_ii``, the
    coupling left to the robust design). A fit without the coupling reads Table I's Ixy (a
    quarter of Ixx) as a wrong inertia: +9 % to +16 % on the paper vehicle, depending on how the
    flight mixes roll and pitch. The yaw torque is taken as zero (the products Ixz, Iyz would
    carry it into roll and pitch).
    """
    inertia = scaled_inertia(profile, scale)
    tau_m = 0.5 * (profile.rotors.time_constant_up + profile.rotors.time_constant_down)
    blocks = []
    for axis_profile in (replace(profile, inertia=inertia), _pitch_as_roll(replace(profile, inertia=inertia))):
        # horizontal_model is the roll axis; pitch is the roll axis of the profile with x and y swapped
        model = horizontal_model(axis_profile, 1.0)  # the hold is dropped below: its delay is irrelevant
        names = model.names[1:]
        blocks.append(dict(A=model.A[1:, 1:], B=model.A[1:, 0:1] * GRAVITY, C=model.C[:, 1:] / GRAVITY,
                           w=names.index("w"), tau=names.index("tau"),
                           j_eff=1.0 / float(np.linalg.inv(axis_profile.inertia)[0, 0]),
                           kd=float(axis_profile.inner.rate_d[0])))
    k = blocks[0]["A"].shape[0]
    A = np.zeros((2 * k, 2 * k))
    B = np.zeros((2 * k, 2))
    C = np.zeros((2, 2 * k))
    net_torque = np.zeros((2, 2 * k))  # tau - K_eta w of each axis, as rows over the joint state
    for a, block in enumerate(blocks):
        own = slice(a * k, (a + 1) * k)
        A[own, own] = block["A"]
        B[own, a] = block["B"][:, 0]
        C[a, own] = block["C"][0]
        net_torque[a, own] = block["A"][block["w"]] * block["j_eff"]
    coupled = np.linalg.inv(inertia)[:2, :2] @ net_torque  # w_dot of roll and pitch
    for a, block in enumerate(blocks):
        own = slice(a * k, (a + 1) * k)
        w_row, tau_row = a * k + block["w"], a * k + block["tau"]
        uncoupled = A[w_row].copy()
        A[w_row] = coupled[a]
        # the rate PID's derivative acts on the measured w_dot (horizontal_model's tau row: -K_D w_dot / tau_m)
        A[tau_row, own] += block["kd"] / tau_m * uncoupled[own]
        A[tau_row] -= block["kd"] / tau_m * coupled[a]
    return A, B, C


def predict_attitude(segments, profile: VehicleProfile, scale: float, delay: float,
                     offsets: np.ndarray | None = None) -> list[np.ndarray]:
    """The model's roll and pitch (rad, (N, 2) per segment) for the segments' commands."""
    A, B, C = attitude_model(profile, scale)
    out = []
    for segment in segments:
        commands = np.column_stack([segment.roll_cmd, segment.pitch_cmd])
        start = np.array([segment.roll[0], segment.pitch[0]])  # the model starts at rest there
        predicted = start + delayed_response(A, B, C, commands - start, segment.dt, delay)
        if offsets is not None:
            predicted = predicted + offsets[segment.log]
        out.append(predicted)
    return out


def _shifted(segments, responses: list[np.ndarray], delay: float) -> list[np.ndarray]:
    """Zero-delay model outputs delayed by ``delay`` rounded to whole samples (the start grid's cheap
    form: a whole-sample delay of a held command is a shift of the response)."""
    out = []
    for segment, response in zip(segments, responses):
        k = int(round(delay / segment.dt))
        start = np.array([segment.roll[0], segment.pitch[0]])
        shifted = np.tile(start, (len(segment), 1))
        if k < len(segment):
            shifted[k:] += response[:len(segment) - k] - start
        out.append(shifted)
    return out


def linear_range(segment) -> np.ndarray:
    """(N,) bool: the samples the linear model can be asked about: no commanded tilt beyond
    ``LINEAR_TILT_DEG`` within ``LINEAR_MARGIN_S`` (before or after: the response lasts, and the
    zero-phase filter spreads a mismatch both ways)."""
    tilted = np.hypot(segment.roll_cmd, segment.pitch_cmd) > np.radians(LINEAR_TILT_DEG)
    if not tilted.any():
        return np.ones(len(segment), dtype=bool)
    reach = int(np.ceil(LINEAR_MARGIN_S / segment.dt))
    spread = np.convolve(tilted.astype(float), np.ones(2 * reach + 1), mode="same") > 0
    return ~spread


def fit_attitude(segments, profile: VehicleProfile, logs: int, block_ids, weights: np.ndarray) -> AttitudeFit:
    """Fit (c, d, offsets) to the segments (module docstring).

    segments : :class:`~flightops.identify.flight_data.Segment` list; logs: how many logs they come
    from; block_ids : per segment (N,) the bootstrap block of each sample; weights : (draws,
    blocks) the bootstrap draws.
    """
    fitted = [linear_range(s) & ((s.t - s.t[0]) >= START_S) for s in segments]
    filters = [butter(2, BAND_HZ, btype="bandpass", fs=1.0 / s.dt, output="sos") for s in segments]
    measured = np.concatenate([sosfiltfilt(sos, np.column_stack([s.roll, s.pitch]), axis=0)[f]
                               for s, f, sos in zip(segments, fitted, filters)])
    rows_log = np.concatenate([np.full(int(f.sum()), s.log) for s, f in zip(segments, fitted)])
    rows_block = np.concatenate([ids[f] for ids, f in zip(block_ids, fitted)])
    members = [rows_log == k for k in range(logs)]

    def projected(predicted: list[np.ndarray]) -> np.ndarray:
        """Measured - model, with each log's offsets at their best (their means: variable projection)."""
        r = measured - np.concatenate([sosfiltfilt(sos, pr, axis=0)[f] for pr, f, sos in
                                       zip(predicted, fitted, filters)])
        for rows in members:
            r[rows] -= r[rows].mean(axis=0)
        return r.ravel()

    def residual(p: np.ndarray) -> np.ndarray:
        return projected(predict_attitude(segments, profile, float(np.exp(p[0])), float(p[1])))

    # A delay fit has local minima, and the model's output has a kink wherever the delay crosses a whole
    # sample (the held command's steps move past a sample time), where a gradient method can stall; and a
    # longer delay mimics a slower loop. So: a coarse grid over both (whole-sample delays: shifts of one
    # response per scale), then a local fit from the best three.
    grid = []
    for c in np.geomspace(SCALE_RANGE[0] * 2.0, SCALE_RANGE[1] / 2.0, 7):
        responses = predict_attitude(segments, profile, float(c), 0.0)
        for d in np.arange(0.0, DELAY_MAX + 1e-9, 0.01):
            grid.append((float(np.sum(projected(_shifted(segments, responses, float(d))) ** 2)), float(c), float(d)))
    bounds = ([np.log(SCALE_RANGE[0]), 0.0], [np.log(SCALE_RANGE[1]), DELAY_MAX])
    results = []
    for _, c, d in sorted(grid)[:3]:
        start = np.array([np.log(c), min(max(d, 2e-3), DELAY_MAX - 2e-3)])
        results.append(least_squares(residual, start, bounds=bounds, x_scale=np.array([0.1, 0.01]),
                                     diff_step=1e-3))
    result = min(results, key=lambda x: x.cost)
    p, r = result.x, result.fun
    # offsets at the optimum (the variable projection's means)
    scale, delay = float(np.exp(p[0])), float(p[1])
    raw = measured - np.concatenate([sosfiltfilt(sos, pr, axis=0)[f] for pr, f, sos in
                                     zip(predict_attitude(segments, profile, scale, delay), fitted, filters)])
    offsets = np.array([raw[rows].mean(axis=0) if rows.any() else np.zeros(2) for rows in members])
    # Linearised block bootstrap: the Jacobian of (log c, d) from the fit, and the offsets' own columns (a
    # draw refits them with its weights too); two equations (roll, pitch) per sample, each with its block's
    # weight. Using the projected Jacobian beside the offset columns spans the same space as the raw one.
    indicator = np.zeros((r.size, 2 * logs))
    for k, rows in enumerate(members):
        for axis in range(2):
            indicator[np.flatnonzero(rows) * 2 + axis, 2 * k + axis] = -1.0
    J = np.hstack([result.jac, indicator])
    row_weight = weights[:, np.repeat(rows_block, 2)]  # (draws, 2 x rows)
    draws = np.empty((weights.shape[0], 2))
    free = np.ones(J.shape[1], dtype=bool)
    free[1] = False  # the delay held at its bound: the constrained step
    for k, w in enumerate(row_weight):
        Jw = J * w[:, None]
        step, *_ = np.linalg.lstsq(Jw.T @ J, -(Jw.T @ r), rcond=None)
        if not bounds[0][1] <= p[1] + step[1] <= bounds[1][1]:
            # the draw's step would take the delay past its bound (a fit at d = 0 stops there with the
            # gradient still pointing out): hold it there and let the others take the step
            edge = float(np.clip(p[1] + step[1], bounds[0][1], bounds[1][1]))
            rhs = -(Jw.T @ (r + J[:, 1] * (edge - p[1])))
            step = np.zeros_like(step)
            step[free] = np.linalg.lstsq((Jw.T @ J)[np.ix_(free, free)], rhs[free], rcond=None)[0]
            step[1] = edge - p[1]
        draws[k] = p + step[:2]
    predicted = tuple(predict_attitude(segments, profile, scale, delay, offsets))
    return AttitudeFit(inertia_scale=scale, delay=delay, offsets=offsets,
                       inertia_scale_draws=np.exp(np.clip(draws[:, 0], *np.log(SCALE_RANGE))),
                       delay_draws=np.clip(draws[:, 1], 0.0, DELAY_MAX), rms=float(np.sqrt(np.mean(r * r))),
                       predicted=predicted, fitted=tuple(fitted))
