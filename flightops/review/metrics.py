"""Flight metrics as pure functions over arrays (no MCAP, no rerun), so the simulator and the
Monte Carlo studies use the same definitions as the review.

Conventions: times in s (shape (N,), increasing), positions in m (N, 3), angles in rad.
The paper's metrics (Section V): ISE = integral of e^2 dt per axis; IADU = integral of |du/dt| dt
of each control channel; a target counts as reached (eq. 4) once the vehicle stays within d_arv
of it for at least delta t_DA; coverage efficiency = (covered - repeatedly covered) / free
workspace (Fig. 9).

A simulated flight's figures are accumulated while it flies by
:class:`flightops.sim.metrics.MetricsAccumulator`, a streaming form of these functions; where the
two differ (ISE at the ends of the record, IADU of the force, eq. 4's interpolated crossings,
smoothing of the path) its module docstring says how and why, and
``tests/test_sim_review_metrics.py`` pins them against each other.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.integrate import trapezoid

from flightops.vehicle.dynamics import tilt_angle


def desired_at(t: np.ndarray, t_desired: np.ndarray, desired: np.ndarray) -> np.ndarray:
    """The desired values (M, k) at times ``t`` (N,), linearly interpolated (held at the ends)."""
    desired = np.asarray(desired, dtype=float)
    if desired.ndim == 1:
        return np.interp(t, t_desired, desired)
    return np.column_stack([np.interp(t, t_desired, desired[:, k]) for k in range(desired.shape[1])])


def tracking_error(t: np.ndarray, position: np.ndarray, t_desired: np.ndarray, desired: np.ndarray) -> np.ndarray:
    """Position error e = p - p_d (N, 3), m, with p_d interpolated at the state times ``t``."""
    return np.asarray(position, dtype=float) - desired_at(t, t_desired, desired)


def ise(t: np.ndarray, error: np.ndarray) -> np.ndarray:
    """Integral of squared error per column, trapezoidal: int e_k^2 dt (m^2 s for positions).

    The trapezoid over the sample times, as a real log's irregular samples need. The simulator's
    accumulator holds each sample for its control step instead (its ISE exceeds this one by
    ``(e_0^2 + e_last^2) dt / 2``; see :mod:`flightops.sim.metrics`).
    """
    error = np.asarray(error, dtype=float)
    if len(t) < 2:
        return np.zeros(error.shape[1:] or ())
    return trapezoid(error ** 2, t, axis=0)


def iadu(u: np.ndarray) -> np.ndarray:
    """Integral of the absolute control rate per column, int |du/dt| dt.

    For a sampled control held between samples this integral is the total variation, the sum of
    |u[k+1] - u[k]|, independent of the time step (so it needs no t). The review applies it to each
    logged command channel (thrust, roll, pitch, yaw rate); the simulator's accumulator sums the
    same increments while flying, for those channels and for the NLH∞ force vector, which a log
    does not carry (:mod:`flightops.sim.metrics`).
    """
    u = np.asarray(u, dtype=float)
    if len(u) < 2:
        return np.zeros(u.shape[1:] or ())
    return np.abs(np.diff(u, axis=0)).sum(axis=0)


def tilt(quaternion_wxyz: np.ndarray) -> np.ndarray:
    """Angle between the body z axis and world up (N,), rad: cos(tilt) = 1 - 2 (qx^2 + qy^2).

    The simulator's :func:`flightops.vehicle.dynamics.tilt_angle`, on the quaternions normalised
    first (a logged quaternion need not be exactly unit).
    """
    q = np.asarray(quaternion_wxyz, dtype=float)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    return tilt_angle(q.reshape(-1, 4)).reshape(q.shape[:-1])


def roll_pitch(quaternion_wxyz: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Roll and pitch (rad) of the ZYX (yaw, pitch, roll) Euler angles of body->world quaternions."""
    q = np.asarray(quaternion_wxyz, dtype=float)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    roll = np.arctan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2.0 * (w * y - z * x), -1.0, 1.0))
    return roll, pitch


def path_length(position: np.ndarray, t: np.ndarray | None = None, smoothing: float = 1.0) -> float:
    """Distance flown (m): the sum of the steps between samples.

    A logged position is an estimate with noise; summing its raw steps adds about the noise
    amplitude per sample (2 cm of white noise at 100 Hz adds ~100 m per minute). With sample
    times ``t`` (s), the positions are first smoothed by a Savitzky-Golay filter (quadratic, over
    ``smoothing`` seconds), which keeps the flown curve and removes the noise's length. Without
    ``t`` it is the raw sum, the simulator's ``distance`` of the true path (:mod:`flightops.sim.metrics`).
    """
    position = np.asarray(position, dtype=float)
    if len(position) < 2:
        return 0.0
    if t is not None and smoothing > 0 and len(position) > 5:
        from scipy.signal import savgol_filter

        dt = float(np.median(np.diff(np.asarray(t, dtype=float))))
        window = int(round(smoothing / dt)) | 1 if dt > 0 else 0
        if 5 <= window <= len(position):
            position = savgol_filter(position, window, 2, axis=0)
    return float(np.linalg.norm(np.diff(position, axis=0), axis=1).sum())


@dataclass(frozen=True)
class TargetVisit:
    """Eq. 4 for one target: reached, when the dwell completed (s, NaN if never), longest stay (s)."""

    reached: bool
    time: float
    longest_stay: float


def _crossing(t0, t1, d0, d1, radius) -> float:
    # Time where the (linearly interpolated) distance crosses ``radius`` between two samples.
    if d1 == d0:
        return t0
    return t0 + (radius - d0) / (d1 - d0) * (t1 - t0)


def target_visits(t: np.ndarray, position: np.ndarray, targets: np.ndarray, arrival_distance: float,
                  dwell_time: float) -> list[TargetVisit]:
    """Which targets were reached per eq. 4: the vehicle stayed within ``arrival_distance`` (m) of
    the target for at least ``dwell_time`` (s) without leaving.

    A stay runs from the entry to the exit time, each found by linear interpolation of the
    distance between the samples around the crossing (a stay under way at the start or end of
    the record is cut there). Tolerance 1e-9 s on the dwell. The simulator's streaming
    accumulator measures the stay from sample to sample instead, a lower bound of this one
    (:mod:`flightops.sim.metrics`); the Monte Carlo runs use this function.
    """
    t = np.asarray(t, dtype=float)
    position = np.asarray(position, dtype=float)
    visits = []
    for target in np.asarray(targets, dtype=float).reshape(-1, 3):
        d = np.linalg.norm(position - target, axis=1)
        inside = d <= arrival_distance
        best, when = 0.0, np.nan
        if inside.any():
            edges = np.diff(inside.astype(np.int8))
            starts = list(np.flatnonzero(edges == 1) + 1)
            ends = list(np.flatnonzero(edges == -1))
            if inside[0]:
                starts.insert(0, 0)
            if inside[-1]:
                ends.append(len(t) - 1)
            for a, b in zip(starts, ends):
                enter = t[a] if a == 0 else _crossing(t[a - 1], t[a], d[a - 1], d[a], arrival_distance)
                leave = t[b] if b == len(t) - 1 else _crossing(t[b], t[b + 1], d[b], d[b + 1], arrival_distance)
                stay = leave - enter
                best = max(best, stay)
                if np.isnan(when) and stay >= dwell_time - 1e-9:
                    when = enter + dwell_time
        visits.append(TargetVisit(reached=not np.isnan(when), time=float(when), longest_stay=float(best)))
    return visits


@dataclass(frozen=True)
class Coverage:
    """Coverage on a voxel grid: free, covered (>= 1 sphere), repeatedly covered (>= 2) volumes
    (m^3) and efficiency = (covered - repeatedly covered) / free."""

    free_volume: float
    covered_volume: float
    repeated_volume: float
    efficiency: float
    voxel_size: float


def coverage_efficiency(lower: np.ndarray, upper: np.ndarray, sensor_centres: np.ndarray, sensor_radius: float,
                        obstacles=(), voxel_size: float | None = None) -> Coverage:
    """Coverage efficiency of sensing spheres in a workspace box, on a voxel grid (Fig. 9).

    Parameters
    ----------
    lower, upper
        The workspace box corners, m (3,).
    sensor_centres
        Centres of the sensor footprints, m (k, 3): the R_s sphere at each target that was held
        (reached per eq. 4).
    sensor_radius
        R_s, m.
    obstacles
        Objects with ``contains(xy) -> bool`` and ``top`` (m), e.g.
        :class:`~flightops.flightlog.plan_geometry.ObstacleShape`: a voxel whose centre is inside
        one below its top is not free space and is never counted.
    voxel_size
        Edge of a voxel, m; default the largest of R_s / 8 and the edge that keeps the grid
        within about 2 million voxels.

    Notes
    -----
    The paper defines the efficiency as (covered - repeatedly covered) / total workspace without
    saying how volumes are measured. Here "covered" is the volume of free voxels (centres) inside
    at least one sphere and "repeatedly covered" those inside two or more, so the numerator is
    the volume seen exactly once; the denominator is the free volume (the workspace minus the
    obstacles, which no sensor can cover). Occlusion by obstacles is ignored.
    """
    lower, upper = np.asarray(lower, dtype=float), np.asarray(upper, dtype=float)
    extent = upper - lower
    if voxel_size is None:
        voxel_size = max(sensor_radius / 8.0 if sensor_radius > 0 else 0.0,
                         float(np.prod(extent) / 2.0e6) ** (1.0 / 3.0))
    counts = np.maximum(1, np.round(extent / voxel_size).astype(int))
    step = extent / counts
    axes = [lower[k] + (np.arange(counts[k]) + 0.5) * step[k] for k in range(3)]
    free = np.ones(tuple(counts), dtype=bool)
    gx, gy = np.meshgrid(axes[0], axes[1], indexing="ij")
    xy = np.stack([gx, gy], axis=-1)
    for obstacle in obstacles:
        column = obstacle.contains(xy)  # (nx, ny)
        below = axes[2] <= obstacle.top  # (nz,)
        free &= ~(column[:, :, None] & below[None, None, :])
    hits = np.zeros(tuple(counts), dtype=np.int16)
    r2 = sensor_radius ** 2
    for centre in np.asarray(sensor_centres, dtype=float).reshape(-1, 3):
        # Only the voxels of the sphere's bounding box: the grid stays small per sphere.
        lo = [max(0, int(np.floor((centre[k] - sensor_radius - lower[k]) / step[k]))) for k in range(3)]
        hi = [min(counts[k], int(np.ceil((centre[k] + sensor_radius - lower[k]) / step[k])) + 1) for k in range(3)]
        if any(h <= l for l, h in zip(lo, hi)):
            continue
        dx = (axes[0][lo[0]:hi[0]] - centre[0]) ** 2
        dy = (axes[1][lo[1]:hi[1]] - centre[1]) ** 2
        dz = (axes[2][lo[2]:hi[2]] - centre[2]) ** 2
        inside = dx[:, None, None] + dy[None, :, None] + dz[None, None, :] <= r2
        hits[lo[0]:hi[0], lo[1]:hi[1], lo[2]:hi[2]] += inside
    cell = float(np.prod(step))
    free_volume = float(free.sum()) * cell
    covered = float(((hits >= 1) & free).sum()) * cell
    repeated = float(((hits >= 2) & free).sum()) * cell
    efficiency = (covered - repeated) / free_volume if free_volume > 0 else 0.0
    return Coverage(free_volume=free_volume, covered_volume=covered, repeated_volume=repeated,
                    efficiency=efficiency, voxel_size=float(step.max()))


def delivery_delay(received: np.ndarray, stamp: np.ndarray, window: float = 10.0) -> tuple[np.ndarray, float]:
    """How late each state arrived, above the fastest delivery near it, and the vehicle clock's drift.

    ``received`` (s, the ground's clock) and ``stamp`` (s, the vehicle's) of each state: their
    difference is the clock offset plus the delivery delay. A one-way link cannot separate the
    two, so the delay is measured above the smallest difference within +-window/2 (the offset and
    the fastest delivery, which follows a drifting clock); the drift (ppm, the vehicle's clock
    slow when positive) is the slope of the per-second minima. Returns (delay s (N,), drift ppm).
    """
    received, stamp = np.asarray(received, dtype=float), np.asarray(stamp, dtype=float)
    d = received - stamp
    seconds = np.floor(received - received[0]).astype(np.int64)
    starts = np.flatnonzero(np.r_[True, np.diff(seconds) != 0])
    minima = np.minimum.reduceat(d, starts)
    centres = seconds[starts]
    half = int(np.ceil(window / 2))
    floor = np.array([minima[(centres >= c - half) & (centres <= c + half)].min() for c in centres])
    drift = float(np.polyfit(centres.astype(float), minima, 1)[0] * 1e6) if len(centres) >= 3 else float("nan")
    return d - floor[np.searchsorted(centres, seconds)], drift


def failsafes_fired(kind: np.ndarray) -> int:
    """How many events are failsafes (kind ``"failsafe"``)."""
    return int(np.sum(np.asarray(kind, dtype=object) == "failsafe"))
