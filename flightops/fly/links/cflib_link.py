"""The Crazyflie link: :class:`~flightops.fly.link.VehicleLink` over stock cflib (radio, USB or UDP).

Everything Crazyflie-specific stays in here: degrees, the 16-bit thrust, cflib's pitch sign, log
blocks, the high-level commander and the trajectory memory, and cflib's threads.

What cflib does not do, and this adapter does:

- **Reconnect on the same connection first.** After an outage, :meth:`CflibLink.connect` waits for the
  state stream to resume on the connection cflib still holds before it starts a new one.
- **Connect with a timeout.** cflib never retries or times out over UDP: one lost reply during the
  connection sequence and ``open_link`` waits forever (``SyncCrazyflie`` blocks; the callback API
  just never calls back). :meth:`CflibLink.connect` opens the link on a worker thread, waits for
  cflib's "fully connected" (TOCs and parameter values), starts the state log blocks and waits for
  the first state, all within the timeout; otherwise it tears the half-open link down on a cleanup
  thread and raises :class:`LinkError` saying how far the connection got.
- **Surface callback errors.** cflib catches and logs any exception raised in a callback; this
  adapter's callbacks catch their own, and a logging handler on cflib's loggers collects cflib's
  errors; :meth:`CflibLink.health` returns them.
- **Close without commanding.** ``Crazyflie.close_link()`` sends a zero-thrust setpoint first, which
  stops the motors; this adapter detaches the link before closing, so neither :meth:`close` nor a
  reconnect ever stops a flying vehicle.

The state stream is two log blocks at 100 Hz (26 bytes each at most): ``stateEstimate.x/y/z/vx/vy/vz``
with ``supervisor.info``, and ``stateEstimate.qx/qy/qz/qw`` with ``gyro.x/y/z`` and ``pm.vbat`` fetched
as FP16 (0.06 deg/s and 2 mV resolution where they sit). A state is published when the position block
arrives, with the latest attitude block. The Crazyflie's world frame is whatever its positioning
system defines (x, y horizontal, z up), taken as ENU; its body frame is FLU.

The firmware's thrust lock: streamed RPYT thrust stays at zero until one zero-thrust RPYT setpoint
has been seen since boot, even after a high-level take-off; :meth:`CflibLink.arm` sends that
setpoint on the ground, so switching to streamed attitude in the air never meets a locked thrust.

Attitude setpoints go through the legacy commander: roll, pitch and yaw rate in degrees, cflib's
``send_setpoint`` negating the pitch as the firmware's legacy frame needs (so the pitch given here is
the right-handed pitch about body y: positive tips the nose down and accelerates along +x), and the
thrust in newtons through the thrust map (:mod:`flightops.sim.crazyflie.thrust_map`) to the 16-bit
command, clamped to what the firmware accepts (0-60000).
"""

from __future__ import annotations

import logging
import math
import os
import re
import statistics
import struct
import threading
import time
from collections import deque
from typing import Callable, Sequence

import numpy as np

from flightops.errors import InputError
from flightops.fly.link import (CAP_ATTITUDE, CAP_FULL_STATE, CAP_TRAJECTORY, AttitudeSetpoint, FullStateSetpoint,
                                LinkError, LinkState, LinkStats, TrajectoryPiece)
from flightops.fly.links.heading import heading_rate, tilt_at_heading
from flightops.fly.references import yaw_of
from flightops.sim.crazyflie.thrust_map import PWM_MAX_ACCEPTED, crazyflie_thrust_map

logger = logging.getLogger(__name__)

STATE_PERIOD_MS = 10
TRAJECTORY_ID = 1
POLY4D_BYTES = 132
RATE_WINDOW_S = 1.0
LOSS_WINDOW_S = 3.0
LATENCY_WINDOW_S = 5.0

_POSITION_BLOCK = ("stateEstimate.x", "stateEstimate.y", "stateEstimate.z",
                   "stateEstimate.vx", "stateEstimate.vy", "stateEstimate.vz")
_ATTITUDE_BLOCK = ("stateEstimate.qx", "stateEstimate.qy", "stateEstimate.qz", "stateEstimate.qw")
_SUPERVISOR_BITS = ("can be armed", "armed", "auto-armed", "can fly", "flying", "tumbled", "locked", "crashed",
                    "hl_active", "hl_finished", "hl_disabled")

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


def _init_cflib_drivers() -> None:
    import cflib.crtp

    with _drivers_lock:
        if not cflib.crtp.CLASSES:  # init_drivers() appends every time it is called
            cflib.crtp.init_drivers()


def decode_supervisor_bits(bits: int) -> list[str]:
    return [name for index, name in enumerate(_SUPERVISOR_BITS) if bits >> index & 1]


def _mode_of(bits: int | None) -> str:
    if bits is None:
        return ""
    names = decode_supervisor_bits(bits)
    return "|".join(name for name in names if name not in ("can be armed", "can fly")) or "idle"


class _CflibErrorCollector(logging.Handler):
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


class _Window:
    """Timestamps (monotonic s) of recent events, for rates."""

    def __init__(self, span: float):
        self.span = span
        self._times: deque[float] = deque()

    def add(self, now: float) -> None:
        self._times.append(now)
        self._trim(now)

    def _trim(self, now: float) -> None:
        while self._times and self._times[0] < now - self.span:
            self._times.popleft()

    def rate(self, now: float, since: float) -> float:
        self._trim(now)
        span = min(self.span, max(now - since, 1e-3))
        return len(self._times) / span


class CflibLink:
    """A Crazyflie through cflib. Create with :func:`open_cflib_link`; call :meth:`connect` first.

    Parameters
    ----------
    uri
        The cflib URI (``radio://0/80/2M/E7E7E7E7E7``, ``usb://0``, ``udp://127.0.0.1:19850``).
    profile
        The vehicle profile (for its thrust map; the stock Crazyflie 2.1 map when it has none).
    cache_dir
        Where cflib may cache the TOCs (keyed by their CRC); None downloads them every time.
    """

    capabilities = frozenset({CAP_ATTITUDE, CAP_FULL_STATE, CAP_TRAJECTORY})

    def __init__(self, uri: str, profile: object = None, cache_dir: str | None = None):
        self.uri = validate_uri(uri)
        self.name = f"crazyflie:{uri}"
        self._thrust_map = crazyflie_thrust_map(profile)
        self._cache_dir = cache_dir
        self._lock = threading.Lock()
        self._cf = None
        self._configs: list = []
        self._latest: LinkState | None = None
        self._attitude: tuple[np.ndarray, np.ndarray, float] | None = None
        self._supervisor_bits: int | None = None
        self._has_supervisor_info = False
        self._link_alive = False
        self._health: deque[str] = deque(maxlen=100)
        self._collector: _CflibErrorCollector | None = None
        self._connected_at = 0.0
        self._state_window = _Window(RATE_WINDOW_S)
        self._command_window = _Window(RATE_WINDOW_S)
        self._rtts: deque[tuple[float, float]] = deque()
        self._gaps: deque[tuple[float, int, int]] = deque()  # (time, received, lost)
        self._last_stamp: int | None = None
        self._stamp_wraps = 0
        self._pings_sent = 0
        self._echoes = 0
        self._thrust_clamps = 0
        self._uploaded_pieces = 0
        self._chunks: list = []  # the uploaded trajectory's chunks (flightops.fly.pieces.UploadChunk)
        self._buffer_pieces = 0
        self._chunks_started = 0
        self._sequence_cancel: threading.Event | None = None
        self._sequence_lock = threading.Lock()
        self._ground_z: float | None = None
        self._first_state = threading.Event()
        self._last_heard: float | None = None  # monotonic time of the last packet from the vehicle

    # --- health ------------------------------------------------------------------------------------
    def _report(self, message: str) -> None:
        logger.info("%s: %s", self.name, message)
        self._health.append(message)

    def _guarded(self, what: str, callback: Callable) -> Callable:
        """Wrap a callback so an exception is reported instead of vanishing into cflib's log."""

        def run(*args):
            try:
                callback(*args)
            except Exception as exc:
                self._report(f"{what} failed: {type(exc).__name__}: {exc}")

        return run

    def health(self) -> str | None:
        messages = []
        while self._health:
            messages.append(self._health.popleft())
        return "; ".join(messages) if messages else None

    # --- connect / close ---------------------------------------------------------------------------
    def _fresh(self, now: float) -> bool:
        state = self._latest
        return self._cf is not None and self._link_alive and state is not None and state.age(now) < 0.5

    def connect(self, timeout: float) -> None:
        if not timeout > 0:
            raise ValueError(f"connect timeout must be > 0 s, got {timeout}")
        started = time.monotonic()
        deadline = started + timeout
        if self._fresh(started):
            return
        if self._cf is not None and self._link_alive:
            if self._resumed(deadline):
                return
            self._teardown()
            raise LinkError(f"{self.name}: the state stream did not resume within the {timeout:g} s timeout on the "
                            "existing connection; it was closed, and the next connect starts afresh")
        self._teardown()
        _init_cflib_drivers()
        from cflib.crazyflie import Crazyflie

        cf = Crazyflie(rw_cache=self._cache_dir) if self._cache_dir else Crazyflie()
        progress = {"stage": "waiting for the first reply", "packets": 0, "last_packet": None}
        established, fully_connected, failed = threading.Event(), threading.Event(), threading.Event()
        failure: list[str] = []

        def on_packet(_packet) -> None:
            progress["packets"] += 1
            progress["last_packet"] = time.monotonic()

        def on_established(_uri) -> None:
            progress["stage"] = "downloading the log and parameter TOCs"
            established.set()

        def on_connected(_uri) -> None:
            progress["stage"] = "reading the parameter values"

        def on_fully_connected(_uri) -> None:
            fully_connected.set()

        def on_failed(_uri, message) -> None:
            lines = [line.strip() for line in str(message or "").splitlines() if line.strip()]
            failure.append(" - ".join(lines[:2]) if lines else "no reason given")
            failed.set()

        def on_lost(_uri, message) -> None:
            self._link_alive = False
            self._report(f"link lost: {str(message).splitlines()[0] if message else 'no reason given'}")

        cf.packet_received.add_callback(self._guarded("packet counter", on_packet))
        cf.link_established.add_callback(self._guarded("link-established callback", on_established))
        cf.connected.add_callback(self._guarded("connected callback", on_connected))
        cf.fully_connected.add_callback(self._guarded("fully-connected callback", on_fully_connected))
        cf.connection_failed.add_callback(self._guarded("connection-failed callback", on_failed))
        cf.connection_lost.add_callback(self._guarded("connection-lost callback", on_lost))
        cf.add_header_callback(self._guarded("ping echo", self._on_echo), 15, 0)
        cf.packet_sent.add_callback(self._guarded("ping counter", self._on_sent))

        def open_in_worker() -> None:
            try:
                cf.open_link(self.uri)
            except Exception as exc:  # cflib reports most failures through connection_failed
                failure.append(f"{type(exc).__name__}: {exc}")
                failed.set()

        worker = threading.Thread(target=open_in_worker, name="cflib-open-link", daemon=True)
        self._collector = _CflibErrorCollector(self._report)
        logging.getLogger("cflib").addHandler(self._collector)
        worker.start()

        def give_up(reason: str) -> None:
            self._abandon(cf, worker)
            seen = progress["packets"]
            detail = "nothing answered" if seen == 0 else (
                f"{seen} packets received, the last {time.monotonic() - progress['last_packet']:.1f} s ago")
            raise LinkError(f"{self.name}: {reason} within the {timeout:g} s timeout, while {progress['stage']} "
                            f"({detail}); cflib does not retry over UDP, so one lost reply stalls its connection")

        while not (fully_connected.is_set() or failed.is_set()):
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                give_up("no connection")
            fully_connected.wait(min(remaining, 0.05))
        if failed.is_set() and not fully_connected.is_set():
            self._abandon(cf, worker)
            raise LinkError(f"{self.name}: connection failed: {failure[0] if failure else 'unknown reason'}")

        self._cf = cf
        self._link_alive = True
        self._connected_at = time.monotonic()
        progress["stage"] = "starting the state log blocks"
        try:
            self._start_state_stream(cf)
        except Exception as exc:
            self._cf = None
            self._abandon(cf, worker)
            raise LinkError(f"{self.name}: could not start the state log blocks: {exc}") from exc
        progress["stage"] = "waiting for the first state"
        remaining = deadline - time.monotonic()
        if not self._first_state.wait(max(0.0, remaining)):
            self._cf = None
            self._configs = []
            self._link_alive = False
            give_up("no state arrived")

    def _resumed(self, deadline: float) -> bool:
        """Wait until ``deadline`` for the state stream to resume on the connection cflib still holds.

        cflib gives a link up only when its driver says so (the radio after its retries, UDP never),
        so after an outage the same connection carries the log blocks again as soon as the vehicle
        is heard, with no TOC download; a fresh connection would take longer than the vehicle's
        2 s commander watchdog leaves (its first packets lost in the outage stall cflib for good).
        """
        while time.monotonic() < deadline:
            if self._fresh(time.monotonic()):
                return True
            time.sleep(0.01)
        return self._fresh(time.monotonic())

    def _abandon(self, cf, worker: threading.Thread) -> None:
        """Shut a half-open Crazyflie down on a cleanup thread (cflib's threads take up to ~2 s to stop)."""

        def cleanup() -> None:
            worker.join(timeout=10.0)
            self._shutdown(cf)

        threading.Thread(target=cleanup, name="cflib-cleanup", daemon=True).start()
        self._detach_collector()

    @staticmethod
    def _shutdown(cf) -> None:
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

    def _detach_collector(self) -> None:
        if self._collector is not None:
            logging.getLogger("cflib").removeHandler(self._collector)
            self._collector = None

    def _teardown(self, wait: float = 0.0) -> None:
        self._cancel_sequence()
        cf, self._cf = self._cf, None
        self._link_alive = False
        self._latest = None
        self._attitude = None
        self._first_state.clear()
        self._last_stamp = None
        if cf is not None:
            for config in self._configs:
                try:
                    config.delete()
                except Exception:
                    pass
            self._configs = []
            cleanup = threading.Thread(target=self._shutdown, args=(cf,), name="cflib-cleanup", daemon=True)
            cleanup.start()
            cleanup.join(timeout=wait)
        self._detach_collector()

    def close(self) -> None:
        """Release the link without commanding the vehicle (idempotent; waits up to 3 s for cflib's threads)."""
        self._teardown(wait=3.0)

    # --- the state stream --------------------------------------------------------------------------
    def _start_state_stream(self, cf) -> None:
        from cflib.crazyflie.log import LogConfig

        toc = cf.log.toc
        missing = [name for name in _POSITION_BLOCK + _ATTITUDE_BLOCK if toc.get_element_by_complete_name(name) is None]
        if missing:
            raise LinkError(f"the vehicle does not log {', '.join(missing)}")
        position = LogConfig("flightops_position", STATE_PERIOD_MS)
        for name in _POSITION_BLOCK:
            position.add_variable(name, "float")
        self._has_supervisor_info = toc.get_element_by_complete_name("supervisor.info") is not None
        if self._has_supervisor_info:
            position.add_variable("supervisor.info", "uint16_t")
        attitude = LogConfig("flightops_attitude", STATE_PERIOD_MS)
        for name in _ATTITUDE_BLOCK:
            attitude.add_variable(name, "float")
        for name in ("gyro.x", "gyro.y", "gyro.z", "pm.vbat"):
            if toc.get_element_by_complete_name(name) is not None:
                attitude.add_variable(name, "FP16")
        for config, callback in ((attitude, self._on_attitude), (position, self._on_position)):
            cf.log.add_config(config)
            config.data_received_cb.add_callback(self._guarded(f"log block {config.name}", callback))
            config.error_cb.add_callback(self._guarded(
                f"log block {config.name} error", lambda conf, msg: self._report(f"log block {conf.name}: {msg}")))
            config.start()
            self._configs.append(config)

    def _on_attitude(self, timestamp: int, data: dict, config) -> None:
        q = np.array([data["stateEstimate.qw"], data["stateEstimate.qx"], data["stateEstimate.qy"],
                      data["stateEstimate.qz"]], dtype=float)
        norm = np.linalg.norm(q)
        q = q / norm if norm > 0 else np.array([1.0, 0.0, 0.0, 0.0])
        rates = np.radians([data.get("gyro.x", 0.0), data.get("gyro.y", 0.0), data.get("gyro.z", 0.0)])
        self._attitude = (q, rates, float(data.get("pm.vbat", math.nan)))

    def _vehicle_time(self, stamp: int) -> float:
        if self._last_stamp is not None and stamp < self._last_stamp and self._last_stamp - stamp > 1 << 23:
            self._stamp_wraps += 1
        return (stamp + (self._stamp_wraps << 24)) / 1000.0

    def _on_position(self, timestamp: int, data: dict, config) -> None:
        now = time.monotonic()
        if self._last_stamp is not None:
            step = ((timestamp - self._last_stamp) & 0xFFFFFF) / STATE_PERIOD_MS
            periods = int(round(step))
            if 1 <= periods <= 100:
                self._gaps.append((now, 1, periods - 1))
        vehicle_time = self._vehicle_time(timestamp)
        self._last_stamp = timestamp
        while self._gaps and self._gaps[0][0] < now - LOSS_WINDOW_S:
            self._gaps.popleft()
        attitude = self._attitude
        if attitude is None:
            return
        quaternion, rates, vbat = attitude
        bits = int(data["supervisor.info"]) if "supervisor.info" in data else None
        self._supervisor_bits = bits
        state = LinkState(
            received=now, vehicle_time=vehicle_time,
            position=np.array([data["stateEstimate.x"], data["stateEstimate.y"], data["stateEstimate.z"]], dtype=float),
            velocity=np.array([data["stateEstimate.vx"], data["stateEstimate.vy"], data["stateEstimate.vz"]],
                              dtype=float),
            quaternion=quaternion, body_rates=rates, battery_voltage=vbat,
            armed=bool(bits is not None and bits >> 1 & 1),
            landed=None if bits is None else not bool(bits >> 4 & 1),
            mode=_mode_of(bits))
        self._latest = state
        self._state_window.add(now)
        self._first_state.set()

    def latest_state(self) -> LinkState | None:
        return self._latest

    def last_heard(self) -> float | None:
        """Monotonic time of the last ping echo or state from the vehicle (the link's pulse)."""
        latest = self._latest.received if self._latest is not None else None
        heard = self._last_heard
        if latest is None:
            return heard
        return latest if heard is None else max(heard, latest)

    def _on_echo(self, packet) -> None:
        if len(packet.data) != 9:
            return
        header, sent = struct.unpack("<Bd", packet.data)
        if header != 0:
            return
        now = time.monotonic()
        self._last_heard = now
        self._echoes += 1
        self._rtts.append((now, time.time() - sent))
        while self._rtts and self._rtts[0][0] < now - LATENCY_WINDOW_S:
            self._rtts.popleft()

    def _on_sent(self, packet) -> None:
        if packet.port == 15 and packet.channel == 0:
            self._pings_sent += 1

    # --- commands ----------------------------------------------------------------------------------
    def _crazyflie(self):
        cf = self._cf
        if cf is None:
            raise LinkError(f"{self.name}: not connected")
        return cf

    def thrust_command(self, newtons: float) -> int:
        """The 16-bit thrust for ``newtons`` of collective thrust, clamped to 0-60000."""
        command = self._thrust_map.pwm(newtons)
        if command > PWM_MAX_ACCEPTED:
            self._thrust_clamps += 1
            command = PWM_MAX_ACCEPTED
        return int(round(command))

    def send_attitude(self, setpoint: AttitudeSetpoint) -> None:
        self._cancel_sequence()
        values = (setpoint.roll, setpoint.pitch, setpoint.yaw_rate, setpoint.thrust)
        if not all(math.isfinite(v) for v in values):
            raise LinkError(f"{self.name}: refusing a non-finite attitude setpoint {values}")
        roll, pitch, yaw_rate = setpoint.roll, setpoint.pitch, setpoint.yaw_rate
        state = self._latest
        if state is not None and math.isfinite(setpoint.yaw):
            # the firmware applies roll and pitch at its own heading, and takes yaw as a rate (heading.py)
            heading = yaw_of(state.quaternion)
            roll, pitch = tilt_at_heading(roll, pitch, setpoint.yaw, heading)
            yaw_rate += heading_rate(setpoint.yaw, heading)
        cf = self._crazyflie()
        cf.commander.send_setpoint(math.degrees(roll), math.degrees(pitch), math.degrees(yaw_rate),
                                   self.thrust_command(setpoint.thrust))
        self._command_window.add(time.monotonic())

    def send_full_state(self, setpoint: FullStateSetpoint) -> None:
        self._cancel_sequence()
        vectors = [np.asarray(v, dtype=float).reshape(3) for v in
                   (setpoint.position, setpoint.velocity, setpoint.acceleration)]
        for label, vector in zip(("position", "velocity", "acceleration"), vectors):
            if not np.all(np.isfinite(vector)) or np.any(np.abs(vector) * 1000.0 > 32767):
                raise LinkError(f"{self.name}: full-state {label} {vector.tolist()} is not finite or exceeds the "
                                "packet's +-32.767 (m, m/s, m/s^2 in int16 thousandths)")
        if not math.isfinite(setpoint.yaw):
            raise LinkError(f"{self.name}: refusing a non-finite yaw")
        half = setpoint.yaw / 2.0
        cf = self._crazyflie()
        cf.commander.send_full_state_setpoint(vectors[0], vectors[1], vectors[2],
                                              [0.0, 0.0, math.sin(half), math.cos(half)], 0.0, 0.0, 0.0)
        self._command_window.add(time.monotonic())

    def _hand_over_to_high_level(self, cf) -> None:
        # A streamed setpoint outranks the high-level commander until told the stream has stopped.
        cf.commander.send_notify_setpoint_stop(0)

    def takeoff(self, height: float, duration: float) -> None:
        self._cancel_sequence()
        if not (math.isfinite(height) and height > 0 and duration > 0):
            raise LinkError(f"{self.name}: take-off needs a height > 0 m and a duration > 0 s")
        cf = self._crazyflie()
        state = self._latest
        self._ground_z = float(state.position[2]) if state is not None else 0.0
        self._hand_over_to_high_level(cf)
        cf.high_level_commander.takeoff(self._ground_z + height, duration, yaw=None)

    def land(self, duration: float) -> None:
        self._cancel_sequence()
        if not duration > 0:
            raise LinkError(f"{self.name}: landing needs a duration > 0 s")
        cf = self._crazyflie()
        self._hand_over_to_high_level(cf)
        cf.high_level_commander.land(self._ground_z if self._ground_z is not None else 0.0, duration, yaw=None)

    def trajectory_capacity(self) -> int:
        """How many poly4d pieces the vehicle's trajectory memory holds (31 on a Crazyflie 2.1)."""
        return self._trajectory_memory(self._crazyflie()).size // POLY4D_BYTES

    def _trajectory_memory(self, cf):
        from cflib.crazyflie.mem import MemoryElement

        memories = cf.mem.get_mems(MemoryElement.TYPE_TRAJ)
        if not memories:
            raise LinkError(f"{self.name}: the vehicle has no trajectory memory")
        return memories[0]

    def upload_trajectory(self, pieces: Sequence[TrajectoryPiece], timeout: float) -> None:
        """Write the trajectory into the trajectory memory; split it when it does not fit.

        A trajectory longer than the memory is flown double-buffered (:func:`~flightops.fly.pieces.
        split_for_memory`): its first two chunks are written now, one per half of the memory, and
        :meth:`start_trajectory` starts a sequencer that switches to the next chunk when one ends and
        writes the chunk after it into the half just flown. Refused (LinkError) when it cannot be
        split: a stretch between two holds longer than half the memory.
        """
        from flightops.fly.pieces import SplitRefused, split_for_memory

        cf = self._crazyflie()
        memory = self._trajectory_memory(cf)
        capacity = memory.size // POLY4D_BYTES
        if not pieces:
            raise LinkError(f"{self.name}: an empty trajectory cannot be uploaded")
        for index, piece in enumerate(pieces):
            coefficients = np.asarray(piece.coefficients, dtype=float)
            if coefficients.shape != (4, 8) or not np.all(np.isfinite(coefficients)):
                raise LinkError(f"{self.name}: trajectory piece {index} needs finite coefficients of shape (4, 8)")
            if not (math.isfinite(piece.duration) and piece.duration > 0):
                raise LinkError(f"{self.name}: trajectory piece {index} has duration {piece.duration}, expected > 0 s")
        try:
            chunks = split_for_memory(list(pieces), capacity)
        except SplitRefused as exc:
            raise LinkError(f"{self.name}: the trajectory has {len(pieces)} poly4d pieces but the Crazyflie's "
                            f"{memory.size}-byte trajectory memory holds {capacity} ({POLY4D_BYTES} bytes each), and "
                            f"it cannot be split into uploads in flight: {exc}; fly it with --control onboard") from None
        self._cancel_sequence()
        self._chunks = chunks
        self._buffer_pieces = capacity if len(chunks) == 1 else capacity // 2
        for k in range(min(2, len(chunks))):
            self._write_chunk(cf, memory, k, timeout)
        self._uploaded_pieces = len(pieces)

    def _write_chunk(self, cf, memory, k: int, timeout: float) -> None:
        """Write chunk ``k`` into buffer ``k % 2`` and define it as trajectory ``TRAJECTORY_ID + k % 2``."""
        from cflib.crazyflie.mem import Poly4D

        pieces = self._chunks[k].pieces
        poly = [Poly4D(float(piece.duration), *(Poly4D.Poly(list(map(float, row)))
                                                for row in np.asarray(piece.coefficients, dtype=float)))
                for piece in pieces]
        done = threading.Event()
        outcome: list[bool] = []

        def finished(*_args) -> None:
            outcome.append(True)
            done.set()

        def failed(*_args) -> None:
            outcome.append(False)
            done.set()

        offset = (k % 2) * self._buffer_pieces * POLY4D_BYTES
        memory.trajectory = poly
        memory.write_data(self._guarded("trajectory upload", finished), self._guarded("trajectory upload", failed),
                          start_addr=offset)
        if not done.wait(timeout):
            raise LinkError(f"{self.name}: the trajectory upload did not finish within {timeout:g} s (a lost "
                            "acknowledgement stalls cflib's memory writes; reconnect before retrying)")
        if not outcome[0]:
            raise LinkError(f"{self.name}: the vehicle refused the trajectory upload")
        cf.high_level_commander.define_trajectory(TRAJECTORY_ID + k % 2, offset, len(poly))

    def start_trajectory(self) -> None:
        """Start the uploaded trajectory (world coordinates); a split one goes on in a sequencer thread."""
        cf = self._crazyflie()
        if not self._uploaded_pieces:
            raise LinkError(f"{self.name}: no trajectory uploaded")
        self._cancel_sequence()
        self._hand_over_to_high_level(cf)
        cf.high_level_commander.start_trajectory(TRAJECTORY_ID, 1.0, relative_position=False)
        self._chunks_started = 1
        if len(self._chunks) > 1:
            cancel = threading.Event()
            self._sequence_cancel = cancel
            thread = threading.Thread(target=self._run_sequence, args=(cf, time.monotonic(), cancel),
                                      name="cflib-trajectory-sequencer", daemon=True)
            self._sequencer = thread
            thread.start()

    def _run_sequence(self, cf, started: float, cancel: threading.Event) -> None:
        """Start chunk k at its time, then write chunk k + 1 into the half chunk k - 1 was flown from."""
        memory = self._trajectory_memory(cf)
        chunks = self._chunks
        for k in range(1, len(chunks)):
            chunk = chunks[k]
            if cancel.wait(max(0.0, started + chunk.t0 - time.monotonic())):
                return
            try:
                with self._sequence_lock:  # never after a command that took the vehicle over
                    if cancel.is_set():
                        return
                    cf.high_level_commander.start_trajectory(TRAJECTORY_ID + k % 2, 1.0, relative_position=False)
                self._chunks_started = k + 1
                if k + 1 < len(chunks):
                    self._write_chunk(cf, memory, k + 1, timeout=max(0.5, 0.8 * chunk.duration))
            except Exception as exc:  # the vehicle holds the end of the chunk it flies; the executor sees it
                self._report(f"trajectory chunk {k + 1} of {len(self._chunks)}: {exc}; the vehicle will hold the "
                             "end of the chunk it is flying")
                return

    def _cancel_sequence(self) -> None:
        """Stop switching trajectory chunks (any other command takes the vehicle over)."""
        with self._sequence_lock:
            cancel = self._sequence_cancel
            if cancel is not None:
                cancel.set()
                self._sequence_cancel = None

    def arm(self, timeout: float) -> None:
        cf = self._crazyflie()
        deadline = time.monotonic() + timeout
        cf.commander.send_setpoint(0.0, 0.0, 0.0, 0)  # the firmware's thrust lock opens on a zero-thrust setpoint
        if not self._has_supervisor_info:
            cf.supervisor.send_arming_request(True)
            self._report("the vehicle does not log supervisor.info; arming sent but not confirmed")
            return
        while True:
            bits = self._supervisor_bits
            if bits is not None and bits >> 6 & 1:
                raise LinkError(f"{self.name}: the Crazyflie is locked (after an emergency stop, a tumble or a "
                                "watchdog timeout in flight): restart it")
            if bits is not None and bits >> 1 & 1:
                return
            if time.monotonic() >= deadline:
                shown = ", ".join(decode_supervisor_bits(bits)) if bits is not None else "no state"
                raise LinkError(f"{self.name}: not armed within {timeout:g} s (supervisor: {shown})")
            cf.supervisor.send_arming_request(True)
            time.sleep(min(0.2, max(0.0, deadline - time.monotonic())))

    def disarm(self, timeout: float) -> None:
        """Stop the motors and disarm, without locking the Crazyflie.

        The supervisor counts the vehicle as flying until its motors have been off for 2 s (the
        firmware's is-flying hysteresis), and in that state both a disarm request and a commander
        watchdog timeout (no setpoint for 2 s) are an exception in flight: free fall, then locked
        until a reboot. So zero-thrust setpoints are streamed (motors off, watchdog fed) until the
        supervisor stops reporting "flying", and only then is the disarm asked for. A brushed
        Crazyflie re-arms itself at once (auto-arming): stopped motors are all we can ask of it.
        """
        cf = self._crazyflie()
        deadline = time.monotonic() + timeout
        cf.commander.send_setpoint(0.0, 0.0, 0.0, 0)
        if not self._has_supervisor_info:
            cf.supervisor.send_arming_request(False)
            return
        while True:
            bits = self._supervisor_bits
            if bits is not None and not bits >> 4 & 1:
                break
            if time.monotonic() >= deadline:
                raise LinkError(f"{self.name}: the supervisor still reports flying {timeout:g} s after the motors "
                                "stopped; not disarmed (a disarm while flying locks the Crazyflie)")
            time.sleep(0.05)
            cf.commander.send_setpoint(0.0, 0.0, 0.0, 0)
        cf.commander.send_stop_setpoint()
        cf.supervisor.send_arming_request(False)
        while time.monotonic() < deadline:
            bits = self._supervisor_bits
            if bits is not None and (not bits >> 1 & 1 or bits >> 2 & 1):
                return
            time.sleep(0.05)

    def emergency_stop(self) -> None:
        self._cancel_sequence()
        cf = self._cf
        if cf is None:
            return
        for _ in range(2):  # no acknowledgement exists; send twice against a lost packet
            cf.supervisor.send_emergency_stop()
            cf.commander.send_stop_setpoint()

    # --- statistics --------------------------------------------------------------------------------
    def stats(self) -> LinkStats:
        now = time.monotonic()
        received = sum(g[1] for g in self._gaps)
        lost = sum(g[2] for g in self._gaps)
        rtts = [rtt for _, rtt in self._rtts]
        extra = {
            "rtt_p50_s": statistics.median(rtts) if rtts else math.nan,
            "rtt_max_s": max(rtts) if rtts else math.nan,
            "pings_sent": self._pings_sent, "echoes": self._echoes,
            "thrust_clamps": self._thrust_clamps,
            "trajectory_chunks": len(self._chunks), "trajectory_chunks_started": self._chunks_started,
            "supervisor": decode_supervisor_bits(self._supervisor_bits) if self._supervisor_bits is not None else [],
            "link_alive": self._link_alive,
        }
        return LinkStats(
            state_rate_hz=self._state_window.rate(now, self._connected_at),
            command_rate_hz=self._command_window.rate(now, self._connected_at),
            latency_s=statistics.median(rtts) / 2.0 if rtts else math.nan,
            loss=lost / (received + lost) if received + lost else math.nan,
            extra=extra)


def default_toc_cache() -> str | None:
    """The folder cflib caches TOCs in: ``$XDG_CACHE_HOME/flightops/cflib-toc`` (``~/.cache`` by default).

    cflib keys each cached TOC by the CRC the vehicle reports, so a firmware with other variables is
    downloaded afresh. With the cache, a connect (and a reconnect over the radio after an outage)
    skips the TOC download: hundreds of packets, seconds on a busy channel, longer than the
    firmware's 2 s commander watchdog. None (no cache) if the folder cannot be made.
    """
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    folder = os.path.join(base, "flightops", "cflib-toc")
    try:
        os.makedirs(folder, exist_ok=True)
    except OSError as exc:
        logger.warning("no TOC cache (%s): every connect downloads the TOCs", exc)
        return None
    return folder


def open_cflib_link(uri: str, profile: object = None) -> CflibLink:
    """A (not yet connected) :class:`CflibLink` for a cflib URI, caching TOCs (:func:`default_toc_cache`);
    InputError for a malformed one."""
    return CflibLink(uri, profile, cache_dir=default_toc_cache())
