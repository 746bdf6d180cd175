"""Benchmark a fleet: its planning time as the vehicles grow, and the host cost of flying it in-process.

**Planning.** The 4x scene of "Real areas" (``missions/paper_sil.yaml`` tiled 4 x 4 by
``flightops.planning.scenes.tiled_document``, as ``tools/bench_scale.py``) planned for N = 1, 2, 4, 8
vehicles, in this process (the numba cache warmed first): the one-vehicle plan (``planner.plan``) and
the fleet's share (``planning.fleet.plan_fleet`` on that plan: allocation, routes, deconfliction), each
the best of ``--repeats``; the ratio is the fleet's whole planning time (one-vehicle plan + fleet) over the
one-vehicle plan's, both measured in the same run. With ``--mixed`` each N > 1 is also planned as a fleet of
vehicles of their own (a list of vehicles: ``paper`` and ``px4_x500`` at 3 m/s and 2.5 m/s^2 in turn, at the
default homes), its fleet share beside the same N's ``vehicles: N`` (``mixed_fleet_s``, ``mixed_ratio``):
what the per-vehicle limits cost (one tour trajectory per distinct pair of limits, every leg planned per
vehicle's limits).

**Flying.** ``flightops.fly.fleet.FleetFlight`` (every vehicle in the in-process simulator, one lock-step
clock) with 3 and 8 vehicles of ``--fly-spec`` (default paper_sil), for ``--fly-seconds`` of fleet time
(then every vehicle is told to land: Ctrl-C's path), the host's wall time over the vehicle cycles run
(the executors' own cycle counts, from arming to the end: the 1 s of preflight before it is in the wall
time, so short runs overstate the cost a little): host ms per vehicle cycle, physics and logging
included, and the loop rate each vehicle kept on the fleet clock. Run with ``nice``::

    nice .venv/bin/python tools/bench_fleet.py [--vehicles 1 2 4 8] [--fly 3 8] [--json]
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import yaml  # noqa: E402

from flightops.planning.scenes import tiled_document  # noqa: E402
from flightops.world import load_mission  # noqa: E402


#: the vehicles of a mixed fleet, in turn (``--mixed``)
MIXED = ({"profile": "paper"}, {"profile": "px4_x500", "max_speed": 3.0, "max_acceleration": 2.5})


def _mixed(document: dict, vehicles: int) -> list[dict]:
    """A list of ``vehicles`` vehicles of :data:`MIXED` in turn, at the default homes of their largest separation."""
    from flightops.vehicle.profiles import PROFILES
    from flightops.world import SEPARATION_MARGIN, default_homes, parse_mission

    spec = parse_mission(document, "bench")
    separation = 2 * max(PROFILES[m["profile"]].body_radius for m in MIXED) + SEPARATION_MARGIN
    homes = default_homes(spec.workspace, spec.start, vehicles, separation)
    return [{**MIXED[k % len(MIXED)], "home": [float(x) for x in home]} for k, home in enumerate(homes)]


def _spec(document: dict, vehicles: int, folder: Path, label: str = "scene", mixed: bool = False):
    document = json.loads(json.dumps(document))
    if vehicles > 1:
        document["vehicles"] = _mixed(document, vehicles) if mixed else vehicles
    path = folder / f"{label}-{vehicles}.yaml"
    path.write_text(yaml.safe_dump(document))
    return load_mission(path)


def planning_rows(document: dict, counts, repeats: int, folder: Path, mixed: bool = False) -> list[dict]:
    from flightops.planning.fleet import plan_fleet, shared_spec
    from flightops.planning.planner import plan

    rows = []
    for n in counts:
        spec = _spec(document, n, folder)
        base_s, fleet_s, fp = [], [], None
        for _ in range(repeats):
            start = time.perf_counter()
            p = plan(spec, seed=0)
            base_s.append(time.perf_counter() - start)
            if n > 1:
                start = time.perf_counter()
                fp = plan_fleet(spec, seed=0, base=p)
                fleet_s.append(time.perf_counter() - start)
        base, share = min(base_s), (min(fleet_s) if fleet_s else 0.0)
        row = {"vehicles": n, "one_vehicle_plan_s": base, "fleet_s": share, "total_s": base + share,
               "ratio_to_one_vehicle": (base + share) / base,
               "makespan_s": fp.summary.get("makespan_s") if fp is not None else None}
        if mixed and n > 1:
            spec = _spec(document, n, folder, "mixed", mixed=True)
            p = plan(shared_spec(spec), seed=0)
            mixed_s = []
            for _ in range(repeats):
                start = time.perf_counter()
                mp = plan_fleet(spec, seed=0, base=p)
                mixed_s.append(time.perf_counter() - start)
            row.update({"mixed_fleet_s": min(mixed_s), "mixed_ratio": min(mixed_s) / share,
                        "mixed_makespan_s": mp.summary["makespan_s"]})
        rows.append(row)
    return rows


def flying_row(spec_path: Path, vehicles: int, seconds: float, folder: Path) -> dict:
    from flightops.fly.fleet import FleetFlight, FleetOptions, read_fleet_manifest
    from flightops.planning.fleet import plan_fleet
    from flightops.planning.fleet_outputs import fleet_files

    spec = _spec(load_mission(spec_path).document, vehicles, folder, "fly")
    fp = plan_fleet(spec, seed=0)
    out = folder / f"fly-{vehicles}"
    out.mkdir(exist_ok=True)
    manifest_path = None
    for kind, (path, data) in fleet_files(fp, out)[0].items():
        path.write_bytes(data)
        if kind == "fleet":
            manifest_path = path

    def stop_at(t, flight):
        if t >= seconds and not getattr(flight, "_bench_stopped", False):
            flight._bench_stopped = True
            flight.request_stop()

    flight = FleetFlight(read_fleet_manifest(manifest_path),
                         FleetOptions(log_dir=str(folder / f"logs-{vehicles}"), seed=0, on_sample=stop_at))
    report = flight.run().as_dict()
    loops = [lp for v in report["vehicles"] for lp in v["loop"] if lp]
    cycles = sum(lp["cycles"] for lp in loops)
    return {"vehicles": vehicles, "fleet_time_s": report["fleet_time_s"], "wall_s": report["wall_time_s"],
            "vehicle_cycles": cycles, "host_ms_per_vehicle_cycle": 1e3 * report["wall_time_s"] / cycles,
            "real_time_factor": report["fleet_time_s"] / report["wall_time_s"],
            "loop_rate_hz": [lp["achieved_rate_hz"] for lp in loops],
            "late_cycles": sum(lp["late_cycles"] for lp in loops)}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--vehicles", type=int, nargs="+", default=[1, 2, 4, 8])
    parser.add_argument("--tiles", type=int, default=4, help="the scene: paper_sil tiled k x k (default 4)")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--fly", type=int, nargs="*", default=[3, 8], help="vehicles of the flying rows")
    parser.add_argument("--fly-spec", default=str(ROOT / "missions" / "paper_sil.yaml"))
    parser.add_argument("--fly-seconds", type=float, default=20.0, help="fleet time flown before landing all")
    parser.add_argument("--mixed", action="store_true", help="also plan each N as paper and px4_x500 in turn")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()

    base = load_mission(ROOT / "missions" / "paper_sil.yaml").document
    with tempfile.TemporaryDirectory() as folder:
        folder = Path(folder)
        from flightops.planning.planner import plan

        plan(load_mission(ROOT / "missions" / "paper_sil.yaml"), seed=0)  # the numba cache, compiled once
        rows = planning_rows(tiled_document(base, args.tiles), args.vehicles, args.repeats, folder, args.mixed)
        flying = [flying_row(Path(args.fly_spec), n, args.fly_seconds, folder) for n in args.fly]
    if args.json:
        print(json.dumps({"scene": f"paper_sil {args.tiles}x", "planning": rows, "flying": flying}))
        return 0
    print(f"fleet planning on paper_sil {args.tiles}x (best of {args.repeats}; ratio: the fleet's whole planning "
          f"over the one-vehicle plan, same run)")
    print("| vehicles | one-vehicle plan s | fleet share s | total s | ratio |")
    print("|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['vehicles']} | {r['one_vehicle_plan_s']:.2f} | {r['fleet_s']:.2f} | {r['total_s']:.2f} | "
              f"{r['ratio_to_one_vehicle']:.2f} |")
    if args.mixed:
        print("mixed fleets (paper and px4_x500 in turn): fleet share s, its ratio to vehicles: N's, makespan s")
        for r in rows:
            if "mixed_fleet_s" in r:
                print(f"| {r['vehicles']} | {r['mixed_fleet_s']:.2f} | {r['mixed_ratio']:.2f} | "
                      f"{r['mixed_makespan_s']:.1f} |")
    print("in-process fleet flight (lock-step clock): host cost per vehicle cycle")
    print("| vehicles | fleet time s | wall s | vehicle cycles | host ms / vehicle cycle | x real time | loop Hz |")
    print("|---|---|---|---|---|---|---|")
    for r in flying:
        print(f"| {r['vehicles']} | {r['fleet_time_s']:.1f} | {r['wall_s']:.1f} | {r['vehicle_cycles']} | "
              f"{r['host_ms_per_vehicle_cycle']:.2f} | {r['real_time_factor']:.2f} | "
              f"{min(r['loop_rate_hz']):.1f}-{max(r['loop_rate_hz']):.1f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
