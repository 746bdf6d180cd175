"""The radio's retransmission, which the SITL firmware's socket lacks: resend requests, repeat commands.

A Crazyradio resends every packet until the Crazyflie's radio acknowledges it, so a request cflib
sends arrives. The SITL firmware's socket does not: its socket task reads a burst into a 5-deep queue
once per scheduler tick and drops what does not fit (``socketlink.c``; the FreeRTOS POSIX port runs
one task at a time, so the queue drains only every few ticks while the stabilizer runs at 1 kHz).
Measured here with the firmware at rest (IMU at 1 kHz, pose at 20 Hz, the debug counter of a
locally patched copy): some hundred drops a minute, and 0.6 % of log-TOC requests unanswered. cflib
never resends over UDP, so one lost request stalls its connection for good.

:class:`RequestResend` stands in for the radio's retries on the request/reply channels cflib uses
(TOCs, parameter reads and writes, log block control, memory, platform): a request with no answer
(a packet back on its port and channel that repeats its leading bytes) within ``timeout`` is sent
again, up to ``attempts`` times. Every one
of those requests is idempotent or tolerated twice by cflib (a log block created twice answers
EEXIST, which cflib accepts). 
The commands that get no answer (the high-level commander's take-off, land, go-to, trajectory
start; the generic commander's "setpoints stop here"; the localization port's emergency stop) are
sent ``COMMAND_COPIES`` times a few milliseconds apart instead: each is absolute and idempotent, so
a copy that arrives does what the first would have done. It never resends a streamed setpoint: a
lost one is superseded by the next, as on a real radio link when its retries run out. The fault
plan's losses are applied before this (a datagram the plan drops never reaches it), so injected
loss stays loss.
"""

from __future__ import annotations

import threading

#: (port, channel) of the requests cflib waits for an answer to, and how many leading data bytes an
#: answer repeats from its request (how an answer is told from a late answer to an earlier request):
#: log TOC (command, index) and control (command, block), parameter TOC, read and write (id), misc
#: (command, id: extended types, persistent values), memory info (command, memory) and read and write
#: (memory, address), platform commands and version (command), link control (any answer)
REQUEST_ECHO = {(5, 0): 3, (5, 1): 2, (2, 0): 3, (2, 1): 2, (2, 2): 2, (2, 3): 3, (4, 0): 2, (4, 1): 5, (4, 2): 5,
                (13, 0): 1, (13, 1): 1, (15, 1): 0}
REQUEST_CHANNELS = frozenset(REQUEST_ECHO)

#: (port, channel) of the commands that get no answer, sent COMMAND_COPIES times: the high-level
#: commander, the generic commander's meta commands, the generic localization packets
COMMAND_CHANNELS = frozenset({(8, 0), (8, 1), (8, 2), (8, 3), (7, 1), (6, 1)})
COMMAND_COPIES = 3


def _key(datagram: bytes) -> tuple[int, int]:
    return datagram[0] >> 4, datagram[0] & 0x03


def _echo(datagram: bytes) -> bytes:
    """The leading data bytes of a request that its answer repeats."""
    return datagram[1:1 + min(REQUEST_ECHO[_key(datagram)], len(datagram) - 1)]


class RequestResend:
    """Tracks each request (several may be out on one channel: cflib creates and starts log blocks back
    to back) until the firmware answers it."""

    def __init__(self, timeout: float = 0.1, attempts: int = 20):
        self.timeout = float(timeout)
        self.attempts = int(attempts)
        # (port, channel, leading bytes) -> [datagram, sent at, attempts]
        self._pending: dict[tuple[int, int, bytes], list] = {}
        self._lock = threading.Lock()
        self.resent = 0
        self.abandoned = 0

    def sent(self, datagram: bytes, now: float) -> None:
        """A client datagram went to the firmware at ``now`` (s, monotonic)."""
        key = _key(datagram)
        if key in REQUEST_CHANNELS:
            pending = (*key, _echo(datagram))
            with self._lock:
                entry = self._pending.get(pending)
                if entry is not None and entry[0] == datagram:  # its resend: the attempts go on counting
                    entry[1] = now
                else:
                    self._pending[pending] = [datagram, now, 1]

    @staticmethod
    def copies(datagram: bytes) -> int:
        """How many times to send a client datagram (a command without an answer: COMMAND_COPIES)."""
        return COMMAND_COPIES if _key(datagram) in COMMAND_CHANNELS else 1

    def answered(self, datagram: bytes) -> None:
        """The firmware sent ``datagram`` to the client: it answers the pending requests on its channel
        whose leading bytes it repeats (a late answer to an earlier request answers that one only)."""
        key = _key(datagram)
        if key in REQUEST_CHANNELS:
            with self._lock:
                for pending in [p for p in self._pending if p[:2] == key and datagram[1:1 + len(p[2])] == p[2]]:
                    del self._pending[pending]

    def due(self, now: float) -> list[bytes]:
        """The requests to send again now (each counted as sent at ``now``)."""
        out = []
        with self._lock:
            for pending, entry in list(self._pending.items()):
                datagram, at, tries = entry
                if now - at < self.timeout:
                    continue
                if tries >= self.attempts:
                    del self._pending[pending]
                    self.abandoned += 1
                    continue
                entry[1], entry[2] = now, tries + 1
                self.resent += 1
                out.append(datagram)
        return out
