"""One simulated clock for several in-process vehicles, each flown by its own executor thread.

Each in-process simulated vehicle brings its own lock-step clock (:class:`~flightops.fly.links.sim_link.SimClock`:
sleeping advances its physics). A fleet puts them on one clock: every participant (a vehicle's
executor thread, the fleet's supervisor) runs in its own thread, but only one runs at a time, the one
whose wake-up time is earliest (ties: the lower id), and the fleet's time is that wake-up time. So every
executor loop keeps its own rate exactly on the one clock whatever the host's load (the timing a
report shows is simulated time, as a single simulated flight's), the flight is deterministic for its
seeds, and the supervisor, woken after the vehicles at a time they share, sees every vehicle's
physics at that same instant. It is a conservative discrete-event scheduler written by hand because
the executors are blocking loops (threads), and what it needs is small: a token passed on ``Event``s.
"""

from __future__ import annotations

import threading


class Lockstep:
    """The one clock (see the module docstring). Participants ``join`` with their first wake-up time,
    then call :meth:`wait_turn` from their own thread, :meth:`sleep_until` to pass the token on, and
    :meth:`leave` when done (always: a participant that neither sleeps nor leaves stops the clock)."""

    def __init__(self):
        self._lock = threading.Lock()
        self._wake: dict[int, float] = {}
        self._events: dict[int, threading.Event] = {}
        self._running: int | None = None
        self.now = 0.0

    def join(self, pid: int, at: float) -> None:
        with self._lock:
            self._events[pid] = threading.Event()
            self._wake[pid] = float(at)

    def start(self) -> None:
        """Hand the token to the earliest participant (call once, after every participant joined)."""
        with self._lock:
            self._dispatch()

    def _dispatch(self) -> None:  # under the lock
        if not self._wake:
            self._running = None
            return
        pid = min(self._wake, key=lambda p: (self._wake[p], p))
        self.now = max(self.now, self._wake.pop(pid))
        self._running = pid
        self._events[pid].set()

    def wait_turn(self, pid: int) -> None:
        event = self._events[pid]
        event.wait()
        event.clear()

    def sleep_until(self, pid: int, deadline: float) -> None:
        """Pass the token on; return when the one clock reaches ``deadline`` and it is ``pid``'s turn."""
        with self._lock:
            self._wake[pid] = float(deadline)
            self._dispatch()
        self.wait_turn(pid)

    def leave(self, pid: int) -> None:
        with self._lock:
            self._wake.pop(pid, None)
            if self._running == pid:
                self._dispatch()


class LockstepSimClock:
    """An executor's clock on the one clock: ``now`` is its simulated vehicle's time (the same numbers as
    the link's own :class:`SimClock`, so the link's state stamps stay on it); ``sleep_until`` waits for
    its turn at ``deadline`` on the one clock, then advances its vehicle there."""

    def __init__(self, lockstep: Lockstep, pid: int, link):
        self._lockstep = lockstep
        self._pid = pid
        self._link = link

    def now(self) -> float:
        return self._link.vehicle.t

    def sleep_until(self, deadline: float) -> None:
        self._lockstep.sleep_until(self._pid, deadline)
        self._link.advance_to(deadline)
