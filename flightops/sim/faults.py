"""What goes wrong on a simulated vehicle, and when: one fault plan for every simulated vehicle.

The simulated Crazyflie (CRTP over UDP, :mod:`flightops.sim.crazyflie`), the simulated PX4
(MAVLink over UDP, :mod:`flightops.sim.px4`) and the in-process link (``--link sim``,
:mod:`flightops.fly.links.sim_link`) take the same frozen :class:`FaultPlan`. Its times are seconds
of *fault time*, whose origin each vehicle states: the Crazyflie's is when the plan is applied (its
start, or ``set_faults``), the PX4's its first arming (a connection takes a variable time to come
up on a loaded machine), the in-process link's the start of the simulation.

Every timed fault has a start and a duration (``math.inf``: to the end), in a :class:`Window` or,
for a fault with a value, in the same two fields beside it (a battery sag: a start and a ramp):

- ``loss``: each datagram, either direction, is dropped with this probability (during ``loss_during``);
- ``latency``, ``jitter``: every datagram is delivered ``latency`` plus a uniform draw in
  ``[0, jitter]`` seconds late, each direction (during ``delay_during``);
- ``cuts``: nothing crosses the link;
- ``stalls``: the state stream stops while the link stays up (the Crazyflie's log blocks, the PX4's
  estimate streams, the in-process link's published state): a stale estimate, not a lost link;
- ``sags``: the battery voltage falls by ``volts`` from ``start``, reached linearly over ``ramp``
  seconds, and stays down (a sag has no end; several add up);
- ``pushes``: an external force (N, world ENU) from ``start`` for ``duration`` (several add up).

The rest exists on one vehicle only: ``silent_after`` (the Crazyflie stops answering after this
many replies: a vehicle that dies part-way through the connection), ``refuse_arming`` and
``refuse_modes`` (the PX4 fails its pre-arm checks, or rejects DO_SET_MODE to these modes). A
vehicle given a fault it does not model refuses the plan (:meth:`FaultPlan.require_only`) rather
than ignore it. The loss and jitter draws come from a ``numpy.random.Generator`` the vehicle seeds
with ``seed``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np

from flightops.errors import InputError


def _check_timing(owner: str, start: float, duration: float) -> None:
    if not (math.isfinite(start) and start >= 0.0):
        raise InputError("fault plan", f"{owner}.start", "seconds >= 0", start)
    if not duration >= 0.0:  # also refuses NaN; inf is "to the end"
        raise InputError("fault plan", f"{owner}.duration", "seconds >= 0 (inf: to the end)", duration)


def _within(start: float, duration: float, t: float | None) -> bool:
    return t is not None and start <= t < start + duration


@dataclass(frozen=True)
class Window:
    """From ``start`` for ``duration`` seconds of fault time (``inf``: to the end)."""

    start: float = 0.0
    duration: float = math.inf

    def __post_init__(self) -> None:
        _check_timing("window", self.start, self.duration)

    def contains(self, t: float | None) -> bool:
        """Whether fault time ``t`` (s; None: the clock has not started) lies in the window."""
        return _within(self.start, self.duration, t)


#: The whole run.
ALWAYS = Window()


@dataclass(frozen=True)
class BatterySag:
    """The pack voltage falls by ``volts`` (V) from ``start``, linearly over ``ramp`` s, and stays down."""

    volts: float
    start: float = 0.0
    ramp: float = 0.0

    def __post_init__(self) -> None:
        _check_timing("sag", self.start, math.inf)
        if not (math.isfinite(self.volts) and self.volts >= 0.0):
            raise InputError("fault plan", "sag.volts", "volts >= 0", self.volts)
        if not (math.isfinite(self.ramp) and self.ramp >= 0.0):
            raise InputError("fault plan", "sag.ramp", "seconds >= 0", self.ramp)

    def drop_at(self, t: float | None) -> float:
        """Volts off the pack at fault time ``t`` (s)."""
        if t is None or t < self.start:
            return 0.0
        if self.ramp <= 0.0:
            return self.volts
        return self.volts * min(1.0, (t - self.start) / self.ramp)


@dataclass(frozen=True)
class Push:
    """An external force (N, world ENU, three values) from ``start`` for ``duration`` seconds."""

    force: tuple[float, float, float]
    start: float = 0.0
    duration: float = math.inf

    def __post_init__(self) -> None:
        _check_timing("push", self.start, self.duration)
        force = tuple(float(f) for f in self.force)
        if len(force) != 3 or not all(math.isfinite(f) for f in force):
            raise InputError("fault plan", "push.force", "three finite forces (N, world ENU)", self.force)
        object.__setattr__(self, "force", force)

    def active(self, t: float | None) -> bool:
        return _within(self.start, self.duration, t)


@dataclass(frozen=True)
class FaultPlan:
    """What goes wrong on a simulated vehicle, and when (see the module docstring).

    loss: probability (0..1) that a datagram is dropped, each direction independently, during
    ``loss_during``; latency: one-way delay (s) of every datagram, plus a uniform draw in
    ``[0, jitter]`` s, during ``delay_during``; cuts, stalls: windows of a cut link and of a stalled
    state stream; sags, pushes: battery sags and external forces; seed: the loss and jitter draws.
    Vehicle-specific: silent_after (Crazyflie: replies before it stops answering), refuse_arming
    and refuse_modes (PX4: the pre-arm checks fail; DO_SET_MODE to these PX4 mode names, such as
    ``OFFBOARD`` or ``AUTO.MISSION``, is rejected).
    """

    loss: float = 0.0
    loss_during: Window = ALWAYS
    latency: float = 0.0
    jitter: float = 0.0
    delay_during: Window = ALWAYS
    cuts: tuple[Window, ...] = ()
    stalls: tuple[Window, ...] = ()
    sags: tuple[BatterySag, ...] = ()
    pushes: tuple[Push, ...] = ()
    seed: int = 0
    # --- faults one vehicle only has
    silent_after: int | None = None
    refuse_arming: bool = False
    refuse_modes: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if not 0.0 <= self.loss <= 1.0:  # also refuses NaN
            raise InputError("fault plan", "loss", "a probability in [0, 1]", self.loss)
        for name in ("latency", "jitter"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise InputError("fault plan", name, "a delay in seconds >= 0", value)
        if self.silent_after is not None and self.silent_after < 0:
            raise InputError("fault plan", "silent_after", "a number of replies >= 0", self.silent_after)
        for name in ("cuts", "stalls", "sags", "pushes", "refuse_modes"):
            object.__setattr__(self, name, tuple(getattr(self, name)))

    # ------------------------------------------------------------------ what a vehicle models

    def faults_in_use(self) -> tuple[str, ...]:
        """The names of the faults this plan sets (its fields away from their defaults; not ``seed``)."""
        quiet = FaultPlan()
        timing = {"loss_during": "loss", "delay_during": "latency"}
        used = []
        for f in fields(self):
            name = timing.get(f.name, f.name)
            if f.name != "seed" and getattr(self, f.name) != getattr(quiet, f.name) and name not in used:
                used.append(name)
        return tuple(used)

    def require_only(self, supported: tuple[str, ...], vehicle: str) -> None:
        """InputError naming the faults of this plan that ``vehicle`` does not model (``supported``: those it does)."""
        unsupported = [name for name in self.faults_in_use() if name not in supported]
        if unsupported:
            raise InputError("fault plan", ", ".join(unsupported), f"faults {vehicle} models ({', '.join(supported)})",
                             "faults of another vehicle")

    # ------------------------------------------------------------------ the faults at fault time t (s)

    def is_cut(self, t: float | None) -> bool:
        """Whether the link is cut at fault time ``t`` (None: the clock has not started: never)."""
        return any(cut.contains(t) for cut in self.cuts)

    def is_stalled(self, t: float | None) -> bool:
        """Whether the state stream is stalled at fault time ``t`` (the link itself works)."""
        return any(stall.contains(t) for stall in self.stalls)

    def voltage_drop_at(self, t: float | None) -> float:
        """Volts taken off the pack at fault time ``t`` (>= 0)."""
        return sum(sag.drop_at(t) for sag in self.sags) if self.sags else 0.0

    def push_at(self, t: float | None) -> np.ndarray:
        """The external force (N, world ENU, shape (3,)) at fault time ``t``."""
        force = np.zeros(3)
        for push in self.pushes:
            if push.active(t):
                force += np.asarray(push.force, dtype=float)
        return force

    def drops(self, t: float | None, rng: np.random.Generator) -> bool:
        """Whether one datagram is lost at fault time ``t`` (one draw from ``rng`` while the loss is on)."""
        return self.loss > 0.0 and self.loss_during.contains(t) and bool(rng.random() < self.loss)

    def delay(self, t: float | None, rng: np.random.Generator) -> float:
        """One datagram's one-way delay (s) at fault time ``t`` (a draw from ``rng`` when there is jitter)."""
        if not self.delay_during.contains(t):
            return 0.0
        return self.latency + (rng.uniform(0.0, self.jitter) if self.jitter > 0 else 0.0)

    @property
    def delays(self) -> bool:
        """Whether any datagram can be delayed (a vehicle needs its delivery line then)."""
        return self.latency > 0.0 or self.jitter > 0.0


#: The faults every vehicle behind a wire protocol models.
WIRE_FAULTS = ("loss", "latency", "jitter", "cuts", "stalls", "sags", "pushes")
