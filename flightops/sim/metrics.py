"""Flight metrics of N vehicles, accumulated at the control rate while a batch flies.

The figures are those of :mod:`flightops.review.metrics` (the pure functions the review runs on a
logged flight), in a streaming form that costs a few array operations per control step for a
batch of hundreds; ``tests/test_sim_review_metrics.py`` pins each against the review of the same
flight logged by :func:`~flightops.sim.recording.write_sim_log`. With T control steps of dt:

- ISE per axis (m^2·s): ``sum e_k^2 dt`` over the T samples, true position against the setpoint:
  each sample's error held for its control step (the zero-order hold the loop flies), so that
  ``flight_time = T dt`` and ``rms_error = sqrt(ISE / flight_time)``. Differs on purpose from
  :func:`~flightops.review.metrics.ise`, the trapezoid over the sample times (a real log's samples
  are irregular), by exactly ``(e_0^2 + e_T-1^2) dt / 2``.
- IADU (eq. of Section V: ``int |du/dt| dt``, the total variation ``sum |u_k - u_k-1|``): of the
  commanded force vector per axis (N), which is the NLH∞ control u of eq. 25-29 and what the
  Monte Carlo studies report (Fig. 7), and of the commanded roll, pitch (rad) and thrust (N)
  separately. The per-channel ones are :func:`~flightops.review.metrics.iadu` of the logged
  commands; the force is not in a flight log (the command channel carries thrust and attitude,
  what the vehicle is sent), so the review cannot have the force's.
- RMS and largest tracking error (3-D, m), as the review's; peak true tilt
  (:func:`flightops.vehicle.dynamics.tilt_angle`, which :func:`~flightops.review.metrics.tilt`
  applies to normalised logged quaternions) and peak commanded |roll|, |pitch| (rad).
- Collisions with the true obstacles (first time, number of control steps in contact): the
  review has no true obstacles.
- Targets reached by eq. 4: within ``d_arv`` of a target for at least ``dwell`` seconds without
  leaving (a target index ``k`` of the setpoint table, its position where the table first holds
  it), measured from sample to sample: the stay runs from the first sample inside to the current
  one. :func:`~flightops.review.metrics.target_visits` interpolates the crossings of the
  ``d_arv`` sphere between samples instead (it needs the next sample after the exit, so it cannot
  stream), so its stay is never shorter: a target this accumulator counts, the review counts too;
  the review may count one whose sampled stay falls short of ``dwell`` by less than a step.
  :func:`~flightops.sim.multi.fly_tables` uses the review's definition after the flight.
- Flight time ``T dt`` (the review's ``duration_s`` is ``(T - 1) dt``, first to last sample) and
  travelled distance, the sum of the true position's steps: the review's
  :func:`~flightops.review.metrics.path_length` without sample times (with them, as the review
  calls it, it first smooths the positions, which a noisy estimate needs and a true state does not).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace

import numpy as np

from flightops.setpoints import SetpointTable
from flightops.vehicle.fast_step import _inline, _jit


def target_positions(table: SetpointTable) -> tuple[np.ndarray, np.ndarray]:
    """(target indices (K,), their positions (K, 3)) as the setpoint table holds them."""
    ids = np.unique(table.target[table.target >= 0])
    positions = np.array([table.position[np.flatnonzero(table.target == k)[0]] for k in ids]).reshape(-1, 3)
    return ids.astype(int), positions


#: :class:`SimMetrics` fields that are not per vehicle
_SHARED = ("collisions_checked", "target_ids", "flight_time")


@dataclass(frozen=True)
class SimMetrics:
    """Per-vehicle metrics, arrays with a leading vehicle axis (N, ...)."""

    ise: np.ndarray  # (N, 3) m^2 s
    iadu_force: np.ndarray  # (N, 3) N
    iadu_roll: np.ndarray  # (N,) rad
    iadu_pitch: np.ndarray  # (N,) rad
    iadu_thrust: np.ndarray  # (N,) N
    rms_error: np.ndarray  # (N,) m
    max_error: np.ndarray  # (N,) m
    peak_tilt: np.ndarray  # (N,) rad (true)
    peak_roll_command: np.ndarray  # (N,) rad
    peak_pitch_command: np.ndarray  # (N,) rad
    peak_roll: np.ndarray  # (N,) rad, the true roll flown (Euler ZYX, as the commands are)
    peak_pitch: np.ndarray  # (N,) rad, the true pitch flown
    collided: np.ndarray  # (N,) bool
    first_collision: np.ndarray  # (N,) s, nan if none
    collision_steps: np.ndarray  # (N,) int
    collisions_checked: bool
    target_ids: np.ndarray  # (K,)
    targets_reached: np.ndarray  # (N, K) bool
    flight_time: float  # s
    distance: np.ndarray  # (N,) m
    crashed: np.ndarray  # (N,) bool
    crash_reason: np.ndarray  # (N,) int (CrashReason)

    def vehicle(self, i: int) -> SimMetrics:
        """Vehicle ``i``'s figures alone: every per-vehicle array cut to its row ``i`` (copies)."""
        return replace(self, **{f.name: np.array(getattr(self, f.name)[i:i + 1], copy=True) for f in fields(self)
                                if f.name not in _SHARED})

    def summary(self, vehicle: int = 0) -> dict:
        """The figures of one vehicle as plain numbers (for the CLI and --json)."""
        i = vehicle
        k = len(self.target_ids)
        return {
            "ise": {"x": float(self.ise[i, 0]), "y": float(self.ise[i, 1]), "z": float(self.ise[i, 2])},
            "iadu": {"force_x": float(self.iadu_force[i, 0]), "force_y": float(self.iadu_force[i, 1]),
                     "force_z": float(self.iadu_force[i, 2]), "total_force": float(self.iadu_force[i].sum()),
                     "roll": float(self.iadu_roll[i]), "pitch": float(self.iadu_pitch[i]),
                     "thrust": float(self.iadu_thrust[i])},
            "rms_error": float(self.rms_error[i]),
            "max_error": float(self.max_error[i]),
            "peak_tilt_deg": float(np.degrees(self.peak_tilt[i])),
            "peak_roll_command_deg": float(np.degrees(self.peak_roll_command[i])),
            "peak_pitch_command_deg": float(np.degrees(self.peak_pitch_command[i])),
            "peak_roll_deg": float(np.degrees(self.peak_roll[i])),
            "peak_pitch_deg": float(np.degrees(self.peak_pitch[i])),
            "collisions_checked": self.collisions_checked,
            "collided": bool(self.collided[i]),
            "first_collision": None if np.isnan(self.first_collision[i]) else float(self.first_collision[i]),
            "targets": {"total": k, "reached": int(self.targets_reached[i].sum()) if k else 0},
            "flight_time": float(self.flight_time),
            "distance": float(self.distance[i]),
            "crashed": bool(self.crashed[i]),
            "crash_reason": int(self.crash_reason[i]),
        }


class MetricsAccumulator:
    """Accumulates :class:`SimMetrics` for N vehicles, one control step at a time."""

    def __init__(self, n: int, dt: float, target_ids: np.ndarray, targets: np.ndarray, arrival_distance: float,
                 dwell: float, collisions_checked: bool):
        self.n, self.dt = n, dt
        self.sq = np.zeros((n, 3))
        self.iadu_force = np.zeros((n, 3))
        self.iadu_rpt = np.zeros((n, 3))
        self.max_error = np.zeros(n)
        self.peak_tilt = np.zeros(n)
        self.peak_roll = np.zeros(n)
        self.peak_pitch = np.zeros(n)
        self.peak_true_roll = np.zeros(n)
        self.peak_true_pitch = np.zeros(n)
        self.collided = np.zeros(n, dtype=bool)
        self.first_collision = np.full(n, np.nan)
        self.collision_steps = np.zeros(n, dtype=int)
        self.collisions_checked = collisions_checked
        self.target_ids = target_ids
        self.targets = targets
        self.arrival_distance = arrival_distance
        self.dwell = dwell
        self.enter = np.full((n, len(target_ids)), np.nan)
        self.reached = np.zeros((n, len(target_ids)), dtype=bool)
        self.distance = np.zeros(n)
        self.previous_force = None
        self.previous_rpt = None
        self.previous_position = None
        self.steps = 0

    def add(self, t: float, position: np.ndarray, setpoint: np.ndarray, tilt: np.ndarray, force: np.ndarray,
            roll: np.ndarray, pitch: np.ndarray, thrust: np.ndarray, collided: np.ndarray | None,
            true_roll: np.ndarray | None = None, true_pitch: np.ndarray | None = None) -> None:
        """One control step: true positions and tilt, the setpoints, the commanded force, roll, pitch and
        thrust, who collided; ``true_roll`` / ``true_pitch`` (rad) the attitude flown (Fig. 13 on the
        vehicle, beside the commands the controller's envelope clips)."""
        err = position - setpoint
        self.sq += err * err * self.dt
        norm = np.sqrt((err * err).sum(axis=1))
        np.maximum(self.max_error, norm, out=self.max_error)
        np.maximum(self.peak_tilt, tilt, out=self.peak_tilt)
        np.maximum(self.peak_roll, np.abs(roll), out=self.peak_roll)
        np.maximum(self.peak_pitch, np.abs(pitch), out=self.peak_pitch)
        if true_roll is not None:
            np.maximum(self.peak_true_roll, np.abs(true_roll), out=self.peak_true_roll)
            np.maximum(self.peak_true_pitch, np.abs(true_pitch), out=self.peak_true_pitch)
        rpt = np.column_stack([roll, pitch, thrust])
        if self.previous_force is not None:
            self.iadu_force += np.abs(force - self.previous_force)
            self.iadu_rpt += np.abs(rpt - self.previous_rpt)
            step = position - self.previous_position
            self.distance += np.sqrt((step * step).sum(axis=1))
        self.previous_force, self.previous_rpt, self.previous_position = force.copy(), rpt, position.copy()
        if collided is not None and collided.any():
            new = collided & ~self.collided
            self.first_collision[new] = t
            self.collided |= collided
            self.collision_steps += collided
        if len(self.target_ids):
            d = np.sqrt(((position[:, None, :] - self.targets[None, :, :]) ** 2).sum(axis=2))
            inside = d <= self.arrival_distance
            self.enter = np.where(inside, np.where(np.isnan(self.enter), t, self.enter), np.nan)
            self.reached |= inside & (t - self.enter >= self.dwell - 1e-9)
        self.steps += 1

    def compiled_arguments(self) -> tuple:
        """The arrays and figures :func:`accumulate_block` takes, from ``dt`` to ``previous_position``, in its order."""
        if self.previous_force is None:
            self.previous_force, self.previous_rpt = np.zeros((self.n, 3)), np.zeros((self.n, 3))
            self.previous_position = np.zeros((self.n, 3))
            started = False
        else:
            started = True
        self.enter = np.ascontiguousarray(self.enter, dtype=float)
        return (self.dt, self.sq, self.iadu_force, self.iadu_rpt, self.max_error, self.peak_tilt, self.peak_roll,
                self.peak_pitch, self.peak_true_roll, self.peak_true_pitch, self.collided, self.first_collision,
                self.collision_steps, np.ascontiguousarray(self.targets, dtype=float).reshape(-1, 3), self.enter,
                self.reached, float(self.arrival_distance), float(self.dwell) - 1e-9, self.distance, started,
                self.previous_force, self.previous_rpt, self.previous_position)

    def result(self, crashed: np.ndarray, crash_reason: np.ndarray) -> SimMetrics:
        duration = self.steps * self.dt
        return SimMetrics(ise=self.sq, iadu_force=self.iadu_force, iadu_roll=self.iadu_rpt[:, 0],
                          iadu_pitch=self.iadu_rpt[:, 1], iadu_thrust=self.iadu_rpt[:, 2],
                          rms_error=np.sqrt(self.sq.sum(axis=1) / max(duration, 1e-12)), max_error=self.max_error,
                          peak_tilt=self.peak_tilt, peak_roll_command=self.peak_roll, peak_pitch_command=self.peak_pitch,
                          peak_roll=self.peak_true_roll, peak_pitch=self.peak_true_pitch,
                          collided=self.collided, first_collision=self.first_collision,
                          collision_steps=self.collision_steps, collisions_checked=self.collisions_checked,
                          target_ids=self.target_ids, targets_reached=self.reached, flight_time=duration,
                          distance=self.distance, crashed=crashed.copy(), crash_reason=crash_reason.copy())


@_inline
def _maximum(a, b):
    """``np.maximum`` of two floats (a NaN wins)."""
    if a != a:
        return a
    if b != b:
        return b
    return a if a >= b else b


@_jit
def accumulate_block(first, end, t, x, setpoint, force, roll, pitch, thrust, hit, checked, dt, sq, iadu_force, iadu_rpt,
                     max_error, peak_tilt, peak_roll, peak_pitch, peak_true_roll, peak_true_pitch, collided,
                     first_collision, collision_steps, targets, enter, reached, arrival, dwell_less, distance, started,
                     previous_force, previous_rpt, previous_position):
    """:meth:`MetricsAccumulator.add` for the vehicles first..end-1 at time ``t`` s, compiled: their true
    states ``x`` (N, 17), the setpoints (N, 3), the commanded force (N, 3), roll, pitch, thrust (N,) and
    who touched an obstacle ``hit`` (N,) (``checked``: collisions were looked for). The same operations,
    so the same numbers, but for the tilt, roll and pitch flown (their arc cosine, arc tangent and arc
    sine are the C library's here, numpy's own in ``add``: they may differ in the last bit).
    ``dwell_less`` is the dwell less 1e-9 s; ``started``: ``previous_*`` hold the last step's values."""
    for i in range(first, end):
        e0 = x[i, 0] - setpoint[i, 0]
        e1 = x[i, 1] - setpoint[i, 1]
        e2 = x[i, 2] - setpoint[i, 2]
        sq[i, 0] = sq[i, 0] + e0 * e0 * dt
        sq[i, 1] = sq[i, 1] + e1 * e1 * dt
        sq[i, 2] = sq[i, 2] + e2 * e2 * dt
        max_error[i] = _maximum(max_error[i], math.sqrt(e0 * e0 + e1 * e1 + e2 * e2))
        qw, qx, qy, qz = x[i, 6], x[i, 7], x[i, 8], x[i, 9]
        peak_tilt[i] = _maximum(peak_tilt[i], math.acos(min(max(1 - 2 * (qx * qx + qy * qy), -1.0), 1.0)))
        peak_roll[i] = _maximum(peak_roll[i], abs(roll[i]))
        peak_pitch[i] = _maximum(peak_pitch[i], abs(pitch[i]))
        true_roll = math.atan2(2 * (qw * qx + qy * qz), 1 - 2 * (qx * qx + qy * qy))
        true_pitch = math.asin(min(max(2 * (qw * qy - qz * qx), -1.0), 1.0))
        peak_true_roll[i] = _maximum(peak_true_roll[i], abs(true_roll))
        peak_true_pitch[i] = _maximum(peak_true_pitch[i], abs(true_pitch))
        rpt0, rpt1, rpt2 = roll[i], pitch[i], thrust[i]
        if started:
            for a in range(3):
                iadu_force[i, a] = iadu_force[i, a] + abs(force[i, a] - previous_force[i, a])
            iadu_rpt[i, 0] = iadu_rpt[i, 0] + abs(rpt0 - previous_rpt[i, 0])
            iadu_rpt[i, 1] = iadu_rpt[i, 1] + abs(rpt1 - previous_rpt[i, 1])
            iadu_rpt[i, 2] = iadu_rpt[i, 2] + abs(rpt2 - previous_rpt[i, 2])
            s0 = x[i, 0] - previous_position[i, 0]
            s1 = x[i, 1] - previous_position[i, 1]
            s2 = x[i, 2] - previous_position[i, 2]
            distance[i] = distance[i] + math.sqrt(s0 * s0 + s1 * s1 + s2 * s2)
        for a in range(3):
            previous_force[i, a] = force[i, a]
            previous_position[i, a] = x[i, a]
        previous_rpt[i, 0], previous_rpt[i, 1], previous_rpt[i, 2] = rpt0, rpt1, rpt2
        if checked and hit[i]:
            if not collided[i]:
                first_collision[i] = t
            collided[i] = True
            collision_steps[i] += 1
        for j in range(targets.shape[0]):
            d0 = x[i, 0] - targets[j, 0]
            d1 = x[i, 1] - targets[j, 1]
            d2 = x[i, 2] - targets[j, 2]
            inside = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2) <= arrival
            if inside:
                if enter[i, j] != enter[i, j]:
                    enter[i, j] = t
                if t - enter[i, j] >= dwell_less:
                    reached[i, j] = True
            else:
                enter[i, j] = math.nan
