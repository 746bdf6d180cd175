"""Late delivery for the latency fault: one thread runs each action at its due time.

Both protocol peers hand a delayed datagram (a send, or a decode) to a :class:`DeliveryLine` with
its due time on the monotonic clock. Actions run in the order of their due times (ties in the order
given), so a constant latency keeps the order of the datagrams and a jitter may reorder them, as a
network does. A heap and a condition variable are all it takes (``sched`` would block the thread
that schedules).
"""

from __future__ import annotations

import heapq
import itertools
import logging
import threading
import time
from typing import Callable

log = logging.getLogger(__name__)


class DeliveryLine:
    """Runs callables at given monotonic times (s), in one daemon thread named ``name``."""

    def __init__(self, name: str) -> None:
        self._heap: list[tuple[float, int, Callable[[], None]]] = []
        self._order = itertools.count()
        self._condition = threading.Condition()
        self._stopping = False
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self._thread.start()

    def schedule(self, due: float, action: Callable[[], None]) -> None:
        """Run ``action()`` at monotonic time ``due`` (s)."""
        with self._condition:
            heapq.heappush(self._heap, (due, next(self._order), action))
            self._condition.notify()

    def _run(self) -> None:
        while True:
            with self._condition:
                while not self._stopping and (not self._heap or self._heap[0][0] > time.monotonic()):
                    timeout = None if not self._heap else max(0.0, self._heap[0][0] - time.monotonic())
                    self._condition.wait(timeout)
                if self._stopping:
                    return
                _, _, action = heapq.heappop(self._heap)
            try:
                action()
            except Exception:  # a bug in what was delivered: say so, keep delivering
                log.exception("a delayed delivery failed")

    def stop(self, timeout: float = 2.0) -> None:
        """Stop the thread; what is still waiting is dropped."""
        with self._condition:
            self._stopping = True
            self._condition.notify()
        self._thread.join(timeout=timeout)
