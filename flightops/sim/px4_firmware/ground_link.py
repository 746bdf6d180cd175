"""The radio between PX4 SITL's onboard MAVLink link and the ground station, with the fault plan on it.

PX4 instance ``i`` sends its onboard link to UDP ``14540 + i`` from ``14580 + i``. This relay takes that
port, so the firmware talks to it, and meets the ground station as the simulated PX4 does
(:class:`~flightops.sim.px4.transport.UdpTransport`: sending to ``host:port``, 14540 by default, for
``udpin://`` clients, or listening there for ``udpout://`` ones), with loss, latency, jitter and cuts.
A *stall* of the fault plan stops the estimate streams (the messages in :data:`STATE_MESSAGES`) from
PX4 to the ground while the rest of the link works, as a hung estimator output would.

PX4 packs several MAVLink frames into one datagram, so a stall filters frame by frame
(:func:`split_frames`).

Only PX4's own socket (``127.0.0.1:14580 + i``) is relayed. ``14540 + i`` is also where a simulated fleet
on PX4's instance ports (``flightops sim px4 --count N``) or anyone else's vehicle sends. Relayed, a
stranger's stream would reach the ground as PX4's, and taken as the firmware's address, the stranger would
get the ground's commands (its arming, its parameter writes). Strangers are counted in
``foreign_datagrams`` and dropped.
"""

from __future__ import annotations

import logging
import socket
import threading
import time
from typing import Callable

import numpy as np

from flightops.sim.faults import FaultPlan
from flightops.sim.px4.transport import UdpTransport

log = logging.getLogger(__name__)

#: MAVLink message ids of the estimate streams a stall stops: ATTITUDE, ATTITUDE_QUATERNION,
#: LOCAL_POSITION_NED, GLOBAL_POSITION_INT, ODOMETRY
STATE_MESSAGES = frozenset({30, 31, 32, 33, 331})


def split_frames(datagram: bytes) -> list[tuple[int | None, bytes]]:
    """The MAVLink frames of a datagram as (message id, frame bytes); a tail that is no whole frame is
    kept as one (None, bytes) piece, so nothing is lost by splitting."""
    frames, offset, n = [], 0, len(datagram)
    while offset < n:
        magic = datagram[offset]
        if magic == 0xFD and offset + 10 <= n:
            length = datagram[offset + 1]
            size = 12 + length + (13 if datagram[offset + 2] & 0x01 else 0)
            msgid = int.from_bytes(datagram[offset + 7:offset + 10], "little")
        elif magic == 0xFE and offset + 6 <= n:
            size = 8 + datagram[offset + 1]
            msgid = datagram[offset + 5]
        else:
            frames.append((None, datagram[offset:]))
            break
        if offset + size > n:
            frames.append((None, datagram[offset:]))
            break
        frames.append((msgid, datagram[offset:offset + size]))
        offset += size
    return frames


def without_state(datagram: bytes) -> bytes:
    """The datagram with its estimate-stream frames taken out (b"" if nothing is left)."""
    return b"".join(frame for msgid, frame in split_frames(datagram) if msgid not in STATE_MESSAGES)


class GroundLink:
    """Relay PX4 instance ``instance``'s onboard link to a ground station at ``host:port`` through the faults.

    ``fault_time()`` gives the plan's time (s since the first arming; None before it); ``rng`` draws the
    losses and delays.
    """

    def __init__(self, onboard_remote: int, onboard_local: int, host: str, port: int, listen: bool,
                 faults: FaultPlan, rng: np.random.Generator, fault_time: Callable[[], float | None]):
        self._faults = faults
        self._fault_time = fault_time
        self._cut_until = 0.0  # monotonic s: cut until then (cut_for)
        self._firmware = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._firmware.bind(("127.0.0.1", onboard_remote))
        self._firmware.settimeout(0.05)
        self._firmware_address = ("127.0.0.1", onboard_local)
        self._ground = UdpTransport(host, port, listen, self._to_firmware, faults, rng, is_cut=self._is_cut,
                                    link_time=lambda: self._fault_time() or 0.0)
        self.stalled_frames = 0
        self.foreign_datagrams = 0
        self._running = True
        self._thread = threading.Thread(target=self._from_firmware_loop, name="px4-firmware-ground-link",
                                        daemon=True)
        self._thread.start()

    @property
    def counters(self):
        return self._ground.counters

    @property
    def ground_address(self) -> tuple:
        """Our socket towards the ground station (host, port)."""
        return self._ground.local_address

    def cut_for(self, duration: float) -> None:
        """Cut the link from now for ``duration`` s (on top of the fault plan's cuts)."""
        self._cut_until = max(self._cut_until, time.monotonic() + float(duration))

    def _is_cut(self) -> bool:
        return time.monotonic() < self._cut_until or self._faults.is_cut(self._fault_time())

    def _to_firmware(self, datagram: bytes, _address) -> None:
        try:
            self._firmware.sendto(datagram, self._firmware_address)
        except OSError as exc:  # PX4 not yet listening
            log.debug("to PX4's onboard link: %s", exc)

    def _from_firmware_loop(self) -> None:
        while self._running:
            try:
                datagram, address = self._firmware.recvfrom(65535)
            except socket.timeout:
                continue
            except OSError:
                if not self._running:
                    return
                continue
            if address != self._firmware_address:
                if not self.foreign_datagrams:
                    log.warning("PX4's onboard port %d: dropping datagrams from %s:%d, which is not PX4 (%s:%d)",
                                self._firmware.getsockname()[1], *address, *self._firmware_address)
                self.foreign_datagrams += 1
                continue
            if self._faults.is_stalled(self._fault_time()):
                kept = without_state(datagram)
                self.stalled_frames += len(split_frames(datagram)) - len(split_frames(kept)) if kept else 1
                if not kept:
                    continue
                datagram = kept
            self._ground.send(datagram)

    def close(self) -> None:
        self._running = False
        self._thread.join(timeout=1.0)
        self._ground.close()
        self._firmware.close()
