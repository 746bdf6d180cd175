"""The Crazyflie's state stream: two log blocks at 100 Hz decoded into :class:`~flightops.fly.link.LinkState`.

The blocks (26 bytes each at most): ``stateEstimate.x/y/z/vx/vy/vz`` with ``supervisor.info``, and
``stateEstimate.qx/qy/qz/qw`` with ``gyro.x/y/z`` and ``pm.vbat`` fetched as FP16 (0.06 deg/s and 2 mV
resolution where they sit). A state is published when the position block arrives, with the latest
attitude block. The Crazyflie's world frame is whatever its positioning system defines (x, y
horizontal, z up), taken as ENU; its body frame is FLU. Each state carries the vehicle's own log
timestamp (``vehicle_time``, unwrapped from its 24 bits) beside the host's receive time.

``supervisor.info`` bits: 0 can be armed, 1 armed, 2 auto-armed, 3 can fly, 4 flying, 5 tumbled,
6 locked, 7 crashed, 8 high-level commander active, 9 its trajectory finished, 10 it is disabled.
"""

from __future__ import annotations

import math
import threading
import time
from typing import Callable

import numpy as np

from flightops.fly.link import LinkError, LinkState
from flightops.fly.links.cflib_stats import LinkStatistics

STATE_PERIOD_MS = 10
POSITION_BLOCK = ("stateEstimate.x", "stateEstimate.y", "stateEstimate.z",
                  "stateEstimate.vx", "stateEstimate.vy", "stateEstimate.vz")
ATTITUDE_BLOCK = ("stateEstimate.qx", "stateEstimate.qy", "stateEstimate.qz", "stateEstimate.qw")
SUPERVISOR_BITS = ("can be armed", "armed", "auto-armed", "can fly", "flying", "tumbled", "locked", "crashed",
                   "hl_active", "hl_finished", "hl_disabled")
BIT_ARMED, BIT_AUTO_ARMED, BIT_FLYING, BIT_LOCKED = 1, 2, 4, 6


def decode_supervisor_bits(bits: int) -> list[str]:
    return [name for index, name in enumerate(SUPERVISOR_BITS) if bits >> index & 1]


def mode_of(bits: int | None) -> str:
    if bits is None:
        return ""
    names = decode_supervisor_bits(bits)
    return "|".join(name for name in names if name not in ("can be armed", "can fly")) or "idle"


class StateStream:
    """The log blocks of one connection and the newest state they gave.

    ``guarded(what, callback)`` wraps a callback so that its exceptions are reported, not lost in
    cflib's log; ``report(message)`` reports a log block's error.
    """

    def __init__(self, statistics: LinkStatistics, guarded: Callable, report: Callable[[str], None]):
        self._statistics = statistics
        self._guarded = guarded
        self._report = report
        self._configs: list = []
        self._attitude: tuple[np.ndarray, np.ndarray, float] | None = None
        self._stamp_wraps = 0
        self._last_stamp: int | None = None
        self.latest: LinkState | None = None
        self.supervisor_bits: int | None = None
        self.has_supervisor_info = False
        self.first_state = threading.Event()

    def start(self, cf) -> None:
        """Add and start the two blocks (LinkError if the vehicle does not log what they need)."""
        from cflib.crazyflie.log import LogConfig

        toc = cf.log.toc
        missing = [name for name in POSITION_BLOCK + ATTITUDE_BLOCK if toc.get_element_by_complete_name(name) is None]
        if missing:
            raise LinkError(f"the vehicle does not log {', '.join(missing)}")
        self.reset()
        self._statistics.restart()
        position = LogConfig("flightops_position", STATE_PERIOD_MS)
        for name in POSITION_BLOCK:
            position.add_variable(name, "float")
        self.has_supervisor_info = toc.get_element_by_complete_name("supervisor.info") is not None
        if self.has_supervisor_info:
            position.add_variable("supervisor.info", "uint16_t")
        attitude = LogConfig("flightops_attitude", STATE_PERIOD_MS)
        for name in ATTITUDE_BLOCK:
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

    def stop(self) -> None:
        """Delete the blocks (best effort: the link may be gone)."""
        for config in self._configs:
            try:
                config.delete()
            except Exception:
                pass
        self._configs = []

    def reset(self) -> None:
        self.latest = None
        self._attitude = None
        self._last_stamp = None
        self.first_state.clear()

    def fresh(self, now: float, within: float = 0.5) -> bool:
        state = self.latest
        return state is not None and state.age(now) < within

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
        self._last_stamp = stamp
        return (stamp + (self._stamp_wraps << 24)) / 1000.0

    def _on_position(self, timestamp: int, data: dict, config) -> None:
        now = time.monotonic()
        self._statistics.state_received(now, timestamp)
        vehicle_time = self._vehicle_time(timestamp)
        attitude = self._attitude
        if attitude is None:
            return
        quaternion, rates, vbat = attitude
        bits = int(data["supervisor.info"]) if "supervisor.info" in data else None
        self.supervisor_bits = bits
        self.latest = LinkState(
            received=now, vehicle_time=vehicle_time,
            position=np.array([data["stateEstimate.x"], data["stateEstimate.y"], data["stateEstimate.z"]], dtype=float),
            velocity=np.array([data["stateEstimate.vx"], data["stateEstimate.vy"], data["stateEstimate.vz"]],
                              dtype=float),
            quaternion=quaternion, body_rates=rates, battery_voltage=vbat,
            armed=bool(bits is not None and bits >> BIT_ARMED & 1),
            landed=None if bits is None else not bool(bits >> BIT_FLYING & 1),
            mode=mode_of(bits))
        self.first_state.set()
