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
- ``px4:URL1,URL2,...`` (MAVSDK) and ``mavlink:URL1,URL2,...`` (pymavlink) (:class:`Px4FleetLinks`): the
  same, one MAVSDK or pymavlink link per vehicle. A PX4's local frame starts where its estimator did, so
  each vehicle's plan is anchored at *its* home in the manifest (``--anchor start``, the default; or
  ``geo``), and with a plan that has a ``home_geo`` each vehicle's GPS origin must agree with that home
  (:class:`~flightops.fly.links.anchor.AnchoredLink`'s ``check_geo``): a link given in the wrong place
  would otherwise fly vehicle k's plan from vehicle j's home. Positions (the separation, the fleet rule)
  are the anchored links' estimates, in the plan's frame.

A fleet link spec's URIs: ``crazyflie:radio://0/80/2M/E7E7E7E7E{1..3}`` (a brace range or list, expanded
here when the shell did not), or a comma list ``crazyflie:URI1,URI2,URI3``, where a piece that is only a
number is the previous URL with that port (``px4:udpin://0.0.0.0:14540,14541``); :func:`expand_link_uris`.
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


def expand_link_uris(rest: str, scheme: str = "crazyflie") -> list[str]:
    """The URIs of a fleet link spec's part after the ``scheme`` (module docstring), in order."""
    uris: list[str] = []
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
        if piece.startswith(scheme + ":"):  # the shell expanded the braces: each word had the scheme
            piece = piece[len(scheme) + 1:]
        if piece.isdigit() and uris and re.search(r":\d+$", uris[-1]):  # a port: the previous URL on that port
            piece = re.sub(r"\d+$", piece, uris[-1])
            uris.append(piece)
        elif piece:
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

    def __init__(self, members: dict[int, str], timeout: float, interrupted=lambda: False, clock=None):
        self._members = dict(members)  # pid -> "vehicle K (URI)"
        self._arrived: set[int] = set()
        self.failure: str | None = None
        self._clock = clock  # its ``now`` (fleet time) stamps the opening
        #: fleet time the members were all through preflight (None: not yet; 0 without members)
        self.opened_at: float | None = None if self._members else 0.0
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
            if self._arrived == set(self._members) and self.opened_at is None:
                self.opened_at = self._clock.now if self._clock is not None else 0.0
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


class _RealTimeLinks:
    """One real link per vehicle, each flown in real time on the host's clock (what the real kinds share).

    ``v.link`` is the link the kind opened; ``v.flown`` the one its executor flies (the same, or an
    :class:`~flightops.fly.links.anchor.AnchoredLink` around it, in the plan's frame), whose estimates
    are the vehicle's position here.
    """

    real_time = True
    truth = "the links' state estimates"

    def __init__(self, flight, scheme: str, uris: list[str]):
        self.flight = flight
        self.scheme = scheme
        self.uris = list(uris)
        self.scheduler = RealTimeClock()
        self._time = _FleetTime(self.scheduler)

    def request_link(self, v) -> str:
        return f"{self.scheme}:{self.uris[v.pid]}"

    def clock(self, v):
        return self._time

    def advance(self, v, t: float) -> None:
        pass

    def _state(self, v):
        link = v.flown if v.flown is not None else v.link
        if link is None or getattr(link, "anchor_offset", ()) is None:  # not yet in the plan's frame
            return None
        return link.latest_state()

    def position(self, v) -> np.ndarray:
        state = self._state(v)
        if state is None:  # never heard: it rests at its home
            return np.array([v.spec.home[0], v.spec.home[1], 0.0])
        return np.array(state.position, dtype=float)

    def armed(self, v) -> bool | None:
        state = self._state(v)
        return None if state is None else bool(state.armed)


class CrazyflieFleetLinks(_RealTimeLinks):
    """``--link crazyflie:URI1,URI2,...``: a stock-cflib link per vehicle, in real time."""

    kind = "crazyflie"

    def __init__(self, flight, uris: list[str]):
        from flightops.fly.links.cflib_connection import validate_uri

        super().__init__(flight, "crazyflie", [validate_uri(u) for u in uris])

    def link_for(self, v, profile, fresh: bool):
        from flightops.fly.links.cflib_link import open_cflib_link

        if fresh or v.link is None:  # a new connection for every flight (the executor closes its link)
            v.link = open_cflib_link(self.uris[v.pid], profile)
        return v.link


class Px4FleetLinks(_RealTimeLinks):
    """``--link px4:URL1,URL2,...`` (MAVSDK) or ``mavlink:URL1,URL2,...`` (pymavlink): one link per PX4 vehicle,
    in real time, each plan anchored at its vehicle's home (module docstring)."""

    def __init__(self, flight, scheme: str, urls: list[str]):
        super().__init__(flight, scheme, urls)
        self.kind = scheme

    def link_for(self, v, profile, fresh: bool):
        from flightops.fly.links import open_link

        if fresh or v.link is None:  # a new connection for every flight (the executor closes its link)
            v.link = open_link(self.request_link(v), profile)
        return v.link


#: the fleet link kinds over real links: scheme -> (class, the spec's form for messages)
_REAL_KINDS = {"crazyflie": (CrazyflieFleetLinks, "Crazyflie URIs", "crazyflie:radio://0/80/2M/E7E7E7E7E{1..N} or "
                             "crazyflie:URI1,URI2,..."),
               "px4": (Px4FleetLinks, "MAVSDK URLs", "px4:udpin://0.0.0.0:14540,14541,... or "
                       "px4:udpin://0.0.0.0:{14540..1454N}"),
               "mavlink": (Px4FleetLinks, "pymavlink URLs", "mavlink:udpin:0.0.0.0:14540,14541,...")}


def fleet_links_for(flight, spec: str):
    """The link kind of ``--link`` ``spec`` for ``flight``; InputError for anything else, a wrong URI count or a
    URI given twice (two executors would fly one vehicle)."""
    count = len(flight.manifest.vehicles)
    if spec == "sim":
        return SimFleetLinks(flight)
    scheme, _, rest = spec.partition(":")
    if scheme in _REAL_KINDS and rest:
        kind, what, form = _REAL_KINDS[scheme]
        uris = expand_link_uris(rest, scheme)
        if len(uris) != count:
            raise InputError("--link", "", f"{count} {what}, one per vehicle in the manifest's order ({form})",
                             f"{len(uris)}: {', '.join(uris)}")
        twice = sorted({u for u in uris if uris.count(u) > 1})
        if twice:
            raise InputError("--link", "", f"{count} different {what}, one per vehicle", f"{', '.join(twice)} twice")
        return kind(flight, uris) if kind is CrazyflieFleetLinks else kind(flight, scheme, uris)
    raise InputError("--link", "", "sim, crazyflie:URI1,URI2,..., px4:URL1,URL2,... or mavlink:URL1,URL2,... for a "
                     "fleet manifest", spec)
