"""The flight in a rerun viewer while it flies (``flightops fly ... --live``).

The control loop only appends plain tuples to a deque (no rerun call, no allocation beyond the
tuple); a thread wakes every ``period`` (0.1 s) and hands what accumulated over a pipe to a
process of its own, which sends it as columns (``send_columns``) with the entity layout and
blueprint of the review (:mod:`flightops.review.recording`), so what a person watches live is
what they review after. If the viewer or the network falls behind, the deque keeps the newest
``MAX_PENDING`` samples and the oldest are dropped: the flight never waits for the viewer.

Where it goes (``target``):

- ``spawn``: a viewer started on this machine (rerun's own binary, shipped with rerun-sdk);
- ``web``: a gRPC server and the web viewer served over HTTP, for a browser (the address is said);
- an address of a viewer or server already running: ``rerun+http://HOST:PORT/proxy``, or
  ``HOST:PORT`` for that.
"""

from __future__ import annotations

import re
import threading
from collections import deque

import numpy as np

from flightops.errors import InputError
from flightops.flightlog.writer import floats as _floats

#: Samples kept while the sending thread is behind (about 40 s of a 100 Hz loop's state, setpoint
#: and command); older ones are dropped.
MAX_PENDING = 12_000
_STATE, _SETPOINT, _COMMAND, _MODE, _EVENT, _LINK = range(6)


def grpc_url(target: str) -> str:
    """The gRPC URL for ``HOST:PORT`` or a ``rerun+http(s)://`` URL; InputError otherwise."""
    if target.startswith(("rerun://", "rerun+http://", "rerun+https://")):
        return target
    match = re.fullmatch(r"([A-Za-z0-9_.-]+|\[[0-9a-fA-F:]+\]):(\d{1,5})", target)
    if match is None:
        raise InputError("--live", "", "spawn, web, HOST:PORT or a rerun+http://HOST:PORT/proxy URL", target)
    return f"rerun+http://{match.group(1)}:{match.group(2)}/proxy"


class LiveView:
    """Streams one flight to a rerun viewer. See the module docstring.

    The rerun work runs in a process of its own (:func:`_viewer_process`): in this process a
    thread only hands the accumulated samples over a pipe every ``period``, so the control loop
    never shares the interpreter's lock with the encoding and sending (measured by
    ``tools/bench_executor.py --live``: with the rerun calls on a thread here, the 500 Hz loop's
    jitter p99 went from 0.07 to 0.9-1.4 ms).

    Parameters
    ----------
    target
        ``spawn``, ``web``, ``HOST:PORT`` or a rerun gRPC URL.
    name
        The flight's name in the recording (its entity paths).
    plan
        The plan (Plan JSON dict) to draw as the static scene, or None.

    Raises
    ------
    InputError
        The target is not one of those, or the viewer cannot be started or reached.
    """

    def __init__(self, target: str, *, name: str = "live", plan: dict | None = None, period: float = 0.1,
                 start_timeout: float = 60.0):
        import multiprocessing

        from flightops.review.recording import entity_name

        if target not in ("spawn", "web"):
            grpc_url(target)  # the expectation, before any process starts
        self.name = entity_name(name)
        self.period = float(period)
        context = multiprocessing.get_context("spawn")  # no fork of a process with threads
        self._conn, child = context.Pipe()
        self._process = context.Process(target=_viewer_process, args=(child, target, self.name, plan),
                                        name="flightops-live-viewer", daemon=True)
        self._process.start()
        child.close()
        if not self._conn.poll(start_timeout):
            self._process.terminate()
            self._process.join(5)
            self._conn.close()
            raise InputError("--live", "", "a rerun viewer that answers", f"no answer in {start_timeout:g} s")
        try:
            status = self._conn.recv()
        except EOFError:  # the viewer process died before it could say why
            self._process.join(5)
            raise InputError("--live", "", "a rerun viewer process that starts",
                             f"it exited with code {self._process.exitcode}") from None
        if status[0] != "ok":
            self._process.join(5)
            raise InputError("--live", "", "a rerun viewer that can be started or reached", status[1])
        self.url, self.web_url = status[1], status[2]
        self._pending: deque = deque(maxlen=MAX_PENDING)
        self.sent = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._forward, name="flightops-live", daemon=True)
        self._thread.start()

    # -- the control loop's side: append only --------------------------------------------------

    # Values are stored as Python floats (``tolist``): pickling numpy scalars costs microseconds
    # each, and the hand-over thread would hold the interpreter's lock for milliseconds per batch.

    def state(self, t, position, velocity, quaternion_wxyz) -> None:
        self._pending.append((_STATE, float(t), _floats(position), _floats(velocity), _floats(quaternion_wxyz)))

    def setpoint(self, t, position, velocity) -> None:
        """A setpoint sent; ``t`` as the log has it."""
        self._pending.append((_SETPOINT, float(t), _floats(position), _floats(velocity)))

    def command(self, t, thrust, roll, pitch) -> None:
        self._pending.append((_COMMAND, float(t), float(thrust), float(roll), float(pitch)))

    def mode(self, t, mode: str) -> None:
        self._pending.append((_MODE, float(t), str(mode)))

    def event(self, t, level: str, kind: str, text: str) -> None:
        self._pending.append((_EVENT, float(t), str(level), str(kind), str(text)))

    def link(self, t, rate_hz, latency_s) -> None:
        self._pending.append((_LINK, float(t), float(rate_hz), float(latency_s)))

    def close(self, timeout: float = 5.0) -> None:
        """Hand over what is left, let the viewer process flush and end (at most ``timeout`` s)."""
        self._stop.set()
        self._thread.join(timeout)
        if not self._thread.is_alive():  # else it is stuck sending to a viewer that does not read: no second writer
            try:
                self._conn.send(None)
            except OSError:  # the viewer process is gone already
                pass
            self._process.join(timeout)
        if self._process.is_alive():
            self._process.terminate()
            self._process.join(timeout)
        self._conn.close()

    def _forward(self) -> None:
        while not self._stop.wait(self.period):
            self._hand_over()
        self._hand_over()

    def _hand_over(self) -> None:
        items = []
        pop = self._pending.popleft
        try:
            while True:
                items.append(pop())
        except IndexError:
            pass
        if items:
            try:
                self._conn.send(items)
                self.sent += len(items)
            except OSError:  # the viewer went away: the flight goes on, the log is the record
                self._stop.set()


def _viewer_process(conn, target: str, name: str, plan: dict | None) -> None:
    """The viewer's side: a recording stream to ``target``, fed with the batches from ``conn``.

    It yields to the flight: a lower priority (nice +10), and rerun's batcher flushing every
    0.1 s instead of every 8 ms, so its threads wake the CPU less often (see :class:`LiveView`)."""
    import os

    os.environ.setdefault("RERUN_FLUSH_TICK_SECS", "0.1")
    try:
        os.nice(10)
    except OSError:
        pass
    try:
        import rerun as rr

        from flightops.review.blueprint import build_blueprint

        rec = rr.RecordingStream("flightops_live", send_properties=False)
        blueprint = build_blueprint(has_link=True)
        url = web_url = None
        if target == "spawn":
            rec.spawn(connect=False)
            rec.set_sinks(rr.GrpcSink(), default_blueprint=blueprint)
        elif target == "web":
            url = rec.serve_grpc(default_blueprint=blueprint)
            rr.serve_web_viewer(connect_to=url, open_browser=False)
            web_url = f"http://localhost:9090/?url={url}"
        else:
            url = grpc_url(target)
            rec.set_sinks(rr.GrpcSink(url), default_blueprint=blueprint)
        rec.log("/", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        if plan is not None:
            from flightops.flightlog.plan_geometry import plan_geometry
            from flightops.review.recording import log_plan

            log_plan(rec, plan_geometry(plan), "world")
    except Exception as exc:  # reported to the flight's process, which refuses to fly on it
        conn.send(("error", f"{type(exc).__name__}: {exc}"))
        return
    conn.send(("ok", url, web_url))
    sender = _Sender(rec, name)
    try:
        while True:
            batch = conn.recv()
            if batch is None:
                break
            sender.send(batch)
    except (EOFError, OSError):  # the flight's process ended without saying so
        pass
    rec.flush()
    rec.disconnect()


class _Sender:
    """Turns batches of samples into rerun columns on the review's entity paths."""

    def __init__(self, rec, name: str):
        self.rec, self.name = rec, name
        self._styled: set[str] = set()
        self._trail: list = []

    def _series(self, path: str, t, values, label: str, color, width: float = 1.5) -> None:
        import rerun as rr

        from flightops.review.recording import _time

        if path not in self._styled:
            self._styled.add(path)
            self.rec.log(path, rr.SeriesLines(names=label, colors=[color], widths=width), static=True)
        self.rec.send_columns(path, indexes=_time(t), columns=rr.Scalars.columns(scalars=np.asarray(values, float)))

    def send(self, items: list) -> None:
        import rerun as rr

        from flightops.review.recording import DESIRED_COLOR, FLIGHT_COLORS, TIMELINE, _time

        name, color = self.name, FLIGHT_COLORS[0]
        by_kind: dict[int, list] = {}
        for item in items:
            by_kind.setdefault(item[0], []).append(item)
        states = by_kind.get(_STATE)
        if states:
            t = np.array([s[1] for s in states])
            p = np.array([s[2] for s in states])
            v = np.array([s[3] for s in states])
            q = np.array([s[4] for s in states])
            if f"flights/{name}/vehicle" not in self._styled:
                self._styled.add(f"flights/{name}/vehicle")
                self.rec.log(f"flights/{name}/vehicle/body", rr.Boxes3D(half_sizes=[[0.12, 0.12, 0.03]],
                                                                       colors=[color]), static=True)
                self.rec.log(f"flights/{name}/vehicle", rr.TransformAxes3D(axis_length=0.25), static=True)
            self.rec.send_columns(f"flights/{name}/vehicle", indexes=_time(t), columns=rr.Transform3D.columns(
                translation=p, quaternion=np.column_stack([q[:, 1:], q[:, :1]])))
            self._trail.extend(p[::5].tolist())  # the flown path so far, at a fifth of the state rate
            self.rec.set_time(TIMELINE, duration=float(t[-1]))
            # static: the viewer keeps only the latest trail, not every copy of it (that would grow as N^2)
            self.rec.log(f"flights/{name}/path", rr.LineStrips3D([self._trail], colors=[color], radii=0.01),
                         static=True)
            for k, axis in enumerate("xyz"):
                self._series(f"plots/position/{axis}/{name}/flown", t, p[:, k], f"{name} {axis}", color)
                self._series(f"plots/velocity/{axis}/{name}/flown", t, v[:, k], f"{name} v{axis}", color)
        setpoints = by_kind.get(_SETPOINT)
        if setpoints:
            t = np.array([s[1] for s in setpoints])
            p = np.array([s[2] for s in setpoints])
            v = np.array([s[3] for s in setpoints])
            for k, axis in enumerate("xyz"):
                self._series(f"plots/position/{axis}/{name}/desired", t, p[:, k], f"{name} {axis} desired",
                             DESIRED_COLOR, 1.0)
                self._series(f"plots/velocity/{axis}/{name}/desired", t, v[:, k], f"{name} v{axis} desired",
                             DESIRED_COLOR, 1.0)
        commands = by_kind.get(_COMMAND)
        if commands:
            t = np.array([c[1] for c in commands])
            dim = tuple(int(c * 0.6) for c in color)
            for j, what in enumerate(("thrust", "roll", "pitch")):
                self._series(f"plots/{what}/{name}/commanded", t, [c[2 + j] for c in commands], f"{name} {what} cmd", dim)
        links = by_kind.get(_LINK)
        if links:
            t = np.array([x[1] for x in links])
            self._series(f"plots/link/rate/{name}", t, [x[2] for x in links], f"{name} rate (Hz)", color)
            self._series(f"plots/link/latency/{name}", t, [x[3] for x in links], f"{name} latency (s)", color)
        modes = by_kind.get(_MODE)
        if modes:
            self.rec.send_columns(f"modes/{name}", indexes=_time([m[1] for m in modes]),
                                  columns=rr.StateChange.columns(state=[m[2] for m in modes]))
        events = by_kind.get(_EVENT)
        if events:
            levels = {"debug": "DEBUG", "info": "INFO", "warning": "WARN", "error": "ERROR", "critical": "CRITICAL"}
            self.rec.send_columns(f"events/{name}", indexes=_time([e[1] for e in events]), columns=rr.TextLog.columns(
                text=[f"[{e[3]}] {e[4]}" for e in events], level=[levels.get(e[2], "INFO") for e in events]))


class LiveRecorder:
    """The executor's recorder that also feeds a :class:`LiveView` (the log stays the record)."""

    def __init__(self, recorder, live: LiveView):
        self.recorder, self.live = recorder, live

    def state(self, t, log_time_ns, position, velocity, quaternion_wxyz, body_rates, battery_v, vehicle_stamp=None):
        if self.recorder is not None:
            self.recorder.state(t, log_time_ns, position, velocity, quaternion_wxyz, body_rates, battery_v,
                                vehicle_stamp=vehicle_stamp)
        self.live.state(t, position, velocity, quaternion_wxyz)

    def setpoint(self, t, log_time_ns, setpoint):
        if self.recorder is not None:
            self.recorder.setpoint(t, log_time_ns, setpoint)
        self.live.setpoint(t, setpoint.position, setpoint.velocity)

    def command(self, t, log_time_ns, thrust, roll, pitch, yaw, yaw_rate, error, estimate):
        if self.recorder is not None:
            self.recorder.command(t, log_time_ns, thrust, roll, pitch, yaw, yaw_rate, error, estimate)
        self.live.command(t, thrust, roll, pitch)

    def event(self, t, log_time_ns, level, kind, text):
        if self.recorder is not None:
            self.recorder.event(t, log_time_ns, level, kind, text)
        self.live.event(t, level, kind, text)

    def mode(self, t, log_time_ns, mode):
        if self.recorder is not None:
            self.recorder.mode(t, log_time_ns, mode)
        self.live.mode(t, mode)

    def link_stats(self, t, log_time_ns, rate_hz, latency_s, loss):
        if self.recorder is not None:
            self.recorder.link_stats(t, log_time_ns, rate_hz, latency_s, loss)
        self.live.link(t, rate_hz, latency_s)

    def close(self) -> None:
        try:
            if self.recorder is not None:
                self.recorder.close()
        finally:
            self.live.close()
