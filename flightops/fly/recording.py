"""The executor's recorder on top of the MCAP flight-log writer (``flightops.flightlog``)."""

from __future__ import annotations

import json
import math
import time
from collections import deque
from datetime import datetime, timezone
from pathlib import Path

from flightops.flightlog import FlightLogWriter
from flightops.setpoints import Setpoint


def log_path_for(log_dir: str | Path, mission: str, link_scheme: str, now: float | None = None) -> Path:
    """``LOG_DIR/MISSION-YYYYmmddTHHMMSSZ-LINK.mcap`` (UTC), unique within the folder."""
    stamp = datetime.fromtimestamp(now if now is not None else time.time(), tz=timezone.utc).strftime("%Y%m%dT%H%M%SZ")
    base = Path(log_dir) / f"{mission}-{stamp}-{link_scheme}"
    path = base.with_suffix(".mcap")
    k = 1
    while path.exists():
        path = Path(f"{base}-{k}.mcap")
        k += 1
    return path


class ClockOffset:
    """The ground's clock minus the vehicle's, from the states' receive times and vehicle stamps
    (the recorder gives it the flight's time ``t``, so it is the offset to the log's vehicle_time).

    Each state gives receive - stamp = offset + its delivery delay; the smallest value over the
    last ``window`` seconds is the offset plus the fastest delivery (a one-way link cannot tell
    the two apart), and follows a drifting crystal. Kept as the minimum of each second, so an
    update costs O(1) amortised on the control loop's thread.
    """

    def __init__(self, window: float = 10.0):
        self.window = float(window)
        self._buckets: deque[list] = deque()  # [second, min(receive - stamp)]

    def update(self, received: float, stamp: float) -> None:
        if not math.isfinite(stamp):
            return
        value, second = received - stamp, math.floor(received)
        if self._buckets and self._buckets[-1][0] == second:
            if value < self._buckets[-1][1]:
                self._buckets[-1][1] = value
        else:
            self._buckets.append([second, value])
        while self._buckets and self._buckets[0][0] < second - self.window:
            self._buckets.popleft()

    @property
    def value(self) -> float:
        """The offset estimate (s), NaN before any stamped state."""
        return min(b[1] for b in self._buckets) if self._buckets else math.nan


class FlightLogRecorder:
    """Adapts :class:`FlightLogWriter` to the executor's ``Recorder`` calls, and estimates the
    vehicle's clock offset (:class:`ClockOffset`) for the link statistics."""

    def __init__(self, writer: FlightLogWriter):
        self.writer = writer
        self.clock_offset = ClockOffset()

    @classmethod
    def open(cls, path: str | Path, *, mission: dict, vehicle: dict, controller: dict, plan_json: str | None,
             setpoints_csv: str | None) -> "FlightLogRecorder":
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        return cls(FlightLogWriter(path, mission=mission, vehicle=vehicle, controller=controller, plan_json=plan_json,
                                   setpoints_csv=setpoints_csv))

    def state(self, t, log_time_ns, position, velocity, quaternion_wxyz, body_rates, battery_v, vehicle_stamp=None):
        if vehicle_stamp is not None:
            self.clock_offset.update(t, vehicle_stamp)
        self.writer.state(t, log_time_ns, position, velocity, quaternion_wxyz, body_rates, battery_v,
                          vehicle_stamp=vehicle_stamp)

    def setpoint(self, t, log_time_ns, setpoint: Setpoint):
        self.writer.setpoint(t, log_time_ns, setpoint.position, setpoint.velocity, setpoint.acceleration, setpoint.yaw,
                             setpoint.target)

    def command(self, t, log_time_ns, thrust, roll, pitch, yaw, yaw_rate, error, estimate):
        self.writer.command(t, log_time_ns, thrust, roll, pitch, yaw, yaw_rate,
                            () if error is None else error, () if estimate is None else estimate)

    def event(self, t, log_time_ns, level, kind, text):
        self.writer.event(t, log_time_ns, level, kind, text)

    def mode(self, t, log_time_ns, mode):
        self.writer.mode(t, log_time_ns, mode)

    def link_stats(self, t, log_time_ns, rate_hz, latency_s, loss):
        self.writer.link_stats(t, log_time_ns, rate_hz, latency_s, loss, clock_offset_s=self.clock_offset.value)

    def close(self) -> None:
        self.writer.close()


def read_plan_json(path: Path) -> str | None:
    """The plan JSON text beside a setpoint file, if there is a valid one.

    Valid means what the log writer and ``flightops review`` need of it (``plan_geometry`` accepts
    it): the writer draws the plan from its first message, and a plan it cannot draw stopped its
    thread there, so nothing of the flight was logged. A plan that is not one is left out.
    """
    from flightops.flightlog.plan_geometry import plan_geometry

    if not path.exists():
        return None
    text = path.read_text()
    try:
        plan_geometry(json.loads(text))
    except ValueError:  # json.JSONDecodeError is one
        return None
    return text
