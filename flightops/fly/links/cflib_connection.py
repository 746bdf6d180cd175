"""Opening and closing a cflib connection, with a timeout and without stopping a flying vehicle.

What cflib does not do, and this module does:

- **Connect with a timeout.** cflib never retries or times out over UDP: one lost reply during the
  connection sequence and ``open_link`` waits forever (``SyncCrazyflie`` blocks; the callback API just
  never calls back). :func:`open_connection` opens the link on a worker thread and waits for cflib's
  ``connected`` (the log and parameter TOCs and the memories: what the link needs), within the
  timeout, or while packets still arrive up to :data:`PATIENCE` times it (a slow download is not a
  stalled one); otherwise it tears the half-open link down on a cleanup thread and raises
  :class:`~flightops.fly.link.LinkError` saying how far the connection got. It does not wait for the
  parameter values (cflib's ``fully_connected``): hundreds of packets, seconds on a radio, and
  nothing the link reads (it writes the parameters it sets by name).
- **Close without commanding.** ``Crazyflie.close_link()`` sends a zero-thrust setpoint first, which
  stops the motors; :func:`shutdown_quietly` detaches the link before closing, so neither a close nor
  a reconnect ever stops a flying vehicle.
- **Surface callback errors.** cflib catches and logs any exception raised in a callback; the
  :class:`ErrorCollector` on cflib's loggers collects them for the link's ``health()``.
"""

from __future__ import annotations

import logging
import re
import threading
import time
from typing import Callable

from flightops.errors import InputError
from flightops.fly.link import LinkError

logger = logging.getLogger(__name__)

_URI_PATTERNS = (
    re.compile(r"^radio://\d+/\d{1,3}/(250K|1M|2M)(/[0-9A-Fa-f]{10})?(\?.*)?$"),
    re.compile(r"^usb://\d+$"),
    re.compile(r"^udp://[A-Za-z0-9.\-]+:\d{1,5}$"),
    re.compile(r"^tcp://[A-Za-z0-9.\-]+:\d{1,5}$"),
)
URI_EXPECTED = "a cflib URI: radio://DONGLE/CHANNEL/250K|1M|2M[/ADDRESS], usb://N, udp://HOST:PORT or tcp://HOST:PORT"

_drivers_lock = threading.Lock()


def validate_uri(uri: str, source: str = "--link") -> str:
    """The URI unchanged if cflib can use it; else InputError naming ``source``."""
    if not any(pattern.match(uri) for pattern in _URI_PATTERNS):
        raise InputError(source, "crazyflie URI", URI_EXPECTED, uri)
    if uri.startswith("radio://"):
        channel = int(uri.split("/")[3])
        if channel > 125:
            raise InputError(source, "crazyflie URI", "a radio channel 0-125", uri)
    if uri.startswith(("udp://", "tcp://")):
        port = int(uri.rsplit(":", 1)[1])
        if not 1 <= port <= 65535:
            raise InputError(source, "crazyflie URI", "a port 1-65535", uri)
    return uri


def init_drivers() -> None:
    import cflib.crtp

    with _drivers_lock:
        if not cflib.crtp.CLASSES:  # init_drivers() appends every time it is called
            cflib.crtp.init_drivers()


class ErrorCollector(logging.Handler):
    """Collects cflib's logged errors (it logs and swallows exceptions raised in callbacks)."""

    def __init__(self, sink: Callable[[str], None]):
        super().__init__(level=logging.WARNING)
        self._sink = sink

    def emit(self, record: logging.LogRecord) -> None:
        if record.levelno < logging.ERROR and "link error" not in record.getMessage().lower():
            return
        try:
            self._sink(f"cflib: {record.getMessage().splitlines()[0]}")
        except Exception:  # never let logging raise into cflib's threads
            pass

    def attach(self) -> "ErrorCollector":
        logging.getLogger("cflib").addHandler(self)
        return self

    def detach(self) -> None:
        logging.getLogger("cflib").removeHandler(self)


def shutdown_quietly(cf) -> None:
    """Close a Crazyflie without ``close_link()``'s zero-thrust setpoint (which would stop the motors).

    The link is detached first, so ``close_link()`` only stops cflib's threads; the driver is closed
    alongside (each side waits out a 1 s poll of cflib's, so doing both at once halves the wait).
    """
    link, cf.link = cf.link, None

    def close_driver() -> None:
        try:
            link.close()
        except Exception as exc:
            logger.warning("cflib link close failed: %s", exc)

    driver = threading.Thread(target=close_driver, name="cflib-cleanup", daemon=True) if link else None
    if driver is not None:
        driver.start()
    try:
        cf.close_link()
    except Exception as exc:
        logger.warning("cflib close_link failed: %s", exc)
    if driver is not None:
        driver.join(timeout=5.0)


def shutdown_later(cf, wait: float = 0.0, after: threading.Thread | None = None) -> None:
    """:func:`shutdown_quietly` on a cleanup thread (cflib's threads take up to ~2 s to stop); waits ``wait`` s."""

    def cleanup() -> None:
        if after is not None:
            after.join(timeout=10.0)
        shutdown_quietly(cf)

    thread = threading.Thread(target=cleanup, name="cflib-cleanup", daemon=True)
    thread.start()
    thread.join(timeout=wait)


#: a connection still receiving (a packet within the last STALL_S) may take up to PATIENCE x the timeout: the
#: TOC download of a real firmware is hundreds of packets, and a busy host or a noisy radio channel slows it
#: without stalling it; one lost reply stalls it (cflib does not retry over UDP), and that ends it
PATIENCE = 3.0
STALL_S = 1.0


def _deadline(opened: float, timeout: float, last_packet: float | None) -> float:
    """When a connection opened at ``opened`` is given up: ``timeout`` s, or while packets still arrive
    (the last one within STALL_S), STALL_S after the last one, up to PATIENCE x ``timeout``."""
    if last_packet is None:
        return opened + timeout
    return max(opened + timeout, min(last_packet + STALL_S, opened + PATIENCE * timeout))


def open_connection(uri: str, name: str, timeout: float, cache_dir: str | None, guarded: Callable,
                    callbacks: dict[str, Callable]):
    """A connected ``cflib.crazyflie.Crazyflie`` (its TOCs and memories read) within ``timeout`` s.

    ``callbacks`` are attached before the link opens: ``lost(uri, message)`` (connection lost),
    ``echo(packet)`` (port 15 channel 0: ping echoes), ``sent(packet)`` (every packet sent). Each is
    wrapped by ``guarded``. Raises LinkError saying how far it got; nothing is left open then.
    """
    init_drivers()
    from cflib.crazyflie import Crazyflie

    cf = Crazyflie(rw_cache=cache_dir) if cache_dir else Crazyflie()
    progress = {"stage": "waiting for the first reply", "packets": 0, "last_packet": None}
    connected, failed = threading.Event(), threading.Event()
    failure: list[str] = []

    def on_packet(_packet) -> None:
        progress["packets"] += 1
        progress["last_packet"] = time.monotonic()

    def on_established(_uri) -> None:
        progress["stage"] = "downloading the log and parameter TOCs"

    def on_connected(_uri) -> None:
        connected.set()

    def on_failed(_uri, message) -> None:
        lines = [line.strip() for line in str(message or "").splitlines() if line.strip()]
        failure.append(" - ".join(lines[:2]) if lines else "no reason given")
        failed.set()

    cf.packet_received.add_callback(guarded("packet counter", on_packet))
    cf.link_established.add_callback(guarded("link-established callback", on_established))
    cf.connected.add_callback(guarded("connected callback", on_connected))
    cf.connection_failed.add_callback(guarded("connection-failed callback", on_failed))
    cf.connection_lost.add_callback(guarded("connection-lost callback", callbacks["lost"]))
    cf.add_header_callback(guarded("ping echo", callbacks["echo"]), 15, 0)
    cf.packet_sent.add_callback(guarded("ping counter", callbacks["sent"]))

    def open_in_worker() -> None:
        try:
            cf.open_link(uri)
        except Exception as exc:  # cflib reports most failures through connection_failed
            failure.append(f"{type(exc).__name__}: {exc}")
            failed.set()

    worker = threading.Thread(target=open_in_worker, name="cflib-open-link", daemon=True)
    worker.start()
    opened = time.monotonic()
    while not (connected.is_set() or failed.is_set()):
        remaining = _deadline(opened, timeout, progress["last_packet"]) - time.monotonic()
        if remaining <= 0:
            shutdown_later(cf, after=worker)
            seen = progress["packets"]
            detail = "nothing answered" if seen == 0 else (
                f"{seen} packets received, the last {time.monotonic() - progress['last_packet']:.1f} s ago")
            waited = time.monotonic() - opened
            raise LinkError(f"{name}: no connection within {waited:.0f} s (timeout {timeout:g} s, longer while packets "
                            f"still arrive), while {progress['stage']} ({detail}); cflib does not retry over UDP, "
                            "so one lost reply stalls its connection")
        connected.wait(min(remaining, 0.05))
    if failed.is_set() and not connected.is_set():
        shutdown_later(cf, after=worker)
        raise LinkError(f"{name}: connection failed: {failure[0] if failure else 'unknown reason'}")
    return cf
