"""How a fleet's vehicles are reached, by the ``--link`` kind: the clock they share and each one's link.

:class:`~flightops.fly.fleet.FleetFlight` flies any of these the same way (the fleet failsafe, the
fleet log, the separation measured); what differs is here:

- ``sim`` (:class:`SimFleetLinks`): in-process simulated vehicles on one lock-step clock
  (:mod:`flightops.fly.lockstep`); positions are the simulated vehicles' *true* ones.
- ``crazyflie:URI1,URI2,...`` (:class:`CrazyflieFleetLinks`): one stock-cflib link per vehicle, in the
  manifest's order, each flown by its own executor thread in *real time* on the host's monotonic
  clock (:class:`RealTimeClock`: every participant runs at once; fleet time 0 is when they all start).
  Positions are the links' latest state estimates (what the ground knows). All the vehicles that start
  at fleet time 0 must connect and pass preflight before any arms (:class:`PreflightGate`).

A fleet link spec's URIs: ``crazyflie:radio://0/80/2M/E7E7E7E7E{1..3}`` (a brace range or list, expanded
here when the shell did not), or a comma list ``crazyflie:URI1,URI2,URI3``; :func:`expand_link_uris`.
"""

from __future__ import annotations

import itertools
import re
import threading
import time

import numpy as np

from flightops.errors import FlightopsError, InputError

_BRACE = re.compile(r"\{([^{}]*)\}")


def _expand_braces(text: str) -> list[str]:
    """Shell-style brace expansion: ``{1..3}`` (integers, also zero-padded) and ``{a,b}``; every group."""
    parts, groups, last = [], [], 0
    for match in _BRACE.finditer(text):
        parts.append(text[last:match.start()])
        body = match.group(1)
        ranged = re.fullmatch(r"(-?\d+)\.\.(-?\d+)", body)
        if ranged:
            a, b = int(ranged.group(1)), int(ranged.group(2))
            width = max(len(ranged.group(1)), len(ranged.group(2))) if ranged.group(1).startswith("0") else 0
            step = 1 if b >= a else -1
            groups.append([str(k).zfill(width) for k in range(a, b + step, step)])
        elif "," in body:
            groups.append(body.split(","))
        else:
            groups.append(["{" + body + "}"])
        last = match.end()
    parts.append(text[last:])
    out = []
    for choice in itertools.product(*groups):
        out.append("".join(p + c for p, c in zip(parts, list(choice) + [""])))
    return out


def expand_link_uris(rest: str) -> list[str]:
    """The URIs of a fleet link spec's part after the scheme (module docstring), in order."""
    uris = []
    # split at commas outside braces
    depth, start = 0, 0
    pieces = []
    for k, ch in enumerate(rest):
        depth += ch == "{"
        depth -= ch == "}"
        if ch == "," and depth == 0:
            pieces.append(rest[start:k])
            start = k + 1
    pieces.append(rest[start:])
    for piece in pieces:
        piece = piece.strip()
        if piece.startswith("crazyflie:"):  # the shell expanded the braces: each word had the scheme
            piece = piece[len("crazyflie:"):]
        if piece:
            uris.extend(_expand_braces(piece))
    return uris


class FleetPreflightRefused(FlightopsError):
    """A vehicle of the fleet could not connect or was refused before arming: nobody armed (exit 2)."""

    exit_code = 2


class RealTimeClock:
    """:class:`~flightops.fly.lockstep.Lockstep`'s interface on the host's monotonic clock: every
    participant runs at once; ``now`` is fleet time (s since :meth:`start`)."""

    def __init__(self):
        self._started = threading.Event()
        self._t0 = 0.0

    def join(self, pid: int, at: float) -> None:
        pass

    def start(self) -> None:
        self._t0 = time.monotonic()
        self._started.set()

    @property
    def now(self) -> float:
        return time.monotonic() - self._t0 if self._started.is_set() else 0.0

    def wait_turn(self, pid: int) -> None:
        self._started.wait()

    def sleep_until(self, pid, deadline: float) -> None:
        remaining = self._t0 + deadline - time.monotonic()
        if remaining > 0:
            time.sleep(remaining)

    def leave(self, pid: int) -> None:
        pass


class _FleetTime:
    """One vehicle's view of a :class:`RealTimeClock` (``now`` / ``sleep_until`` in fleet time)."""

    def __init__(self, clock: RealTimeClock):
        self._clock = clock

    def now(self) -> float:
        return self._clock.now

    def sleep_until(self, deadline: float) -> None:
        self._clock.sleep_until(None, deadline)


class PreflightGate:
    """Nobody arms until every member has passed preflight; if one fails, every member is refused.

    A member calls :meth:`arrive` on entering ARM (blocks; raises PreflightRefused when the fleet is
    refused) or :meth:`fail` when its connect or preflight failed."""

    def __init__(self, members: dict[int, str], timeout: float, interrupted=lambda: False):
        self._members = dict(members)  # pid -> "vehicle K (URI)"
        self._arrived: set[int] = set()
        self.failure: str | None = None
        self._cond = threading.Condition()
        self._timeout = timeout
        self._interrupted = interrupted

    def fail(self, pid: int, why: str) -> None:
        with self._cond:
            if pid in self._members and self.failure is None:
                self.failure = f"{self._members[pid]}: {why}"
            self._cond.notify_all()

    def arrive(self, pid: int) -> None:
        from flightops.fly.preflight import PreflightRefused

        if pid not in self._members:
            return
        deadline = time.monotonic() + self._timeout
        with self._cond:
            self._arrived.add(pid)
            self._cond.notify_all()
            while self.failure is None and self._arrived != set(self._members):
                if self._interrupted():
                    self.failure = "interrupted before arming"
                    break
                if time.monotonic() > deadline:
                    missing = ", ".join(self._members[p] for p in self._members if p not in self._arrived)
                    self.failure = f"{missing}: not ready to arm within {self._timeout:g} s"
                    break
                self._cond.wait(0.1)
            self._cond.notify_all()
            if self.failure is not None:
                raise PreflightRefused(f"the fleet is not armed: {self.failure}")


class SimFleetLinks:
    """``--link sim``: in-process simulated vehicles on one lock-step clock."""

    kind = "sim"
    real_time = False
    truth = "true positions"

    def __init__(self, flight):
        from flightops.fly.lockstep import Lockstep

        self.flight = flight
        self.scheduler = Lockstep()

    def request_link(self, v) -> str:
        return "sim"

    def link_for(self, v, profile, fresh: bool):
        if v.link is None:
            from flightops.fly.links.sim_link import InProcessSimLink
            from flightops.fly.lockstep import LockstepSimClock
            from flightops.sim.uncertainty import UncertaintyModel

            options = self.flight.options
            uncertainty = UncertaintyModel.named(options.uncertainty) if options.uncertainty != "none" else None
            home = v.spec.home
            v.link = InProcessSimLink(profile, seed=options.seed + v.spec.index - 1,
                                      start=(float(home[0]), float(home[1]), 0.0), uncertainty=uncertainty,
                                      faults=options.faults.get(v.spec.index))
            v.link.clock = LockstepSimClock(self.scheduler, v.pid, v.link)
        return v.link

    def clock(self, v):
        return v.link.clock

    def advance(self, v, t: float) -> None:
        if v.flying:
            v.link.advance_to(t)

    def position(self, v) -> np.ndarray:
        return np.array(v.link.vehicle.state.position, dtype=float)

    def armed(self, v) -> bool | None:
        return None if v.link is None else bool(v.link.vehicle.state.armed)


class CrazyflieFleetLinks:
    """``--link crazyflie:URI1,URI2,...``: a stock-cflib link per vehicle, in real time."""

    kind = "crazyflie"
    real_time = True
    truth = "the links' state estimates"

    def __init__(self, flight, uris: list[str]):
        from flightops.fly.links.cflib_connection import validate_uri

        self.flight = flight
        self.uris = [validate_uri(u) for u in uris]
        self.scheduler = RealTimeClock()
        self._time = _FleetTime(self.scheduler)

    def request_link(self, v) -> str:
        return f"crazyflie:{self.uris[v.pid]}"

    def link_for(self, v, profile, fresh: bool):
        from flightops.fly.links.cflib_link import open_cflib_link

        if fresh or v.link is None:  # a new connection for every flight (the executor closes its link)
            v.link = open_cflib_link(self.uris[v.pid], profile)
        return v.link

    def clock(self, v):
        return self._time

    def advance(self, v, t: float) -> None:
        pass

    def position(self, v) -> np.ndarray:
        state = v.link.latest_state() if v.link is not None else None
        if state is None:  # never heard: it rests at its home
            return np.array([v.spec.home[0], v.spec.home[1], 0.0])
        return np.array(state.position, dtype=float)

    def armed(self, v) -> bool | None:
        state = v.link.latest_state() if v.link is not None else None
        return None if state is None else bool(state.armed)


def fleet_links_for(flight, spec: str):
    """The link kind of ``--link`` ``spec`` for ``flight``; InputError for anything else or a wrong URI count."""
    count = len(flight.manifest.vehicles)
    if spec == "sim":
        return SimFleetLinks(flight)
    scheme, _, rest = spec.partition(":")
    if scheme == "crazyflie" and rest:
        uris = expand_link_uris(rest)
        if len(uris) != count:
            raise InputError("--link", "", f"{count} Crazyflie URIs, one per vehicle in the manifest's order "
                             "(crazyflie:radio://0/80/2M/E7E7E7E7E{1..N} or crazyflie:URI1,URI2,...)",
                             f"{len(uris)}: {', '.join(uris)}")
        return CrazyflieFleetLinks(flight, uris)
    raise InputError("--link", "", "sim or crazyflie:URI1,URI2,... for a fleet manifest (PX4 fleets are not built "
                     "yet)", spec)
