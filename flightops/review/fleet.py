"""Review a fleet flight (``logs/NAME-STAMP-fleet-sim/``: ``fleet.jsonl`` and one MCAP log per vehicle and sortie).

Each vehicle's logs are analysed by the single-flight review (:func:`flightops.review.analysis.analyse`, with
the fleet's plan ``NAME.plan.json`` beside the manifest attached when the log carries none), and drawn by its
recording (:func:`flightops.review.recording.log_flight`, as flight ``vK`` or ``vK.sNN``), so each vehicle has
the single review's metrics, path, pose and time series. Added for the fleet, on the same ``mission_time``
timeline (the vehicles' logs are on the fleet clock): ``world/vehicles/vK/planned`` (its setpoints' path, in
its colour), ``world/vehicles/vK/home``, ``events/fleet`` (the fleet log's events as text),
``plots/separation/A-B`` (horizontal distance of each pair while vertically within the vertical separation)
and ``plots/separation/bound``.

Fleet metrics (:func:`fleet_metrics`, pure numpy over the logged positions):

- **coverage**: the targets reached by some vehicle (the single review's rule: within the arrival distance
  for the dwell) over all the plan's targets;
- **makespan flown**: from the first take-off (the first ``TAKEOFF`` mode of any log) to the last landing
  (the last logged state of any log: the executor logs until the vehicle is down and disarmed);
- **separation flown**, per pair and overall, by the plan's rule (docs/fleet.md): the least horizontal
  distance while the two are vertically closer than ``vertical_separation_m``, beside the planned bound
  ``separation_m``; the positions are the logged (estimated) states, put on one grid of :data:`GRID` s by
  linear interpolation, a vehicle before its first and after its last logged state standing where it was;
- **near misses**: the intervals in which a pair breaks the rule (closer than the bound horizontally while
  vertically within the vertical separation), with their pair, start, end and least distance.
"""

from __future__ import annotations

import dataclasses
import json
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from flightops.errors import InputError

#: s between two samples of the fleet's positions in the separation check
GRID = 0.01
_VEHICLE_DIR = re.compile(r"^v(\d+)(?:\.s(\d+))?$")


def is_fleet_log(path) -> bool:
    """A fleet flight's folder (holding ``fleet.jsonl``) or its ``fleet.jsonl``."""
    path = Path(path)
    return (path.is_dir() and (path / "fleet.jsonl").is_file()) or path.name == "fleet.jsonl"


@dataclass(frozen=True)
class FleetLogs:
    folder: Path
    records: list
    manifest: dict
    plan: dict | None
    logs: list  # (vehicle index, sortie index, path), in that order


def _plan_beside(manifest_path: str, folder: Path) -> dict | None:
    """NAME.plan.json beside the manifest the flight flew (its path as written, from the cwd of then: tried
    as given and from the folder's parents)."""
    if not manifest_path:
        return None
    name = Path(manifest_path).name.replace(".fleet.json", ".plan.json")
    given = Path(manifest_path).with_name(name)
    candidates = [given] if given.is_absolute() else [given, *(p / given for p in folder.resolve().parents)]
    for candidate in candidates:
        try:
            return json.loads(candidate.read_text())
        except (OSError, ValueError):
            continue
    return None


def load_fleet(path) -> FleetLogs:
    """The fleet log, its manifest, the fleet's plan (when found) and every vehicle's MCAP log.

    Raises
    ------
    InputError
        No ``fleet.jsonl``, not a fleet log, or no vehicle log in the folder.
    """
    from flightops.fly.fleet_log import FLEET_LOG_FORMAT, read_fleet_log

    path = Path(path)
    folder = path if path.is_dir() else path.parent
    jsonl = folder / "fleet.jsonl"
    if not jsonl.is_file():
        raise InputError(str(folder), "fleet.jsonl", "a fleet flight's folder (flightops fly NAME.fleet.json)",
                         "no fleet.jsonl")
    records = read_fleet_log(jsonl)
    if not records or records[0].get("kind") != "manifest" or records[0].get("format") != FLEET_LOG_FORMAT:
        raise InputError(str(jsonl), "first record", f"the manifest record of a {FLEET_LOG_FORMAT} log",
                         records[0] if records else "an empty file")
    logs = []
    for sub in sorted(folder.iterdir()):
        match = _VEHICLE_DIR.match(sub.name)
        if sub.is_dir() and match:
            for mcap in sorted(sub.glob("*.mcap")):
                logs.append((int(match.group(1)), int(match.group(2) or 1), mcap))
    if not logs:
        raise InputError(str(folder), "vK/*.mcap", "one MCAP log per vehicle", "none")
    logs.sort(key=lambda x: (x[0], x[1]))
    return FleetLogs(folder, records, records[0].get("document") or {},
                     _plan_beside(str(records[0].get("manifest", "")), folder), logs)


def positions_on_grid(tracks, grid: np.ndarray) -> np.ndarray:
    """(V, T, 3): each vehicle's positions (``tracks``: per vehicle (t (n,), position (n, 3)), t increasing)
    interpolated onto ``grid``, held at its first and last before and after."""
    out = np.empty((len(tracks), len(grid), 3))
    for k, (t, p) in enumerate(tracks):
        for axis in range(3):
            out[k, :, axis] = np.interp(grid, t, p[:, axis])
    return out


def _pair_value(matrix, labels, a: int, b: int, default: float) -> float:
    """Pair (a, b)'s entry (positions in ``labels``) of a V x V matrix by vehicle index - 1, else ``default``."""
    return float(matrix[labels[a] - 1][labels[b] - 1]) if matrix is not None else default


def separation_flown(grid: np.ndarray, positions: np.ndarray, separation: float, vertical_separation: float,
                     labels=None, pair_bounds=None, pair_verticals=None) -> dict:
    """Per pair (``labels``, the vehicles' indices; default 1, 2, ...) and overall: the least horizontal distance
    while vertically within the pair's vertical separation (and when), the least 3D distance, and the near misses
    (intervals breaking the rule).

    pair_bounds, pair_verticals: m, V x V matrices by vehicle index - 1 (the manifest's ``pair_separations_m`` and
    ``pair_vertical_separations_m``: the pairs of a fleet of different vehicles differ), each pair's bound and
    vertical separation; else ``separation`` and ``vertical_separation`` for every pair."""
    pairs, misses = [], []
    count = positions.shape[0]
    labels = list(labels) if labels is not None else list(range(1, count + 1))
    for a in range(count):
        for b in range(a + 1, count):
            bound = _pair_value(pair_bounds, labels, a, b, separation)
            vertical = _pair_value(pair_verticals, labels, a, b, vertical_separation)
            d = positions[a] - positions[b]
            horizontal = np.hypot(d[:, 0], d[:, 1])
            close = np.abs(d[:, 2]) < vertical
            distance = np.linalg.norm(d, axis=1)
            entry = {"vehicles": [labels[a], labels[b]], "planned_bound_m": bound, "vertical_separation_m": vertical,
                     "horizontal_m": None, "horizontal_t": None, "distance_m": float(distance.min()),
                     "distance_t": float(grid[int(distance.argmin())])}
            if close.any():
                masked = np.where(close, horizontal, np.inf)
                k = int(masked.argmin())
                entry["horizontal_m"], entry["horizontal_t"] = float(masked[k]), float(grid[k])
            pairs.append(entry)
            breaking = close & (horizontal < bound)
            edges = np.diff(np.concatenate([[0], breaking.astype(np.int8), [0]]))
            for start, stop in zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)):
                k = start + int(horizontal[start:stop].argmin())
                misses.append({"vehicles": [labels[a], labels[b]], "start_s": float(grid[start]),
                               "end_s": float(grid[stop - 1]), "min_horizontal_m": float(horizontal[k]),
                               "at_s": float(grid[k])})
    horizontals = [p["horizontal_m"] for p in pairs if p["horizontal_m"] is not None]
    return {"planned_bound_m": separation, "vertical_separation_m": vertical_separation,
            "min_horizontal_m": min(horizontals) if horizontals else None,
            "min_distance_m": min((p["distance_m"] for p in pairs), default=None), "pairs": pairs,
            "near_misses": sorted(misses, key=lambda x: x["start_s"])}


def separation_series(grid: np.ndarray, positions: np.ndarray, separation: dict, labels=None) -> dict:
    """(A, B) -> horizontal distance over ``grid``, NaN where the pair is vertically apart by its rule
    (``separation``: :func:`separation_flown`'s result, whose pairs say their vertical separations)."""
    out = {}
    labels = list(labels) if labels is not None else list(range(1, positions.shape[0] + 1))
    verticals = {tuple(p["vehicles"]): p.get("vertical_separation_m", separation["vertical_separation_m"])
                 for p in separation["pairs"]}
    for a in range(positions.shape[0]):
        for b in range(a + 1, positions.shape[0]):
            d = positions[a] - positions[b]
            vertical = verticals.get((labels[a], labels[b]), separation["vertical_separation_m"])
            out[(labels[a], labels[b])] = np.where(np.abs(d[:, 2]) < vertical, np.hypot(d[:, 0], d[:, 1]), np.nan)
    return out


@dataclass(frozen=True)
class FleetReview:
    metrics: dict
    flights: list  # FlightAnalysis per log
    vehicles: list  # vehicle index per flight
    grid: np.ndarray
    positions: np.ndarray  # (V, T, 3), the vehicles of ``labels``
    logs: FleetLogs
    labels: tuple = ()  # the vehicles with logged states, in the order of ``positions``


def _tracks(flights, vehicles):
    """Per vehicle with logged states (in index order): its index and its logs' states joined in time."""
    out = []
    for index in sorted(set(vehicles)):
        parts = [f.log.state for f, v in zip(flights, vehicles) if v == index and len(f.log.state)]
        if not parts:
            continue
        t = np.concatenate([s.t for s in parts])
        p = np.concatenate([s.position for s in parts])
        order = np.argsort(t, kind="stable")
        out.append((index, t[order], p[order]))
    return out


def _manifest_matrix(manifest: dict, key: str, count: int):
    """The manifest's V x V matrix ``key`` when it covers vehicles 1..``count``, else None (an older manifest)."""
    matrix = manifest.get(key)
    return matrix if isinstance(matrix, list) and len(matrix) >= count and all(
        isinstance(row, list) and len(row) >= count for row in matrix) else None


def fleet_metrics(flights, vehicles, manifest: dict, grid_step: float = GRID):
    """The fleet's metrics from its vehicles' analysed flights (see the module docstring); returns
    (metrics, grid, positions, labels)."""
    tracks = _tracks(flights, vehicles)
    if not tracks:
        raise InputError("fleet", "vK/*.mcap", "at least one vehicle log with states", "none")
    labels = tuple(index for index, _, _ in tracks)
    start = min(t[0] for _, t, _ in tracks)
    end = max(t[-1] for _, t, _ in tracks)
    grid = np.arange(start, end + grid_step / 2, grid_step)
    positions = positions_on_grid([(t, p) for _, t, p in tracks], grid)
    separation = float(manifest.get("separation_m") or 0.0)
    vertical = float(manifest.get("vertical_separation_m") or 0.0)
    takeoffs = [float(f.log.mode.t[list(f.log.mode.mode).index("TAKEOFF")]) for f in flights
                if "TAKEOFF" in list(f.log.mode.mode)]
    landings = [float(f.log.state.t[-1]) for f in flights if len(f.log.state)]
    metrics: dict = {"mission": manifest.get("mission", ""), "vehicles": len(set(vehicles)),
                     "vehicles_with_states": list(labels),
                     "makespan_s": (max(landings) - min(takeoffs)) if takeoffs and landings else None,
                     "first_takeoff_s": min(takeoffs) if takeoffs else None,
                     "last_landing_s": max(landings) if landings else None,
                     "planned_makespan_s": manifest.get("makespan_s")}
    totals = [f.metrics["targets"]["total"] for f in flights if "targets" in f.metrics]
    if totals:
        reached = sorted({k for f in flights if "targets" in f.metrics for k in f.metrics["targets"]["reached_indices"]})
        by = {k: sorted({v for f, v in zip(flights, vehicles) if k in f.metrics.get("targets", {}).get(
            "reached_indices", [])}) for k in reached}
        metrics["coverage"] = {"targets": totals[0], "reached": len(reached), "fraction": len(reached) / totals[0],
                               "reached_indices": reached, "reached_by": {str(k): v for k, v in by.items()}}
    count = max(labels)
    bounds, verticals = (_manifest_matrix(manifest, key, count)
                         for key in ("pair_separations_m", "pair_vertical_separations_m"))
    metrics["separation"] = separation_flown(grid, positions, separation, vertical, labels, bounds, verticals)
    return metrics, grid, positions, labels


def analyse_fleet(path) -> FleetReview:
    """Load and analyse a fleet flight (each vehicle's logs by the single review)."""
    from flightops.flightlog.reader import read_log
    from flightops.review.analysis import analyse

    logs = load_fleet(path)
    flights, vehicles = [], []
    for index, sortie, mcap in logs.logs:
        log = read_log(mcap)
        if log.plan is None and logs.plan is not None:
            log = dataclasses.replace(log, plan=logs.plan)
        name = f"v{index}" if sortie == 1 and not any(v == index and s > 1 for v, s, _ in logs.logs) \
            else f"v{index}.s{sortie:02d}"
        flights.append(analyse(log, name))
        vehicles.append(index)
    metrics, grid, positions, labels = fleet_metrics(flights, vehicles, logs.manifest)
    metrics["log_dir"] = str(logs.folder)
    metrics["flights"] = [f.metrics for f in flights]
    return FleetReview(metrics, flights, vehicles, grid, positions, logs, labels)


def write_fleet_recording(review: FleetReview, rrd_path=None, *, spawn: bool = False) -> None:
    """Every vehicle in one scene on one timeline, the fleet's events and the pairs' separation."""
    import rerun as rr

    from flightops.review.blueprint import build_blueprint
    from flightops.review.recording import (FLIGHT_COLORS, TIMELINE, entity_name, log_flight, log_plan,
                                            open_recording)

    rec = open_recording(build_blueprint(has_link=False, has_separation=True), rrd_path, spawn=spawn)
    geometry = next((f.geometry for f in review.flights if f.geometry is not None), None)
    if geometry is not None:
        log_plan(rec, geometry, "world")
    indices = sorted(set(review.vehicles))

    def color(index):
        return FLIGHT_COLORS[indices.index(index) % len(FLIGHT_COLORS)]

    homes = {int(v.get("index", 0)): v.get("home") for v in review.logs.manifest.get("vehicles", [])}
    for index in indices:
        if homes.get(index) is not None:
            rec.log(f"world/vehicles/v{index}/home", rr.Points3D([homes[index]], radii=0.04, colors=[color(index)],
                                                                 labels=[f"home v{index}"]), static=True)
    for flight, index in zip(review.flights, review.vehicles):
        if len(flight.log.setpoint) > 1:
            rec.log(f"world/vehicles/{entity_name(flight.name)}/planned",
                    rr.LineStrips3D([flight.log.setpoint.position], colors=[color(index)], radii=0.006), static=True)
        log_flight(rec, flight, color(index))
    events = [r for r in review.logs.records[1:] if "t" in r]
    if events:
        texts = [f"[{r['kind']}] " + ", ".join(f"{k}={v}" for k, v in r.items() if k not in ("kind", "t"))
                 for r in events]
        rec.send_columns("events/fleet", indexes=[rr.TimeColumn(TIMELINE, duration=[float(r["t"]) for r in events])],
                         columns=rr.TextLog.columns(text=texts, level=["INFO"] * len(texts)))
    sep = review.metrics["separation"]
    time = [rr.TimeColumn(TIMELINE, duration=review.grid)]
    for (a, b), series in separation_series(review.grid, review.positions, sep, review.labels).items():
        path = f"plots/separation/{a}-{b}"
        rec.log(path, rr.SeriesLines(names=f"v{a}-v{b} horizontal (m)"), static=True)
        rec.send_columns(path, indexes=time, columns=rr.Scalars.columns(scalars=series))
    for name, (label, bound) in _bound_lines(sep).items():
        path = f"plots/separation/{name}"
        rec.log(path, rr.SeriesLines(names=label, colors=[(200, 0, 0)]), static=True)
        rec.send_columns(path, indexes=time, columns=rr.Scalars.columns(scalars=np.full(len(review.grid), bound)))
    rec.flush()
    rec.disconnect()


def _bound_lines(separation: dict) -> dict:
    """The bounds to draw: name -> (label, m). One line when every pair has the one bound, else one per bound with
    the pairs it holds for (a fleet of different vehicles)."""
    by_bound: dict = {}
    for p in separation["pairs"]:
        by_bound.setdefault(round(float(p["planned_bound_m"]), 9), []).append(p["vehicles"])
    if len(by_bound) <= 1:
        bound = next(iter(by_bound), separation["planned_bound_m"])
        return {"bound": ("planned bound (m)", bound)}
    return {"bound/" + "_".join(f"{a}-{b}" for a, b in pairs): (
        "bound of " + ", ".join(f"v{a}-v{b}" for a, b in pairs) + " (m)", bound) for bound, pairs in by_bound.items()}


def separation_png(review: FleetReview) -> bytes:
    """Pairwise horizontal distance over time (while vertically within the rule) with the planned bound."""
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    from flightops.review.plots import _png

    sep = review.metrics["separation"]
    fig, ax = plt.subplots(figsize=(9, 4.5))
    for (a, b), series in separation_series(review.grid, review.positions, sep, review.labels).items():
        ax.plot(review.grid, series, lw=1.2, label=f"v{a}-v{b}")
    for style, (label, bound) in zip(("--", ":", "-.", (0, (5, 1))) * 16, _bound_lines(sep).values()):
        ax.axhline(bound, color="tab:red", ls=style, label=f"{label.replace(' (m)', '')} {bound:.3f} m")
    for miss in sep["near_misses"]:
        ax.axvspan(miss["start_s"], miss["end_s"], color="tab:red", alpha=0.2)
    ax.set_xlabel("fleet time (s)")
    verticals = sorted({p.get("vertical_separation_m", sep["vertical_separation_m"]) for p in sep["pairs"]})
    ax.set_ylabel("horizontal distance (m), while within " + (f"{verticals[0]:g} m vertically" if len(verticals) <= 1
                                                              else "the pair's vertical separation"))
    ax.set_title(f"{review.metrics['mission']}: separation flown")
    ax.legend(loc="upper right", fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    data = _png(fig)
    plt.close(fig)
    return data


def review_fleet(path, rrd=None, *, spawn: bool = False, report_dir=None):
    """Review a fleet flight: returns (review, report files). Writes the recording (atomically) and the
    separation PNG plus ``fleet.json`` into ``report_dir`` (default: the fleet's folder)."""
    from flightops.atomic import write_atomic
    from flightops.console import to_json

    review = analyse_fleet(path)
    if rrd is not None or spawn:
        from flightops.review import write_rrd_atomically

        write_rrd_atomically(rrd, lambda tmp: write_fleet_recording(review, tmp, spawn=spawn))
    folder = Path(report_dir) if report_dir is not None else review.logs.folder
    files = [write_atomic(folder / "fleet-separation.png", separation_png(review)),
             write_atomic(folder / "fleet-metrics.json", to_json(review.metrics, indent=2) + "\n")]
    return review, files


def summary_lines(metrics: dict) -> list[str]:
    """The fleet's figures as text."""
    lines = [f"fleet {metrics['mission']}: {metrics['vehicles']} vehicles"]
    if metrics.get("makespan_s") is not None:
        planned = metrics.get("planned_makespan_s")
        lines.append(f"  makespan flown {metrics['makespan_s']:.2f} s (first take-off {metrics['first_takeoff_s']:.2f} s"
                     f" to last landing {metrics['last_landing_s']:.2f} s)"
                     + (f"; planned {planned:.2f} s of setpoints" if planned is not None else ""))
    if "coverage" in metrics:
        c = metrics["coverage"]
        lines.append(f"  coverage: {c['reached']} of {c['targets']} targets reached by some vehicle ({c['fraction']:.0%})")
    s = metrics["separation"]
    flown = "none" if s["min_horizontal_m"] is None else f"{s['min_horizontal_m']:.3f} m"
    own = len({(p["planned_bound_m"], p.get("vertical_separation_m")) for p in s["pairs"]}) > 1  # pairs differ
    within = "each pair's own vertical separation" if own else f"{s['vertical_separation_m']:g} m vertically"
    lines.append(f"  separation flown (logged positions, horizontal while within {within}): {flown}; planned bound "
                 f"{s['planned_bound_m']:.3f} m; least 3D {s['min_distance_m']:.3f} m")
    for p in s["pairs"]:
        h = "-" if p["horizontal_m"] is None else f"{p['horizontal_m']:.3f} m at {p['horizontal_t']:.2f} s"
        rule = (f" (bound {p['planned_bound_m']:.3f} m, within {p.get('vertical_separation_m', 0.0):g} m vertically)"
                if own else "")
        lines.append(f"    v{p['vehicles'][0]}-v{p['vehicles'][1]}: {h}{rule}; 3D {p['distance_m']:.3f} m")
    lines.append(f"  near misses: {len(s['near_misses'])}")
    for miss in s["near_misses"][:10]:
        lines.append(f"    v{miss['vehicles'][0]}-v{miss['vehicles'][1]} {miss['start_s']:.2f}-{miss['end_s']:.2f} s, "
                     f"least {miss['min_horizontal_m']:.3f} m at {miss['at_s']:.2f} s")
    return lines
