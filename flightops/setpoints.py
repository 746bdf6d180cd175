"""The setpoint file: a time-parameterised trajectory sampled at a constant rate.

This is the contract between the planner and everything that flies: the executor, the simulator
and the exports read it, nothing else. A file looks like::

    # format: flightops-setpoints/1
    # frame: ENU
    # rate_hz: 100
    # mission: paper_sil
    # vehicle: paper
    # workspace_center: 0 0 2.75
    # workspace_half_extents: 5 5 2.25
    # max_speed: 2
    # max_acceleration: 2
    # max_tilt_deg: 25
    # arrival_distance: 0.3
    # home_geo: 47.397742 8.545594 488
    t,x,y,z,vx,vy,vz,ax,ay,az,yaw,target
    0.000000,-4.000000,-4.000000,1.000000,0.000000,...,-1

SI units throughout (m, m/s, m/s^2, rad), world ENU. ``target`` is the index of the target point
being held for data acquisition at that sample, or -1 while travelling. ``max_tilt_deg`` (optional,
(0, 80]) is the mission's tilt limit: the executor's ground outer loop never commands more (files
without it get the profile default, 25°). ``arrival_distance`` (optional, m) is the
mission's d_arv (eq. 4): the NLH∞ design of every flight of the file, flown or simulated, tolerates a
third of it (:mod:`flightops.control.mission_design`; files without it: 0.3 m, the paper's). ``home_geo`` (optional: latitude, longitude deg, altitude m
AMSL) is where the frame's origin lies on Earth, so a vehicle that knows where its own local frame
starts (a PX4's GPS_GLOBAL_ORIGIN) can fly the plan where it was planned. More metadata lines and more trailing columns may follow;
a reader keeps the metadata it does not know in ``extra``.

:func:`read_setpoints` validates a file (format version, constant step, finite values, inside the
workspace, within the vehicle limits) and names the line of the first problem.
"""

from __future__ import annotations

import io
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from flightops.angles import wrap_angle
from flightops.atomic import write_atomic
from flightops.errors import InputError

FORMAT = "flightops-setpoints/1"
#: the mission manifest that lists a split mission's sortie setpoint files (written by the planner,
#: read by ``flightops fly``: :mod:`flightops.fly.sorties`)
MANIFEST_FORMAT = "flightops-mission-manifest/1"
COLUMNS = ("t", "x", "y", "z", "vx", "vy", "vz", "ax", "ay", "az", "yaw")
TARGET_COLUMN = "target"
#: Tolerance on the limits: values are printed with 6 decimals and the planner's own sampling.
LIMIT_TOLERANCE = 1e-3


@dataclass(frozen=True)
class SetpointMeta:
    """The metadata block of a setpoint file."""

    mission: str
    vehicle: str
    rate_hz: float
    frame: str = "ENU"
    workspace_center: tuple[float, float, float] | None = None
    workspace_half_extents: tuple[float, float, float] | None = None
    max_speed: float | None = None  # m/s
    max_acceleration: float | None = None  # m/s^2
    max_tilt_deg: float | None = None  # the mission's tilt limit (deg), the ceiling of the ground outer loop
    arrival_distance: float | None = None  # m: the mission's d_arv (eq. 4), an input of the NLH∞ design
    home_geo: tuple[float, float, float] | None = None  # the frame's origin: latitude, longitude deg, altitude m AMSL
    extra: dict[str, str] = field(default_factory=dict)


@dataclass(frozen=True)
class Setpoint:
    """One desired state. position m (3,), velocity m/s (3,), acceleration m/s^2 (3,), yaw rad."""

    t: float
    position: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray
    yaw: float
    target: int


@dataclass(frozen=True)
class SetpointTable:
    """A whole setpoint file in arrays.

    t: s, shape (N,); position m, velocity m/s, acceleration m/s^2: shape (N, 3); yaw rad (N,);
    target: int (N,), -1 while travelling.
    """

    t: np.ndarray
    position: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray
    yaw: np.ndarray
    target: np.ndarray
    meta: SetpointMeta

    def __len__(self) -> int:
        return int(self.t.shape[0])

    @property
    def duration(self) -> float:
        return float(self.t[-1]) if len(self) else 0.0

    @property
    def dt(self) -> float:
        return 1.0 / self.meta.rate_hz

    def index_at(self, t: float) -> int:
        """Index of the last sample at or before mission time ``t`` (clamped to the table)."""
        k = int(math.floor(t * self.meta.rate_hz + 1e-9))
        return min(max(k, 0), len(self) - 1)

    def at(self, t: float) -> Setpoint:
        """The desired state at mission time ``t`` (s), linearly interpolated between samples.

        Before the start it is the first sample; after the end it is the last position held at
        rest (zero velocity and acceleration), so a controller can hold it.
        """
        if t >= self.t[-1]:
            return Setpoint(float(t), self.position[-1].copy(), np.zeros(3), np.zeros(3), float(self.yaw[-1]),
                            int(self.target[-1]))
        if t <= 0.0:
            k, w = 0, 0.0
        else:
            s = t * self.meta.rate_hz
            k = min(int(math.floor(s)), len(self) - 2)
            w = s - k
        a, b = k, k + 1

        def mix(v: np.ndarray) -> np.ndarray:
            return v[a] + w * (v[b] - v[a])

        return Setpoint(float(t), mix(self.position), mix(self.velocity), mix(self.acceleration),
                        float(self.yaw[a] + w * wrap_angle(self.yaw[b] - self.yaw[a])), int(self.target[a]))

    def truncated(self, duration: float) -> "SetpointTable":
        """The first ``duration`` seconds (for short test flights)."""
        n = min(len(self), int(math.floor(duration * self.meta.rate_hz)) + 1)
        return SetpointTable(self.t[:n], self.position[:n], self.velocity[:n], self.acceleration[:n], self.yaw[:n],
                             self.target[:n], self.meta)


# --------------------------------------------------------------------------------------------
# Writing



def _vec(values) -> str:
    return " ".join(f"{float(v):g}" for v in values)


def format_setpoints(table: SetpointTable) -> str:
    """The file text for ``table``: deterministic, so the same plan gives byte-identical files."""
    meta = table.meta
    out = io.StringIO()
    out.write(f"# format: {FORMAT}\n")
    out.write(f"# frame: {meta.frame}\n")
    out.write(f"# rate_hz: {meta.rate_hz:g}\n")
    out.write(f"# mission: {meta.mission}\n")
    out.write(f"# vehicle: {meta.vehicle}\n")
    if meta.workspace_center is not None:
        out.write(f"# workspace_center: {_vec(meta.workspace_center)}\n")
    if meta.workspace_half_extents is not None:
        out.write(f"# workspace_half_extents: {_vec(meta.workspace_half_extents)}\n")
    if meta.max_speed is not None:
        out.write(f"# max_speed: {meta.max_speed:g}\n")
    if meta.max_acceleration is not None:
        out.write(f"# max_acceleration: {meta.max_acceleration:g}\n")
    if meta.max_tilt_deg is not None:
        out.write(f"# max_tilt_deg: {meta.max_tilt_deg:g}\n")
    if meta.arrival_distance is not None:
        out.write(f"# arrival_distance: {meta.arrival_distance:g}\n")
    if meta.home_geo is not None:
        latitude, longitude, altitude = meta.home_geo
        out.write(f"# home_geo: {latitude:.9f} {longitude:.9f} {altitude:.3f}\n")
    for key, value in meta.extra.items():
        out.write(f"# {key}: {value}\n")
    out.write(",".join(COLUMNS + (TARGET_COLUMN,)) + "\n")
    rows = np.column_stack([table.t, table.position, table.velocity, table.acceleration, table.yaw])
    # One %-format per row (the C formatter; 5-10x faster than formatting value by value). A
    # value that rounds to zero from below prints "-0.000000"; it is written "0.000000" (the
    # text "-0.000000" cannot occur inside another field: every field has exactly six decimals).
    row_format = ",".join(["%.6f"] * rows.shape[1]) + ",%d"
    targets = np.asarray(table.target, dtype=np.int64).tolist()
    body = "\n".join(row_format % (*row, target) for row, target in zip(rows.tolist(), targets))
    out.write(body.replace("-0.000000", "0.000000"))
    if body:
        out.write("\n")
    return out.getvalue()


def write_setpoints(path: str | Path, table: SetpointTable) -> Path:
    """Write ``table`` to ``path`` atomically."""
    return write_atomic(path, format_setpoints(table))


# --------------------------------------------------------------------------------------------
# Reading and validation


def read_setpoints(path: str | Path, *, workspace_margin: float = 0.0, max_speed: float | None = None,
                   max_acceleration: float | None = None) -> SetpointTable:
    """Load and validate a setpoint file.

    The checks: the format line, the metadata the format requires, the header, one finite number
    per column on every row, time from 0 at the constant step 1/rate_hz, every position inside
    the workspace box (from the file's metadata, grown by ``workspace_margin`` m), every speed and
    acceleration within the limits (``max_speed``/``max_acceleration`` if given, else the file's).

    Raises
    ------
    InputError
        Naming the file and the line of the first problem.
    """
    source = str(path)
    try:
        raw = Path(path).read_bytes()
    except FileNotFoundError:
        raise InputError(source, "", "an existing setpoint file", "no such file") from None
    except IsADirectoryError:
        raise InputError(source, "", "a setpoint file", "a directory") from None
    except OSError as exc:
        raise InputError(source, "", "a readable setpoint file", exc.strerror) from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        raise InputError(source, "", "a UTF-8 text setpoint file", "undecodable bytes") from None
    return parse_setpoints(text, source, workspace_margin=workspace_margin, max_speed=max_speed,
                           max_acceleration=max_acceleration)


def parse_setpoints(text: str, source: str = "<setpoints>", *, workspace_margin: float = 0.0,
                    max_speed: float | None = None, max_acceleration: float | None = None) -> SetpointTable:
    """Validate setpoint file ``text`` (see :func:`read_setpoints`)."""
    lines = text.splitlines()
    if not lines or lines[0].strip() != f"# format: {FORMAT}":
        got = lines[0][:40] if lines else "an empty file"
        raise InputError(source, "line 1", f"'# format: {FORMAT}'", got)
    meta_values: dict[str, tuple[str, int]] = {}
    index = 1
    while index < len(lines) and lines[index].startswith("#"):
        body = lines[index][1:].strip()
        if ":" not in body:
            raise InputError(source, f"line {index + 1}", "a metadata line '# key: value'", lines[index])
        key, value = body.split(":", 1)
        meta_values[key.strip()] = (value.strip(), index + 1)
        index += 1
    meta = _parse_meta(meta_values, source)
    if index >= len(lines):
        raise InputError(source, f"line {index + 1}", "a header row beginning 't,x,y,z,vx,vy,vz,ax,ay,az,yaw'",
                         "end of file")
    header = [h.strip() for h in lines[index].split(",")]
    if tuple(header[: len(COLUMNS)]) != COLUMNS:
        raise InputError(source, f"line {index + 1}", "a header row beginning 't,x,y,z,vx,vy,vz,ax,ay,az,yaw'",
                         lines[index])
    header_line = index + 1
    data_lines = lines[index + 1:]
    if not data_lines:
        raise InputError(source, f"line {header_line + 1}", "at least one setpoint row", "end of file")
    data = _parse_rows(data_lines, len(header), header_line, source)
    target_col = header.index(TARGET_COLUMN) if TARGET_COLUMN in header else None
    target = (data[:, target_col].astype(int) if target_col is not None
              else np.full(data.shape[0], -1, dtype=int))
    table = SetpointTable(t=data[:, 0], position=data[:, 1:4], velocity=data[:, 4:7], acceleration=data[:, 7:10],
                          yaw=data[:, 10], target=target, meta=meta)
    _validate(table, source, header_line, workspace_margin, max_speed, max_acceleration)
    for array in (table.t, table.position, table.velocity, table.acceleration, table.yaw, table.target):
        array.flags.writeable = False
    return table


def _parse_meta(values: dict[str, tuple[str, int]], source: str) -> SetpointMeta:
    def need(key: str) -> tuple[str, int]:
        if key not in values:
            raise InputError(source, "metadata", f"a '# {key}: ...' line before the header", "none")
        return values[key]

    def number(key: str, positive: bool = True) -> float | None:
        if key not in values:
            return None
        text, line = values[key]
        try:
            value = float(text)
        except ValueError:
            raise InputError(source, f"line {line}", f"a number for '{key}'", text) from None
        if not math.isfinite(value) or (positive and value <= 0):
            raise InputError(source, f"line {line}", f"a positive number for '{key}'", text)
        return value

    def triple(key: str, positive: bool) -> tuple[float, float, float] | None:
        if key not in values:
            return None
        text, line = values[key]
        try:
            parts = tuple(float(p) for p in text.split())
        except ValueError:
            parts = ()
        if len(parts) != 3 or not all(math.isfinite(p) for p in parts) or (positive and min(parts) <= 0):
            kind = "positive numbers" if positive else "numbers"
            raise InputError(source, f"line {line}", f"three {kind} for '{key}'", text)
        return parts  # type: ignore[return-value]

    frame, frame_line = need("frame")
    if frame != "ENU":
        raise InputError(source, f"line {frame_line}", "frame ENU", frame)
    need("rate_hz")
    rate = number("rate_hz")
    mission, _ = need("mission")
    vehicle, _ = need("vehicle")
    known = {"format", "frame", "rate_hz", "mission", "vehicle", "workspace_center", "workspace_half_extents",
             "max_speed", "max_acceleration", "max_tilt_deg", "arrival_distance", "home_geo"}
    extra = {k: v for k, (v, _) in values.items() if k not in known}
    max_tilt_deg = number("max_tilt_deg")
    if max_tilt_deg is not None and max_tilt_deg > 80.0:
        raise InputError(source, f"line {values['max_tilt_deg'][1]}", "a tilt limit 'max_tilt_deg' in (0, 80] degrees",
                         values["max_tilt_deg"][0])
    return SetpointMeta(mission=mission, vehicle=vehicle, rate_hz=float(rate), frame=frame,
                        workspace_center=triple("workspace_center", False),
                        workspace_half_extents=triple("workspace_half_extents", True),
                        max_speed=number("max_speed"), max_acceleration=number("max_acceleration"),
                        max_tilt_deg=max_tilt_deg, arrival_distance=number("arrival_distance", positive=True),
                        home_geo=_home_geo(triple("home_geo", False), values, source),
                        extra=extra)


def _home_geo(value, values, source):
    if value is not None and not (-90.0 <= value[0] <= 90.0 and -180.0 <= value[1] <= 180.0):
        raise InputError(source, f"line {values['home_geo'][1]}", "'home_geo' as latitude (-90..90), longitude "
                         "(-180..180) in degrees and altitude in m", values["home_geo"][0])
    return value


def _parse_rows(data_lines: list[str], width: int, header_line: int, source: str) -> np.ndarray:
    # Fast path: numpy parses the whole block; on failure, find and name the first bad line.
    try:
        data = np.loadtxt(io.StringIO("\n".join(data_lines)), delimiter=",", ndmin=2, dtype=float)
        if data.shape[1] == width and np.isfinite(data).all():
            return data
    except ValueError:
        pass
    for offset, line in enumerate(data_lines):
        number = header_line + 1 + offset
        parts = line.split(",")
        if len(parts) != width:
            raise InputError(source, f"line {number}", f"{width} comma-separated values", f"{len(parts)} values")
        try:
            values = [float(p) for p in parts]
        except ValueError:
            raise InputError(source, f"line {number}", "numbers in every column", line[:60]) from None
        if not all(math.isfinite(v) for v in values):
            raise InputError(source, f"line {number}", "finite numbers (no nan or inf)", line[:60])
    raise InputError(source, f"line {header_line + 1}", "rows of numbers", "unparseable data")  # pragma: no cover


def _validate(table: SetpointTable, source: str, header_line: int, margin: float, max_speed: float | None,
              max_acceleration: float | None) -> None:
    def line_of(k: int) -> str:
        return f"line {header_line + 1 + int(k)}"

    t = table.t
    if abs(t[0]) > 1e-6:
        raise InputError(source, line_of(0), "the first setpoint at t = 0", float(t[0]))
    if len(t) > 1:
        step = np.diff(t)
        bad = np.flatnonzero(np.abs(step - table.dt) > 2e-6 + 1e-9 * t[1:])
        if bad.size:
            k = bad[0] + 1
            raise InputError(source, line_of(k), f"a constant time step of {table.dt:g} s (rate_hz {table.meta.rate_hz:g})",
                             f"t = {t[k]:.6f} after {t[k - 1]:.6f}")
    meta = table.meta
    if meta.workspace_center is not None and meta.workspace_half_extents is not None:
        center = np.array(meta.workspace_center)
        half = np.array(meta.workspace_half_extents) + margin + 1e-6
        outside = np.flatnonzero(np.any(np.abs(table.position - center) > half, axis=1))
        if outside.size:
            k = outside[0]
            raise InputError(source, line_of(k), "a position inside the workspace box" +
                             (f" (grown by {margin:g} m)" if margin else ""),
                             [round(float(v), 3) for v in table.position[k]])
    limit_v = max_speed if max_speed is not None else meta.max_speed
    if limit_v is not None:
        speed = np.linalg.norm(table.velocity, axis=1)
        over = np.flatnonzero(speed > limit_v * (1 + LIMIT_TOLERANCE) + 1e-6)
        if over.size:
            k = over[0]
            raise InputError(source, line_of(k), f"a speed <= {limit_v:g} m/s", f"{speed[k]:.3f} m/s")
    limit_a = max_acceleration if max_acceleration is not None else meta.max_acceleration
    if limit_a is not None:
        accel = np.linalg.norm(table.acceleration, axis=1)
        over = np.flatnonzero(accel > limit_a * (1 + LIMIT_TOLERANCE) + 1e-6)
        if over.size:
            k = over[0]
            raise InputError(source, line_of(k), f"an acceleration <= {limit_a:g} m/s^2", f"{accel[k]:.3f} m/s^2")
