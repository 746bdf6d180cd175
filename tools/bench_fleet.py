"""Benchmark a fleet: its planning time as the vehicles grow, and the host cost of flying it in-process.

**Planning.** The 4x scene of "Real areas" (``missions/paper_sil.yaml`` tiled 4 x 4 by
``flightops.planning.scenes.tiled_document``, as ``tools/bench_scale.py``) planned for N = 1, 2, 4, 8
vehicles, in this process (the numba cache warmed first): the one-vehicle plan (``planner.plan``) and
the fleet's share (``planning.fleet.plan_fleet`` on that plan: allocation, routes, deconfliction), each
the best of ``--repeats``, and the fleet's share again with its legs from and to the homes planned in
``--workers`` processes (:mod:`flightops.planning.fleet_legs`, as ``flightops plan`` does; default: the
cores), its speed-up over the serial share of the same run; the ratio is the fleet's whole planning time (one-vehicle plan + fleet) over the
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
included, and the loop rate each vehicle kept on the fleet clock.

**Flying in real time over cflib** (``--realtime 3 8``): the executor as a user runs it, ``flightops fly
NAME.fleet.json --link crazyflie:udp://...`` in its own process (stock cflib, one link and one executor
thread per vehicle, the host's clock), against N simulated Crazyflies in one world in this process
(:class:`~flightops.sim.crazyflie.fleet_server.SimulatedCrazyflieFleet`), flying the Crazyflie lab scaled
:data:`REALTIME_LAB_SCALE` times in x and y (an 8 x 8 m room: eight Crazyflies' homes and routes do not
deconflict in the 2 x 2 m lab) for ``--realtime-seconds`` from the first arming, then Ctrl-C (every vehicle
lands). Each vehicle's loop rate, jitter (p99, max) and late cycles as its executor counted them on the
wall clock, the world's skipped steps, the host's load, and the ``fly`` process's CPU time over its wall
time (``fly_cores``: from start-up to exit, connecting and landing included; less bent by the load than
the rates). Run with ``nice``::

    nice .venv/bin/python tools/bench_fleet.py [--vehicles 1 2 4 8] [--fly 3 8] [--realtime 3 8] [--json]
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


#: x and y of the Crazyflie lab scaled by this for the real-time rows (module docstring)
REALTIME_LAB_SCALE = 4.0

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


def _planned(plan_fleet, spec, **options):
    """(the fleet plan, None), or (None, why) for a fleet the deconfliction refuses: its last step, so the time
    to the refusal is the planning time all the same (the legs, the routes, the offset search)."""
    from flightops.errors import PlanningError

    try:
        return plan_fleet(spec, **options), None
    except PlanningError as refusal:
        return None, str(refusal)


def planning_rows(document: dict, counts, repeats: int, folder: Path, mixed: bool = False,
                  workers: int = 1) -> list[dict]:
    from flightops.planning.fleet import plan_fleet, shared_spec
    from flightops.planning.planner import plan

    rows = []
    for n in counts:
        spec = _spec(document, n, folder)
        base_s, fleet_s, parallel_s, fp, refused = [], [], [], None, None
        for _ in range(repeats):
            start = time.perf_counter()
            p = plan(spec, seed=0)
            base_s.append(time.perf_counter() - start)
            if n > 1:
                start = time.perf_counter()
                fp, refused = _planned(plan_fleet, spec, seed=0, base=p)
                fleet_s.append(time.perf_counter() - start)
                if workers > 1:  # the same plan with the legs in worker processes, as flightops plan does
                    start = time.perf_counter()
                    _planned(plan_fleet, spec, seed=0, base=p, workers=workers)
                    parallel_s.append(time.perf_counter() - start)
        base, share = min(base_s), (min(fleet_s) if fleet_s else 0.0)
        row = {"vehicles": n, "one_vehicle_plan_s": base, "fleet_s": share, "total_s": base + share,
               "ratio_to_one_vehicle": (base + share) / base,
               "makespan_s": fp.summary.get("makespan_s") if fp is not None else None}
        if n > 1 and refused:
            row["not_deconflicted"] = refused
        if parallel_s:
            row.update({"workers": workers, "fleet_parallel_s": min(parallel_s),
                        "parallel_speedup": share / min(parallel_s)})
        if mixed and n > 1:
            spec = _spec(document, n, folder, "mixed", mixed=True)
            p = plan(shared_spec(spec), seed=0)
            mixed_s = []
            for _ in range(repeats):
                start = time.perf_counter()
                mp, _ = _planned(plan_fleet, spec, seed=0, base=p)
                mixed_s.append(time.perf_counter() - start)
            row.update({"mixed_fleet_s": min(mixed_s), "mixed_ratio": min(mixed_s) / share,
                        "mixed_makespan_s": mp.summary["makespan_s"] if mp is not None else None})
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


def _realtime_lab(vehicles: int, folder: Path) -> Path:
    """The Crazyflie lab scaled :data:`REALTIME_LAB_SCALE` times in x and y for ``vehicles``, planned by the CLI."""
    import subprocess

    k = REALTIME_LAB_SCALE
    spec = yaml.safe_load((ROOT / "missions" / "crazyflie_lab.yaml").read_text())
    spec.update(name=f"rtlab{vehicles}", vehicles=vehicles)
    spec["workspace"]["half_extents"] = [spec["workspace"]["half_extents"][0] * k,
                                         spec["workspace"]["half_extents"][1] * k, spec["workspace"]["half_extents"][2]]
    for obstacle in spec["obstacles"]:
        obstacle["points"] = [[x * k, y * k] for x, y in obstacle["points"]]
    spec["start"] = [spec["start"][0] * k, spec["start"][1] * k, spec["start"][2]]
    out = folder / f"realtime-{vehicles}"
    out.mkdir(exist_ok=True)
    (out / "spec.yaml").write_text(yaml.safe_dump(spec))
    done = subprocess.run([sys.executable, "-m", "flightops", "plan", str(out / "spec.yaml"), "-o", str(out)],
                          capture_output=True, text=True)
    if done.returncode != 0:
        raise SystemExit(f"bench_fleet: the {vehicles}-vehicle real-time lab did not plan: {done.stderr.strip()}")
    return out / f"rtlab{vehicles}.fleet.json"


def realtime_row(vehicles: int, seconds: float, folder: Path) -> dict:
    """``flightops fly`` of a ``vehicles`` fleet over cflib in real time against the imitation's fleet (docstring)."""
    import os
    import resource
    import signal
    import subprocess

    from flightops.sim.crazyflie.fleet_server import SimulatedCrazyflieFleet

    manifest = _realtime_lab(vehicles, folder)
    homes = [tuple(v["home"][:2]) for v in json.loads(manifest.read_text())["vehicles"]]
    with SimulatedCrazyflieFleet(homes, port=0) as fleet:
        link = "crazyflie:" + ",".join(fleet.uris)
        command = [sys.executable, "-m", "flightops", "fly", str(manifest), "--link", link, "--log",
                   str(folder / f"realtime-logs-{vehicles}"), "--json", "--stall-bound", "1.0", "--stale-bound", "0.5"]
        children = resource.getrusage(resource.RUSAGE_CHILDREN)
        before = children.ru_utime + children.ru_stime
        started = time.monotonic()
        process = subprocess.Popen(command, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        deadline = time.monotonic() + 120.0
        while not any(v.physics.state.position[2] > 0.05 for v in fleet.vehicles):  # the first take-off
            if process.poll() is not None or time.monotonic() > deadline:
                process.kill()
                raise SystemExit(f"bench_fleet: the {vehicles}-vehicle flight did not take off: "
                                 f"{process.communicate()[1][-2000:]}")
            time.sleep(0.05)
        time.sleep(seconds)
        load = os.getloadavg()[0]
        process.send_signal(signal.SIGINT)  # Ctrl-C: every vehicle lands
        stdout, stderr = process.communicate(timeout=120.0)
        wall = time.monotonic() - started
        children = resource.getrusage(resource.RUSAGE_CHILDREN)
        cpu = children.ru_utime + children.ru_stime - before
        overruns = fleet.overruns
    lines = [line for line in stdout.splitlines() if line.startswith("{")]
    if not lines:
        raise SystemExit(f"bench_fleet: no report from the {vehicles}-vehicle flight: {stderr[-2000:]}")
    report = json.loads(lines[-1])
    loops = [v["loop"][0] for v in report["vehicles"] if v["loop"]]
    return {"vehicles": vehicles, "flown_s": seconds, "outcome": report["outcome"], "load_1min": load,
            "loop_rate_hz": [lp["achieved_rate_hz"] for lp in loops],
            "jitter_p99_ms": [1e3 * lp["jitter_p99_s"] for lp in loops],
            "jitter_max_ms": [1e3 * lp["jitter_max_s"] for lp in loops],
            "late_cycles": [lp["late_cycles"] for lp in loops], "cycles": [lp["cycles"] for lp in loops],
            "world_steps_skipped": overruns, "fly_cpu_s": cpu, "fly_wall_s": wall,
            "fly_cores": cpu / wall}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--vehicles", type=int, nargs="+", default=[1, 2, 4, 8])
    parser.add_argument("--tiles", type=int, default=4, help="the scene: paper_sil tiled k x k (default 4)")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--fly", type=int, nargs="*", default=[3, 8], help="vehicles of the flying rows")
    parser.add_argument("--fly-spec", default=str(ROOT / "missions" / "paper_sil.yaml"))
    parser.add_argument("--fly-seconds", type=float, default=20.0, help="fleet time flown before landing all")
    parser.add_argument("--mixed", action="store_true", help="also plan each N as paper and px4_x500 in turn")
    parser.add_argument("--realtime", type=int, nargs="*", default=[],
                        help="vehicles of the real-time rows over cflib (e.g. 3 8; none by default)")
    parser.add_argument("--realtime-seconds", type=float, default=30.0, help="s flown before Ctrl-C")
    parser.add_argument("--workers", type=int, default=None,
                        help="also plan each fleet with its legs in this many processes (default: the cores)")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    if args.workers is None:
        from flightops.planning.fleet_legs import default_workers

        args.workers = default_workers()

    base = load_mission(ROOT / "missions" / "paper_sil.yaml").document
    with tempfile.TemporaryDirectory() as folder:
        folder = Path(folder)
        from flightops.planning.planner import plan

        plan(load_mission(ROOT / "missions" / "paper_sil.yaml"), seed=0)  # the numba cache, compiled once
        rows = planning_rows(tiled_document(base, args.tiles), args.vehicles, args.repeats, folder, args.mixed,
                             args.workers)
        flying = [flying_row(Path(args.fly_spec), n, args.fly_seconds, folder) for n in args.fly]
        realtime = [realtime_row(n, args.realtime_seconds, folder) for n in args.realtime]
    if args.json:
        print(json.dumps({"scene": f"paper_sil {args.tiles}x", "planning": rows, "flying": flying,
                          "realtime": realtime}))
        return 0
    print(f"fleet planning on paper_sil {args.tiles}x (best of {args.repeats}; ratio: the fleet's whole planning "
          f"over the one-vehicle plan, same run)")
    print(f"| vehicles | one-vehicle plan s | fleet share s | total s | ratio | fleet share, legs in {args.workers} "
          "processes s | its speed-up |")
    print("|---|---|---|---|---|---|---|")
    for r in rows:
        parallel = (f"{r['fleet_parallel_s']:.2f} | {r['parallel_speedup']:.2f}" if "fleet_parallel_s" in r
                    else "- | -")
        print(f"| {r['vehicles']} | {r['one_vehicle_plan_s']:.2f} | {r['fleet_s']:.2f} | {r['total_s']:.2f} | "
              f"{r['ratio_to_one_vehicle']:.2f} | {parallel} |")
    for r in rows:
        if "not_deconflicted" in r:
            print(f"{r['vehicles']} vehicles: planned to the deconfliction, which refused: {r['not_deconflicted']}")
    if args.mixed:
        print("mixed fleets (paper and px4_x500 in turn): fleet share s, its ratio to vehicles: N's, makespan s")
        for r in rows:
            if "mixed_fleet_s" in r:
                makespan = "refused" if r["mixed_makespan_s"] is None else f"{r['mixed_makespan_s']:.1f}"
                print(f"| {r['vehicles']} | {r['mixed_fleet_s']:.2f} | {r['mixed_ratio']:.2f} | {makespan} |")
    print("in-process fleet flight (lock-step clock): host cost per vehicle cycle")
    print("| vehicles | fleet time s | wall s | vehicle cycles | host ms / vehicle cycle | x real time | loop Hz |")
    print("|---|---|---|---|---|---|---|")
    for r in flying:
        print(f"| {r['vehicles']} | {r['fleet_time_s']:.1f} | {r['wall_s']:.1f} | {r['vehicle_cycles']} | "
              f"{r['host_ms_per_vehicle_cycle']:.2f} | {r['real_time_factor']:.2f} | "
              f"{min(r['loop_rate_hz']):.1f}-{max(r['loop_rate_hz']):.1f} |")
    if realtime:
        print(f"real-time fleet flight over cflib ({REALTIME_LAB_SCALE:g}x lab), each vehicle's executor loop on the "
              "wall clock (min-max over the vehicles)")
        print("| vehicles | flown s | load | loop Hz | jitter p99 ms | jitter max ms | late cycles | world steps skipped "
              "| fly process cores |")
        print("|---|---|---|---|---|---|---|---|---|")
        for r in realtime:
            def span(values, form="{:.1f}"):
                return f"{form.format(min(values))}-{form.format(max(values))}"
            print(f"| {r['vehicles']} | {r['flown_s']:.0f} | {r['load_1min']:.1f} | {span(r['loop_rate_hz'])} | "
                  f"{span(r['jitter_p99_ms'])} | {span(r['jitter_max_ms'])} | {span(r['late_cycles'], '{}')} | "
                  f"{r['world_steps_skipped']} | {r['fly_cores']:.2f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
