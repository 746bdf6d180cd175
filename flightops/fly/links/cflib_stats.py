"""The Crazyflie link's measurements: state and command rates, log-packet loss, ping round trips.

cflib's threads add to them (a log block arrives, a ping echo comes back) while the executor reads
them (:meth:`LinkStatistics.snapshot`, once a second): every access holds one lock. (Unlocked, the
same pattern raised "deque mutated during iteration" 59 times in 59,693 reads in a stress run: an
emergency landing every 15-20 minutes of flight.)
"""

from __future__ import annotations

import math
import statistics
import threading
from collections import deque
from dataclasses import dataclass

RATE_WINDOW_S = 1.0
LOSS_WINDOW_S = 1.0  # short enough that a degrading link shows within a second
LATENCY_WINDOW_S = 5.0


def _trim(items: deque, now: float, span: float) -> None:
    """Drop the items (tuples, time first) older than ``span`` seconds before ``now``."""
    while items and items[0][0] < now - span:
        items.popleft()


@dataclass(frozen=True)
class StatisticsSnapshot:
    state_rate_hz: float
    command_rate_hz: float
    latency_s: float  # half the median ping round trip
    loss: float  # share of state log packets missing (their timestamps tell), nan before any
    rtt_p50_s: float
    rtt_max_s: float
    pings_sent: int
    echoes: int


class LinkStatistics:
    """Thread-safe counters of one connection. ``period_ms`` is the state log block's period."""

    def __init__(self, period_ms: int):
        self.period_ms = period_ms
        self._lock = threading.Lock()
        self._states: deque[tuple[float]] = deque()
        self._commands: deque[tuple[float]] = deque()
        self._rtts: deque[tuple[float, float]] = deque()
        self._gaps: deque[tuple[float, int]] = deque()  # (time, log packets lost before this one)
        self._last_stamp: int | None = None
        self.pings_sent = 0
        self.echoes = 0

    def state_received(self, now: float, stamp_ms: int) -> None:
        """A state log packet with the vehicle's 24-bit millisecond timestamp arrived at ``now``."""
        with self._lock:
            if self._last_stamp is not None:
                periods = int(round(((stamp_ms - self._last_stamp) & 0xFFFFFF) / self.period_ms))
                if 1 <= periods <= 100:
                    self._gaps.append((now, periods - 1))
            self._last_stamp = stamp_ms
            _trim(self._gaps, now, LOSS_WINDOW_S)
            self._states.append((now,))
            _trim(self._states, now, RATE_WINDOW_S)

    def command_sent(self, now: float) -> None:
        with self._lock:
            self._commands.append((now,))
            _trim(self._commands, now, RATE_WINDOW_S)

    def ping_sent(self) -> None:
        with self._lock:
            self.pings_sent += 1

    def echo(self, now: float, round_trip: float) -> None:
        with self._lock:
            self.echoes += 1
            self._rtts.append((now, round_trip))
            _trim(self._rtts, now, LATENCY_WINDOW_S)

    def restart(self) -> None:
        """A new connection: the log timestamps start afresh."""
        with self._lock:
            self._last_stamp = None

    def snapshot(self, now: float, since: float) -> StatisticsSnapshot:
        """The figures at ``now``; rates over the last second (or since ``since``, if later)."""
        with self._lock:
            _trim(self._states, now, RATE_WINDOW_S)
            _trim(self._commands, now, RATE_WINDOW_S)
            span = min(RATE_WINDOW_S, max(now - since, 1e-3))
            received = len(self._gaps)
            lost = sum(g[1] for g in self._gaps)
            rtts = [rtt for _, rtt in self._rtts]
            return StatisticsSnapshot(
                state_rate_hz=len(self._states) / span, command_rate_hz=len(self._commands) / span,
                latency_s=statistics.median(rtts) / 2.0 if rtts else math.nan,
                loss=lost / (received + lost) if received + lost else math.nan,
                rtt_p50_s=statistics.median(rtts) if rtts else math.nan, rtt_max_s=max(rtts) if rtts else math.nan,
                pings_sent=self.pings_sent, echoes=self.echoes)

