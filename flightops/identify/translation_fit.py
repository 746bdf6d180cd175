"""Mass (with the thrust map trusted), translational drag and the position source's latency, from eq. 3.

Eq. 3's first line, with the true thrust ``s T`` where ``T`` is the commanded collective thrust
(N, as the ground loop computed it through the profile's thrust map) and ``s`` the map's error::

    m dv/dt = R e_z s T - K_xi v - m g e_z + d

Only ``s / m`` and ``K_xi / s`` are identifiable from a log: a vehicle 15 % heavier than its
profile and one whose motors give 15 % less than the map says fly the same. Divided by ``s``::

    dv/dt + g e_z = theta (R e_z T_hat) - kappa_i v_i + beta_i          (per world axis i)

with ``theta = s / m``, ``kappa_i = K_xi,i / m`` and ``beta = d / m`` (a constant force per log:
Table I's ``d_xi``, a mis-trimmed frame, wind). Linear in (theta, kappa, beta), one theta for
the three axes. Reported:

- **mass** ``m_eff = 1 / theta = m / s``: the mass with the thrust map trusted. If the map is
  right it is the mass; if the mass is right it says the map is off by ``m / m_eff``. Either way it
  is what the outer loop's ``m̂`` must be for its force to be the force the vehicle gets.
- **drag** ``K_eff = kappa / theta`` per axis, N/(m/s), with the map trusted likewise.
- **latency** ``L``: how much later the logged velocity is than the logged attitude. The logged
  velocity is taken as the true one ``L`` seconds ago, ``v_log(t) = v(t - L)``, so the model is
  evaluated against ``v_log(t + L)``. L is not linear in the equation: the fit is solved on a 1 ms
  grid of L and the best L is where its objective is smallest (refined by a parabola).

The thrust ``T_hat`` is the logged command after the rotors' lag (the profile's motor time
constant, first order) and the command delay the attitude fit found (the thrust goes up the same
link as the attitude): what the rotors give at each moment, not what was asked.

Differences from a textbook fit, and why:

- **Instrumental variables, not least squares.** The data are closed-loop: the commands are
  computed from noisy measurements and react to the gusts, so the regressors (thrust, attitude,
  velocity) are correlated with the equation's error (the velocity noise's derivative, the
  gusts). Ordinary least squares read a 40 ms latency as 34.5 ms and a 0.20 N/(m/s) drag as 0.18
  from the sensor noise alone, and the loop's answer to the gusts (more thrust, no more
  acceleration) as +12 % mass. The instruments are the
  setpoints the loop tracked, which no noise or gust reaches: the force the reference asks for,
  ``m̂ (a_ref + g e_z)``, at lags 0-0.3 s (the vehicle follows late), and the reference velocity at
  0 and 0.2 s (for the drag), filtered like the equation. Two-stage least squares
  (``theta = (X'Z W Z'X)^-1 X'Z W Z'y``, ``W = (Z'Z)^-1``), and L minimises the GMM objective
  ``r' W r`` of the instrument moments ``r = Z'(y - X theta)`` (over-identified, 21 instruments for
  7 unknowns, so the objective can tell latencies apart). The price: only what the plan asked
  for informs the fit (a hover says nothing), and the intervals are wider.
- **The acceleration is never differentiated raw.** The velocity is noisy (5 cm/s per sample on
  the paper vehicle: raw differences at 100 Hz are +-7 m/s^2). Both sides of the equation (and the
  instruments) are low-passed by the same zero-phase filter (Butterworth, ``CUTOFF_HZ``,
  forward-backward) and the filtered velocity is differentiated: a linear time-invariant filter
  applied to both sides of a linear equation keeps it true (the filter's start and end,
  ``EDGE_S`` of each segment, are left out).
- **A constant force per log is fitted** (beta): without it a steady push would read as mass or
  drag. So the mass comes from how the acceleration follows the thrust (climbs, turns), not from
  the hover thrust alone: a constant vertical force and a wrong weight are the same in a hover.

Confidence intervals: the block bootstrap of :mod:`flightops.identify.bootstrap`. The instrument
moments of every block at every L are summed once, so each draw (block weights) is an exact
refit, L included.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.signal import butter, sosfiltfilt

from flightops.identify.delayed_response import delayed_response, first_order_lag
from flightops.vehicle.profiles import GRAVITY, VehicleProfile

#: Hz: the low-pass applied to both sides of the equation
CUTOFF_HZ = 3.0
#: s at both ends of each segment left out (the filter's transients)
EDGE_S = 1.0
#: s: the latencies searched (a latency below 0 would be an attitude older than the position)
LATENCY_RANGE = (-0.05, 0.25)
LATENCY_STEP = 0.001
#: s: the lags of the reference force and reference velocity used as instruments
FORCE_LAGS = (0.0, 0.1, 0.2, 0.3)
VELOCITY_LAGS = (0.0, 0.2)


@dataclass(frozen=True)
class TranslationFit:
    """The fitted translational model.

    mass kg, drag N/(m/s) (3,) (NaN on an axis not fitted), latency s, force N (logs, 3) the constant force per log (world);
    *_draws: bootstrap values ((draws,) or (draws, 3)); rms: residual RMS, m/s^2; measured and
    predicted: per segment (N, 3) the filtered acceleration and the model's, m/s^2 (NaN outside
    the fitted samples).
    """

    mass: float
    drag: np.ndarray
    latency: float
    force: np.ndarray
    mass_draws: np.ndarray
    drag_draws: np.ndarray
    latency_draws: np.ndarray
    rms: float
    measured: tuple[np.ndarray, ...]
    predicted: tuple[np.ndarray, ...]


def motor_thrust(segment, profile: VehicleProfile, delay: float) -> np.ndarray:
    """The collective thrust the rotors give (N, (N,)): the held command, ``delay`` s late, through
    the motors' first-order lag (the mean of the profile's up and down time constants)."""
    tau = 0.5 * (profile.rotors.time_constant_up + profile.rotors.time_constant_down)
    A, B, C = first_order_lag(tau)
    start = segment.thrust_cmd[0]
    return start + delayed_response(A, B, C, segment.thrust_cmd - start, segment.dt, delay)


@dataclass(frozen=True)
class _Rows:
    """One segment's filtered equation pieces on its grid."""

    force: np.ndarray  # (N, 3) filtered R e_z T_hat, N
    velocity: np.ndarray  # (N, 3) filtered logged velocity, m/s
    acceleration: np.ndarray  # (N, 3) its derivative, m/s^2
    instruments: np.ndarray  # (N, 3, q) the instruments of each axis' equation
    rows: np.ndarray  # (N,) bool: the samples fitted (the same for every latency)


def _parameters(logs: int) -> int:
    return 4 + 3 * logs


def _instrument_count(logs: int) -> int:
    return 3 * (len(FORCE_LAGS) + len(VELOCITY_LAGS)) + 3 * logs


def _segment_rows(segment, profile: VehicleProfile, delay: float, logs: int) -> _Rows:
    sos = butter(4, CUTOFF_HZ, fs=1.0 / segment.dt, output="sos")
    thrust = motor_thrust(segment, profile, delay)
    force = sosfiltfilt(sos, segment.body_z * thrust[:, None], axis=0)
    velocity = sosfiltfilt(sos, segment.velocity, axis=0)
    acceleration = np.gradient(velocity, segment.dt, axis=0)
    t = segment.t - segment.t[0]
    end = t[-1]
    lag_room = max(max(FORCE_LAGS), max(VELOCITY_LAGS))
    rows = (t >= EDGE_S + lag_room - min(LATENCY_RANGE[0], 0.0)) & (t <= end - EDGE_S - max(LATENCY_RANGE[1], 0.0))
    # instruments: the force the reference asks for (nominal mass) and the reference velocity, at a few lags
    # (the vehicle follows its reference late); the same low-pass as the equation
    reference_force = profile.mass * (segment.reference_acceleration + np.array([0.0, 0.0, GRAVITY]))
    reference_force = sosfiltfilt(sos, reference_force, axis=0)
    reference_velocity = sosfiltfilt(sos, segment.reference_velocity, axis=0)
    n = len(segment)
    lags = len(FORCE_LAGS) + len(VELOCITY_LAGS)
    Z = np.zeros((n, 3, _instrument_count(logs)))
    for i in range(3):
        columns = [np.interp(segment.t - lag, segment.t, reference_force[:, i]) for lag in FORCE_LAGS]
        columns += [np.interp(segment.t - lag, segment.t, reference_velocity[:, i]) for lag in VELOCITY_LAGS]
        Z[:, i, i * lags:(i + 1) * lags] = np.column_stack(columns)
        Z[:, i, 3 * lags + 3 * segment.log + i] = 1.0
    return _Rows(force, velocity, acceleration, Z, rows)


def _design(piece: _Rows, segment, latency: float, logs: int,
            free_drag=(True, True, True)) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(X (3 n, p), y (3 n,), Z (3 n, q)) of one segment at ``latency``: rows axis-major within each sample.

    Parameters p: [theta, kappa_x, kappa_y, kappa_z, beta (logs x 3)].
    """
    t = segment.t
    rows = np.flatnonzero(piece.rows)
    at = t[rows] + latency
    v = np.column_stack([np.interp(at, t, piece.velocity[:, i]) for i in range(3)])
    a = np.column_stack([np.interp(at, t, piece.acceleration[:, i]) for i in range(3)])
    n = rows.size
    p = _parameters(logs)
    X = np.zeros((n, 3, p))
    X[:, :, 0] = piece.force[rows]
    for i in range(3):
        X[:, i, 1 + i] = -v[:, i] if free_drag[i] else 0.0
        X[:, i, 4 + 3 * segment.log + i] = 1.0
    y = a.copy()
    y[:, 2] += GRAVITY
    return X.reshape(3 * n, p), y.reshape(3 * n), piece.instruments[rows].reshape(3 * n, -1)


def _gmm(szz: np.ndarray, szx: np.ndarray, szy: np.ndarray, fixed: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two-stage least squares from the instrument moments, for a stack of latencies.

    szz (q, q); szx (k, q, p); szy (k, q); fixed (p,) bool: parameters held at 0 (their columns of X
    are zero). Returns (theta (k, p), the GMM objective (k,)): ``theta = (X'Z W Z'X)^-1 X'Z W Z'y``
    with ``W = (Z'Z)^-1``, objective ``r' W r``, ``r = Z'(y - X theta)``.
    """
    W = np.linalg.inv(szz + 1e-12 * np.trace(szz) * np.eye(szz.shape[0]))
    M = np.swapaxes(szx, 1, 2) @ W  # X'Z W, (k, p, q)
    theta = np.linalg.solve(M @ szx + np.diag(fixed.astype(float)), (M @ szy[..., None]))[..., 0]
    r = szy - (szx @ theta[..., None])[..., 0]
    return theta, np.sum((r @ W) * r, axis=1)


def fit_translation(segments, profile: VehicleProfile, logs: int, command_delay: float, block_ids,
                    weights: np.ndarray, free_drag=(True, True, True)) -> TranslationFit:
    """Fit mass, drag, constant force and latency (module docstring).

    segments : :class:`~flightops.identify.flight_data.Segment` list; logs : how many logs;
    command_delay : s, the delay of the commands (from the attitude fit); block_ids : per segment
    (N,) the bootstrap block of each sample; weights : (draws, blocks) the bootstrap draws;
    free_drag : per world axis, whether its drag is fitted (an axis the plan never moves along says
    nothing about it: its drag is left out of the equation, NaN in the result).
    """
    fixed = np.zeros(_parameters(logs), dtype=bool)
    fixed[1:4] = ~np.asarray(free_drag, dtype=bool)
    pieces = [_segment_rows(s, profile, command_delay, logs) for s in segments]
    latencies = np.arange(LATENCY_RANGE[0], LATENCY_RANGE[1] + 0.5 * LATENCY_STEP, LATENCY_STEP)
    p, q = _parameters(logs), _instrument_count(logs)
    blocks = weights.shape[1]
    # the instrument moments of every block, at every latency: Z'Z, Z'X, Z'y
    zz = np.zeros((blocks, q, q))
    zx = np.zeros((blocks, latencies.size, q, p))
    zy = np.zeros((blocks, latencies.size, q))
    for piece, segment, ids in zip(pieces, segments, block_ids):
        row_blocks = np.repeat(ids[piece.rows], 3)
        present = np.unique(row_blocks)
        selections = [(b, row_blocks == b) for b in present]
        for k, latency in enumerate(latencies):
            X, y, Z = _design(piece, segment, float(latency), logs, free_drag)
            for b, sel in selections:
                Zb = Z[sel]
                if k == 0:
                    zz[b] += Zb.T @ Zb
                zx[b, k] += Zb.T @ X[sel]
                zy[b, k] += Zb.T @ y[sel]

    def solve(w: np.ndarray) -> tuple[np.ndarray, float]:
        """(parameters, latency) for block weights ``w`` (blocks,)."""
        theta, objective = _gmm(np.tensordot(w, zz, axes=1), np.tensordot(w, zx, axes=1), np.tensordot(w, zy, axes=1),
                                fixed)
        k = int(np.argmin(objective))
        latency = float(latencies[k])
        if 0 < k < latencies.size - 1:
            r0, r1, r2 = objective[k - 1], objective[k], objective[k + 1]
            curvature = r0 - 2 * r1 + r2
            if curvature > 0:
                latency += float(np.clip(0.5 * (r0 - r2) / curvature, -0.5, 0.5)) * LATENCY_STEP
        return theta[k], latency

    _, latency = solve(np.ones(blocks))
    # the parameters at the refined latency, exactly
    rows = [_design(piece, segment, latency, logs, free_drag) for piece, segment in zip(pieces, segments)]
    X = np.concatenate([r[0] for r in rows])
    y = np.concatenate([r[1] for r in rows])
    Z = np.concatenate([r[2] for r in rows])
    best = _gmm(Z.T @ Z, (Z.T @ X)[None], (Z.T @ y)[None], fixed)[0][0]
    residual = y - X @ best
    draws = [solve(w) for w in weights]
    thetas = np.array([d[0] for d in draws])
    theta = best[0]
    measured, predicted = [], []
    for (Xs, ys, _), piece in zip(rows, pieces):
        full_m = np.full((piece.rows.size, 3), np.nan)
        full_p = np.full((piece.rows.size, 3), np.nan)
        full_m[piece.rows] = ys.reshape(-1, 3) - [0.0, 0.0, GRAVITY]
        full_p[piece.rows] = (Xs @ best).reshape(-1, 3) - [0.0, 0.0, GRAVITY]
        measured.append(full_m)
        predicted.append(full_p)
    drag = np.where(fixed[1:4], np.nan, best[1:4] / theta)
    drag_draws = np.where(fixed[1:4], np.nan, thetas[:, 1:4] / thetas[:, :1])
    return TranslationFit(mass=float(1.0 / theta), drag=drag, latency=latency,
                          force=best[4:].reshape(logs, 3) / theta,
                          mass_draws=1.0 / thetas[:, 0], drag_draws=drag_draws,
                          latency_draws=np.array([d[1] for d in draws]),
                          rms=float(np.sqrt(np.mean(residual ** 2))), measured=tuple(measured),
                          predicted=tuple(predicted))
