"""A fleet plan's files: one setpoint file per vehicle and sortie, the fleet manifest, and the exports.

Names: ``NAME.vK.setpoints.csv`` (vehicle K's one flight) or ``NAME.vK.sNN.setpoints.csv`` (its
sortie NN), and the exports beside them under the same stem: ``NAME.vK[.sNN].poly7.csv``
(Crazyflie) and ``NAME.vK[.sNN].plan`` (QGroundControl). Everything is rendered in memory; the
caller writes it all or nothing (:class:`~flightops.atomic.AtomicOutputs`).

**What each export can carry of a fleet.** The fleet is deconflicted on the *timing* of its setpoints
(each vehicle's start offset, and where each one is when): an export that keeps a vehicle's timing
keeps its share of that, one that does not cannot.

- ``crazyflie`` (the poly7 trajectory the Crazyflie's high-level commander and Crazyswarm fly): each
  sortie's trajectory exactly, with its timing; what the file cannot hold is *when* it starts, so
  the manifest gives each sortie's start on the fleet clock (``setpoints_start_s``), which whoever
  starts the trajectories must keep (``flightops fly NAME.fleet.json`` keeps it).
- ``qgc`` (a QGroundControl ``.plan`` of the waypoint path): PX4 flies its own speed and acceleration
  between the waypoints and each vehicle starts when it is told, so the plan carries no timing at
  all. Such a fleet is separated only if its *paths* are, whatever the timing: the export is written
  only when every pair of vehicles' paths (the waypoint polylines PX4 flies, and the columns above
  their homes) keeps the pair's separation at any two times
  (:func:`~flightops.planning.deconfliction.paths_apart`); otherwise it is refused, naming the pair
  and where their paths meet.
"""

from __future__ import annotations

from pathlib import Path

from flightops.errors import InputError, PlanningError
from flightops.planning import deconfliction as dc
from flightops.planning.outputs import EXPORT_SUFFIXES

#: the fleet manifest's format (``NAME.fleet.json``)
FLEET_FORMAT = "flightops-fleet-manifest/1"
#: the exports a fleet plan can have, and each one's file suffix
EXPORT_SUFFIX = EXPORT_SUFFIXES  # the same names as a single vehicle's sortie exports
#: m between two points of a path in the QGroundControl export's timing-free check
PATH_STEP = 0.02


def vehicle_file_name(name: str, vehicle: int, sortie: int | None = None, suffix: str = ".setpoints.csv") -> str:
    """``NAME.vK.setpoints.csv`` (one flight) or ``NAME.vK.sNN.setpoints.csv`` (sortie NN), 1-based; another
    ``suffix`` names an export of it."""
    if sortie is None:
        return f"{name}.v{vehicle}{suffix}"
    return f"{name}.v{vehicle}.s{sortie:02d}{suffix}"


def _file_names(name: str, vp, suffix: str = ".setpoints.csv") -> list[str]:
    if len(vp.setpoints) == 1:
        return [vehicle_file_name(name, vp.index, suffix=suffix)]
    return [vehicle_file_name(name, vp.index, k, suffix) for k in range(1, len(vp.setpoints) + 1)]


def sortie_starts(vp) -> list[float]:
    """s on the fleet clock where each of the vehicle's sorties' setpoints begin (its offset, then each sortie
    the vehicle's gap after the previous one's end)."""
    starts, at = [], float(vp.offset)
    for trajectory in vp.trajectories:
        starts.append(at)
        at += float(trajectory.duration) + float(vp.gap)
    return starts


def fleet_document(fp, exports: tuple[str, ...] = ()) -> dict:
    """The fleet manifest (``NAME.fleet.json``, format ``FLEET_FORMAT``).

    Keys: format, mission, plan_hash, clock (what fleet time 0 is), separation_m (the largest pair's),
    pair_separations_m (V x V), vertical_separation_m (the largest pair's), pair_vertical_separations_m (V x V), swap_time_s (vehicle 1's), vehicles (each: index,
    home [x, y, z] -- z the take-off height --, profile, its limits (max_speed_mps, max_acceleration_mps2,
    max_tilt_deg, radius_m), endurance_s, reserve, sortie_budget_s, swap_time_s, gap_s (setpoints to
    setpoints between its sorties), start_offset_s, targets, sorties: setpoints file, setpoints_start_s,
    targets, duration_s, and ``exports`` {kind: file} when exported), makespan_s, total_distance_m,
    one_vehicle {makespan_s, distance_m, profile, ...}, closest_approach (the check's pair, time,
    positions, distances, the pair's separation).
    """
    import math

    p = fp.base
    spec = p.spec
    vehicles = []
    for vp in fp.vehicles:
        names = _file_names(spec.name, vp)
        exported = {kind: _file_names(spec.name, vp, EXPORT_SUFFIX[kind]) for kind in exports}
        sorties = []
        for k, (file, traj, table, start) in enumerate(zip(names, vp.trajectories, vp.setpoints, sortie_starts(vp))):
            entry = {"index": k + 1, "setpoints": file, "setpoints_start_s": start, "duration_s": float(traj.duration),
                     "targets": sorted(set(int(t) for t in table.target[table.target >= 0]),
                                       key=list(table.target).index)}
            if exported:
                entry["exports"] = {kind: files[k] for kind, files in exported.items()}
            sorties.append(entry)
        v = vp.vehicle
        vehicles.append({"index": vp.index, "home": [float(c) for c in vp.home], "profile": v.profile,
                         "max_speed_mps": float(v.max_speed), "max_acceleration_mps2": float(v.max_acceleration),
                         "max_tilt_deg": round(math.degrees(v.max_tilt), 6), "radius_m": float(v.radius),
                         "endurance_s": v.endurance, "reserve": float(v.reserve), "sortie_budget_s": vp.budget,
                         "swap_time_s": float(v.swap_time), "gap_s": float(vp.gap),
                         "start_offset_s": vp.offset, "targets": [int(t) for t in vp.targets],
                         "sorties": sorties})
    s = fp.summary
    return {"format": FLEET_FORMAT, "mission": spec.name, "plan_hash": p.plan_hash,
            "clock": "fleet time 0 is when the vehicles with start_offset_s 0 begin their setpoints; a vehicle "
                     "waits on the ground at home for its offset, then takes off",
            "separation_m": s["separation_m"], "pair_separations_m": s["pair_separations_m"],
            "vertical_separation_m": s["vertical_separation_m"],
            "pair_vertical_separations_m": s["pair_vertical_separations_m"],
            "swap_time_s": float(fp.vehicles[0].vehicle.swap_time), "vehicles": vehicles,
            "makespan_s": s["makespan_s"], "total_distance_m": s["total_distance_m"], "one_vehicle": s["one_vehicle"],
            "closest_approach": s["closest_approach"]}


def fleet_files(fp, out_dir, exports: tuple[str, ...] = (), home: tuple | None = None):
    """({kind: (path, bytes)}, warnings): every vehicle's setpoint files, its exports, and the fleet manifest.

    home: (lat deg, lon deg, alt m AMSL) of the ENU origin, for ``qgc``. Raises InputError (``--export qgc``)
    when the vehicles' paths do not keep their separations whatever the timing (module docstring), and
    PlanningError when a vehicle got no target (``summary["idle_vehicles"]``: a manifest's every vehicle is
    flown; an idle one is not built).
    """
    from flightops.console import to_json
    from flightops.setpoints import format_setpoints

    out_dir = Path(out_dir)
    name = fp.base.spec.name
    for idle in fp.summary.get("idle_vehicles", ()):  # flightops fly flies every vehicle of a manifest
        raise PlanningError(f"{fp.base.spec.source}: vehicle {idle['vehicle']} would fly no target ({idle['why']}), "
                            "and a fleet manifest flies every vehicle; leave it out of vehicles, or move its home "
                            "nearer the targets" + (" or raise its endurance" if "battery" in idle["why"] else ""))
    files, warnings = {}, []
    for vp in fp.vehicles:
        for k, (file, table) in enumerate(zip(_file_names(name, vp), vp.setpoints), start=1):
            files[f"vehicle{vp.index}.sortie{k}"] = (out_dir / file, format_setpoints(table).encode())
    if "crazyflie" in exports:
        more = _crazyflie_exports(fp, out_dir, files)
        warnings.extend(more)
    if "qgc" in exports:
        _qgc_exports(fp, out_dir, files, home)
    files["fleet"] = (out_dir / f"{name}.fleet.json",
                      (to_json(fleet_document(fp, tuple(e for e in EXPORT_SUFFIX if e in exports)), indent=1)
                       + "\n").encode())
    return files, warnings


def _crazyflie_exports(fp, out_dir: Path, files: dict) -> list[str]:
    from flightops.export.crazyflie import poly7_csv

    warnings = []
    name = fp.base.spec.name
    for vp in fp.vehicles:
        for k, (file, trajectory) in enumerate(zip(_file_names(name, vp, EXPORT_SUFFIX["crazyflie"]),
                                                   vp.trajectories), start=1):
            text, more = poly7_csv(trajectory.segments)
            warnings.extend(f"{file}: {w}" for w in more)
            files[f"crazyflie.vehicle{vp.index}.sortie{k}"] = (out_dir / file, text.encode())
    return warnings


def _qgc_exports(fp, out_dir: Path, files: dict, home) -> None:
    from flightops.export.qgc import qgc_plan

    spec = fp.base.spec
    fleet = spec.fleet
    height = float(spec.start[2])
    points = [dc.path_points(vp.home, [w for w, _ in vp.routes], height, PATH_STEP) for vp in fp.vehicles]
    separations = fleet.separations if fleet.separations is not None else fleet.separation
    meeting = dc.paths_apart(points, separations, fleet.verticals(), PATH_STEP)
    if meeting is not None:
        raise InputError("command line", "--export qgc", "a fleet whose vehicles' paths keep their separations "
                         "whatever the timing, since a QGroundControl .plan carries none (PX4 flies its own speed "
                         "between the waypoints, and each vehicle starts when it is told); this fleet is deconflicted "
                         f"in time only: {meeting.describe()}. Fly {spec.name}.fleet.json with flightops fly, or "
                         "use --export crazyflie (each trajectory with its timing)")
    for vp in fp.vehicles:
        for k, (file, (waypoints, held)) in enumerate(zip(_file_names(spec.name, vp, EXPORT_SUFFIX["qgc"]),
                                                          vp.routes), start=1):
            text = qgc_plan(waypoints, held, home, vp.home, spec.workspace.lower, spec.workspace.upper,
                            spec.hold_time, spec.arrival_distance, vp.vehicle.max_speed, True)
            files[f"qgc.vehicle{vp.index}.sortie{k}"] = (out_dir / file, text.encode())
