"""Tracking figures the end-to-end tests compute from a flight log's arrays alone.

Independent of the executor's running figure and of ``flightops.review``: each is a few lines of
``np.interp`` on the log's state and setpoint channels. Two ways of pairing them are kept because
they answer different questions on a loaded machine:

* :func:`mission_rms_at_states` interpolates the setpoints at each received state's time, the
  pairing ``flightops review`` uses, so it checks the review's figure (and its MISSION window)
  to a tight tolerance whatever the machine did;
* :func:`mission_rms_at_setpoints` interpolates the states at each sent setpoint's time, the
  pairing of the executor's own running figure. After a stall (the loop starved for a few hundred
  ms, the states logged in a burst) the two pairings weight the stall differently: seen in one CI
  run, 0.052 m at the setpoints against 0.042 m at the states.
"""

from __future__ import annotations

import math

import numpy as np


def phase_interval(log, phase: str) -> tuple[float, float]:
    """[start, end) of the first ``phase`` in the log's mode series (s, the log's flight time)."""
    modes = list(log.mode.mode)
    k = modes.index(phase)
    end = log.mode.t[k + 1] if k + 1 < len(modes) else math.inf
    return float(log.mode.t[k]), float(end)


def _rms(error: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.sum(error ** 2, axis=1))))


def mission_rms_at_states(log) -> tuple[float, int]:
    """RMS (m) of |state - setpoint| over the MISSION phase at the received states, and how many."""
    t0, t1 = phase_interval(log, "MISSION")
    s, sp = log.state, log.setpoint
    inside = (s.t >= t0) & (s.t < t1) & (s.t >= sp.t[0]) & (s.t <= sp.t[-1])
    reference = np.column_stack([np.interp(s.t[inside], sp.t, sp.position[:, k]) for k in range(3)])
    return _rms(s.position[inside] - reference), int(inside.sum())


def mission_rms_at_setpoints(log) -> tuple[float, int]:
    """RMS (m) of |state - setpoint| over the MISSION phase at the sent setpoints, and how many."""
    t0, t1 = phase_interval(log, "MISSION")
    s, sp = log.state, log.setpoint
    inside = (sp.t >= t0) & (sp.t < t1) & (sp.t >= s.t[0]) & (sp.t <= s.t[-1])
    state = np.column_stack([np.interp(sp.t[inside], s.t, s.position[:, k]) for k in range(3)])
    return _rms(state - sp.position[inside]), int(inside.sum())


def mission_rms_of_truth(log, wall_times, positions) -> tuple[float, int]:
    """RMS (m) of |TRUE position - setpoint| over the MISSION phase at the sent setpoints, and how many.

    ``wall_times`` (s since the epoch, increasing) and ``positions`` (N, 3) are the physics' true
    positions as a test sampled them; the setpoints are placed on the same clock by their log times
    (the executor's wall-clock epoch plus its monotonic flight time). What the vehicle did, not what
    its estimate said: the figure to compare between two vehicles on the same physics.
    """
    t0, t1 = phase_interval(log, "MISSION")
    sp = log.setpoint
    wall = np.asarray(wall_times, dtype=float)
    at = sp.log_time_ns.astype(float) * 1e-9
    inside = (sp.t >= t0) & (sp.t < t1) & (at >= wall[0]) & (at <= wall[-1])
    truth = np.column_stack([np.interp(at[inside], wall, np.asarray(positions)[:, k]) for k in range(3)])
    return _rms(truth - sp.position[inside]), int(inside.sum())
