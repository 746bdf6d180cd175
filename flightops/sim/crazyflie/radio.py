"""The simulated Crazyflie's end of cflib's UDP link, with the fault plan on it.

Both simulated Crazyflies use it: the imitation (:mod:`flightops.sim.crazyflie.server`) and the real
firmware on our physics (:mod:`flightops.sim.crazyflie_firmware`). cflib's UDP driver sends from a
connected socket on a random local port, one CRTP packet per datagram; the vehicle answers the
address the last datagram came from. cflib's scan probe (a lone ``0xFF``) is answered with itself.

Every datagram either way passes the :class:`~flightops.sim.crazyflie.faults.FaultInjector` first
(loss, a cut, latency and jitter through a :class:`~flightops.sim.delivery_line.DeliveryLine`), so a
peer sees only what a faulty radio link would have carried.
"""

from __future__ import annotations

import socket
import threading
import time
from typing import Callable

from flightops.sim.crazyflie.crtp import SCAN_PROBE
from flightops.sim.crazyflie.faults import FaultInjector
from flightops.sim.delivery_line import DeliveryLine


class SimulatedRadio:
    """A UDP port cflib connects to; received datagrams go to ``on_datagram(datagram, address)``.

    ``on_error(message)`` hears what went wrong with the socket; ``name`` names the threads.
    """

    def __init__(self, host: str, port: int, faults: FaultInjector, on_datagram: Callable[[bytes, tuple], None],
                 on_error: Callable[[str], None], name: str):
        self._host, self._requested_port = host, port
        self.faults = faults
        self._on_datagram = on_datagram
        self._on_error = on_error
        self._name = name
        self._socket: socket.socket | None = None
        self._delivery: DeliveryLine | None = None
        self._thread: threading.Thread | None = None
        self._stopping = threading.Event()
        self.client: tuple[str, int] | None = None  # where the last datagram came from

    def open(self) -> None:
        """Bind the port (OSError if taken) and start receiving."""
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            sock.bind((self._host, self._requested_port))
        except OSError:
            sock.close()
            raise
        sock.settimeout(0.2)
        self._socket = sock
        self._stopping.clear()
        self._delivery = DeliveryLine(f"{self._name}-delivery")
        self._thread = threading.Thread(target=self._receive_loop, name=f"{self._name}-receive", daemon=True)
        self._thread.start()

    def close(self) -> None:
        """Stop receiving and release the port (idempotent)."""
        self._stopping.set()
        if self._thread is not None:
            self._thread.join(timeout=3.0)
            self._thread = None
        if self._delivery is not None:
            self._delivery.stop()
            self._delivery = None
        if self._socket is not None:
            self._socket.close()
            self._socket = None

    @property
    def port(self) -> int:
        return self._requested_port if self._socket is None else self._socket.getsockname()[1]

    @property
    def uri(self) -> str:
        return f"udp://{self._host}:{self.port}"

    def _send_now(self, datagram: bytes, address: tuple[str, int]) -> None:
        sock = self._socket
        if sock is None:
            return
        try:
            sock.sendto(datagram, address)
        except OSError as exc:
            if not self._stopping.is_set():
                self._on_error(f"could not send to {address}: {exc}")

    def send(self, datagram: bytes, address: tuple[str, int] | None = None) -> None:
        """Send to ``address`` (default: the client), as the fault plan lets it through."""
        address = address or self.client
        if address is None:
            return
        now = time.monotonic()
        if not self.faults.admit_outbound(now):
            return
        delay = self.faults.delay(now)
        if delay > 0.0 and self._delivery is not None:
            self._delivery.schedule(now + delay, lambda: self._send_now(datagram, address))
        else:
            self._send_now(datagram, address)

    def _receive_loop(self) -> None:
        sock = self._socket
        while not self._stopping.is_set():
            try:
                datagram, address = sock.recvfrom(256)
            except socket.timeout:
                continue
            except OSError as exc:
                if self._stopping.is_set():
                    return
                self._on_error(f"receive failed: {exc}")
                continue
            if not datagram:
                continue
            if datagram == SCAN_PROBE:
                self.send(SCAN_PROBE, address)  # any valid packet tells the scan a Crazyflie is here
                continue
            now = time.monotonic()
            if not self.faults.admit_inbound(now, datagram[0] >> 4):
                continue
            delay = self.faults.delay(now)
            if delay > 0.0 and self._delivery is not None:
                self._delivery.schedule(now + delay, lambda d=datagram, a=address: self._deliver(d, a))
            else:
                self._deliver(datagram, address)

    def _deliver(self, datagram: bytes, address: tuple[str, int]) -> None:
        self.client = address
        self._on_datagram(datagram, address)
