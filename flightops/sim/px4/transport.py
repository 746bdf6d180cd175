"""The simulated PX4's one UDP socket, with the wire faults (loss, latency, cuts) applied.

Two ways to meet a ground station, as PX4 SITL's MAVLink instances do:

- ``send`` (default): bind an ephemeral port and send to ``host:port``; this is what PX4's
  onboard link does towards 14540, and it suits MAVSDK's ``udpin://0.0.0.0:14540`` and
  pymavlink's ``udpin:0.0.0.0:14540``, which listen and answer whoever spoke.
- ``listen``: bind ``host:port`` and answer the last address heard from, for clients that
  connect out (``udpout://127.0.0.1:14540``).
"""

from __future__ import annotations

import logging
import socket
import threading
import time
from dataclasses import dataclass
from typing import Callable

import numpy as np

from flightops.sim.delivery_line import DeliveryLine
from flightops.sim.faults import FaultPlan

log = logging.getLogger(__name__)


@dataclass
class WireCounters:
    sent: int = 0
    received: int = 0
    dropped_out: int = 0
    dropped_in: int = 0


class UdpTransport:
    """One UDP socket; ``send`` never blocks; received datagrams go to ``on_datagram``.

    ``is_cut`` is asked before every datagram in either direction; while it answers True nothing
    passes. Loss and latency come from ``faults`` at the fault time ``link_time()`` (s), drawn
    from ``rng``.
    """

    def __init__(self, host: str, port: int, listen: bool, on_datagram: Callable[[bytes, tuple], None],
                 faults: FaultPlan, rng: np.random.Generator, is_cut: Callable[[], bool] = lambda: False,
                 local_port: int = 0, link_time: Callable[[], float] = lambda: 0.0):
        self.faults = faults
        self.counters = WireCounters()
        self._rng = rng
        self._rng_lock = threading.Lock()
        self._on_datagram = on_datagram
        self._is_cut = is_cut
        self._link_time = link_time
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        if listen:
            self._sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            self._sock.bind((host, port))
            self.remote: tuple | None = None
        else:
            self._sock.bind(("0.0.0.0" if host in ("0.0.0.0", "") else host, local_port))
            self.remote = (host if host not in ("0.0.0.0", "") else "127.0.0.1", port)
        self.listen = listen
        self._sock.settimeout(0.05)
        self._send_lock = threading.Lock()
        self._running = True
        self._delivery = DeliveryLine("px4-sim-delay") if faults.delays else None
        self._thread = threading.Thread(target=self._receive_loop, name="px4-sim-rx", daemon=True)
        self._thread.start()

    @property
    def local_address(self) -> tuple:
        return self._sock.getsockname()

    def _lost(self) -> bool:
        t = self._link_time()
        with self._rng_lock:
            return self.faults.drops(t, self._rng)

    def _delay(self) -> float:
        t = self._link_time()
        with self._rng_lock:
            return self.faults.delay(t, self._rng)

    def send(self, data: bytes) -> None:
        """Send one datagram to the ground station (dropped while cut, lost or unaddressed)."""
        if self.remote is None or self._is_cut() or self._lost():
            self.counters.dropped_out += 1
            return
        delay = self._delay()
        if delay > 0 and self._delivery is not None:
            remote = self.remote
            self._delivery.schedule(time.monotonic() + delay, lambda: self._sendto(data, remote))
        else:
            self._sendto(data, self.remote)

    def _sendto(self, data: bytes, address: tuple) -> None:
        try:
            with self._send_lock:
                self._sock.sendto(data, address)
            self.counters.sent += 1
        except OSError as exc:  # nobody listening (ICMP refused) is normal for UDP
            log.debug("send to %s failed: %s", address, exc)

    def _receive_loop(self) -> None:
        while self._running:
            try:
                data, address = self._sock.recvfrom(65535)
            except socket.timeout:
                continue
            except OSError:
                if not self._running:
                    return
                time.sleep(0.01)  # ICMP port unreachable surfaces here on Linux; keep listening
                continue
            if self._is_cut() or self._lost():
                self.counters.dropped_in += 1
                continue
            if self.listen:
                self.remote = address
            self.counters.received += 1
            delay = self._delay()
            if delay > 0 and self._delivery is not None:
                self._delivery.schedule(time.monotonic() + delay, lambda d=data, a=address: self._deliver(d, a))
            else:
                self._deliver(data, address)

    def _deliver(self, data: bytes, address: tuple) -> None:
        try:
            self._on_datagram(data, address)
        except Exception:  # a bug in a handler: say so, keep serving
            log.exception("the simulated PX4 failed to handle a datagram from %s", address)

    def close(self) -> None:
        self._running = False
        if self._delivery is not None:
            self._delivery.stop(timeout=1.0)
        self._thread.join(timeout=1.0)
        self._sock.close()
