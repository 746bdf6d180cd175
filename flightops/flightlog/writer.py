"""Writing flight logs: a threaded writer for live flights and a batch writer for simulated ones.

The file is MCAP (https://mcap.dev) with zstd-compressed chunks, written with the ``mcap``
package. Why ``mcap`` and not ``foxglove-sdk`` (measured by ``tools/bench_flightlog.py``, same
messages, same run, this 2-core machine): foxglove-sdk's Rust writer moves about 2x as many
state calls per second (116 k against 58 k, our protobuf encoding included), but either is 20 to
40 times what a 500 Hz loop needs (2.5 k messages/s); what matters for the control loop is that
nothing heavy runs on its thread, and foxglove-sdk compresses a full chunk inside ``log()`` on
the caller's thread (worst call 3.8 ms, mcap's 6.3 ms at 1 MiB chunks), so it would need the same
queue and thread. ``mcap`` also gives the record-level access that recovery needs (one library
reads, writes and rewrites), is pure Python, and brings no global logging context or server.
foxglove-sdk stays a benchmark-only extra.

A live flight uses :class:`FlightLogWriter`: each call (``state``, ``setpoint``, ...) only puts a
tuple of plain floats on a queue; a thread of its own encodes the protobuf messages, adds them to
the current chunk and closes the chunk (compression, message index, write to the OS) at least
every ``chunk_seconds``. So the control loop never waits for compression or the disk, and a
process killed mid-flight loses at most the last ``chunk_seconds`` of data: every record before
is complete on disk, and :func:`~flightops.flightlog.reader.read_log` or ``flightops log
recover`` read it back.

A simulated flight that exists as arrays uses :func:`write_flight`, which writes the same file in
one call on the calling thread.

Every log starts with these records, so that one file is enough to review a flight:

- metadata ``mission`` (name, spec, plan_hash = sha256 of the plan JSON), ``vehicle``,
  ``controller`` (and its gains), ``software`` (versions), ``flightlog`` (format, start time);
  each also carries ``json``, the whole dict as JSON, so that values keep their types;
- attachments ``plan.json`` and ``setpoints.csv`` when given;
- the scene of the plan (``/plan/scene``, ``/plan/targets``) when a plan is given.
"""

from __future__ import annotations

import hashlib
import json
import os
import platform
import queue
import threading
import time
from pathlib import Path

import numpy as np
from mcap.writer import CompressionType, Writer

from flightops import __version__
from flightops.console import to_json
from flightops.flightlog import channels as ch
from flightops.flightlog.channels import CHANNELS, MessageEncoder
from flightops.flightlog.plan_geometry import plan_geometry
from flightops.flightlog.scene import scene_update, target_poses
from flightops.flightlog.schema import file_descriptor_set
from flightops.flightlog.series import (
    CommandSeries,
    EventSeries,
    LinkSeries,
    ModeSeries,
    SetpointSeries,
    StateSeries,
    default_log_times,
    level_number,
)

FORMAT = "flightops-flightlog/1"
PROFILE = "flightops"
PLAN_ATTACHMENT = "plan.json"
SETPOINTS_ATTACHMENT = "setpoints.csv"


def _text(value) -> str:
    return value if isinstance(value, str) else to_json(value)


def plan_hash(plan_json: str | None) -> str:
    """sha256 (hex) of the plan JSON text, or "" without a plan."""
    return hashlib.sha256(plan_json.encode("utf-8")).hexdigest() if plan_json else ""


def _software() -> dict:
    from importlib.metadata import version

    def v(name: str) -> str:
        try:
            return version(name)
        except Exception:  # pragma: no cover - a missing distribution
            return ""

    return {"flightops": __version__, "python": platform.python_version(), "mcap": v("mcap"),
            "protobuf": v("protobuf"), "platform": platform.platform()}


class _Sink:
    """The MCAP file: header, metadata, attachments, channels, then messages in chunks."""

    def __init__(self, path: str | os.PathLike, *, mission: dict, vehicle: dict, controller: dict,
                 plan_json: str | None, setpoints_csv: str | None, start_time_ns: int, chunk_seconds: float,
                 chunk_bytes: int = 64 * 1024 * 1024):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file = open(self.path, "wb")
        self._writer = Writer(self._file, chunk_size=chunk_bytes, compression=CompressionType.ZSTD)
        self._writer.start(profile=PROFILE, library=f"flightops/{__version__}")
        self.channel_ids: dict[str, int] = {}
        for topic, cls in CHANNELS.items():
            schema_id = self._writer.register_schema(cls.DESCRIPTOR.full_name, "protobuf", file_descriptor_set(cls))
            self.channel_ids[topic] = self._writer.register_channel(topic, "protobuf", schema_id)
        mission = dict(mission or {})
        mission.setdefault("plan_hash", plan_hash(plan_json))
        records = {"mission": mission, "vehicle": dict(vehicle or {}), "controller": dict(controller or {}),
                   "software": _software(),
                   "flightlog": {"format": FORMAT, "start_time_ns": int(start_time_ns),
                                 "chunk_seconds": float(chunk_seconds)}}
        for name, record in records.items():
            data = {str(k): _text(v) for k, v in record.items()}
            data["json"] = to_json(record)
            self._writer.add_metadata(name, data)
        for name, media_type, content in ((PLAN_ATTACHMENT, "application/json", plan_json),
                                          (SETPOINTS_ATTACHMENT, "text/csv", setpoints_csv)):
            if content is not None:
                self._writer.add_attachment(create_time=int(start_time_ns), log_time=int(start_time_ns), name=name,
                                            media_type=media_type, data=content.encode("utf-8"))
        self.messages = 0
        self._file.flush()

    def add(self, topic: str, log_time_ns: int, data: bytes) -> None:
        self._writer.add_message(self.channel_ids[topic], int(log_time_ns), data, int(log_time_ns))
        self.messages += 1

    def add_metadata(self, name: str, data: dict) -> None:
        self._writer.add_metadata(name, data)

    def flush(self) -> None:
        """Close the chunk in progress and hand everything to the operating system."""
        self._writer.flush()

    def close(self) -> None:
        self._writer.finish()
        self._file.close()


def _scene_messages(plan_json: str | None, log_time_ns: int) -> list[tuple[str, int, bytes]]:
    if not plan_json:
        return []
    plan = json.loads(plan_json) if isinstance(plan_json, str) else plan_json
    return _plan_messages(plan, log_time_ns)


def _plan_messages(plan: dict, log_time_ns: int) -> list[tuple[str, int, bytes]]:
    geometry = plan_geometry(plan)
    return [(ch.SCENE, log_time_ns, scene_update(geometry, log_time_ns).SerializeToString()),
            (ch.TARGETS, log_time_ns, target_poses(geometry, log_time_ns).SerializeToString())]


def floats(values) -> list:
    """Plain Python floats of a vector (cheap to queue and pickle; numpy scalars are not)."""
    return values.tolist() if isinstance(values, np.ndarray) else [float(v) for v in values]


#: A live chunk is also closed when it holds this many bytes (uncompressed). Closing a chunk holds
#: the GIL while ``mcap`` writes its message index (about 1 us per message, in Python): small
#: chunks keep each such pause short (~0.5 ms), so the control loop's thread is never kept waiting
#: long. Compression itself releases the GIL.
LIVE_CHUNK_BYTES = 64 * 1024
#: The writer thread lets other threads run (``time.sleep(0)``) after this many queued items in a
#: row, so a backlog never holds the GIL for a whole switch interval (5 ms).
YIELD_EVERY = 32

_STATE, _SETPOINT, _COMMAND, _EVENT, _MODE, _LINK, _PLAN, _FLUSH, _CLOSE = range(9)

#: How many items the queue holds before the writer starts dropping (about 20 s of a 500 Hz loop's
#: state, setpoint and command). A writer falls that far behind only when the disk stalls or the
#: machine starves its thread; memory must not grow without bound meanwhile.
QUEUE_LIMIT = 30_000
#: What is dropped first when the queue is full: the least important channel goes at the limit,
#: the next at 1.25 times it, and so on. Setpoints first (the setpoint file is attached, so the
#: rows sent can be rebuilt from it), then outer-loop commands and link statistics, the state last.
#: Events, modes and the plan are never dropped (rare, and they say what happened).
DROP_ORDER = ((_SETPOINT, 1.0), (_COMMAND, 1.25), (_LINK, 1.25), (_STATE, 1.5))
_KIND_NAMES = {_STATE: "state", _SETPOINT: "setpoint", _COMMAND: "command", _LINK: "link"}


class FlightLogWriter:
    """A flight log written from a live control loop, on a thread of its own.

    Parameters
    ----------
    path
        The ``.mcap`` file to write (its folder is created).
    mission, vehicle, controller
        Metadata records (dicts; values that are not strings are stored as JSON). ``mission``
        should hold ``name`` and ``spec``; ``plan_hash`` is added from ``plan_json``.
    plan_json, setpoints_csv
        The plan and the setpoint file, as text, stored as attachments; the plan is also drawn on
        ``/plan/scene`` and ``/plan/targets``.
    chunk_seconds
        A chunk is closed (compressed and written) at the latest this long (s, wall clock) after
        its first message was taken from the queue, so a killed process loses at most that much.
    start_time_ns
        Unix time (ns) of the flight's start, for the metadata and the scene; default now.

    Every logging method takes ``t`` (mission time on the vehicle's clock, s) and ``log_time_ns``
    (Unix time, ns), returns at once and never blocks: the values are copied into a tuple of
    floats and queued. Errors of the writing thread (a full disk) are kept and raised by
    :meth:`close`; :attr:`error` shows them earlier. The queue is bounded (:data:`QUEUE_LIMIT`):
    a writer that falls behind drops the least important series first (:data:`DROP_ORDER`),
    counts it in :attr:`dropped`, says so once per series in an event, and records the counts in
    the metadata record ``flightlog_dropped`` at the end.
    """

    def __init__(self, path, *, mission: dict, vehicle: dict, controller: dict, plan_json: str | None = None,
                 setpoints_csv: str | None = None, chunk_seconds: float = 1.0, start_time_ns: int | None = None):
        if not chunk_seconds > 0:
            raise ValueError("chunk_seconds: expected a positive number of seconds")
        start = time.time_ns() if start_time_ns is None else int(start_time_ns)
        # Validate the plan before anything is created: a plan that cannot be drawn raises here, on
        # the caller's side, not in the writer thread (which would then log nothing of the flight).
        plan = json.loads(plan_json) if plan_json else None
        if plan is not None:
            plan_geometry(plan)
        self.path = Path(path)
        self.chunk_seconds = float(chunk_seconds)
        self._sink = _Sink(path, mission=mission, vehicle=vehicle, controller=controller, plan_json=plan_json,
                           setpoints_csv=setpoints_csv, start_time_ns=start, chunk_seconds=chunk_seconds,
                           chunk_bytes=LIVE_CHUNK_BYTES)
        self._queue: queue.SimpleQueue = queue.SimpleQueue()
        self._put = self._queue.put
        self._qsize = self._queue.qsize
        self._drop_at = {kind: int(QUEUE_LIMIT * factor) for kind, factor in DROP_ORDER}
        #: Items dropped because the queue was full, by series name.
        self.dropped: dict[str, int] = {name: 0 for name in _KIND_NAMES.values()}
        self.error: BaseException | None = None
        self._closed = False
        self.chunks_closed = 0
        if plan is not None:
            self._put((_PLAN, plan, start))
        self._thread = threading.Thread(target=self._run, name=f"flightlog-writer:{self.path.name}", daemon=True)
        self._thread.start()

    # -- the control loop's side: enqueue only ------------------------------------------------

    def state(self, t, log_time_ns, position, velocity, quaternion_wxyz, body_rates, battery_v, thrust=None,
              vehicle_stamp=None) -> None:
        """Log the vehicle state: position m (3,), velocity m/s (3,), quaternion_wxyz body->world
        (4,), body_rates rad/s FLU (3,), battery_v V, thrust N (optional, measured collective),
        vehicle_stamp s (optional: the vehicle's own timestamp of it). ``t`` and ``log_time_ns`` are
        when the ground received it."""
        if self._qsize() >= self._drop_at[_STATE]:
            return self._drop(_STATE)
        self._put((_STATE, float(t), int(log_time_ns), floats(position), floats(velocity),
                   floats(quaternion_wxyz), floats(body_rates), float(battery_v),
                   None if thrust is None else float(thrust), None if vehicle_stamp is None else float(vehicle_stamp)))

    def setpoint(self, t, log_time_ns, position, velocity, acceleration, yaw, target=-1) -> None:
        """Log a setpoint sent (a setpoint-file row): position m, velocity m/s, acceleration m/s^2
        (3,) each, yaw rad, target index (-1 while travelling); ``t`` is the row's time."""
        if self._qsize() >= self._drop_at[_SETPOINT]:
            return self._drop(_SETPOINT)
        self._put((_SETPOINT, float(t), int(log_time_ns), floats(position), floats(velocity),
                   floats(acceleration), float(yaw), int(target)))

    def command(self, t, log_time_ns, thrust, roll, pitch, yaw, yaw_rate, error=(), estimate=()) -> None:
        """Log an outer-loop command: thrust N, roll, pitch, yaw rad, yaw_rate rad/s, and the
        controller's error (9,) and estimate (9,)."""
        if self._qsize() >= self._drop_at[_COMMAND]:
            return self._drop(_COMMAND)
        self._put((_COMMAND, float(t), int(log_time_ns), float(thrust), float(roll), float(pitch), float(yaw),
                   float(yaw_rate), floats(error), floats(estimate)))

    def event(self, t, log_time_ns, level, kind: str, text: str) -> None:
        """Log an event: level (``"info"``, ``"warning"``, ``"error"``... or a foxglove.Log level
        number), kind (``"failsafe"``, ``"mode"``, ``"warning"``...), text."""
        self._put((_EVENT, float(t), int(log_time_ns), level_number(level), str(kind), str(text)))

    def mode(self, t, log_time_ns, mode: str) -> None:
        """Log a flight-mode change (also written as an info event of kind ``mode``)."""
        self._put((_MODE, float(t), int(log_time_ns), str(mode)))

    def link_stats(self, t, log_time_ns, rate_hz, latency_s, loss, clock_offset_s=None) -> None:
        """Log link statistics: rate_hz, latency_s s, loss fraction (0..1), clock_offset_s s
        (optional: the flight's clock ``t`` minus the vehicle's)."""
        if self._qsize() >= self._drop_at[_LINK]:
            return self._drop(_LINK)
        self._put((_LINK, float(t), int(log_time_ns), float(rate_hz), float(latency_s), float(loss),
                   None if clock_offset_s is None else float(clock_offset_s)))

    def scene_from_plan(self, plan: dict, log_time_ns: int | None = None) -> None:
        """Draw a plan (a Plan JSON dict) on ``/plan/scene`` and ``/plan/targets``. A plan given to
        the constructor is drawn already; call this after replanning."""
        plan_geometry(plan)  # validate on the caller's side: a bad plan fails here, not in the thread
        self._put((_PLAN, plan, time.time_ns() if log_time_ns is None else int(log_time_ns)))

    def _drop(self, kind: int) -> None:
        name = _KIND_NAMES[kind]
        self.dropped[name] += 1
        if self.dropped[name] == 1:  # say so once per series, in the log itself (events are never dropped)
            now = time.time_ns()
            self._put((_EVENT, float("nan"), now, level_number("warning"), "log",
                       f"the log writer fell {self._qsize()} items behind: dropping {name} messages"))

    def flush(self) -> None:
        """Ask the writer to close the chunk in progress now (it does not wait)."""
        self._put((_FLUSH,))

    def close(self) -> None:
        """Write everything queued, finish the file (indexes, summary, footer) and stop the thread."""
        if self._closed:
            return
        self._closed = True
        self._put((_CLOSE,))
        self._thread.join()
        if self.error is not None:
            raise self.error

    def __enter__(self) -> "FlightLogWriter":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    @property
    def messages_written(self) -> int:
        return self._sink.messages

    # -- the writer thread ---------------------------------------------------------------------

    def _run(self) -> None:
        sink, encoder, get = self._sink, MessageEncoder(), self._queue.get
        # Close a chunk a little before chunk_seconds so that compressing and writing it still
        # ends within chunk_seconds of its first message.
        budget = self.chunk_seconds * 0.9
        deadline = None
        in_a_row = 0
        try:
            while True:
                timeout = None if deadline is None else max(0.0, deadline - time.monotonic())
                try:
                    item = get(timeout=timeout)
                except queue.Empty:
                    item = None
                if item is not None:
                    kind = item[0]
                    if kind == _CLOSE:
                        if any(self.dropped.values()):
                            sink.add_metadata("flightlog_dropped", {**{k: str(v) for k, v in self.dropped.items()},
                                                                    "json": to_json(self.dropped)})
                        break
                    if kind == _FLUSH:
                        self._close_chunk()
                        deadline = None
                        continue
                    self._write(sink, encoder, item)
                    if deadline is None:
                        deadline = time.monotonic() + budget
                    in_a_row += 1
                    if in_a_row >= YIELD_EVERY:
                        in_a_row = 0
                        time.sleep(0)
                else:
                    in_a_row = 0
                if deadline is not None and time.monotonic() >= deadline:
                    self._close_chunk()
                    deadline = None
            sink.close()
        except BaseException as exc:  # kept for close(); the control loop must not see it mid-flight
            self.error = exc
            try:
                sink.close()
            except BaseException:
                pass

    def _close_chunk(self) -> None:
        self._sink.flush()
        self.chunks_closed += 1

    @staticmethod
    def _write(sink: _Sink, encoder: MessageEncoder, item: tuple) -> None:
        kind, t, log_ns = item[0], item[1], item[2]
        if kind == _STATE:
            state, tf, pose = encoder.state(t, log_ns, *item[3:])
            sink.add(ch.STATE, log_ns, state)
            sink.add(ch.TF, log_ns, tf)
            sink.add(ch.POSE, log_ns, pose)
        elif kind == _SETPOINT:
            sink.add(ch.SETPOINT, log_ns, encoder.setpoint(t, *item[3:]))
        elif kind == _COMMAND:
            sink.add(ch.COMMAND, log_ns, encoder.command(t, *item[3:]))
        elif kind == _LINK:
            sink.add(ch.LINK, log_ns, encoder.link(t, *item[3:]))
        elif kind == _MODE:
            sink.add(ch.MODE, log_ns, encoder.mode(t, item[3]))
            sink.add(ch.EVENTS, log_ns, encoder.event(log_ns, 2, "mode", f"mode: {item[3]}"))
        elif kind == _EVENT:
            sink.add(ch.EVENTS, log_ns, encoder.event(log_ns, *item[3:]))
        elif kind == _PLAN:
            for topic, log_time, data in _plan_messages(item[1], item[2]):
                sink.add(topic, log_time, data)


def write_flight(path, *, mission: dict, vehicle: dict, controller: dict, state: StateSeries,
                 setpoint: SetpointSeries | None = None, command: CommandSeries | None = None,
                 link: LinkSeries | None = None, mode: ModeSeries | None = None, events: EventSeries | None = None,
                 plan_json: str | None = None, setpoints_csv: str | None = None, start_time_ns: int | None = None,
                 chunk_seconds: float = 1.0) -> Path:
    """Write a whole flight that exists as arrays (a simulated flight) to ``path`` in one call.

    The series are those :func:`~flightops.flightlog.reader.read_log` returns; a series without
    ``log_time_ns`` gets ``start_time_ns + t`` (default start: now). Messages are written in
    log-time order, a chunk per ``chunk_seconds`` of log time. The file is written to a temporary
    name and renamed, so a failure leaves no half log behind. Returns the path.
    """
    start = time.time_ns() if start_time_ns is None else int(start_time_ns)
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    columns: list[tuple[np.ndarray, list[tuple[str, bytes]]]] = []
    encoder = MessageEncoder()

    def log_times(series) -> np.ndarray:
        return series.log_time_ns if series.log_time_ns is not None else default_log_times(series.t, start)

    def rows(series, names):
        return zip(*(getattr(series, n).tolist() for n in names))

    if state is not None and len(state):
        lt = log_times(state)
        msgs = []
        for (t, p, v, q, w, b, f, s), ns in zip(rows(state, ("t", "position", "velocity", "quaternion_wxyz",
                                                             "body_rates", "battery_v", "thrust", "vehicle_stamp")),
                                                lt.tolist()):
            a, c, d = encoder.state(t, ns, p, v, q, w, b, f, s)
            msgs.append((ch.STATE, a))
            msgs.append((ch.TF, c))
            msgs.append((ch.POSE, d))
        columns.append((np.repeat(lt, 3), msgs))
    if setpoint is not None and len(setpoint):
        msgs = [(ch.SETPOINT, encoder.setpoint(*r)) for r in rows(setpoint, ("t", "position", "velocity",
                                                                            "acceleration", "yaw", "target"))]
        columns.append((log_times(setpoint), msgs))
    if command is not None and len(command):
        msgs = [(ch.COMMAND, encoder.command(*r)) for r in rows(command, ("t", "thrust", "roll", "pitch", "yaw",
                                                                          "yaw_rate", "error", "estimate"))]
        columns.append((log_times(command), msgs))
    if link is not None and len(link):
        msgs = [(ch.LINK, encoder.link(*r)) for r in rows(link, ("t", "rate_hz", "latency_s", "loss", "clock_offset_s"))]
        columns.append((log_times(link), msgs))
    if mode is not None and len(mode):
        lt = log_times(mode)
        msgs = []
        for (t, m), ns in zip(rows(mode, ("t", "mode")), lt.tolist()):
            msgs.append((ch.MODE, encoder.mode(t, m)))
            msgs.append((ch.EVENTS, encoder.event(ns, 2, "mode", f"mode: {m}")))
        columns.append((np.repeat(lt, 2), msgs))
    if events is not None and len(events):
        lt = log_times(events)
        msgs = [(ch.EVENTS, encoder.event(ns, lvl, k, x))
                for (lvl, k, x), ns in zip(rows(events, ("level", "kind", "text")), lt.tolist())]
        columns.append((lt, msgs))
    try:
        sink = _Sink(tmp, mission=mission, vehicle=vehicle, controller=controller, plan_json=plan_json,
                     setpoints_csv=setpoints_csv, start_time_ns=start, chunk_seconds=chunk_seconds)
        try:
            first = min([int(c[0][0]) for c in columns if len(c[0])] + [start])
            for topic, log_time, data in _scene_messages(plan_json, first):
                sink.add(topic, log_time, data)
            if columns:
                times = np.concatenate([c[0] for c in columns])
                messages = [m for c in columns for m in c[1]]
                order = np.argsort(times, kind="stable")
                step = int(chunk_seconds * 1e9)
                chunk_end = int(times[order[0]]) + step
                for k, ns in zip(order.tolist(), times[order].tolist()):
                    if ns >= chunk_end:
                        sink.flush()
                        chunk_end = ns + step
                    topic, data = messages[k]
                    sink.add(topic, ns, data)
        finally:
            sink.close()
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path
