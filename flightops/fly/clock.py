"""Clocks for the executor's fixed-rate loop.

A real flight runs on :class:`MonotonicClock` (``time.monotonic``; the wall clock may jump). The
in-process simulator link brings its own lock-step clock, whose ``sleep_until`` advances the
simulated vehicle instead of sleeping, so a simulated flight runs faster than real time and is
deterministic, through exactly the same executor code.
"""

from __future__ import annotations

import time
from typing import Protocol


class Clock(Protocol):
    def now(self) -> float:
        """Seconds on a monotonic scale."""

    def sleep_until(self, deadline: float) -> None:
        """Return at (or just after) ``deadline``; immediately if it has passed."""


class MonotonicClock:
    """The host's monotonic clock. Sleeps to the deadline in one ``time.sleep``.

    It used to sleep to 1 ms before the deadline and yield (``time.sleep(0)``) until it: measured here, 0.04 ms
    late at the median instead of 0.18 ms (p99 0.12 against 0.22 ms), but one 100 Hz loop then took 3.7 % of
    a core against 0.8 %, and a fleet runs one loop per vehicle in one interpreter, where the spinning also
    passes the GIL to and fro (eight vehicles over cflib: the ``fly`` process 0.46-0.54 cores against 0.44,
    ``tools/bench_fleet.py --realtime 8``). A 100 Hz loop does not need the 0.15 ms: its jitter budget is
    milliseconds.
    """

    def now(self) -> float:
        return time.monotonic()

    def sleep_until(self, deadline: float) -> None:
        remaining = deadline - time.monotonic()
        if remaining > 0:
            time.sleep(remaining)
