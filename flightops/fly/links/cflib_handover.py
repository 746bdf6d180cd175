"""Handing a flying Crazyflie from our setpoint stream to its high-level commander's landing.

The firmware's high-level commander outranks nothing until the stream's priority is relaxed (the
generic commander's "setpoints stop here" notice). Then its planner's setpoint flies, and a planner
that has no plan (idle, ``plan_init``'s state and a finished landing's) asks for the null setpoint:
motors off (``crtp_commander_high_level.c``, ``crtpCommanderHighLevelGetSetpoint``). So a notice that
arrives before any landing does drops the vehicle until a landing arrives. Measured on the real firmware
(SITL, our physics) under 60 % packet loss with the notice sent right after the landings: motors at 0
for 0.1 s, 1.0-1.2 m/s of descent, in 3 of about 10 degraded-link landings.

So the landing goes first, several copies, and the notice follows only ``HANDOVER_DELAY`` s later, with
more copies of the landing before it: the planner has a landing by then unless every copy was lost
(0.6^12 at 60 % loss). Until the notice arrives the vehicle holds the last streamed setpoint, well
inside the firmware's 0.5 s level-out watchdog. A landing the firmware already flies is not replanned
by a later copy (``plan_land`` refuses while landing), so the copies are harmless. A setpoint streamed
again before the delay is over (the executor took the vehicle back) cancels the pending notice.
"""

from __future__ import annotations

import threading
import time

#: copies of a landing sent at once (a lossy link carries one of them)
LAND_COPIES = 6
#: s between the first landing and the notice that the stream stopped
HANDOVER_DELAY = 0.15
#: copies of that notice
STREAM_STOP_COPIES = 2


class LandingHandover:
    """Sends landings and, ``HANDOVER_DELAY`` s after the first one, the notice that hands the vehicle
    over to them; thread-safe (the notice is sent from a timer thread)."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._timer: threading.Timer | None = None
        self._due: float | None = None  # monotonic s at which the notice is (or was) sent

    def land(self, cf, height: float, duration: float) -> None:
        """Ask ``cf`` to land at ``height`` m in ``duration`` s, and hand it over once it had time to plan."""
        self._send_landings(cf, height, duration)
        with self._lock:
            now = time.monotonic()
            if self._due is None:
                self._due = now + HANDOVER_DELAY
                self._timer = threading.Timer(HANDOVER_DELAY, self._hand_over, args=(cf, height, duration))
                self._timer.daemon = True
                self._timer.name = "cflib-landing-handover"
                self._timer.start()
                return
            late = now >= self._due
        if late:  # asked again after the hand-over: its notice may have been lost, so send it again
            self.notify_stream_stopped(cf)

    def cancel(self) -> None:
        """Something else commands the vehicle now (our stream again, a take-off, a stop): a pending
        hand-over is off, and a later landing starts anew."""
        with self._lock:
            if self._timer is not None:
                self._timer.cancel()
            self._timer, self._due = None, None

    def _hand_over(self, cf, height: float, duration: float) -> None:
        with self._lock:
            if self._timer is None:  # cancelled meanwhile
                return
            self._timer = None
        self._send_landings(cf, height, duration)
        self.notify_stream_stopped(cf)

    @staticmethod
    def _send_landings(cf, height: float, duration: float) -> None:
        for _ in range(LAND_COPIES):
            cf.high_level_commander.land(height, duration, yaw=None)

    @staticmethod
    def notify_stream_stopped(cf) -> None:
        """Tell the firmware our stream stopped: its high-level commander's setpoint flies from now on."""
        for _ in range(STREAM_STOP_COPIES):
            cf.commander.send_notify_setpoint_stop(0)
