"""The mission: workspace box (eq. 1), obstacles with uncertain prior boundaries (eq. 2), and the
parameters of every planning stage, loaded from a ``missions/*.yaml`` spec.

The schema is documented field by field in ``docs/mission-spec.md``. Loading is strict: a
missing, mistyped or out-of-range field, or an unknown key (a typo), raises one
:class:`~flightops.errors.InputError` that names the file, the field and what was expected.
Nothing here knows how the mission is planned or flown.

Frames and units: world ENU (x east, y north, z up), metres, seconds; the ground is the plane
z = 0. Angles are radians in code; the spec gives the tilt limit in degrees (``max_tilt_deg``).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from flightops.errors import InputError
from flightops.spec_reader import REQUIRED as _REQUIRED
from flightops.spec_reader import SpecReader as _Reader
from flightops.vehicle import PROFILE_NAMES
from flightops.vehicle.profiles import PROFILES

SPEC_FORMAT = "flightops-mission/1"
DEFAULT_MISSION = "default"  # the embedded mission `flightops demo` plans and flies
MAX_CLEARANCE = 5.0  # m, the largest vehicle.radius or planner.safety_margin a spec may give
#: s the trajectory holds each target beyond delta t_DA. Eq. 4 counts a target only if the vehicle
#: stays within d_arv for delta t_DA without leaving. A plan that holds exactly delta t_DA leaves no
#: room for a vehicle that arrives behind its setpoint, or swings out past d_arv once as it stops
#: (Theorem 1's acceleration jumps to zero at a stop). In the success study on paper_sil (NLH∞, Table I)
#: 20-25 % of the flights then missed a target at RMS errors of 0.12-0.15 m; with 0.5 s, 12-17 %;
#: with 1.0 s, 10-14 %, and the risk-aware planner's success went from 77 % to 85 %. 0 reproduces
#: the paper's plan.
DEFAULT_HOLD_MARGIN = 1.0


def _frozen(values: Any, shape: tuple[int, ...] | None = None) -> np.ndarray:
    array = np.array(values, dtype=float)
    if shape is not None:
        array = array.reshape(shape)
    array.flags.writeable = False
    return array


@dataclass(frozen=True)
class Workspace:
    """The mission box of eq. 1: ``|q - center| <= half_extents`` per axis.

    center, half_extents: m, shape (3,), ENU.
    """

    center: np.ndarray
    half_extents: np.ndarray

    @property
    def lower(self) -> np.ndarray:
        return self.center - self.half_extents

    @property
    def upper(self) -> np.ndarray:
        return self.center + self.half_extents

    def contains(self, points: np.ndarray, margin: float = 0.0) -> np.ndarray:
        """Whether each point (m, shape (..., 3)) lies in the box grown by ``margin`` (m)."""
        points = np.asarray(points, dtype=float)
        return np.all(np.abs(points - self.center) <= self.half_extents + margin + 1e-9, axis=-1)


@dataclass(frozen=True)
class Obstacle:
    """A vertical obstacle: known through a few uncertain points of its boundary (eq. 2), or exactly.

    points: for ``kind == "points"``, prior boundary points, m, shape (n, 2), n >= 5, the
    horizontal projection O^b_xy; for ``"box"`` and ``"polygon"``, the exact footprint's
    vertices in order (a box's four corners).
    sigma: standard deviation of each boundary coordinate, m (the paper's sigma_dq; 0 when exact).
    top: the obstacle's top height h_max, m; above it the obstacle carries no risk.
    kind: ``points`` (the paper's), ``box`` or ``polygon`` (known exactly: walls, buildings,
    no-fly zones; see :mod:`flightops.planning.shapes`).
    floor: the height of its bottom, m (0: it stands on the ground; a no-fly zone may start higher).
    """

    name: str
    points: np.ndarray
    sigma: float
    top: float
    kind: str = "points"
    floor: float = 0.0


@dataclass(frozen=True)
class VehicleLimits:
    """The vehicle profile to fly, the limits the trajectory must respect, and the body's size.

    radius: m, the horizontal radius of the body with its propellers; the planner keeps the
    body, not only its centre, clear of the obstacles (by default the profile's ``body_radius``).
    """

    profile: str  # a shipped profile's name, or the absolute path of a profile file
    max_speed: float  # m/s
    max_acceleration: float  # m/s^2
    max_tilt: float  # rad
    radius: float = 0.0  # m
    endurance: float | None = None  # s of flight on one battery; None: no limit (one flight)
    reserve: float = 0.2  # share of the endurance kept in hand (vehicle.reserve)
    swap_time: float = 120.0  # s between sorties: landing, battery swap, take-off (vehicle.swap_time)


@dataclass(frozen=True)
class TourParams:
    """The genetic algorithm of Alg. 7 and the local search that polishes its result."""

    population: int = 60
    generations: int = 300
    mutation_rate: float = 0.3
    elite: int = 2
    stall_generations: int = 80
    local_search: bool = True
    ga: bool | str = "auto"  # run the GA first: True, False, or "auto" (up to GA_AUTO_TARGETS targets)


@dataclass(frozen=True)
class PlannerParams:
    """Parameters of Alg. 2-7 (see docs/mission-spec.md for each one's role)."""

    seed: int = 1
    nodes: int = 150  # n_PRM^nodes
    neighbour_distance: float = 2.0  # D_nei, m
    links_per_node: int = 8  # L_PRM
    allowable_risk: float = 0.2  # P_adm
    risk_lambda: float = 0.1  # lambda of Alg. 2
    safety_margin: float = 0.05  # m, clearance of the vehicle body beyond its radius
    augmentation_nodes: int = 5  # n_aug
    max_augmentation_rounds: int = 100
    risk_aware_links: bool = True
    shortcut_path: bool = True  # skip waypoints whose neighbours link directly (not in the paper)
    return_home: bool = True
    tour: TourParams = field(default_factory=TourParams)


@dataclass(frozen=True)
class TrajectoryParams:
    """Theorem 1: the effort weight R_a = diag(effort_weight) of eq. 15 (s^4/m^2 per axis)."""

    effort_weight: np.ndarray


@dataclass(frozen=True)
class FleetParams:
    """The ``fleet`` section and the fleet's vehicles: how far apart they stay, where each one starts, what each is.

    separation: m, the least horizontal distance between two vehicles' centres (unless vertically
    apart): ``fleet.separation`` when given (every pair), else the largest pair's default;
    vertical_separation: m, how far below another a vehicle must be to pass under it
    horizontally closer than its pair's separation: ``fleet.vertical_separation`` when given (every pair),
    else the largest pair's default (:func:`default_vertical_separation`); vertical_separations: m, shape
    (N, N), each pair's; homes: m, shape (N, 2), each
    vehicle's home (x, y) on the ground; it takes off to the spec's start height above it.
    members: each vehicle's profile and limits (``vehicles: N``: N times the spec's ``vehicle``; a list of
    vehicles: each entry's, its defaults the spec's ``vehicle``). separations: m, shape (N, N), each pair's
    separation (0 on the diagonal): ``fleet.separation``, or the sum of the two profiles' body radii plus
    :data:`SEPARATION_MARGIN`. listed: the spec gave a list of vehicles (not a count).
    """

    separation: float
    vertical_separation: float
    homes: np.ndarray
    members: tuple = ()
    separations: np.ndarray | None = None
    listed: bool = False
    vertical_separations: np.ndarray | None = None

    def verticals(self):
        """m: the pairs' vertical separations ((N, N) matrix), or the one number."""
        return self.vertical_separations if self.vertical_separations is not None else self.vertical_separation

    def pair_separation(self, a: int, b: int) -> float:
        """m, the separation of vehicles ``a`` and ``b`` (0-based)."""
        return float(self.separations[a, b]) if self.separations is not None else float(self.separation)


#: the most vehicles a spec may plan for
MAX_VEHICLES = 16
#: m added to the two vehicles' body radii for the default ``fleet.separation``
SEPARATION_MARGIN = 0.3
#: m, the least default ``fleet.vertical_separation``: below a Crazyflie's downwash (Crazyswarm's downwash
#: ellipsoid, Preiss et al. ICRA 2017: 0.3 m half-height, so 0.5 m with room)
DEFAULT_VERTICAL_SEPARATION = 0.5


def default_vertical_separation(radii) -> np.ndarray:
    """m, (N, N): each pair's default vertical separation, from the two bodies' radii (m, (N,)).

    At least :data:`DEFAULT_VERTICAL_SEPARATION` (the Crazyflie's downwash), and at least the two body radii
    plus :data:`SEPARATION_MARGIN`, as the horizontal default: a vehicle passing right above another must
    clear its body as one passing beside it does (the simulated worlds' collision is at the sum of the radii;
    0.5 m is less than one x500's 0.82 m width, so the 0.5 m rule let two x500s pass 0.5 m apart vertically,
    a collision). Two Crazyflies 0.5 m (0.44 m by their bodies), paper + paper 0.894 m, x500 + x500
    1.122 m. No profile carries a downwash figure; an x500's downwash reaches further below than this (the
    rule is a body's clearance, not a downwash-free zone for large vehicles).
    """
    radii = np.asarray(radii, dtype=float)
    pairs = np.maximum(DEFAULT_VERTICAL_SEPARATION, radii[:, None] + radii[None, :] + SEPARATION_MARGIN)
    np.fill_diagonal(pairs, 0.0)
    return pairs


@dataclass(frozen=True)
class GeoHome:
    """Where the local ENU origin lies on Earth, for the QGroundControl export (deg, deg, m AMSL)."""

    latitude: float
    longitude: float
    altitude: float


@dataclass(frozen=True)
class MissionSpec:
    """A whole mission spec, validated. ``source`` is the file it came from (for messages)."""

    name: str
    workspace: Workspace
    start: np.ndarray  # m, shape (3,): the take-off point p0; home is the ground below it
    obstacles: tuple[Obstacle, ...]
    sensor_radius: float  # R_s, m
    arrival_distance: float  # d_arv, m
    dwell_time: float  # delta t_DA, s
    hold_margin: float  # s the trajectory holds each target beyond delta t_DA (arrival.hold_margin)
    vehicle: VehicleLimits
    planner: PlannerParams
    trajectory: TrajectoryParams
    setpoint_rate: float  # Hz
    home_geo: GeoHome | None
    source: str
    document: dict  # the spec as loaded, with defaults filled in (echoed into plan files)
    min_coverage: float | None = None  # sensor.min_coverage: the share of the free volume to see
    vehicles: int = 1  # how many vehicles share the targets (``vehicles``)
    fleet: FleetParams | None = None  # with vehicles > 1: separations and homes (``fleet``)

    @property
    def hold_time(self) -> float:
        """s the trajectory holds at each target: delta t_DA plus the hold margin."""
        return self.dwell_time + self.hold_margin

    def with_seed(self, seed: int) -> "MissionSpec":
        """The same mission with another planner seed."""
        from dataclasses import replace

        planner = replace(self.planner, seed=int(seed))
        document = _deep_copy(self.document)
        document["planner"]["seed"] = int(seed)
        return replace(self, planner=planner, document=document)


def _deep_copy(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: _deep_copy(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_deep_copy(v) for v in value]
    return value


# --------------------------------------------------------------------------------------------
# Loading


_TOP_KEYS = ("format", "name", "workspace", "start", "obstacles", "sensor", "arrival", "vehicle", "planner",
             "trajectory", "setpoints", "home_geo", "vehicles", "fleet")


def parse_mission(document: Any, source: str = "<mission>") -> MissionSpec:
    """Validate a parsed YAML document and build the :class:`MissionSpec`.

    Raises
    ------
    InputError
        Naming ``source``, the field and the expectation, for the first problem found.
    """
    top = _Reader(source, document, "", _TOP_KEYS)
    top.text("format", _REQUIRED, choices=(SPEC_FORMAT,), what=f"'{SPEC_FORMAT}'")
    name = top.text("name", _REQUIRED, pattern=r"[A-Za-z0-9][A-Za-z0-9_.-]{0,63}",
                    what="a name of letters, digits, '_', '-' or '.' (it names the output files)")

    ws = top.child("workspace", ("center", "half_extents"))
    center = ws.vector("center", 3, _REQUIRED)
    half = ws.vector("half_extents", 3, _REQUIRED, positive=True)
    workspace = Workspace(center=center, half_extents=half)
    if workspace.lower[2] < -1e-9:
        raise InputError(source, "workspace", "a box above the ground (center z - half_extents z >= 0)",
                         f"floor at z = {workspace.lower[2]:g} m")

    start = top.vector("start", 3, _REQUIRED)
    if not workspace.contains(start):
        raise InputError(source, "start", "a point inside the workspace box", [float(v) for v in start])

    obstacles = _parse_obstacles(source, top, workspace)

    sensor = top.child("sensor", ("radius", "min_coverage"))
    sensor_radius = sensor.number("radius", _REQUIRED, low=0.0, low_open=True, what="a sensor radius > 0 m")
    min_coverage = None
    if sensor.mapping.get("min_coverage") is not None:
        min_coverage = sensor.number("min_coverage", _REQUIRED, low=0.0, low_open=True, high=1.0,
                                     what="a share of the free volume in (0, 1], e.g. 0.99")
    arrival = top.child("arrival", ("distance", "dwell", "hold_margin"))
    arrival_distance = arrival.number("distance", _REQUIRED, low=0.0, low_open=True, what="a distance > 0 m")
    dwell = arrival.number("dwell", _REQUIRED, low=0.0, what="a dwell time >= 0 s")
    hold_margin = arrival.number("hold_margin", DEFAULT_HOLD_MARGIN, low=0.0, high=60.0,
                                 what="a hold margin of 0-60 s")

    veh = top.child("vehicle", ("profile", "max_speed", "max_acceleration", "max_tilt_deg", "radius", "endurance",
                                "reserve", "swap_time"))
    profile, profile_params = _vehicle_profile(source, veh)
    vehicle = VehicleLimits(
        profile=profile,
        max_speed=veh.number("max_speed", _REQUIRED, low=0.0, low_open=True, high=30.0),
        max_acceleration=veh.number("max_acceleration", _REQUIRED, low=0.0, low_open=True, high=30.0),
        max_tilt=math.radians(veh.number("max_tilt_deg", 25.0, low=0.0, low_open=True, high=80.0)),
        radius=veh.number("radius", profile_params.body_radius, low=0.0, high=MAX_CLEARANCE,
                          what=f"a body radius >= 0 and <= {MAX_CLEARANCE:g} m"),
        endurance=(veh.number("endurance", _REQUIRED, low=10.0, high=36000.0,
                              what="a flight time on one battery of 10 s to 10 h")
                   if veh.mapping.get("endurance") is not None else None),
        reserve=veh.number("reserve", 0.2, low=0.0, high=0.9, what="a share of the endurance of 0-0.9"),
        swap_time=veh.number("swap_time", 120.0, low=0.0, high=36000.0, what="a time between sorties of 0 s to 10 h"),
    )

    planner = _parse_planner(top)

    traj = top.child("trajectory", ("effort_weight",), required=False)
    raw_weight = traj.mapping.get("effort_weight", 1.0)
    if isinstance(raw_weight, (list, tuple)):
        weight = traj.vector("effort_weight", 3, positive=True)
    else:
        weight = _frozen([traj.number("effort_weight", 1.0, low=0.0, low_open=True)] * 3)
    trajectory = TrajectoryParams(effort_weight=weight)

    sp = top.child("setpoints", ("rate_hz",), required=False)
    rate = sp.number("rate_hz", 100.0, low=1.0, high=1000.0)

    home_geo = None
    if document.get("home_geo") is not None:
        geo = top.child("home_geo", ("latitude", "longitude", "altitude"))
        home_geo = GeoHome(
            latitude=geo.number("latitude", _REQUIRED, low=-90.0, high=90.0),
            longitude=geo.number("longitude", _REQUIRED, low=-180.0, high=180.0),
            altitude=geo.number("altitude", 0.0, low=-500.0, high=9000.0),
        )

    vehicles, fleet = _parse_fleet(top, workspace, start, vehicle, profile_params.body_radius)

    return MissionSpec(
        name=name, workspace=workspace, start=start, obstacles=obstacles, sensor_radius=sensor_radius,
        arrival_distance=arrival_distance, dwell_time=dwell, hold_margin=hold_margin, vehicle=vehicle,
        planner=planner, trajectory=trajectory, setpoint_rate=rate, home_geo=home_geo, source=source, document=top.document,
        min_coverage=min_coverage, vehicles=vehicles, fleet=fleet,
    )


def _parse_fleet(top: _Reader, workspace: Workspace, start: np.ndarray, vehicle: VehicleLimits, body_radius: float):
    """``vehicles`` and ``fleet`` -> (N, FleetParams or None).

    ``vehicles`` is a count (every vehicle the spec's ``vehicle``) or a list of vehicles, each with its
    home, profile and limits (:func:`_fleet_members`). A spec without them (or with ``vehicles: 1``) echoes
    neither, so its plan (and plan hash) is what it was before fleets existed.
    """
    source = top.source
    if isinstance(top.mapping.get("vehicles"), list):
        return _listed_fleet(top, workspace, start, vehicle)
    vehicles = top.integer("vehicles", 1, low=1, high=MAX_VEHICLES)
    if vehicles == 1:
        top.document.pop("vehicles", None)
        if top.mapping.get("fleet") is not None:
            raise InputError(source, "fleet", "a fleet section only with vehicles >= 2", "vehicles: 1")
        return 1, None
    fl = top.child("fleet", ("separation", "vertical_separation", "homes"), required=False)
    separation = fl.number("separation", 2.0 * body_radius + SEPARATION_MARGIN, low=0.0, low_open=True, high=100.0,
                           what="a horizontal separation > 0 and <= 100 m")
    vertical, verticals = _vertical_separation(fl, [body_radius] * vehicles)
    raw = fl.mapping.get("homes")
    if raw is None:
        homes = default_homes(workspace, start, vehicles, separation, source)
    else:
        expectation = f"a list of {vehicles} homes [x, y] in metres (one per vehicle), inside the workspace"
        if not isinstance(raw, list) or len(raw) != vehicles or not all(_is_point(h) for h in raw):
            raise InputError(source, "fleet.homes", expectation, raw)
        homes = np.array(raw, dtype=float)
        for k, home in enumerate(homes):
            _home_inside(source, f"fleet.homes[{k}]", home, workspace, start)
    fl.document["homes"] = homes.tolist()
    pairs = np.full((vehicles, vehicles), separation)
    np.fill_diagonal(pairs, 0.0)
    return vehicles, FleetParams(separation=separation, vertical_separation=vertical, homes=_frozen(homes),
                                 members=(vehicle,) * vehicles, separations=_frozen(pairs),
                                 vertical_separations=_frozen(verticals))


#: the fields of one entry of a list of vehicles
VEHICLE_ENTRY_KEYS = ("home", "profile", "max_speed", "max_acceleration", "max_tilt_deg", "radius", "endurance",
                      "reserve", "swap_time")


def _is_point(value) -> bool:
    return isinstance(value, (list, tuple)) and len(value) == 2 and all(
        not isinstance(v, bool) and isinstance(v, (int, float)) and math.isfinite(v) for v in value)


def _home_inside(source: str, field_name: str, home, workspace: Workspace, start: np.ndarray) -> None:
    if not workspace.contains(np.array([home[0], home[1], start[2]])):
        raise InputError(source, field_name, "a home inside the workspace's x-y extents", [float(v) for v in home])


def _vertical_separation(fl: _Reader, radii) -> tuple[float, np.ndarray]:
    """``fleet.vertical_separation`` for every pair, else each pair's default (:func:`default_vertical_separation`)
    -> (the largest pair's, the (N, N) matrix). The spec's echo holds the largest (0.5 m for Crazyflies, as before)."""
    pairs = default_vertical_separation(radii)
    if fl.mapping.get("vertical_separation") is not None:
        pairs[:] = fl.number("vertical_separation", _REQUIRED, low=0.0, high=100.0,
                             what="a vertical separation >= 0 and <= 100 m")
        np.fill_diagonal(pairs, 0.0)
        return float(pairs.max()), pairs
    largest = float(pairs.max())
    fl.document["vertical_separation"] = largest
    return largest, pairs


def _listed_fleet(top: _Reader, workspace: Workspace, start: np.ndarray, vehicle: VehicleLimits):
    """``vehicles: [{home, profile, ...}, ...]``: each vehicle its own home, profile and limits -> (N, FleetParams)."""
    source = top.source
    raw = top.mapping["vehicles"]
    if not 2 <= len(raw) <= MAX_VEHICLES:
        raise InputError(source, "vehicles", f"a list of 2-{MAX_VEHICLES} vehicles (or a number of vehicles)",
                         f"{len(raw)} vehicles")
    members, radii, homes, documents = [], [], [], []
    for k, entry in enumerate(raw):
        limits, body_radius, home, document = _fleet_member(source, entry, f"vehicles[{k}]", vehicle, workspace, start)
        members.append(limits)
        radii.append(body_radius)
        homes.append(home)
        documents.append(document)
    top.document["vehicles"] = documents
    fl = top.child("fleet", ("separation", "vertical_separation", "homes"), required=False)
    if fl.mapping.get("homes") is not None:
        raise InputError(source, "fleet.homes", "no fleet.homes with a list of vehicles (each vehicle's home is "
                         "vehicles[k].home)", fl.mapping["homes"])
    radii = np.array(radii)
    pairs = radii[:, None] + radii[None, :] + SEPARATION_MARGIN
    if fl.mapping.get("separation") is not None:
        pairs[:] = fl.number("separation", _REQUIRED, low=0.0, low_open=True, high=100.0,
                             what="a horizontal separation > 0 and <= 100 m")
    np.fill_diagonal(pairs, 0.0)
    vertical, verticals = _vertical_separation(fl, radii)
    return len(members), FleetParams(separation=float(pairs.max()), vertical_separation=vertical,
                                     homes=_frozen(homes), members=tuple(members), separations=_frozen(pairs),
                                     listed=True, vertical_separations=_frozen(verticals))


def _fleet_member(source: str, entry, path: str, vehicle: VehicleLimits, workspace: Workspace, start: np.ndarray):
    """One entry of a list of vehicles -> (its VehicleLimits, its profile's body radius, home (x, y), its document).

    Every field but ``home`` defaults to the spec's ``vehicle`` (its ``radius`` only when the entry flies the
    spec's profile; another profile's default radius is that profile's ``body_radius``).
    """
    reader = _Reader(source, entry, path, VEHICLE_ENTRY_KEYS)
    home = entry.get("home")
    if not _is_point(home):
        raise InputError(source, f"{path}.home", "the vehicle's home [x, y] in metres, on the ground below its "
                         "take-off point", home)
    _home_inside(source, f"{path}.home", home, workspace, start)
    reader.document["home"] = [float(v) for v in home]
    profile, params = _vehicle_profile(source, reader, default=vehicle.profile)
    same = profile == vehicle.profile
    endurance = None
    if entry.get("endurance") is not None or vehicle.endurance is not None:
        endurance = reader.number("endurance", vehicle.endurance, low=10.0, high=36000.0,
                                  what="a flight time on one battery of 10 s to 10 h")
    limits = VehicleLimits(
        profile=profile,
        max_speed=reader.number("max_speed", vehicle.max_speed, low=0.0, low_open=True, high=30.0),
        max_acceleration=reader.number("max_acceleration", vehicle.max_acceleration, low=0.0, low_open=True,
                                       high=30.0),
        max_tilt=math.radians(reader.number("max_tilt_deg", math.degrees(vehicle.max_tilt), low=0.0, low_open=True,
                                            high=80.0)),
        radius=reader.number("radius", vehicle.radius if same else params.body_radius, low=0.0, high=MAX_CLEARANCE,
                             what=f"a body radius >= 0 and <= {MAX_CLEARANCE:g} m"),
        endurance=endurance,
        reserve=reader.number("reserve", vehicle.reserve, low=0.0, high=0.9, what="a share of the endurance of 0-0.9"),
        swap_time=reader.number("swap_time", vehicle.swap_time, low=0.0, high=36000.0,
                                what="a time between sorties of 0 s to 10 h"),
    )
    return limits, float(params.body_radius), (float(home[0]), float(home[1])), reader.document


def default_homes(workspace: Workspace, start: np.ndarray, count: int, separation: float,
                  source: str = "<mission>") -> np.ndarray:
    """The default homes: the spec's start, then neighbours 2 x ``separation`` apart along x.

    They go from the start towards the workspace's centre along x; a home that would leave the
    workspace starts a new row 2 x ``separation`` towards the centre along y.
    """
    step = 2.0 * separation
    sx = 1.0 if workspace.center[0] >= start[0] else -1.0
    sy = 1.0 if workspace.center[1] >= start[1] else -1.0
    homes = []
    x, y = float(start[0]), float(start[1])
    while len(homes) < count:
        if not workspace.contains(np.array([x, y, start[2]])):
            if len(homes) and x == float(start[0]):
                break  # a new row is out of the box too
            x, y = float(start[0]), y + sy * step
            continue
        homes.append((round(x, 9), round(y, 9)))
        x += sx * step
    if len(homes) < count:
        raise InputError(source, "fleet.homes", f"{count} homes {step:g} m apart inside the workspace "
                         "(give fleet.homes, or a smaller fleet.separation)", f"room for {len(homes)}")
    return np.array(homes, dtype=float)


def _vehicle_profile(source: str, veh: _Reader, default=_REQUIRED):
    """``vehicle.profile`` (or ``vehicles[k].profile``): a shipped profile's name, or a profile file (``*.yaml``)
    relative to the spec's folder, which is loaded (and so validated) here; the name to record (a file's
    absolute path) and the profile."""
    from flightops.vehicle.profiles import get_profile, is_profile_file

    field_name = veh._name("profile")
    name = veh.text("profile", default, what=f"a vehicle profile ({', '.join(PROFILE_NAMES)}) or a profile "
                    "file (.yaml, relative to the spec)")
    if name in PROFILES:
        return name, PROFILES[name]
    if not is_profile_file(name):
        raise InputError(source, field_name, f"a vehicle profile ({', '.join(PROFILE_NAMES)}) or a profile "
                         "file (.yaml, relative to the spec)", name)
    spec_file = Path(source)
    folder = spec_file.parent if spec_file.is_file() else Path.cwd()
    path = (folder / name).resolve()
    if not path.is_file():
        raise InputError(source, field_name, "a vehicle profile file that exists (relative to the spec's "
                         f"folder: {path})", name)
    resolved = str(path)
    veh.document["profile"] = resolved
    return resolved, get_profile(resolved)


def _parse_obstacles(source: str, top: _Reader, workspace: Workspace) -> tuple[Obstacle, ...]:
    raw = top.mapping.get("obstacles", [])
    if raw is None:
        raw = []
    if not isinstance(raw, list):
        raise InputError(source, "obstacles", "a list of obstacles", raw)
    obstacles = []
    documents = []
    names = set()
    for index, item in enumerate(raw):
        path = f"obstacles[{index}]"
        if isinstance(item, dict) and ("box" in item or "polygon" in item or "geojson" in item):
            for obstacle, document in _exact_obstacles(source, item, path, workspace, top):
                if obstacle.name in names:
                    raise InputError(source, f"{path}.name", "a name no other obstacle has", obstacle.name)
                names.add(obstacle.name)
                obstacles.append(obstacle)
            documents.append(document)
            continue
        ob = _Reader(source, item, path, ("name", "points", "sigma", "top"))
        name = ob.text("name", f"obstacle_{index}", pattern=r"[A-Za-z0-9_.-]{1,64}",
                       what="a name of letters, digits, '_', '-' or '.'")
        if name in names:
            raise InputError(source, f"{path}.name", "a name no other obstacle has", name)
        names.add(name)
        points = item.get("points") if isinstance(item, dict) else None
        expectation = "a list of at least 5 boundary points [x, y] or [x, y, z] in metres (eq. 2)"
        if not isinstance(points, list) or len(points) < 5:
            raise InputError(source, f"{path}.points", expectation,
                             f"{len(points)} points" if isinstance(points, list) else points)
        widths = {len(p) if isinstance(p, (list, tuple)) else -1 for p in points}
        if widths not in ({2}, {3}) or not all(
                not isinstance(v, bool) and isinstance(v, (int, float)) and math.isfinite(v) for p in points for v in p):
            raise InputError(source, f"{path}.points", expectation, points)
        array = np.array(points, dtype=float)
        ob.document["points"] = array.tolist()
        if widths == {3}:
            top_height = ob.number("top", float(array[:, 2].max()), low=0.0, low_open=True,
                                   what="the obstacle's top height > 0 m")
        else:
            top_height = ob.number("top", _REQUIRED, low=0.0, low_open=True, what="the obstacle's top height > 0 m")
        sigma = ob.number("sigma", 0.0, low=0.0, what="a boundary uncertainty (standard deviation) >= 0 m")
        xy = array[:, :2]
        inside = np.all(np.abs(xy - workspace.center[:2]) <= workspace.half_extents[:2] + 1e-9, axis=1)
        if not inside.all():
            bad = xy[~inside][0]
            raise InputError(source, f"{path}.points", "boundary points inside the workspace's x-y extents",
                             [float(bad[0]), float(bad[1])])
        spread = np.ptp(xy, axis=0)
        if np.min(spread) <= 1e-6:
            raise InputError(source, f"{path}.points", "points spread in both x and y (they lie on a line)", points)
        obstacles.append(Obstacle(name=name, points=_frozen(xy), sigma=sigma, top=top_height))
        documents.append(ob.document)
    top.document["obstacles"] = documents
    return tuple(obstacles)


def _exact_obstacles(source: str, item: dict, path: str, workspace: Workspace, top: "_Reader"):
    """Obstacles known exactly: ``box``, ``polygon`` or ``geojson`` -> [(Obstacle, ...)], its document.

    Yields (obstacle, document) pairs; a GeoJSON file gives one obstacle per Polygon feature (the
    document is the entry itself, echoed once).
    """
    from flightops.planning.shapes import box_corners

    kinds = [k for k in ("box", "polygon", "geojson") if k in item]
    if len(kinds) > 1:
        raise InputError(source, path, "one of box, polygon or geojson", kinds)
    kind = kinds[0]
    allowed = {"box": ("name", "box", "top", "floor"), "polygon": ("name", "polygon", "top", "floor"),
               "geojson": ("geojson", "top", "floor", "name")}[kind]
    ob = _Reader(source, item, path, allowed)
    heights = None  # a GeoJSON entry may leave the top to each feature's properties
    if "top" in item or kind != "geojson":
        heights = ob.number("top", _REQUIRED, low=0.0, low_open=True, what="the obstacle's top (ceiling) height > 0 m")
    floor = ob.number("floor", 0.0, low=0.0, what="the obstacle's floor height >= 0 m")
    if heights is not None and not heights > floor:
        raise InputError(source, f"{path}.top", f"a top above the floor ({floor:g} m)", heights)
    if kind == "geojson":
        entries = _geojson_polygons(source, item, path, top, heights, floor)
        return [(Obstacle(name=n, points=_frozen(poly), sigma=0.0, top=t, kind="polygon", floor=f), ob.document)
                for n, poly, t, f in entries]
    name = ob.text("name", f"obstacle_{path[10:-1]}", pattern=r"[A-Za-z0-9_.-]{1,64}",
                   what="a name of letters, digits, '_', '-' or '.'")
    if kind == "box":
        box = ob.child("box", ("center", "size", "yaw_deg"))
        centre = box.vector("center", 2, _REQUIRED)
        size = box.vector("size", 2, _REQUIRED, positive=True)
        yaw = math.radians(box.number("yaw_deg", 0.0, low=-360.0, high=360.0))
        polygon = box_corners(centre, size, yaw)
    else:
        polygon = _polygon_field(source, item.get("polygon"), f"{path}.polygon")
        ob.document["polygon"] = polygon.tolist()
    _inside_workspace(source, polygon, f"{path}.{kind}", workspace)
    return [(Obstacle(name=name, points=_frozen(polygon), sigma=0.0, top=heights, kind=kind, floor=floor),
             ob.document)]


def _polygon_field(source: str, value, field: str) -> np.ndarray:
    """A simple polygon's vertices from a list of [x, y] (closing vertex optional)."""
    expectation = "a list of at least 3 vertices [x, y] in metres, in order, edges not crossing"
    if not isinstance(value, list) or len(value) < 3 or not all(
            isinstance(p, (list, tuple)) and len(p) == 2 and all(
                not isinstance(v, bool) and isinstance(v, (int, float)) and math.isfinite(v) for v in p) for p in value):
        raise InputError(source, field, expectation, value)
    polygon = np.array(value, dtype=float)
    if len(polygon) > 3 and np.allclose(polygon[0], polygon[-1]):
        polygon = polygon[:-1]
    x, y = polygon[:, 0], polygon[:, 1]
    area = 0.5 * abs(float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y)))
    if len(polygon) < 3 or area <= 1e-6:
        raise InputError(source, field, expectation, "a polygon with no area")
    from flightops.planning.shapes import is_simple

    if not is_simple(polygon):
        raise InputError(source, field, expectation, "edges that cross")
    return polygon


def _inside_workspace(source: str, polygon: np.ndarray, field: str, workspace: Workspace) -> None:
    inside = np.all(np.abs(polygon - workspace.center[:2]) <= workspace.half_extents[:2] + 1e-9, axis=1)
    if not inside.all():
        bad = polygon[~inside][0]
        raise InputError(source, field, "a footprint inside the workspace's x-y extents",
                         [round(float(bad[0]), 3), round(float(bad[1]), 3)])


def _geojson_polygons(source: str, item: dict, path: str, top: "_Reader", default_top, floor: float):
    """Polygon features of a GeoJSON file (WGS84 lon/lat) in the local ENU frame of ``home_geo``.

    The conversion is the local tangent plane at ``home_geo`` (equirectangular: east = R cos(lat0)
    dlon, north = R dlat with the WGS84 radii of curvature at lat0): within 1 cm over 1 km. Each
    feature's ``properties`` may give ``name``, ``top`` and ``floor`` (m); otherwise the entry's.
    """
    raw = item.get("geojson")
    field = f"{path}.geojson"
    if not isinstance(raw, str):
        raise InputError(source, field, "a GeoJSON file name (relative to the spec)", raw)
    home = top.mapping.get("home_geo")
    if not isinstance(home, dict) or "latitude" not in home or "longitude" not in home:
        raise InputError(source, "home_geo", "a home_geo {latitude, longitude} to place GeoJSON obstacles", home)
    file = Path(source).parent / raw if source not in ("<mission>", "<embedded>") else Path(raw)
    try:
        document = json.loads(file.read_text())
    except FileNotFoundError:
        raise InputError(source, field, "an existing GeoJSON file", str(file)) from None
    except (OSError, ValueError) as exc:
        raise InputError(str(file), "", "a GeoJSON file", str(exc)) from None
    features = None
    if isinstance(document, dict):
        features = [document] if document.get("type") == "Feature" else document.get("features")
    if not isinstance(features, list):
        raise InputError(str(file), "features", "a FeatureCollection or a Feature", type(document).__name__)
    lat0, lon0 = math.radians(float(home["latitude"])), float(home["longitude"])
    a, e2 = 6378137.0, 6.69437999014e-3  # WGS84
    north_radius = a * (1 - e2) / (1 - e2 * math.sin(lat0) ** 2) ** 1.5
    east_radius = a / math.sqrt(1 - e2 * math.sin(lat0) ** 2) * math.cos(lat0)
    out = []
    for k, feature in enumerate(features):
        geometry = feature.get("geometry") if isinstance(feature, dict) else None
        if not isinstance(geometry, dict) or geometry.get("type") != "Polygon":
            continue  # points and lines are not obstacles
        props = feature.get("properties") or {}
        ring = geometry.get("coordinates", [None])[0]
        where = f"features[{k}].geometry.coordinates"
        if not isinstance(ring, list) or len(ring) < 4:
            raise InputError(str(file), where, "a closed ring of [longitude, latitude] positions", ring)
        lonlat = np.array([p[:2] for p in ring], dtype=float)
        east = np.radians(lonlat[:, 0] - lon0) * east_radius
        north = (np.radians(lonlat[:, 1]) - lat0) * north_radius
        polygon = _polygon_field(str(file), np.column_stack([east, north]).tolist(), where)
        name = str(props.get("name", f"{item.get('name', 'geojson')}_{k}"))
        height = props.get("top", default_top)
        if not isinstance(height, (int, float)) or isinstance(height, bool) or not height > 0:
            raise InputError(str(file), f"features[{k}].properties.top",
                             f"a top height > 0 m (or {path}.top for every feature)", height)
        bottom = props.get("floor", floor)
        out.append((name, polygon, float(height), float(bottom)))
    if not out:
        raise InputError(str(file), "features", "at least one Polygon feature", "none")
    return out


def _parse_planner(top: _Reader) -> PlannerParams:
    pl = top.child("planner", ("seed", "nodes", "neighbour_distance", "links_per_node", "allowable_risk",
                               "risk_lambda", "safety_margin", "augmentation_nodes", "max_augmentation_rounds",
                               "risk_aware_links", "shortcut_path", "return_home", "tour"), required=False)
    defaults = PlannerParams()
    tour_reader = pl.child("tour", ("population", "generations", "mutation_rate", "elite", "stall_generations",
                                    "local_search", "ga"), required=False)
    td = TourParams()
    tour = TourParams(
        population=tour_reader.integer("population", td.population, low=4, high=100000),
        generations=tour_reader.integer("generations", td.generations, low=1, high=1000000),
        mutation_rate=tour_reader.number("mutation_rate", td.mutation_rate, low=0.0, high=1.0),
        elite=tour_reader.integer("elite", td.elite, low=0, high=1000),
        stall_generations=tour_reader.integer("stall_generations", td.stall_generations, low=1, high=1000000),
        local_search=tour_reader.boolean("local_search", td.local_search),
        ga=_ga_choice(top.source, tour_reader),
    )
    if tour.ga is False and not tour.local_search:
        raise InputError(top.source, "planner.tour", "ga or local_search on (the paper's GA, the search, or both)",
                         "both false")
    if tour.elite >= tour.population:
        raise InputError(top.source, "planner.tour.elite", f"fewer elite tours than the population ({tour.population})",
                         tour.elite)
    return PlannerParams(
        seed=pl.integer("seed", defaults.seed, low=0, high=2**63 - 1),
        nodes=pl.integer("nodes", defaults.nodes, low=10, high=100000),
        neighbour_distance=pl.number("neighbour_distance", defaults.neighbour_distance, low=0.0, low_open=True),
        links_per_node=pl.integer("links_per_node", defaults.links_per_node, low=1, high=1000),
        allowable_risk=pl.number("allowable_risk", defaults.allowable_risk, low=0.0, low_open=True),
        risk_lambda=pl.number("risk_lambda", defaults.risk_lambda, low=0.0),
        safety_margin=pl.number("safety_margin", defaults.safety_margin, low=0.0, high=MAX_CLEARANCE,
                                what=f"a safety margin >= 0 and <= {MAX_CLEARANCE:g} m"),
        augmentation_nodes=pl.integer("augmentation_nodes", defaults.augmentation_nodes, low=1, high=10000),
        max_augmentation_rounds=pl.integer("max_augmentation_rounds", defaults.max_augmentation_rounds, low=1,
                                           high=100000),
        risk_aware_links=pl.boolean("risk_aware_links", defaults.risk_aware_links),
        shortcut_path=pl.boolean("shortcut_path", defaults.shortcut_path),
        return_home=pl.boolean("return_home", defaults.return_home),
        tour=tour,
    )


def _ga_choice(source: str, reader: "_Reader") -> bool | str:
    value = reader.mapping.get("ga", "auto")
    if value not in (True, False, "auto") or isinstance(value, (int, float)) and not isinstance(value, bool):
        raise InputError(source, "planner.tour.ga", "true, false or 'auto'", value)
    reader.document["ga"] = value
    return value


def load_mission(path: str | Path) -> MissionSpec:
    """Load and validate a mission spec from a YAML file.

    ``path`` may also be the name of an embedded mission (``default``).
    """
    text, source = _read_spec_text(path)
    try:
        document = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f"line {mark.line + 1}" if mark is not None else ""
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise InputError(source, where, f"valid YAML ({problem})") from None
    if document is None:
        raise InputError(source, "", "a mission spec (the file is empty)")
    return parse_mission(document, source)


def _read_spec_text(path: str | Path) -> tuple[str, str]:
    if str(path) == DEFAULT_MISSION:
        return embedded_mission_text(), f"<embedded {DEFAULT_MISSION} mission>"
    path = Path(path)
    source = str(path)
    try:
        raw = path.read_bytes()
    except FileNotFoundError:
        raise InputError(source, "", "an existing mission spec file", "no such file") from None
    except IsADirectoryError:
        raise InputError(source, "", "a mission spec file", "a directory") from None
    except OSError as exc:
        raise InputError(source, "", "a readable mission spec file", exc.strerror) from None
    try:
        return raw.decode("utf-8"), source
    except UnicodeDecodeError:
        raise InputError(source, "", "a UTF-8 text file", "undecodable bytes") from None


def embedded_mission_text() -> str:
    """The YAML text of the embedded default mission."""
    return resources.files("flightops.data").joinpath("default_mission.yaml").read_text(encoding="utf-8")
