"""A flight as arrays, one frozen dataclass per channel: what :func:`write_flight` takes and
:func:`read_log` returns.

Every series has ``t`` (mission time on the vehicle's clock, s, shape (N,)) and ``log_time_ns``
(Unix time in ns when the message was logged, int64, shape (N,)). Frames and units: world ENU,
body FLU, SI, radians.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np


def _as(values, dtype, shape_tail: tuple[int, ...], name: str, n: int | None) -> np.ndarray:
    array = np.asarray(values, dtype=dtype)
    if dtype is not object and array.ndim == 0:
        raise ValueError(f"{name}: expected an array, got a scalar")
    if array.shape[1:] != shape_tail:
        raise ValueError(f"{name}: expected shape (N, {', '.join(map(str, shape_tail))}), got {array.shape}"
                         if shape_tail else f"{name}: expected shape (N,), got {array.shape}")
    if n is not None and array.shape[0] != n:
        raise ValueError(f"{name}: expected {n} rows, got {array.shape[0]}")
    return array


class _Series:
    """Shared behaviour: length, slicing by a boolean mask, default log times."""

    _shapes: dict = {}

    def __len__(self) -> int:
        return int(self.t.shape[0])

    def select(self, mask: np.ndarray):
        """The rows where ``mask`` (bool, shape (N,)) is true."""
        return type(self)(**{f.name: (None if getattr(self, f.name) is None else getattr(self, f.name)[mask])
                             for f in fields(self)})

    def _check(self) -> None:
        n = len(self.t)
        for f in fields(self):
            dtype, tail = self._shapes[f.name]
            value = getattr(self, f.name)
            if f.name == "log_time_ns" and value is None:
                continue  # filled in by the writer from its start time
            object.__setattr__(self, f.name, _as(value, dtype, tail, f.name, n))


def interpolate_columns(at: np.ndarray, t: np.ndarray, values: np.ndarray) -> np.ndarray:
    """``values`` sampled at times ``t`` (increasing), linearly interpolated at ``at`` (held at the ends),
    each column of an (N, k) array on its own; a 1-D array stays 1-D."""
    values = np.asarray(values, dtype=float)
    if values.ndim == 1:
        return np.interp(at, t, values)
    return np.column_stack([np.interp(at, t, values[:, k]) for k in range(values.shape[1])])


def default_log_times(t: np.ndarray, start_time_ns: int) -> np.ndarray:
    """Log times for a flight whose mission time 0 is at Unix time ``start_time_ns``."""
    return start_time_ns + np.round(np.asarray(t, dtype=float) * 1e9).astype(np.int64)


@dataclass(frozen=True)
class StateSeries(_Series):
    """Vehicle state. position m (N,3), velocity m/s (N,3), quaternion_wxyz body->world (N,4),
    body_rates rad/s FLU (N,3), battery_v V (N,), thrust N (N,) (NaN where not reported),
    vehicle_stamp s (N,): the vehicle's own timestamp of each state (NaN where the link has none)."""

    t: np.ndarray
    position: np.ndarray
    velocity: np.ndarray
    quaternion_wxyz: np.ndarray
    body_rates: np.ndarray
    battery_v: np.ndarray
    thrust: np.ndarray | None = None
    log_time_ns: np.ndarray | None = None
    vehicle_stamp: np.ndarray | None = None

    _shapes = {"t": (float, ()), "position": (float, (3,)), "velocity": (float, (3,)),
               "quaternion_wxyz": (float, (4,)), "body_rates": (float, (3,)), "battery_v": (float, ()),
               "thrust": (float, ()), "log_time_ns": (np.int64, ()), "vehicle_stamp": (float, ())}

    def __post_init__(self):
        for name in ("thrust", "vehicle_stamp"):
            if getattr(self, name) is None:
                object.__setattr__(self, name, np.full(len(np.asarray(self.t)), np.nan))
        self._check()


@dataclass(frozen=True)
class SetpointSeries(_Series):
    """Setpoints sent: position m (N,3), velocity m/s (N,3), acceleration m/s^2 (N,3), yaw rad (N,),
    target int (N,) (-1 while travelling). ``t`` is the setpoint row's time."""

    t: np.ndarray
    position: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray
    yaw: np.ndarray
    target: np.ndarray
    log_time_ns: np.ndarray | None = None

    _shapes = {"t": (float, ()), "position": (float, (3,)), "velocity": (float, (3,)),
               "acceleration": (float, (3,)), "yaw": (float, ()), "target": (np.int64, ()),
               "log_time_ns": (np.int64, ())}

    def __post_init__(self):
        self._check()


@dataclass(frozen=True)
class CommandSeries(_Series):
    """Outer-loop commands: thrust N (N,), roll, pitch, yaw rad (N,), yaw_rate rad/s (N,),
    error (N,9) = [position error m, velocity error m/s, integral of position error m s],
    estimate (N,9) the estimator's state."""

    t: np.ndarray
    thrust: np.ndarray
    roll: np.ndarray
    pitch: np.ndarray
    yaw: np.ndarray
    yaw_rate: np.ndarray
    error: np.ndarray
    estimate: np.ndarray
    log_time_ns: np.ndarray | None = None

    _shapes = {"t": (float, ()), "thrust": (float, ()), "roll": (float, ()), "pitch": (float, ()),
               "yaw": (float, ()), "yaw_rate": (float, ()), "error": (float, (9,)), "estimate": (float, (9,)),
               "log_time_ns": (np.int64, ())}

    def __post_init__(self):
        self._check()


@dataclass(frozen=True)
class LinkSeries(_Series):
    """Link statistics: rate_hz (N,), latency_s s (N,), loss fraction 0..1 (N,), clock_offset_s s
    (N,): the ground's flight clock (``t``) minus the vehicle's (NaN where unknown)."""

    t: np.ndarray
    rate_hz: np.ndarray
    latency_s: np.ndarray
    loss: np.ndarray
    log_time_ns: np.ndarray | None = None
    clock_offset_s: np.ndarray | None = None

    _shapes = {"t": (float, ()), "rate_hz": (float, ()), "latency_s": (float, ()), "loss": (float, ()),
               "log_time_ns": (np.int64, ()), "clock_offset_s": (float, ())}

    def __post_init__(self):
        if self.clock_offset_s is None:
            object.__setattr__(self, "clock_offset_s", np.full(len(np.asarray(self.t)), np.nan))
        self._check()


@dataclass(frozen=True)
class ModeSeries(_Series):
    """Flight-mode changes: mode names (N,), each valid from its ``t`` to the next."""

    t: np.ndarray
    mode: np.ndarray
    log_time_ns: np.ndarray | None = None

    _shapes = {"t": (float, ()), "mode": (object, ()), "log_time_ns": (np.int64, ())}

    def __post_init__(self):
        self._check()


#: foxglove.Log levels, by name (the numbers are foxglove.Log.Level's).
LEVELS = {"unknown": 0, "debug": 1, "info": 2, "warning": 3, "error": 4, "fatal": 5}
LEVEL_NAMES = {v: k for k, v in LEVELS.items()}


def level_number(level: int | str) -> int:
    """A foxglove.Log level from its name (``"warning"``) or number (3)."""
    if isinstance(level, str):
        if level.lower() not in LEVELS:
            raise ValueError(f"level: expected one of {', '.join(LEVELS)}, got {level!r}")
        return LEVELS[level.lower()]
    return int(level)


@dataclass(frozen=True)
class EventSeries(_Series):
    """Events (mode changes, failsafes, warnings): level (N,) foxglove.Log level numbers,
    kind (N,) a short category (``"failsafe"``, ``"mode"``, ``"warning"``), text (N,)."""

    t: np.ndarray
    level: np.ndarray
    kind: np.ndarray
    text: np.ndarray
    log_time_ns: np.ndarray | None = None

    _shapes = {"t": (float, ()), "level": (np.int64, ()), "kind": (object, ()), "text": (object, ()),
               "log_time_ns": (np.int64, ())}

    def __post_init__(self):
        self._check()


def empty(series_type):
    """A series of ``series_type`` with no rows."""
    values = {}
    for f in fields(series_type):
        dtype, tail = series_type._shapes[f.name]
        values[f.name] = np.zeros((0,) + tail, dtype=dtype)
    return series_type(**values)
