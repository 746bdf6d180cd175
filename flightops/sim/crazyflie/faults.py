"""The simulated Crazyflie's fault injector: a :class:`~flightops.sim.faults.FaultPlan` on its radio link.

The plan (what goes wrong and when) is the one every simulated vehicle takes; here its fault time
counts from when the plan is applied (the peer's start, or ``SimulatedCrazyflie.set_faults``). A
:class:`FaultInjector` applies it to the datagrams crossing the simulated radio link and to the
vehicle, and counts what it did so a test can check the link lost what was asked. What the plan's
faults are on a Crazyflie:

- loss, latency, jitter, cuts: on every datagram, in either direction (a jitter may reorder them);
  the vehicle keeps flying a cut on its last setpoint and its own watchdog;
- stalls: the log blocks stop while everything else (ping echoes, commanders) carries on: a stalled
  state estimate or log task, which the ground must tell from a lost link;
- silent_after (the Crazyflie's own fault): the vehicle drops everything it would send after this
  many replies: a vehicle that dies part-way through the connection sequence;
- sags and pushes: on the physics core.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass, field

import numpy as np

from flightops.sim.faults import WIRE_FAULTS, FaultPlan

#: What the simulated Crazyflie models of a fault plan.
CRAZYFLIE_FAULTS = (*WIRE_FAULTS, "silent_after")


@dataclass
class LinkCounters:
    """What crossed the simulated link: datagrams received/sent and those the faults dropped."""

    received: int = 0
    dropped_in: int = 0
    sent: int = 0
    dropped_out: int = 0
    by_port_in: dict = field(default_factory=dict)

    def copy(self) -> "LinkCounters":
        return LinkCounters(self.received, self.dropped_in, self.sent, self.dropped_out, dict(self.by_port_in))


class FaultInjector:
    """Applies a :class:`FaultPlan` on a clock (seconds, the peer's monotonic time); thread-safe."""

    def __init__(self, plan: FaultPlan, now: float):
        self._lock = threading.Lock()
        self.counters = LinkCounters()
        self._apply(plan, now)

    def _apply(self, plan: FaultPlan, now: float) -> None:
        plan.require_only(CRAZYFLIE_FAULTS, "the simulated Crazyflie")
        self.plan = plan
        self._origin = now
        self._rng = np.random.default_rng(plan.seed)
        self._replies = 0

    def replace(self, plan: FaultPlan, now: float) -> None:
        """Switch to ``plan``; its times count from ``now``."""
        with self._lock:
            self._apply(plan, now)

    def _elapsed(self, now: float) -> float:
        return now - self._origin

    def is_cut(self, now: float) -> bool:
        with self._lock:
            return self.plan.is_cut(self._elapsed(now))

    def log_stalled(self, now: float) -> bool:
        """True while the log blocks are stalled (the link itself still works)."""
        with self._lock:
            return self.plan.is_stalled(self._elapsed(now))

    def admit_inbound(self, now: float, port: int | None = None) -> bool:
        """Count a datagram arriving at the vehicle; False when the faults drop it."""
        with self._lock:
            elapsed = self._elapsed(now)
            if self.plan.is_cut(elapsed) or self.plan.drops(elapsed, self._rng):
                self.counters.dropped_in += 1
                return False
            self.counters.received += 1
            if port is not None:
                self.counters.by_port_in[port] = self.counters.by_port_in.get(port, 0) + 1
            return True

    def admit_outbound(self, now: float) -> bool:
        """Count a datagram the vehicle sends; False when the faults drop it."""
        with self._lock:
            plan, elapsed = self.plan, self._elapsed(now)
            silent = plan.silent_after is not None and self._replies >= plan.silent_after
            if silent or plan.is_cut(elapsed) or plan.drops(elapsed, self._rng):
                self.counters.dropped_out += 1
                return False
            self._replies += 1
            self.counters.sent += 1
            return True

    def delay(self, now: float) -> float:
        """The one-way delay (s) of a datagram crossing now."""
        with self._lock:
            return self.plan.delay(self._elapsed(now), self._rng)

    def battery_offset(self, now: float) -> float:
        """Volts to subtract from the battery voltage now (>= 0)."""
        with self._lock:
            plan, elapsed = self.plan, self._elapsed(now)
        return plan.voltage_drop_at(elapsed)

    def disturbance(self, now: float) -> np.ndarray:
        """The external force (N, world ENU) to apply now."""
        with self._lock:
            plan, elapsed = self.plan, self._elapsed(now)
        return plan.push_at(elapsed)

    def snapshot(self) -> LinkCounters:
        with self._lock:
            return self.counters.copy()
