"""``flightops plan``'s work: plan a spec and write its files, all or nothing.

:func:`plan_to_files` loads the spec, checks every option before planning (a missing home for
``--export qgc`` fails before any work), plans, renders every file in memory and only then
writes them, each atomically (:class:`~flightops.atomic.AtomicOutputs`): an error at any point
leaves the output folder untouched (not even created).

Files, in ``out_dir``: ``NAME.plan.json`` (the plan), ``NAME.setpoints.csv`` (the setpoint
file) -- or, for a mission split into battery sorties (``vehicle.endurance``), one
``NAME.sNN.setpoints.csv`` per sortie and the manifest ``NAME.mission.json`` that
``flightops fly`` takes --, and on request ``NAME.poly7.csv`` (Crazyflie), ``NAME.plan`` (QGroundControl),
``NAME.png`` (the picture). A fleet (``vehicles``) writes, instead of the setpoint files and
exports, one setpoint file per vehicle and sortie, their exports under the same names, and the fleet
manifest ``NAME.fleet.json`` (:mod:`~flightops.planning.fleet_outputs`). Everything but the plan
JSON's ``timings`` is the same, byte for byte, for the same spec and seed.
"""

from __future__ import annotations

import sys
from pathlib import Path

from flightops.atomic import AtomicOutputs
from flightops.console import Console, to_json
from flightops.errors import InputError
from flightops.export.crazyflie import poly7_csv
from flightops.export.qgc import parse_home, qgc_plan
from flightops.planning.fleet import plan_fleet, shared_spec
from flightops.planning.fleet_legs import default_workers
from flightops.planning.planner import STAGES, Plan, plan, plan_document
from flightops.setpoints import MANIFEST_FORMAT, format_setpoints
from flightops.world import load_mission

EXPORTS = ("crazyflie", "qgc")


class _StageBar:
    """A progress bar over the planner's stages on a terminal; silent otherwise."""

    def __init__(self, name: str):
        self.bar = None
        if sys.stderr.isatty():
            from tqdm import tqdm

            self.bar = tqdm(total=len(STAGES), desc=f"planning {name}", unit="stage", file=sys.stderr, leave=False)
        self.started = False

    def __call__(self, stage: str) -> None:
        if self.bar is None:
            return
        if self.started:
            self.bar.update(1)
        self.started = True
        self.bar.set_postfix_str(stage)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.update(self.bar.total - self.bar.n)
            self.bar.close()


class _LegBar:
    """A progress bar over a fleet's legs from and to its homes (:mod:`.fleet_legs`) on a terminal; silent
    otherwise."""

    def __init__(self, name: str):
        self.name = name
        self.bar = None

    def __call__(self, done: int, total: int) -> None:
        if self.bar is None:
            if not sys.stderr.isatty():
                return
            from tqdm import tqdm

            self.bar = tqdm(total=total, desc=f"planning {self.name}'s legs from and to the homes", unit="leg",
                            file=sys.stderr, leave=False)
        self.bar.update(done - self.bar.n)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def _home_for(spec, home: str | None) -> tuple[float, float, float]:
    if home is not None:
        return parse_home(home)
    if spec.home_geo is None:
        raise InputError(spec.source, "home_geo", "a home_geo {latitude, longitude, altitude} for --export qgc "
                         "(or --home LAT,LON,ALT on the command line)", "nothing")
    return spec.home_geo.latitude, spec.home_geo.longitude, spec.home_geo.altitude


def render_files(p: Plan, out_dir: Path, exports: tuple[str, ...] = (), home: tuple | None = None,
                 plot: bool = False, fleet=None) -> tuple[dict[str, tuple[Path, bytes]], list[str]]:
    """Every file of a plan in memory -> ({kind: (path, bytes)}, warnings).

    ``fleet``: a :class:`~flightops.planning.fleet.FleetPlan` of ``p``: its vehicles' setpoint files, their
    exports (one per vehicle and sortie, :mod:`~flightops.planning.fleet_outputs`) and ``NAME.fleet.json``
    replace the one vehicle's setpoint files and exports.
    """
    name = p.spec.name
    files: dict[str, tuple[Path, bytes]] = {}
    warnings: list[str] = []
    files["plan"] = (out_dir / f"{name}.plan.json", (to_json(plan_document(p), indent=1) + "\n").encode())
    if fleet is not None:
        from flightops.planning.fleet_outputs import fleet_files

        more, warnings = fleet_files(fleet, out_dir, exports, home)
        files.update(more)
        exports = ()  # the fleet's are per vehicle and sortie
    elif p.sorties:  # one file per battery, and the manifest that flies them in turn; no whole-mission file
        for sortie in p.sorties:
            files[f"sortie{sortie.index}"] = (out_dir / sortie_file_name(name, sortie.index),
                                              format_setpoints(sortie.setpoints).encode())
        warnings.extend(_sortie_exports(p, out_dir, exports, home, files))
        files["manifest"] = (out_dir / f"{name}.mission.json",
                             (to_json(manifest_document(p, exports), indent=1) + "\n").encode())
        exports = ()  # one per sortie, as the setpoint files (a whole-mission export would fly every sortie at once)
    else:
        files["setpoints"] = (out_dir / f"{name}.setpoints.csv", format_setpoints(p.setpoints).encode())
    if "crazyflie" in exports:
        text, more = poly7_csv(p.trajectory.segments)
        warnings.extend(more)
        files["crazyflie"] = (out_dir / f"{name}.poly7.csv", text.encode())
    if "qgc" in exports:
        spec = p.spec
        text = qgc_plan(p.tour.waypoints, p.tour.waypoint_targets, home, spec.start, spec.workspace.lower,
                        spec.workspace.upper, spec.hold_time, spec.arrival_distance, spec.vehicle.max_speed,
                        spec.planner.return_home)
        files["qgc"] = (out_dir / f"{name}.plan", text.encode())
    if plot:
        from flightops.planning.plot import plan_png

        files["plot"] = (out_dir / f"{name}.png", plan_png(p))
    return files, warnings


def sortie_file_name(name: str, index: int, suffix: str = ".setpoints.csv") -> str:
    """``NAME.s01.setpoints.csv``: the setpoint file of sortie ``index`` (1-based); with ``suffix`` its export's."""
    return f"{name}.s{index:02d}{suffix}"


#: each export's file suffix (a sortie's export is named as its setpoint file)
EXPORT_SUFFIXES = {"crazyflie": ".poly7.csv", "qgc": ".plan"}


def _sortie_exports(p: Plan, out_dir: Path, exports, home, files: dict) -> list[str]:
    """One export per sortie (``NAME.sNN.poly7.csv``, ``NAME.sNN.plan``) into ``files``; the warnings, per file.

    Each sortie's own trajectory (poly7) or its own waypoints from the start and back (a .plan): a battery
    is swapped between them, so no export may fly the whole mission at once."""
    spec = p.spec
    warnings = []
    for sortie in p.sorties:
        if "crazyflie" in exports:
            file = sortie_file_name(spec.name, sortie.index, EXPORT_SUFFIXES["crazyflie"])
            text, more = poly7_csv(sortie.trajectory.segments)
            warnings.extend(f"{file}: {w}" for w in more)
            files[f"crazyflie.sortie{sortie.index}"] = (out_dir / file, text.encode())
        if "qgc" in exports:
            file = sortie_file_name(spec.name, sortie.index, EXPORT_SUFFIXES["qgc"])
            text = qgc_plan(sortie.tour.waypoints, sortie.tour.waypoint_targets, home, spec.start,
                            spec.workspace.lower, spec.workspace.upper, spec.hold_time, spec.arrival_distance,
                            spec.vehicle.max_speed, True)
            files[f"qgc.sortie{sortie.index}"] = (out_dir / file, text.encode())
    return warnings


def manifest_document(p: Plan, exports: tuple[str, ...] = ()) -> dict:
    """The mission manifest (``NAME.mission.json``, format ``MANIFEST_FORMAT``) of a split plan.

    Keys: format, mission, plan_hash, endurance_s, reserve, budget_s, swap_time_s, sorties (each:
    index, setpoints -- the file name, beside the manifest --, targets, duration_s, and with ``exports``
    ``exports`` {kind: file}), and mission_flight_time_s, the sum of the sorties' durations.
    """
    vehicle = p.spec.vehicle
    kinds = [kind for kind in EXPORT_SUFFIXES if kind in exports]
    sorties = [{"index": s.index, "setpoints": sortie_file_name(p.spec.name, s.index), "targets": s.targets,
                "duration_s": s.duration} for s in p.sorties]
    if kinds:
        for entry in sorties:
            entry["exports"] = {kind: sortie_file_name(p.spec.name, entry["index"], EXPORT_SUFFIXES[kind])
                                for kind in kinds}
    return {
        "format": MANIFEST_FORMAT, "mission": p.spec.name, "plan_hash": p.plan_hash,
        "endurance_s": vehicle.endurance, "reserve": vehicle.reserve, "budget_s": p.summary["sortie_budget_s"],
        "swap_time_s": vehicle.swap_time,
        "sorties": sorties,
        "mission_flight_time_s": p.summary["mission_flight_time_s"],
    }


def plan_to_files(spec_path, out_dir, seed: int | None = None, exports: tuple[str, ...] = (), home: str | None = None,
                  plot: bool = False, console: Console | None = None) -> dict:
    """Plan ``spec_path`` and write its files into ``out_dir``; return the summary.

    Parameters
    ----------
    spec_path : a mission spec file, or ``"default"`` for the embedded mission.
    out_dir : the output folder (created if needed, only when the files are written).
    seed : overrides the spec's planner seed.
    exports : any of ``"crazyflie"``, ``"qgc"``.
    home : ``"LAT,LON,ALT"`` for the QGC export (overrides the spec's ``home_geo``).
    plot : also write the PNG.
    console : where the human summary goes (and the warnings).

    Returns
    -------
    dict
        ``mission, seed, plan_hash``, the plan's figures (targets, waypoints, distance_m,
        duration_s, min_clearance_m, ...), ``timings`` (s per stage, and ``total``) and ``files``
        ({kind: path}).

    Raises
    ------
    InputError, PlanningError
        Before anything is written.
    """
    console = console or Console()
    unknown = [e for e in exports if e not in EXPORTS]
    if unknown:
        raise InputError("command line", "--export", "one of " + ", ".join(EXPORTS), unknown[0])
    out_dir = Path(out_dir)
    if out_dir.exists() and not out_dir.is_dir():
        raise InputError("command line", "--output", "a folder for the plan's files", f"{out_dir} is a file")
    spec = load_mission(spec_path)
    home_geo = _home_for(spec, home) if "qgc" in exports else None
    bar = _StageBar(spec.name)
    try:
        p = plan(shared_spec(spec), seed=seed, progress=bar)  # a fleet's: the one-vehicle plan it shares
    finally:
        bar.close()
    fleet = None
    if spec.vehicles > 1:
        legs = _LegBar(spec.name)
        try:
            fleet = plan_fleet(spec, base=p, workers=default_workers(), leg_progress=legs)
        finally:
            legs.close()
    files, warnings = render_files(p, out_dir, tuple(exports), home_geo, plot, fleet=fleet)
    outputs = AtomicOutputs()
    for path, data in files.values():
        outputs.add(path, data)
    outputs.commit()
    for text in warnings:
        console.warn(text)
    summary = {"mission": spec.name, "seed": p.seed, "plan_hash": p.plan_hash, "planner": p.config_name,
               **p.summary, "timings": {**p.timings, "total": sum(p.timings.values())},
               "files": {kind: str(path) for kind, (path, _) in files.items()}, "warnings": warnings}
    if fleet is not None:
        summary["fleet"] = fleet.summary
    console.say(format_summary(summary))
    return summary


def format_summary(summary: dict) -> str:
    """The summary for a person."""
    clearance = summary.get("min_clearance_m")
    clearance_text = (f"{clearance:.2f} m (vehicle body, radius {summary['vehicle_radius_m']:.3g} m)"
                      if clearance is not None else "n/a (no obstacle below the path)")
    along = summary.get("roadmap_waypoints", summary["waypoints"])
    shortcut = f" (shortcut from {along} along the roadmap)" if along != summary["waypoints"] else ""
    stages = ", ".join(f"{k} {1000 * v:.0f} ms" for k, v in summary["timings"].items() if k != "total")
    lines = [
        f"planned {summary['mission']} (seed {summary['seed']}, {summary['planner']})",
        f"  targets {summary['targets']}, waypoints {summary['waypoints']}{shortcut}, distance "
        f"{summary['distance_m']:.1f} m, duration {summary['duration_s']:.1f} s",
        f"  minimum clearance {clearance_text}, peak speed {summary['max_speed_mps']:.2f} m/s, "
        f"peak acceleration {summary['max_acceleration_mps2']:.2f} m/s^2",
        f"  roadmap {summary['roadmap_nodes']} nodes, {summary['roadmap_edges']} links, "
        f"{summary['augmentation_rounds']} augmentation rounds",
        f"  time {1000 * summary['timings']['total']:.0f} ms ({stages})",
    ]
    if summary.get("sorties", 1) > 1:
        durations = ", ".join(f"{d:.0f}" for d in summary["sortie_durations_s"])
        lines.insert(2, f"  {summary['sorties']} battery sorties of at most {summary['sortie_budget_s']:.0f} s "
                        f"({durations} s; {summary['mission_flight_time_s']:.0f} s of flight in all)")
    if "coverage" in summary:
        added = summary.get("coverage_targets_added", 0)
        lines.insert(2, f"  coverage {100.0 * summary['coverage']:.1f} % of the free volume within the sensor radius"
                        + (f" ({added} targets added for sensor.min_coverage)" if added else ""))
    if "fleet" in summary:
        f = summary["fleet"]
        one = f["one_vehicle"]
        near = f["closest_approach"]
        profiles = [Path(name).name for name in f["profiles"]]
        mixed = f" ({', '.join(profiles)})" if len(set(profiles)) > 1 else f" of {profiles[0]}"
        lines.insert(2, f"  fleet of {f['vehicles']}{mixed}: makespan {f['makespan_s']:.1f} s (one vehicle, "
                        f"{Path(one['profile']).name} as vehicle 1, {one['makespan_s']:.1f} s), distance "
                        f"{f['total_distance_m']:.1f} m (one vehicle {one['distance_m']:.1f} m), start offsets "
                        + ", ".join(f"{o:g}" for o in f["start_offsets_s"]) + " s")
        horizontal = "n/a" if near["horizontal_m"] is None else f"{near['horizontal_m']:.2f} m"
        lines.insert(3, f"  closest approach {horizontal} horizontally ({near['vertical_m']:.2f} m vertically) of "
                        f"vehicles {near['vehicles'][0]} and {near['vehicles'][1]} at t = {near['time_s']:.1f} s; "
                        f"separation {f['separation_m']:.3g} m, vertical {f['vertical_separation_m']:.3g} m")
        if f.get("holds"):  # the deconfliction's second enforcement (planning/holds.py)
            lines.insert(4, "  longer holds: " + "; ".join(
                f"vehicle {h['vehicle']} +{h['extra_s']:g} s at target {h['target']} (sortie {h['sortie']})"
                for h in f["holds"]))
    lines += [f"  wrote {path}" for path in summary["files"].values()]
    return "\n".join(lines)
