"""From a flight log to what the fits read: the airborne stretches flown by the ground loop, on one grid.

A fit needs the command the ground outer loop sent and the state the vehicle reported, side by
side. The log has both at their own times (states as they arrived, commands as they were sent);
:func:`flight_segments` puts them on one uniform grid at the command rate:

- the command (roll, pitch rad; collective thrust N) is **held** from one logged command to the
  next, as the link holds it on the vehicle (a command up to a quarter period after a grid time
  counts as sent at it: the grid is the commands' own nominal times);
- the state (velocity m/s world ENU; attitude as ZYX roll and pitch, rad, and the body z axis in the
  world) is **interpolated** linearly between the states that bracket each grid time (the
  quaternion component-wise, then normalised: at 100 Hz the error is far below the attitude noise).

The setpoint the loop tracked is held onto the grid like the commands. A grid time is used only
where the vehicle flies on the ground loop's commands: a command and a setpoint were sent within
2.5 command periods, the thrust command is positive, a state arrived within
``STATE_GAP_S``, and the vehicle is more than ``GROUND_CLEARANCE_M`` above the lowest height of the
log (the ground: below that, ground effect and contact are not eq. 3). Each unbroken run of such
times of at least ``MIN_SEGMENT_S`` is a :class:`Segment`.

Bad input is one :class:`~flightops.errors.InputError` naming the log: no state, no commands
(a flight flown by the vehicle's own controller, ``--control onboard``/``uploaded``, logs none), no
setpoints, or too little flight on the ground loop's commands.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from flightops.errors import InputError
from flightops.flightlog.reader import FlightLog
from flightops.vehicle.dynamics import euler_from_quaternion

#: m above the log's lowest height below which a sample is left out (ground effect, contact)
GROUND_CLEARANCE_M = 0.25
#: s: a grid time farther than this from the nearest state on either side is left out
STATE_GAP_S = 0.05
#: s: the shortest stretch a fit uses (its filter and its model's start need room)
MIN_SEGMENT_S = 3.0
#: s of usable flight a log must have
MIN_FLIGHT_S = 10.0


@dataclass(frozen=True)
class Segment:
    """One unbroken airborne stretch on a uniform grid (``log`` names the flight it comes from).

    t s (N,); dt s; roll_cmd, pitch_cmd rad (N,) and thrust_cmd N (N,): the held commands;
    roll, pitch rad (N,): the measured attitude (ZYX Euler angles, body FLU in world ENU);
    body_z (N, 3): the measured body z axis in the world; velocity m/s (N, 3) world ENU, as
    logged (the position source's latency included); reference_velocity m/s and
    reference_acceleration m/s^2 (N, 3): the setpoint the ground loop tracked, held like the
    commands (what the flight was asked to do, independent of its noise and gusts: the
    translational fit's instruments).
    """

    log: int
    t: np.ndarray
    dt: float
    roll_cmd: np.ndarray
    pitch_cmd: np.ndarray
    thrust_cmd: np.ndarray
    roll: np.ndarray
    pitch: np.ndarray
    body_z: np.ndarray
    velocity: np.ndarray
    reference_velocity: np.ndarray
    reference_acceleration: np.ndarray

    def __len__(self) -> int:
        return int(self.t.shape[0])

    @property
    def duration(self) -> float:
        return float(len(self) * self.dt)


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """(start, stop) index pairs of the runs of True in ``mask``."""
    padded = np.concatenate([[False], mask, [False]]).astype(np.int8)
    edges = np.flatnonzero(np.diff(padded))
    return list(zip(edges[0::2], edges[1::2]))


def _interpolate(at: np.ndarray, t: np.ndarray, values: np.ndarray) -> np.ndarray:
    return np.column_stack([np.interp(at, t, values[:, k]) for k in range(values.shape[1])])


def flight_segments(log: FlightLog, index: int = 0) -> list[Segment]:
    """The airborne stretches of ``log`` flown on the ground loop's commands (module docstring).

    index : the log's number among those fitted together (each log gets its own constant
        disturbance and attitude offset in the fits).

    Raises
    ------
    InputError
        The log has no state, no outer-loop commands, or less than ``MIN_FLIGHT_S`` s of usable
        flight (naming the log and what is missing).
    """
    state, command = log.state, log.command
    finite = np.isfinite(state.velocity).all(axis=1) & np.isfinite(state.quaternion_wxyz).all(axis=1) \
        & np.isfinite(state.position).all(axis=1) & np.isfinite(state.t)
    state = state.select(finite)
    if len(state) < 2:
        raise InputError(log.path, "state", "a flight log with the vehicle's state (position, velocity, attitude)",
                         f"{len(state)} states")
    usable = np.isfinite(command.t) & np.isfinite(command.thrust) & np.isfinite(command.roll) \
        & np.isfinite(command.pitch)
    command = command.select(usable)
    command = command.select(np.argsort(command.t, kind="stable"))
    if len(command) < 2:
        raise InputError(log.path, "command", "a flight flown by the ground outer loop (its attitude and thrust "
                         "commands logged: flightops fly --control nlhinf)", f"{len(command)} commands")
    setpoint = log.setpoint.select(np.isfinite(log.setpoint.t) & np.isfinite(log.setpoint.velocity).all(axis=1)
                                   & np.isfinite(log.setpoint.acceleration).all(axis=1))
    setpoint = setpoint.select(np.argsort(setpoint.t, kind="stable"))
    if len(setpoint) < 2:
        raise InputError(log.path, "setpoint", "the setpoints the ground loop tracked (logged beside its commands)",
                         f"{len(setpoint)} setpoints")
    order = np.argsort(state.t, kind="stable")
    ts = state.t[order]
    keep = np.concatenate([[True], np.diff(ts) > 0])  # repeated stamps: the first
    order, ts = order[keep], ts[keep]
    tc = command.t
    period = float(np.median(np.diff(tc)))
    if not period > 0:
        raise InputError(log.path, "command", "commands at increasing times", f"a median period of {period} s")
    grid = tc[0] + period * np.arange(int(np.floor((tc[-1] - tc[0]) / period + 0.5)) + 1)
    # the command in force at each grid time: the last one sent by then, a quarter period of timing
    # jitter (and rounding: the grid and the logged times differ in their last bits) counted as on
    # time; without the allowance most commands of a perfectly regular log land one whole period late
    k = np.clip(np.searchsorted(tc, grid + 0.25 * period, side="right") - 1, 0, len(tc) - 1)
    fresh_command = (grid - tc[k]) <= 2.5 * period
    thrust = command.thrust[k]
    # the state around each grid time: both neighbours within STATE_GAP_S
    after = np.clip(np.searchsorted(ts, grid, side="left"), 0, len(ts) - 1)
    before = np.clip(after - 1, 0, len(ts) - 1)
    gap_after = np.abs(ts[after] - grid)
    gap_before = np.abs(grid - ts[before])
    covered = (grid >= ts[0]) & (grid <= ts[-1]) & (np.minimum(gap_before, gap_after) <= STATE_GAP_S) \
        & (ts[after] - ts[before] <= 2 * STATE_GAP_S)
    position = _interpolate(grid, ts, state.position[order])
    ground = float(np.min(state.position[:, 2]))
    airborne = position[:, 2] > ground + GROUND_CLEARANCE_M
    mask = fresh_command & (thrust > 0) & covered & airborne
    quaternion = state.quaternion_wxyz[order].copy()
    # q and -q are one attitude: make the series continuous before interpolating between samples
    flips = np.concatenate([[False], np.sum(quaternion[1:] * quaternion[:-1], axis=1) < 0])
    quaternion[np.cumsum(flips) % 2 == 1] *= -1.0
    quaternion = _interpolate(grid, ts, quaternion)
    quaternion /= np.linalg.norm(quaternion, axis=1, keepdims=True)
    euler = euler_from_quaternion(quaternion)
    w, x, y, z = quaternion.T
    body_z = np.column_stack([2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)])
    velocity = _interpolate(grid, ts, state.velocity[order])
    ks = np.clip(np.searchsorted(setpoint.t, grid + 0.25 * period, side="right") - 1, 0, len(setpoint) - 1)
    fresh_setpoint = np.abs(grid - setpoint.t[ks]) <= 2.5 * period
    mask &= fresh_setpoint
    need = int(np.ceil(MIN_SEGMENT_S / period))
    segments = []
    for a, b in _runs(mask):
        if b - a < need:
            continue
        segments.append(Segment(log=index, t=grid[a:b], dt=period, roll_cmd=command.roll[k[a:b]],
                                pitch_cmd=command.pitch[k[a:b]], thrust_cmd=thrust[a:b], roll=euler[a:b, 0],
                                pitch=euler[a:b, 1], body_z=body_z[a:b], velocity=velocity[a:b],
                                reference_velocity=setpoint.velocity[ks[a:b]],
                                reference_acceleration=setpoint.acceleration[ks[a:b]]))
    flown = sum(s.duration for s in segments)
    if flown < MIN_FLIGHT_S:
        raise InputError(log.path, "state", f"at least {MIN_FLIGHT_S:.0f} s of flight on the ground loop's commands, "
                         f"more than {GROUND_CLEARANCE_M} m above the ground, in stretches of at least "
                         f"{MIN_SEGMENT_S:.0f} s", f"{flown:.1f} s")
    return segments
