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

    It used to sleep to 1 ms before the deadline and yield (``time.sleep(0)``) until it: 0.04 ms late at the
    median instead of ~0.2 ms, but each loop spun a tenth of its 10 ms period, and a fleet runs one loop per
    vehicle in one interpreter, where eight spinning loops took ~0.3 of a core and the GIL from the threads
    with work to do (a 100 Hz loop does not need the 0.15 ms: its jitter budget is milliseconds).
    """

    def now(self) -> float:
        return time.monotonic()

    def sleep_until(self, deadline: float) -> None:
        remaining = deadline - time.monotonic()
        if remaining > 0:
            time.sleep(remaining)
