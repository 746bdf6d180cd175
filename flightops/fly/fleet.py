"""Fly a fleet manifest (``NAME.fleet.json``): every vehicle at once, on one clock (the simulator's or the host's).

:func:`read_fleet_manifest` validates the whole manifest before anything is made (the format, every
vehicle's fields, every sortie's setpoint file, that each belongs to the manifest's plan and starts
over its vehicle's home); :class:`FleetFlight` flies it.

**The links** are built by the ``--link`` kind (:mod:`flightops.fly.fleet_links`): ``sim`` as below, or
``crazyflie:URI1,URI2,...``, ``px4:URL1,URL2,...`` (MAVSDK) and ``mavlink:URL1,URL2,...`` (pymavlink): a
real link per vehicle, each executor thread in real time on the host's clock, every vehicle starting at
fleet time 0 connected and through preflight before any arms; a PX4 vehicle's plan is anchored at its
own home in the manifest (its local frame starts where its estimator did). The rest of this module (the
fleet failsafe, the fleet log, the separation measured) is the same for all.

**One clock** (:mod:`flightops.fly.lockstep`, ``--link sim``). Each vehicle is its own in-process simulated vehicle
(:class:`~flightops.fly.links.sim_link.InProcessSimLink`, resting at its home, seeded ``seed + K - 1``)
flown by its own :class:`~flightops.fly.executor.FlightExecutor` in its own thread at its own rate;
one scheduler runs them on one simulated clock. Fleet time 0 is when the vehicles without a start
offset begin their flights (connect, preflight, take-off); a vehicle with ``start_offset_s`` d stands on
the ground at its home, unarmed, until fleet time d, so its setpoints begin d s after theirs, as the
plan's deconfliction has it. A vehicle with several sorties flies them in turn (as
:mod:`flightops.fly.sorties` does, no operator waits), each sortie's setpoints beginning the plan's
gap (its ``swap_time_s``, else the manifest's; at least a landing and a take-off) after the previous one's
ended: the same simulated vehicle lands at home, waits and flies again (its battery is not swapped in the
simulator). Each vehicle flies its own profile (its setpoint files', which must be the manifest's
``vehicles[k].profile``: the simulated vehicle's physics, the controller's design, the envelope checked);
the fleet rule and the report use each pair's own separation (``pair_separations_m``, else
``separation_m`` for every pair).

**The fleet failsafe.** Each vehicle's own failsafes are its executor's. A vehicle *stops* when it
holds or lands on its own (a failsafe, a crash, a tracking error, an error in its loop) before its
mission's end. Then:

1. every other vehicle in the air holds (a fleet hold: from MISSION it brakes to a stop along its path,
   its mission's time slowing to a stop over the fleet's common ramp, :meth:`FleetFlight._braking`, then
   standing still; it does not land by itself after ``hold_before_land``); a vehicle on
   the ground waiting for its start or its next sortie waits; a vehicle landing at the end of its
   mission lands (straight down at its home, as planned).
2. The conflict is cleared when every stopped vehicle is on the ground, disarmed (its flight over),
   and out of the others' way: at its home (within ``start_tolerance``), or where no remaining setpoint
   of any other vehicle (nor the column above its home) comes within ``separation_m`` horizontally
   while less than ``vertical_separation_m`` apart vertically. Then the others resume where they stopped,
   and the fleet's remaining timeline (waiting starts, next sorties) moves by the hold's length, so their
   offsets relative to each other are kept. The stopped vehicle's remaining sorties are not flown.
3. If a stopped vehicle comes down in another's way, or the conflict is not cleared within
   :data:`FLEET_HOLD_LIMIT` s of fleet time, every vehicle in the air lands by the fleet's landing plan
   (:mod:`flightops.fly.fleet_landing`: in order, a vehicle above another's column moving aside first,
   checked pair by pair) and no waiting vehicle takes off.

Ctrl-C (:meth:`FleetFlight.request_stop`) lands every vehicle in the air by the same landing plan and
starts no other; a second stops the motors (each executor's own interrupt path). A vehicle that never took off (refused
preflight) stands at its home: not a conflict.

**Separation flown** is measured (``--link sim``) from the simulated vehicles' *true* positions (not their estimates;
over real links from the links' state estimates, which is all the ground has),
every pair at every sample of :data:`SAMPLE_PERIOD` on the one clock, by the plan's rule: the least
horizontal distance while the two are vertically closer than ``vertical_separation_m``, and the least 3D
distance.
"""

from __future__ import annotations

import json
import logging
import math
import threading
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Callable

import numpy as np

from flightops.errors import FlightopsError, InputError
from flightops.fly.manifest_file import load_manifest
from flightops.fly.phases import Outcome, Phase
from flightops.fly.preflight import PreflightRefused
from flightops.fly.references import braking_advance
from flightops.setpoints import read_setpoints

#: the fleet manifest's format (written by flightops.planning.fleet; spelled here so fly imports nothing of planning)
FLEET_FORMAT = "flightops-fleet-manifest/1"
#: s of fleet time between two samples of the true positions (separation, targets, the fleet rule)
SAMPLE_PERIOD = 0.01
#: s of fleet time a fleet hold may last before every held vehicle lands
FLEET_HOLD_LIMIT = 30.0
#: m: a stopped vehicle this close to its home (horizontally) is at home
AT_HOME = 0.3
#: a fleet hold brakes over this many times v_max / a_max: its deceleration is at most a_max / this, so with the
#: path's own acceleration the reference asks at most 1.5 a_max (at 1x, 0.8 s for the x500 lab, an x500 overshot
#: its stop point by 0.28 m)
BRAKING_FACTOR = 2.0
#: s after the braking of a fleet's hold before its landing plan is made from where the vehicles are
LANDING_SETTLE = 0.5
#: s over real links a vehicle with a start offset begins its flight (connect, preflight) before its turn to arm, so
#: that a connect slower than the first vehicles' does not make it late (connect and preflight took 1.6-2.6 s to real
#: PX4s over MAVSDK): it waits unarmed for its turn (FleetFlight._arm_in_turn)
ARM_LEAD = 2.0

logger = logging.getLogger(__name__)


class _NotArmed(PreflightRefused):
    """A vehicle waiting for its turn to arm when the fleet stopped (Ctrl-C, landing all, the vehicle stopped): it
    does not fly, and nothing was armed (:meth:`FleetFlight._arm_in_turn`)."""


@dataclass(frozen=True)
class FleetSortie:
    index: int
    setpoints: Path
    duration: float
    first: np.ndarray  # the first setpoint (m)


@dataclass(frozen=True)
class FleetVehicle:
    index: int
    home: np.ndarray  # (x, y, take-off height) m
    profile: str
    offset: float
    sorties: tuple[FleetSortie, ...]
    swap_time: float | None = None  # s between its sorties; None: the manifest's swap_time_s
    braking_s: float = 0.0  # s: its setpoint files' max_speed / max_acceleration (a fleet hold's braking)
    gap: float | None = None  # s from a sortie's last setpoint to the next one's first (the manifest's gap_s)


@dataclass(frozen=True)
class FleetManifest:
    path: Path
    mission: str
    plan_hash: str
    separation: float
    vertical_separation: float
    swap_time: float
    vehicles: tuple[FleetVehicle, ...]
    document: dict
    planned_closest: dict | None
    pair_separations: np.ndarray | None = None  # m, (V, V): each pair's (a fleet of different vehicles)
    pair_vertical_separations: np.ndarray | None = None  # m, (V, V): each pair's vertical separation

    @property
    def vertical_separations(self):
        """m: the pairs' vertical separations, a (V, V) matrix, or the one number for every pair."""
        return (self.pair_vertical_separations if self.pair_vertical_separations is not None
                else self.vertical_separation)

    def pair_vertical_separation(self, a: int, b: int) -> float:
        """m, the planned vertical separation of vehicles ``a`` and ``b`` (0-based)."""
        return (float(self.pair_vertical_separations[a, b]) if self.pair_vertical_separations is not None
                else self.vertical_separation)

    def pair_separation(self, a: int, b: int) -> float:
        """m, the planned separation of vehicles ``a`` and ``b`` (0-based)."""
        return float(self.pair_separations[a, b]) if self.pair_separations is not None else self.separation


def _number(source, name, value, low=0.0, strict=False):
    ok = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value) and (
        value > low if strict else value >= low)
    if not ok:
        raise InputError(source, name, f"a number {'>' if strict else '>='} {low:g}", value)
    return float(value)


def read_fleet_manifest(path: str | Path) -> FleetManifest:
    """The fleet manifest at ``path`` with every vehicle's setpoint files read and checked.

    Raises
    ------
    InputError
        Naming the manifest (or the setpoint file) and the field.
    """
    path = Path(path)
    source = str(path)
    document = load_manifest(path, "fleet manifest", FLEET_FORMAT)
    separation = _number(source, "separation_m", document.get("separation_m"), strict=True)
    vertical = _number(source, "vertical_separation_m", document.get("vertical_separation_m"))
    swap = _number(source, "swap_time_s", document.get("swap_time_s", 0.0))
    entries = document.get("vehicles")
    if not isinstance(entries, list) or len(entries) < 2:
        raise InputError(source, "vehicles", "a list of at least two vehicles", entries)
    plan_hash = str(document.get("plan_hash", ""))
    vehicles = []
    for k, entry in enumerate(entries):
        where = f"vehicles[{k}]"
        if not isinstance(entry, dict):
            raise InputError(source, where, "a vehicle (an object)", entry)
        if entry.get("index") != k + 1:
            raise InputError(source, f"{where}.index", f"{k + 1} (the vehicles in order)", entry.get("index"))
        home = entry.get("home")
        if not (isinstance(home, list) and len(home) == 3 and all(
                isinstance(h, (int, float)) and not isinstance(h, bool) and math.isfinite(h) for h in home)):
            raise InputError(source, f"{where}.home", "[x, y, take-off height] in m", home)
        profile = entry.get("profile")
        if not isinstance(profile, str) or not profile:
            raise InputError(source, f"{where}.profile", "a vehicle profile name", profile)
        offset = _number(source, f"{where}.start_offset_s", entry.get("start_offset_s"))
        sorties_in = entry.get("sorties")
        if not isinstance(sorties_in, list) or not sorties_in:
            raise InputError(source, f"{where}.sorties", "a non-empty list of sorties", sorties_in)
        sorties = []
        braking = 0.0
        for j, sortie in enumerate(sorties_in):
            sfield = f"{where}.sorties[{j}].setpoints"
            if not isinstance(sortie, dict) or not isinstance(sortie.get("setpoints"), str):
                raise InputError(source, sfield, "a setpoint file name", sortie)
            file = path.parent / sortie["setpoints"]
            if not file.exists():
                raise InputError(source, sfield, "an existing setpoint file beside the manifest",
                                 f"{sortie['setpoints']} (no such file)")
            table = read_setpoints(file)  # its own InputError names the file and the line
            if plan_hash and table.meta.extra.get("plan_hash") != plan_hash:
                raise InputError(str(file), "plan_hash", f"{plan_hash} (the manifest's plan)",
                                 table.meta.extra.get("plan_hash"))
            if table.meta.vehicle != profile:
                raise InputError(str(file), "vehicle", f"{profile} (the manifest's {where}.profile)",
                                 table.meta.vehicle)
            first = np.array(table.position[0], dtype=float)
            off = float(np.hypot(first[0] - home[0], first[1] - home[1]))
            if off > AT_HOME:
                raise InputError(source, f"{where}.home", f"the point below {file.name}'s first setpoint "
                                 f"({first[0]:.2f}, {first[1]:.2f})", f"{home} ({off:.2f} m away)")
            sorties.append(FleetSortie(j + 1, file, float(table.duration), first))
            if table.meta.max_speed and table.meta.max_acceleration:
                braking = max(braking, float(table.meta.max_speed) / float(table.meta.max_acceleration))
        own_swap = (_number(source, f"{where}.swap_time_s", entry["swap_time_s"])
                    if entry.get("swap_time_s") is not None else None)
        gap = _number(source, f"{where}.gap_s", entry["gap_s"]) if entry.get("gap_s") is not None else None
        vehicles.append(FleetVehicle(k + 1, np.array(home, dtype=float), profile, offset, tuple(sorties), own_swap,
                                     braking, gap))
    closest = document.get("closest_approach") if isinstance(document.get("closest_approach"), dict) else None
    pairs = _pair_separations(source, document.get("pair_separations_m"), len(vehicles))
    verticals = _pair_separations(source, document.get("pair_vertical_separations_m"), len(vehicles),
                                  "pair_vertical_separations_m")
    return FleetManifest(path, str(document.get("mission", "")), plan_hash, separation, vertical, swap,
                         tuple(vehicles), document, closest, pairs, verticals)


def _pair_separations(source: str, value, count: int, name: str = "pair_separations_m") -> np.ndarray | None:
    """``pair_separations_m`` (or ``pair_vertical_separations_m``): absent (every pair ``separation_m``, or
    ``vertical_separation_m``), or a symmetric count x count matrix, > 0 off the diagonal."""
    if value is None:
        return None
    expectation = f"a symmetric {count} x {count} matrix of separations in m (> 0 off the diagonal)"
    if not (isinstance(value, list) and len(value) == count and all(
            isinstance(row, list) and len(row) == count and all(
                isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) for x in row)
            for row in value)):
        raise InputError(source, name, expectation, value)
    matrix = np.array(value, dtype=float)
    off = ~np.eye(count, dtype=bool)
    if not np.allclose(matrix, matrix.T) or np.any(matrix[off] <= 0):
        raise InputError(source, name, expectation, value)
    return matrix


def _gap(swap_time: float, height: float) -> float:
    """s from one sortie's last setpoint to the next one's first, for a manifest without ``gap_s``: the plan's rule
    (planning/deconfliction.py, written again here from the executor's defaults: up 0.5 m/s, down 0.3 m/s, at
    least 2 s each, 1 s settling; 2.2 s for the landing's tail, its detection and the next preflight)."""
    return max(float(swap_time), max(2.0, height / 0.3) + 2.2 + max(2.0, height / 0.5) + 1.0)


@dataclass
class FleetOptions:
    """How to fly a fleet (``flightops fly NAME.fleet.json`` takes these from its options)."""

    link: str = "sim"
    log_dir: str | None = "logs"
    seed: int = 0
    uncertainty: str = "none"
    rate_hz: float | None = None
    control: str = "nlhinf"
    controller: str = "nlhinf"
    limits: object = None  # FlightLimits; None: the defaults
    connect_timeout: float = 10.0  # s, each vehicle's connect (real links)
    faults: dict = field(default_factory=dict)  # vehicle index (1-based) -> FaultPlan, for tests and studies
    anchor: str | None = None  # PX4 links: start (default: at each vehicle's home) or geo
    px4_params: dict = field(default_factory=dict)  # --px4-param: written to every PX4 vehicle before its checks
    accept_px4_failsafes: bool = False
    on_sample: Callable | None = None  # called as on_sample(t, flight) at every sample (tests)


@dataclass
class _Vehicle:
    spec: FleetVehicle
    pid: int
    link: object = None
    flown: object = None  # the link its executor flies (``link``, or an AnchoredLink around it: the plan's frame)
    executor: object = None
    session: object = None
    reports: list = field(default_factory=list)
    log_paths: list = field(default_factory=list)
    run_starts: list = field(default_factory=list)  # fleet time each flight's executor started
    mission_starts: list = field(default_factory=list)  # fleet time each sortie's setpoints began
    done: bool = False
    flying: bool = False
    stopped: str | None = None  # why it stopped (the fleet failsafe's trigger)
    fleet_landing: bool = False
    error: str | None = None
    cleared: bool | None = None  # stopped, then down: out of the others' way (None: not down yet)


class FleetFlight:
    """One fleet flight (see the module docstring): ``FleetFlight(manifest, options).run()``."""

    def __init__(self, manifest: FleetManifest, options: FleetOptions | None = None, say=lambda text: None):
        from flightops.fly.fleet_links import PreflightGate, fleet_links_for
        from flightops.fly.preflight import FlightLimits

        self.manifest = manifest
        self.options = options or FleetOptions()
        self.links = fleet_links_for(self, self.options.link)
        self.limits = self.options.limits or FlightLimits()
        self.say = say
        self.lockstep = self.links.scheduler
        self.vehicles = [_Vehicle(v, pid) for pid, v in enumerate(manifest.vehicles)]
        self._interrupts = 0
        # over real links: the vehicles starting at fleet time 0 arm only when all passed preflight, the others in
        # turn after them (_arm_in_turn)
        self.gate = (PreflightGate({v.pid: f"vehicle {v.spec.index} ({self.links.request_link(v).partition(':')[2]})"
                                    for v in self.vehicles if v.spec.offset == 0.0},
                                   timeout=self.options.connect_timeout + 60.0, interrupted=self._interrupted,
                                   clock=self.links.scheduler)
                     if self.links.real_time else None)
        self._lock = threading.Lock()
        self.holding_since: float | None = None
        self.paused = 0.0  # s of fleet hold so far: the fleet's timeline moved by it
        self.landing_all: str | None = None
        self._landing_started: float | None = None  # fleet time the landing of all began (Ctrl-C, or the rule's)
        self._landing_plan = None  # its LandingPlan, once every vehicle holds still
        self._landing_told: set[int] = set()
        self.events: list[dict] = []
        self.log = None
        self.log_dir: Path | None = None
        count = len(self.vehicles)
        self._pairs = [(a, b) for a in range(count) for b in range(a + 1, count)]
        self.pair_min = {p: {"horizontal_m": math.inf, "horizontal_t": None, "distance_m": math.inf,
                             "distance_t": None, "vertical_at_horizontal_m": None} for p in self._pairs}
        self.targets = _plan_targets(manifest)
        # a PX4 vehicle's GPS origin may put it at most half-way to the nearest other home off its own
        homes = [v.home[:2] for v in manifest.vehicles]
        self.home_tolerance = 0.5 * min(float(np.hypot(*(homes[a] - homes[b]))) for a, b in self._pairs)
        self.target_best = [(math.inf, None)] * len(self.targets)
        self._target_array = np.array(self.targets, dtype=float).reshape(-1, 3)
        self._target_best_m = np.full(len(self.targets), math.inf)
        self._epoch_ns = time.time_ns()
        self.wall_s = 0.0

    # ---------------------------------------------------------------- public

    def request_stop(self) -> None:
        """Ctrl-C: every vehicle in the air lands by the fleet's landing plan (the supervisor's next sample), none
        takes off; the second stops every vehicle's motors. Signal-safe (it only sets flags)."""
        with self._lock:
            self._interrupts += 1
            second = self._interrupts >= 2
        if second:
            for v in self.vehicles:
                if v.executor is not None:
                    v.executor.request_stop()
                    v.executor.request_stop()

    def run(self) -> "FleetReport":
        self._prepare_all()
        wall = time.perf_counter()
        self._event("start", 0.0, vehicles=len(self.vehicles),
                    offsets_s=[v.spec.offset for v in self.vehicles])
        threads = [threading.Thread(target=self._fly_vehicle, args=(v,), name=f"fleet-v{v.spec.index}", daemon=True)
                   for v in self.vehicles]
        supervisor = threading.Thread(target=self._supervise, name="fleet-supervisor", daemon=True)
        for v in self.vehicles:
            self.lockstep.join(v.pid, v.spec.offset)
        self.lockstep.join(len(self.vehicles), 0.0)
        for thread in threads + [supervisor]:
            thread.start()
        self.lockstep.start()
        for thread in threads + [supervisor]:
            while thread.is_alive():  # a timeout, so that Ctrl-C reaches the handler at once
                thread.join(0.1)
        self.wall_s = time.perf_counter() - wall
        if self.gate is not None and self.gate.failure is not None and not any(
                any(p == Phase.ARM.name for _, p in r.phases) for v in self.vehicles for r in v.reports):
            from flightops.fly.fleet_links import FleetPreflightRefused

            self._event("refused", self.lockstep.now, why=self.gate.failure)
            if self.log is not None:
                self.log.close()
            raise FleetPreflightRefused(f"the fleet is not armed, nobody took off: {self.gate.failure}")
        report = self._report()
        for (a, b), m in self.pair_min.items():
            self._event("separation", self.lockstep.now, vehicles=[a + 1, b + 1], **m)
        self._event("end", self.lockstep.now, outcome=report.outcome.name.lower())
        if self.log is not None:
            self.log.close()
        return report

    # ---------------------------------------------------------------- setting up

    def _prepare_all(self) -> None:
        from flightops.fly.fleet_log import FLEET_LOG_FORMAT, FleetLog
        from flightops.fly.recording import log_path_for

        for v in self.vehicles:  # every vehicle's flights validated (and its link made) before any log is written
            for sortie in v.spec.sorties:
                self._prepare(v, sortie, 0.0, log=False)
        if self.options.log_dir is not None:
            self.log_dir = log_path_for(self.options.log_dir, self.manifest.mission, f"fleet-{self.links.kind}").with_suffix("")
            self.log = FleetLog(self.log_dir / "fleet.jsonl")
            self.log.write("manifest", 0.0, format=FLEET_LOG_FORMAT, manifest=str(self.manifest.path),
                           document=self.manifest.document)

    def _prepare(self, v: _Vehicle, sortie: FleetSortie, now: float, log: bool):
        from flightops.fly.session import FlightRequest, prepare_flight

        log_dir = None
        if log and self.log_dir is not None:
            log_dir = str(self.log_dir / (f"v{v.spec.index}" + (f".s{sortie.index:02d}" if len(v.spec.sorties) > 1
                                                                   else "")))
        request = FlightRequest(setpoints=str(sortie.setpoints), link=self.links.request_link(v),
                                control=self.options.control, connect_timeout=self.options.connect_timeout,
                                rate_hz=self.options.rate_hz, log_dir=log_dir, controller=self.options.controller,
                                seed=self.options.seed + v.spec.index - 1, uncertainty=self.options.uncertainty,
                                limits=self.limits, epoch_ns=self._epoch_ns + int(round(now * 1e9)),
                                anchor=self.options.anchor, px4_params=dict(self.options.px4_params),
                                accept_px4_failsafes=self.options.accept_px4_failsafes,
                                anchor_ground=(float(v.spec.home[0]), float(v.spec.home[1])),
                                anchor_geo_tolerance=self.home_tolerance)
        if not log:
            request = replace(request, log_dir=None)
        return prepare_flight(request, link_factory=lambda scheme, rest, req, profile, table: self.links.link_for(
            v, profile, fresh=log))

    # ---------------------------------------------------------------- the vehicles' threads

    def _interrupted(self) -> bool:
        with self._lock:
            return self._interrupts > 0

    def _wait_for(self, v: _Vehicle, planned: float) -> bool:
        """Stand on the ground until fleet time ``planned`` (moved by the fleet's holds); False: do not fly."""
        clock = self.links.clock(v)
        while True:
            if self._interrupted() or self.landing_all or v.stopped:
                return False
            if self.holding_since is None and clock.now() - self.paused >= planned - 1e-9:
                return True
            clock.sleep_until(clock.now() + 0.05)

    def _arm_in_turn(self, v: _Vehicle) -> None:
        """Over real links, as vehicle ``v``'s first flight enters ARM: the fleet arms on one clock. The vehicles
        without a start offset arm together once all passed preflight (the gate), and the gate's opening is the
        fleet's arming epoch; a vehicle with offset d arms d s after it (moved by the fleet's holds), whatever its
        own connect and preflight took, so that its setpoints begin d s after theirs as the plan's deconfliction
        has it (each vehicle's arming and take-off then take the same time). Before, each vehicle's clock started
        with its connect: vehicle 1's MAVSDK connect to a real PX4 took 0.9 s longer than vehicle 2's, vehicle 2
        armed 0.1 s after vehicle 1 instead of 1.0 s, and the two passed 0.78 m apart against a bound of 1.12 m.
        Raises :class:`_NotArmed` (it does not fly) when the fleet stops first."""
        if v.spec.offset == 0.0:
            self.gate.arrive(v.pid)
            return
        clock = self.links.clock(v)
        while True:
            if self.gate.failure is not None:
                raise PreflightRefused(f"the fleet is not armed: {self.gate.failure}")
            if self._interrupted() or self.landing_all or v.stopped:
                raise _NotArmed(f"vehicle {v.spec.index}: the fleet stopped before its turn to arm")
            epoch = self.gate.opened_at
            if (epoch is not None and self.holding_since is None
                    and clock.now() - self.paused >= epoch + v.spec.offset - 1e-9):
                break
            clock.sleep_until(clock.now() + 0.01)
        now = clock.now()
        self._event("arming", now, vehicle=v.spec.index, slot_s=epoch + v.spec.offset + self.paused,
                    late_s=round(now - self.paused - epoch - v.spec.offset, 3))

    def _fly_vehicle(self, v: _Vehicle) -> None:
        from flightops.fly.session import run_flight

        lockstep = self.lockstep
        lockstep.wait_turn(v.pid)
        try:
            planned = v.spec.offset
            for sortie in v.spec.sorties:
                # over real links a vehicle with an offset connects ARM_LEAD s early, then waits for its turn to arm
                early = ARM_LEAD if self.gate is not None and sortie.index == 1 and planned > 0.0 else 0.0
                if not self._wait_for(v, max(0.0, planned - early)):
                    break
                now = self.links.clock(v).now()
                v.session = self._prepare(v, sortie, now, log=True)  # its t = 0 is now
                v.executor = v.session.executor
                v.flown = v.session.link
                if self.gate is not None and sortie.index == 1:
                    v.executor.on_phase = lambda phase, why, v=v: (
                        self._arm_in_turn(v) if phase == Phase.ARM else None)
                if self._interrupted():
                    v.executor.request_stop()
                v.run_starts.append(now)
                self._event("start", now, vehicle=v.spec.index, sortie=sortie.index, planned_s=planned + self.paused)
                v.flying = True
                try:
                    report = run_flight(v.session)
                except _NotArmed:  # the fleet stopped before its turn: it stays on the ground, as a waiting one
                    break
                except BaseException as exc:
                    if self.gate is not None and sortie.index == 1:  # refused or unreachable: nobody arms
                        self.gate.fail(v.pid, f"{type(exc).__name__}: {exc}")
                    raise
                finally:
                    v.flying = False
                    v.session = None
                v.reports.append(report)
                v.log_paths.append(report.log_path)
                mission = next((t for t, p in report.phases if p == Phase.MISSION.name), None)
                ended = next((t for t, p in reversed(report.phases) if p == Phase.LAND.name), None)
                if mission is not None:
                    v.mission_starts.append(now + mission)
                self._event("landed", self.links.clock(v).now(), vehicle=v.spec.index, sortie=sortie.index,
                            outcome=report.outcome.name.lower(), position=self.links.position(v))
                if report.outcome is not Outcome.COMPLETED:
                    if not v.stopped and not v.fleet_landing and report.outcome is not Outcome.NOT_FLOWN:
                        v.stopped = f"ended {report.outcome.value}"
                    break
                # the next sortie's setpoints begin the plan's gap after these ended; its flight starts the
                # time this one took from its start to its setpoints earlier
                pre = mission if mission is not None else 0.0
                end = now + (ended if ended is not None else mission + sortie.duration)
                swap = v.spec.swap_time if v.spec.swap_time is not None else self.manifest.swap_time
                gap = v.spec.gap if v.spec.gap is not None else _gap(swap, float(v.spec.home[2]))
                planned = end + gap - pre - self.paused
        except BaseException as exc:  # a bug in a vehicle's flight: it is stopped (its executor landed it)
            if not isinstance(exc, FlightopsError):  # a bug, not a refusal or a lost link: its traceback, to stderr
                logger.error("fleet: vehicle %d's flight failed", v.spec.index, exc_info=True)
            v.error = f"{type(exc).__name__}: {exc}"
            v.stopped = v.stopped or f"its flight failed ({v.error})"
            self._event("error", self.lockstep.now, vehicle=v.spec.index, text=v.error)
        finally:
            if v.session is not None and v.session.recorder is not None:  # prepared, never flown
                v.session.recorder.close()
                v.session = None
            v.done = True
            lockstep.leave(v.pid)

    # ---------------------------------------------------------------- the supervisor

    def _supervise(self) -> None:
        lockstep = self.lockstep
        pid = len(self.vehicles)
        lockstep.wait_turn(pid)
        try:
            while not all(v.done for v in self.vehicles):
                t = lockstep.now
                positions = []
                for v in self.vehicles:
                    self.links.advance(v, t)
                    positions.append(self.links.position(v))
                self._measure(t, positions)
                self._fleet_rule(t, positions)
                if self.options.on_sample is not None:
                    self.options.on_sample(t, self)
                lockstep.sleep_until(pid, t + SAMPLE_PERIOD)
        finally:
            lockstep.leave(pid)

    def _measure(self, t: float, positions) -> None:
        for a, b in self._pairs:
            v_sep = self.manifest.pair_vertical_separation(a, b)
            d = positions[a] - positions[b]
            horizontal, vertical = float(math.hypot(d[0], d[1])), float(abs(d[2]))
            m = self.pair_min[(a, b)]
            distance = math.sqrt(horizontal ** 2 + vertical ** 2)
            if distance < m["distance_m"]:
                m["distance_m"], m["distance_t"] = distance, t
            if vertical < v_sep and horizontal < m["horizontal_m"]:
                m["horizontal_m"], m["horizontal_t"], m["vertical_at_horizontal_m"] = horizontal, t, vertical
        if not self.targets:
            return
        # every target against every vehicle at once (a Python loop of norms was a sixth of the supervisor's
        # time with 8 vehicles); argmin takes the first vehicle of a tie, as the loop did
        distances = np.linalg.norm(self._target_array[:, None, :] - np.asarray(positions, dtype=float)[None], axis=2)
        nearest = distances.argmin(axis=1)
        closest = distances[np.arange(len(nearest)), nearest]
        for k in np.flatnonzero(closest < self._target_best_m):
            self._target_best_m[k] = closest[k]
            self.target_best[k] = (float(closest[k]), self.vehicles[nearest[k]].spec.index)

    def _stops(self, t: float) -> None:
        """Mark the vehicles that held or landed on their own before their mission's end."""
        for v in self.vehicles:
            ex = v.executor
            if v.stopped or v.fleet_landing or not v.flying or ex is None or self._interrupted():
                continue
            phase = ex.phase
            why = None
            if phase == Phase.HOLD and not ex.fleet_holding:
                why = "holds on its own failsafe"
            elif phase == Phase.LAND and ex.mission_time < ex.table.duration - 1e-6:
                why = "lands before its mission's end"
            elif phase == Phase.ABORT:
                why = "stopped its motors"
            if why:
                v.stopped = why
                failsafes = [f"{e.failsafe.name.lower()}" for e in ex._failsafes][-3:]
                self._event("stop", t, vehicle=v.spec.index, why=why, failsafes=failsafes)
                self.say(f"fleet: vehicle {v.spec.index} {why} at {t:.2f} s")

    def _fleet_rule(self, t: float, positions) -> None:
        self._stops(t)
        if self._interrupted() or self.landing_all:
            self._land_all(t, positions)
            return
        stopped = [v for v in self.vehicles if v.stopped]
        if not stopped:
            return
        for v in stopped:
            if v.cleared is None and self._on_the_ground(v):
                v.cleared = self._cleared(v, positions)
                self._event("down", t, vehicle=v.spec.index, position=positions[v.pid], out_of_the_way=v.cleared)
        uncleared = [v for v in stopped if not v.cleared]
        if self.holding_since is None and uncleared:
            self.holding_since = t
            for v in self.vehicles:
                if not v.stopped and not v.done and v.executor is not None:
                    v.executor.request_hold(f"fleet hold: vehicle {uncleared[0].spec.index} {uncleared[0].stopped}",
                                            ramp=self._braking())
                    self._event("hold", t, vehicle=v.spec.index, because=uncleared[0].spec.index)
            self.say(f"fleet: the others hold at {t:.2f} s")
            return
        if self.holding_since is None:
            return
        down_in_the_way = [v for v in uncleared if v.cleared is False]
        if not uncleared:
            held = t - self.holding_since
            # the held vehicles' missions advanced while braking along their paths: the fleet's timeline moves
            # by the rest (references.braking_advance; the same ramp for every vehicle)
            self.paused += held - braking_advance(held, self._braking())
            self.holding_since = None
            for v in self.vehicles:
                if not v.stopped and not v.done and v.executor is not None:
                    v.executor.request_resume()
                    self._event("resume", t, vehicle=v.spec.index, held_s=held)
            self.say(f"fleet: conflict cleared, the others resume at {t:.2f} s (held {held:.2f} s)")
        elif down_in_the_way or t - self.holding_since > FLEET_HOLD_LIMIT:
            why = (f"vehicle {down_in_the_way[0].spec.index} is down in the others' way" if down_in_the_way
                   else f"the conflict was not cleared within {FLEET_HOLD_LIMIT:g} s")
            self.landing_all = why
            for v in self.vehicles:
                if not v.stopped and not v.done and v.executor is not None:
                    v.fleet_landing = True
            self.say(f"fleet: {why}: the others land at {t:.2f} s, by the fleet's landing plan")
            self._land_all(t, positions)

    # ---------------------------------------------------------------- landing all (flightops.fly.fleet_landing)

    def _braking(self) -> float:
        """s: the fleet hold's braking ramp, the same for every vehicle: :data:`BRAKING_FACTOR` times the slowest
        to stop of the fleet (v_max / a_max)."""
        return BRAKING_FACTOR * max((v.spec.braking_s for v in self.vehicles), default=0.0)

    def _down(self, v: _Vehicle) -> bool:
        ex = v.executor
        return v.done or not v.flying or ex is None or ex.phase in (Phase.DISARM, Phase.DONE, Phase.ABORT)

    def _land_all(self, t: float, positions) -> None:
        """Land every vehicle in the air by a deconflicted landing plan: first every one holds (braking along its
        path), then, once they are still, the plan is made from where they are and checked
        (:func:`flightops.fly.fleet_landing.plan_landing`), and each is told to land at its spot when those it
        waits for are down. Ctrl-C's or the rule's; no vehicle takes off (``_wait_for``)."""
        from flightops.fly.fleet_landing import AIR, GROUND, LANDING, plan_landing
        from flightops.fly.phases import Failsafe

        interrupt = self._interrupted()
        why = "interrupted" if interrupt else self.landing_all
        failsafe = Failsafe.INTERRUPT if interrupt else None
        ramp = self._braking()
        if self._landing_started is None:
            self._landing_started = t
            for v in self.vehicles:
                ex = v.executor
                if v.done or ex is None:
                    continue
                if ex.phase in (Phase.CONNECT, Phase.PREFLIGHT, Phase.ARM):
                    if interrupt:
                        ex.request_stop()  # not in the air: it does not take off
                    else:
                        ex.request_land(f"fleet landing: {why}")  # down at its home at its first cycle up
                elif ex.phase in (Phase.TAKEOFF, Phase.MISSION):
                    ex.request_hold(f"fleet landing: {why}: holding for the landing plan", ramp=ramp,
                                    failsafe=failsafe)
            self._event("landing_all", t, why=why)
            return
        settled = self.holding_since is not None and t - self.holding_since >= ramp + LANDING_SETTLE
        if self._landing_plan is None:
            if not settled and t - self._landing_started < ramp + LANDING_SETTLE:
                return
            states = []
            for v in self.vehicles:
                ex = v.executor
                if self._down(v) or ex.phase in (Phase.CONNECT, Phase.PREFLIGHT, Phase.ARM):
                    states.append(GROUND)
                elif ex.phase == Phase.LAND:
                    states.append(LANDING)
                else:
                    states.append(AIR)
            matrix = (self.manifest.pair_separations if self.manifest.pair_separations is not None
                      else self.manifest.separation)
            self._landing_plan = plan_landing(np.array(positions), states, matrix, self.manifest.vertical_separations,
                                              self.limits.takeoff_speed, self.limits.landing_speed)
            self._landing_told = set()
            self._event("landing_plan", t, **self._landing_plan.document())
            if not self._landing_plan.ok:
                self.say(f"fleet: WARNING: the landing plan breaks the separation rule "
                         f"({self._landing_plan.approach.describe()}); landing by it anyway")
        plan = self._landing_plan
        for k in plan.order:
            v = self.vehicles[k]
            if k in self._landing_told or plan.spots[k] is None or v.executor is None:
                continue
            if all(self._down(self.vehicles[j]) for j in plan.waits[k]):
                self._landing_told.add(k)
                v.fleet_landing = True
                v.executor.request_land(f"fleet landing: {why}", spot=plan.spots[k], failsafe=failsafe)
                self._event("land", t, vehicle=v.spec.index, why=why, spot=[float(c) for c in plan.spots[k]],
                            waited_for=[j + 1 for j in plan.waits[k]])

    def _on_the_ground(self, v: _Vehicle) -> bool:
        return v.done or (v.executor is not None and v.executor.phase in (Phase.DONE, Phase.ABORT))

    def _cleared(self, v: _Vehicle, positions) -> bool:
        """Whether stopped vehicle ``v``, on the ground, is out of the others' way (module docstring)."""
        p = positions[v.pid]
        if math.hypot(p[0] - v.spec.home[0], p[1] - v.spec.home[1]) <= AT_HOME:
            return True
        for u in self.vehicles:
            if u is v or u.stopped or u.done:
                continue
            s = self.manifest.pair_separation(v.pid, u.pid)
            vs = self.manifest.pair_vertical_separation(v.pid, u.pid)
            track = [np.array([[u.spec.home[0], u.spec.home[1], z] for z in np.linspace(0.0, u.spec.home[2], 5)])]
            done_sorties = len(u.reports)
            for sortie in u.spec.sorties[done_sorties:]:
                table = read_setpoints(sortie.setpoints) if (u.executor is None or sortie.index != done_sorties + 1) \
                    else u.executor.table
                start = u.executor.mission_time if sortie.index == done_sorties + 1 and u.executor is not None else 0.0
                track.append(table.position[table.t >= start - 1e-9])
            points = np.vstack(track)
            horizontal = np.hypot(points[:, 0] - p[0], points[:, 1] - p[1])
            if np.any((horizontal < s) & (np.abs(points[:, 2] - p[2]) < vs)):
                return False
        return True

    def _event(self, kind: str, t: float, **fields) -> None:
        record = {"kind": kind, "t": float(t), **fields}
        self.events.append(record)
        if self.log is not None:
            self.log.write(kind, t, **fields)

    # ---------------------------------------------------------------- the report

    def _report(self) -> "FleetReport":
        return FleetReport(self)


def _plan_targets(manifest: FleetManifest) -> list[np.ndarray]:
    """The plan's target points (NAME.plan.json beside the manifest), or none without it."""
    plan = manifest.path.with_name(manifest.path.name.replace(".fleet.json", ".plan.json"))
    try:
        document = json.loads(plan.read_text())
        return [np.array(t, dtype=float)[:3] for t in document["targets"]]
    except (OSError, ValueError, KeyError, TypeError):
        return []


class FleetReport:
    """What a fleet flight did: per vehicle, per pair, the targets, the events, the outcome."""

    def __init__(self, flight: FleetFlight):
        self.flight = flight
        m = flight.manifest
        self.vehicles = []
        outcomes = []
        for v in flight.vehicles:
            flown = len(v.reports)
            completed = flown == len(v.spec.sorties) and all(r.outcome is Outcome.COMPLETED for r in v.reports)
            outcome = (Outcome.COMPLETED if completed else
                       Outcome.EMERGENCY_STOP if any(r.outcome is Outcome.EMERGENCY_STOP for r in v.reports) else
                       Outcome.NOT_FLOWN if not any(r.phases and any(p == Phase.TAKEOFF.name for _, p in r.phases)
                                                    for r in v.reports) else Outcome.LANDED_EARLY)
            outcomes.append(outcome)
            final = flight.links.position(v) if v.link is not None else None
            timing = [r.timing.as_dict() if r.timing else None for r in v.reports]
            self.vehicles.append({
                "index": v.spec.index, "outcome": outcome.name.lower(), "outcome_text": outcome.value,
                "sorties": len(v.spec.sorties), "sorties_flown": flown,
                "start_offset_s": v.spec.offset, "flight_starts_s": v.run_starts, "mission_starts_s": v.mission_starts,
                "stopped": v.stopped, "error": v.error,
                "home": v.spec.home.tolist(), "final_position": None if final is None else final.tolist(),
                "final_armed": flight.links.armed(v),
                "home_distance_m": None if final is None else float(math.hypot(final[0] - v.spec.home[0],
                                                                               final[1] - v.spec.home[1])),
                "loop": timing, "logs": v.log_paths, "flights": [r.as_dict() for r in v.reports]})
        self.outcome = (Outcome.COMPLETED if all(o is Outcome.COMPLETED for o in outcomes) else
                        Outcome.EMERGENCY_STOP if Outcome.EMERGENCY_STOP in outcomes else
                        Outcome.NOT_FLOWN if all(o is Outcome.NOT_FLOWN for o in outcomes) else Outcome.LANDED_EARLY)
        self.pairs = [{"vehicles": [a + 1, b + 1], "planned_bound_m": m.pair_separation(a, b),
                       **{k: (None if isinstance(x, float) and math.isinf(x) else x) for k, x in mm.items()}}
                      for (a, b), mm in flight.pair_min.items()]
        horizontals = [p["horizontal_m"] for p in self.pairs if p["horizontal_m"] is not None]
        self.min_horizontal = min(horizontals) if horizontals else None
        self.min_distance = min(p["distance_m"] for p in self.pairs)
        self.targets = [{"target": k, "position": t.tolist(), "closest_m": d, "vehicle": who}
                        for k, (t, (d, who)) in enumerate(zip(flight.targets, flight.target_best))]
        self.separation = m.separation
        self.vertical_separation = m.vertical_separation
        self.planned_closest = m.planned_closest
        self.log_dir = str(flight.log_dir) if flight.log_dir else None

    def as_dict(self) -> dict:
        return {"outcome": self.outcome.name.lower(), "outcome_text": self.outcome.value,
                "exit_code": self.outcome.exit_code, "mission": self.flight.manifest.mission,
                "fleet_time_s": self.flight.lockstep.now, "wall_time_s": self.flight.wall_s,
                "link": self.flight.links.kind,
                "separation": {"measured_from": self.flight.links.truth, "planned_bound_m": self.separation, "vertical_separation_m": self.vertical_separation,
                               "planned_closest_horizontal_m": (self.planned_closest or {}).get("horizontal_m"),
                               "flown_min_horizontal_m": self.min_horizontal, "flown_min_distance_m": self.min_distance,
                               "pairs": self.pairs},
                "targets": self.targets, "fleet_holds_s": self.flight.paused,
                "events": self.flight.events, "vehicles": self.vehicles,
                "log_dir": self.log_dir}

    def summary_lines(self) -> list[str]:
        d = self.as_dict()
        lines = [f"fleet {d['mission']}: {self.outcome.value} (exit code {self.outcome.exit_code}); "
                 f"{d['fleet_time_s']:.1f} s of fleet time in {d['wall_time_s']:.1f} s"]
        for v in self.vehicles:
            loops = [lp for lp in v["loop"] if lp]
            rate = (f"; loop {loops[0]['achieved_rate_hz']:.1f} Hz, jitter p99 {loops[0]['jitter_p99_s'] * 1000:.2f} ms"
                    if loops else "")
            starts = ", ".join(f"{s:.2f}" for s in v["mission_starts_s"]) or "-"
            lines.append(f"  vehicle {v['index']}: {v['outcome_text']}; {v['sorties_flown']} of {v['sorties']} "
                         f"sorties; offset {v['start_offset_s']:g} s, setpoints began at {starts} s{rate}; "
                         f"{v['home_distance_m']:.2f} m from home" + (f"; stopped: {v['stopped']}" if v["stopped"]
                                                                       else ""))
        planned = (self.planned_closest or {}).get("horizontal_m")
        flown = "none" if self.min_horizontal is None else f"{self.min_horizontal:.3f} m"
        lines.append(f"  separation flown ({self.flight.links.truth}, horizontal while within {self.vertical_separation:g} m "
                     f"vertically): {flown}; planned bound {self.separation:.3f} m"
                     + (f", plan's closest {planned:.3f} m" if planned is not None else "")
                     + f"; least 3D distance {self.min_distance:.3f} m")
        for p in self.pairs:
            h = "-" if p["horizontal_m"] is None else f"{p['horizontal_m']:.3f} m at {p['horizontal_t']:.2f} s"
            lines.append(f"    vehicles {p['vehicles'][0]}-{p['vehicles'][1]}: {h} (bound {p['planned_bound_m']:.3f} m); "
                         f"3D {p['distance_m']:.3f} m at {p['distance_t']:.2f} s")
        if self.targets:
            reached = sum(1 for t in self.targets if t["closest_m"] <= 0.1 + 0.05)
            lines.append(f"  targets: {reached} of {len(self.targets)} reached within 0.15 m by some vehicle")
        if self.log_dir:
            lines.append(f"  logs: {self.log_dir} (fleet.jsonl and one MCAP per vehicle)")
        return lines
