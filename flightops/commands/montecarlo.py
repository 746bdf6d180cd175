"""``flightops montecarlo STUDY SPEC.yaml -o DIR``: the paper's Monte Carlo studies (Section V-A).

Writes into DIR: ``runs.csv`` (a row per run, appended as runs finish), ``study.json`` (what
the study is: spec, seed, options; checked on ``--resume``), ``summary.json`` (the figures with
95 % intervals), ``report.md`` (each result next to the paper's claim), PNG figures, and for the
``risk`` study ``NAME.fitted.yaml`` (the spec with the fitted lambda and P_adm). ``--replay K``
re-flies run K alone and writes ``STUDY-runK.mcap`` for ``flightops review``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import time
from pathlib import Path

from flightops.commands.rates import check_loop_rates
from flightops.console import Console, to_json
from flightops.errors import InputError

FORMAT = "flightops-montecarlo/1"
STUDY_FILE = "study.json"


def register(subparsers, common: argparse.ArgumentParser) -> None:
    from flightops.montecarlo import DEFAULT_RUNS, STUDY_NAMES

    parser = subparsers.add_parser(
        "montecarlo", parents=[common], help="the paper's Monte Carlo studies: risk, robustness, success, coverage, "
                                             "controllers (figures, CSV, summary, report)",
        description="Run one of the paper's Monte Carlo studies (Section V-A) on a mission: risk (Fig. 3, fits "
                    "lambda and P_adm), robustness (Figs. 4-7), success (Fig. 8), coverage (Fig. 9), controllers "
                    "(NLH-inf vs PID). Locally on all cores, or on a Dask cluster with --cluster.")
    parser.add_argument("study", choices=(*STUDY_NAMES, "fleet"),
                        help="which study (fleet: N vehicles sharing the spec's targets, issue 13)")
    parser.add_argument("spec", metavar="SPEC.yaml", help="the mission spec ('default' for the embedded one)")
    parser.add_argument("-o", "--output", required=True, metavar="DIR", help="output folder")
    parser.add_argument("--runs", type=int, default=None, metavar="N",
                        help="runs per set (default: " + ", ".join(f"{k} {v}" for k, v in DEFAULT_RUNS.items()) + ")")
    parser.add_argument("--seed", type=int, default=0, help="the study's seed (default 0)")
    parser.add_argument("--resume", action="store_true", help="continue the study already in DIR")
    parser.add_argument("--workers", type=int, default=None, metavar="W", help="local processes (default: all cores)")
    parser.add_argument("--cluster", default=None, metavar="ADDRESS",
                        help="an existing Dask scheduler (tcp://host:8786) to run on instead")
    parser.add_argument("--replay", type=int, default=None, metavar="K",
                        help="re-fly run K alone and write its MCAP flight log into DIR")
    parser.add_argument("--live", nargs="?", const="spawn", default=None, metavar="WHERE",
                        help="with --replay: show the replayed flight in a rerun viewer, with the review's layout: "
                             "one started here (no value) or one already open (HOST:PORT or a rerun+http URL)")
    parser.add_argument("--vehicles", default=None, metavar="N1,N2,...",
                        help="fleet study: the fleet sizes compared (default 1,2,3,4)")
    parser.add_argument("--controller", choices=("nlhinf", "pid"), default="nlhinf",
                        help="outer loop (default nlhinf; the controllers study flies both)")
    parser.add_argument("--risks", default=None, metavar="P1,P2,...",
                        help="success study: the allowable risks compared (default: the spec's x 0.5, 1, 2)")
    parser.add_argument("--latencies", default=None, metavar="S1,S2,...",
                        help="latency study: the position source's latencies compared, s (default 0,0.012,0.016,0.04,0.08; "
                             "the controller stays designed for the profile's own)")
    parser.add_argument("--target-probability", type=float, default=0.05, metavar="P",
                        help="risk study: collision probability per close approach P_adm is chosen for (default 0.05)")
    parser.add_argument("--physics-rate", type=float, default=500.0, metavar="HZ",
                        help="physics rate, Hz (>= 500, a whole multiple of --control-rate; default 500)")
    parser.add_argument("--control-rate", type=float, default=100.0, metavar="HZ",
                        help="outer-loop rate, Hz (default 100)")
    parser.add_argument("--batch", type=int, default=None, metavar="N",
                        help="largest batch of runs flown together (default 256 missions or 512 passes)")
    parser.set_defaults(func=run)


def _number_list(text: str | None, option: str, example: str, valid, expectation: str) -> tuple[float, ...] | None:
    """The comma-separated numbers of ``option`` (None when it was not given), each finite and ``valid``."""
    if text is None:
        return None
    try:
        values = tuple(float(v) for v in text.split(",") if v.strip())
    except ValueError:
        raise InputError(option, "", f"comma-separated numbers ({example})", text) from None
    if not values or any(not (math.isfinite(v) and valid(v)) for v in values):
        raise InputError(option, "", expectation, text)
    return values


def _options(args):
    from flightops.montecarlo.studies import StudyOptions

    check_loop_rates(args.physics_rate, args.control_rate, "--control-rate")
    if not (0.0 < args.target_probability < 1.0):
        raise InputError("--target-probability", "", "a probability between 0 and 1", args.target_probability)
    risks = _number_list(args.risks, "--risks", "0.1,0.2,0.4", lambda r: r > 0, "positive allowable risks")
    latencies = _number_list(args.latencies, "--latencies", "0,0.02,0.04", lambda s: 0.0 <= s <= 1.0,
                             "latencies between 0 and 1 s")
    for name, value, low in (("--runs", args.runs, 1), ("--workers", args.workers, 1), ("--batch", args.batch, 1),
                             ("--replay", args.replay, 0)):
        if value is not None and value < low:
            raise InputError(name, "", f"an integer >= {low}", value)
    return StudyOptions(controller=args.controller, risks=risks, latencies=latencies,
                        target_probability=args.target_probability,
                        physics_rate_hz=args.physics_rate, control_rate_hz=args.control_rate)


def _study_document(study: str, spec, seed: int, options) -> dict:
    return json.loads(to_json({"format": FORMAT, "study": study, "seed": seed, "spec": spec.document,
                               "options": options.document()}))


def _check_study_file(out: Path, document: dict, resume: bool) -> None:
    path = out / STUDY_FILE
    if not path.exists():
        return
    try:
        old = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        raise InputError(str(path), "", "the study file this command wrote (JSON)", "an unreadable file") from None
    if not resume and not (out / "runs.csv").exists():
        return  # no runs yet: the folder may be reused
    for key in ("study", "seed", "spec", "options"):
        if old.get(key) != document.get(key):
            raise InputError(str(path), key, "the same study, seed, spec and options as the runs in this folder "
                                              "(use another -o DIR)", f"a different {key}")


def run(args: argparse.Namespace, console: Console) -> int:
    from flightops.atomic import write_atomic
    from flightops.montecarlo import studies
    from flightops.world import load_mission

    if args.live is not None:
        from flightops.commands.sim import check_live

        if args.replay is None:
            raise InputError("--live", "", "--replay K (a study's runs are not flown one by one in a viewer)", args.live)
        check_live(args.live, True)
    if args.study == "fleet":
        return _run_fleet(args, console)
    options = _options(args)
    spec = load_mission(args.spec)
    context = studies.make_context(args.study, spec, options)
    out = Path(args.output)
    if out.exists() and not out.is_dir():
        raise InputError(str(out), "", "a folder (or a path where one can be made)", "a file")
    document = _study_document(args.study, spec, args.seed, options)
    _check_study_file(out, document, args.resume or args.replay is not None)
    if args.replay is not None:
        return _replay(args, console, context, out)
    from flightops.montecarlo.runner import ProgressBar, run_study

    runs = args.runs or studies.DEFAULT_RUNS[args.study]
    total = studies.total_runs(context, runs)
    study = studies.study(args.study)
    out.mkdir(parents=True, exist_ok=True)
    if not (out / "runs.csv").exists():  # (with runs there, the runner wants --resume)
        write_atomic(out / STUDY_FILE, json.dumps(document, indent=1) + "\n")
    workers = 1 if args.cluster else (args.workers or os.cpu_count() or 1)
    bar = ProgressBar(f"{args.study} on {spec.name}")
    console.say(f"{args.study}: {total} runs ({runs} per set) of {spec.name}, seed {args.seed}, "
                f"{'cluster ' + args.cluster if args.cluster else f'{workers} worker(s)'} -> {out}")
    start = time.perf_counter()
    try:
        rows = run_study(study, context, total, args.seed, out, resume=args.resume, workers=workers,
                         cluster=args.cluster, max_batch=args.batch, progress=bar)
    finally:
        bar.close()
    elapsed = time.perf_counter() - start
    meta = {"seed": args.seed, "runs_per_set": runs, "total_runs": total, "elapsed_s": elapsed,
            "workers": workers, "cluster": args.cluster, "controller": options.controller,
            "physics_rate_hz": options.physics_rate_hz, "control_rate_hz": options.control_rate_hz}
    result = finish(args.study, spec, context, rows, out, meta)
    console.say(f"{len(rows)} runs in {elapsed:.0f} s ({len(rows) / max(elapsed, 1e-9):.2f} runs/s this session); "
                f"{', '.join(result['files'])} in {out}")
    for line in result["headline"]:
        console.say(line)
    console.result(result["summary"] | {"files": result["files"], "output": str(out)})
    return 0


def _run_fleet(args: argparse.Namespace, console: Console) -> int:
    """``montecarlo fleet SPEC``: every N's runs in this process (one batch per N), then the summary, the
    figure, runs.csv and summary.json in DIR (see :mod:`flightops.montecarlo.fleet`)."""
    import csv
    import io

    from flightops.atomic import AtomicOutputs
    from flightops.montecarlo import fleet
    from flightops.montecarlo.runner import ProgressBar
    from flightops.world import load_mission

    check_loop_rates(args.physics_rate, args.control_rate, "--control-rate")
    counts = _number_list(args.vehicles, "--vehicles", "1,2,3,4", lambda v: v == int(v) and 1 <= v <= 16,
                          "whole numbers of vehicles from 1 to 16")
    counts = tuple(sorted({int(v) for v in counts})) if counts else fleet.DEFAULT_VEHICLES
    if args.runs is not None and args.runs < 1:
        raise InputError("--runs", "", "an integer >= 1", args.runs)
    for option, value in (("--resume", args.resume), ("--replay", args.replay), ("--cluster", args.cluster)):
        if value not in (None, False):
            raise InputError(option, "", "not with the fleet study (its runs are flown here, in one go)", value)
    spec = load_mission(args.spec)
    if spec.fleet is not None and spec.fleet.listed:  # the study sizes the fleet itself, N copies of `vehicle`
        raise InputError(spec.source, "vehicles", "a number of vehicles (or none) for the fleet study, which flies "
                         "N copies of the spec's vehicle; a list of vehicles is not studied yet", "a list")
    runs = args.runs or fleet.DEFAULT_RUNS
    out = Path(args.output)
    if out.exists() and not out.is_dir():
        raise InputError(str(out), "", "a folder (or a path where one can be made)", "a file")
    console.say(f"fleet: {runs} runs for each of {', '.join(map(str, counts))} vehicles of {spec.name}, seed "
                f"{args.seed} -> {out} (inter-vehicle physics not modelled)")
    bar = ProgressBar(f"fleet on {spec.name}")
    start = time.perf_counter()
    try:
        rows = fleet.run_fleet_study(spec, counts, runs, args.seed, physics_rate_hz=args.physics_rate,
                                     control_rate_hz=args.control_rate, progress=lambda done, total: bar(done, total))
    finally:
        bar.close()
    summary = fleet.summarize(rows)
    summary["meta"] = {"seed": args.seed, "runs": runs, "vehicles": list(counts), "spec": spec.name,
                       "elapsed_s": time.perf_counter() - start, "physics_rate_hz": args.physics_rate,
                       "control_rate_hz": args.control_rate}
    table = io.StringIO()
    writer = csv.DictWriter(table, fieldnames=fleet.COLUMNS, lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    staged = AtomicOutputs()
    staged.add(out / "runs.csv", table.getvalue())
    staged.add(out / "summary.json", to_json(summary) + "\n")
    staged.add(out / "fleet.png", fleet.figure(summary))
    out.mkdir(parents=True, exist_ok=True)
    staged.commit()
    for n, s in summary["by_vehicles"].items():
        ms, sep = s["makespan_s"], s["min_separation_m"]
        console.say(f"N={n}: success {s['success']['successes'] if s['success']['n'] else 0}/{s['runs']} "
                    f"[{_fmt(s['success']['ci_low'])}, {_fmt(s['success']['ci_high'])}], makespan flown "
                    f"{_fmt(ms['mean'])} s [{_fmt(ms['ci_low'])}, {_fmt(ms['ci_high'])}], least separation flown "
                    f"{_fmt(sep['mean'])} m (min {_fmt(sep.get('min'))}) vs bound {_fmt(s['separation_bound_m'])} m")
    console.result(summary | {"files": ["runs.csv", "summary.json", "fleet.png"], "output": str(out)})
    return 0


def _fmt(value) -> str:
    return "-" if value is None or (isinstance(value, float) and not math.isfinite(value)) else f"{value:.3g}"


def finish(name: str, spec, context, rows: list[dict], out: Path, meta: dict) -> dict:
    """Summary, figures, report (and the fitted spec of the risk study), all written atomically."""
    from flightops.atomic import AtomicOutputs
    from flightops.console import to_json
    from flightops.montecarlo import figures, report, summaries

    summary = summaries.summarize(name, rows, context)
    headline = headline_lines(summary)
    if name == "risk":
        meta = meta | _fitted_spec(spec, summary, out)
    summary["meta"] = meta
    pictures = figures.figures(name, rows, summary)
    staged = AtomicOutputs()
    for file_name, data in pictures.items():
        staged.add(out / file_name, data)
    staged.add(out / "summary.json", to_json(summary) + "\n")
    staged.add(out / "report.md", report.report(summary, meta, list(pictures)))
    staged.commit()
    files = ["runs.csv", STUDY_FILE, "summary.json", "report.md", *pictures]
    if meta.get("fitted_spec"):
        files.append(Path(meta["fitted_spec"]).name)
    return {"summary": summary, "files": files, "headline": headline}


def _fitted_spec(spec, summary: dict, out: Path) -> dict:
    from flightops.errors import FlightopsError
    from flightops.montecarlo.fitted_spec import write_fitted_spec
    from flightops.planning.planner import plan

    lam = summary["lambda"]["estimate"]
    p_adm = summary["allowable_risk"]["recommended"]
    if lam is None or not math.isfinite(lam) or not (p_adm > 0):
        return {"fitted_spec": None, "fitted_plan": "no fit (no usable passes)"}
    path = out / f"{spec.name}.fitted.yaml"
    fitted = write_fitted_spec(spec, lam, p_adm, path, note=f"lambda {lam:.4g}, P_adm {p_adm:.4g} for a collision "
                               f"probability of {summary['allowable_risk']['target_probability']:g} per approach")
    try:
        p = plan(fitted)
        status = f"ok ({p.summary['targets']} targets, {p.summary['distance_m']:.1f} m, {p.summary['duration_s']:.1f} s)"
    except FlightopsError as exc:
        status = f"failed: {exc}"
    return {"fitted_spec": str(path), "fitted_plan": status}


def headline_lines(summary: dict) -> list[str]:
    """A few lines of the main results for the terminal."""
    from flightops.montecarlo.report import _num, _rate

    lines = []
    if summary["study"] == "risk":
        lam = summary["lambda"]
        lines.append(f"lambda {_num(lam['estimate'])} [{_num(lam['ci_low'])}, {_num(lam['ci_high'])}]; P_adm "
                     f"{_num(summary['allowable_risk']['recommended'])} for "
                     f"{summary['allowable_risk']['target_probability']:g} per approach; random passes collided "
                     f"{_rate(summary['collision_rate'])}")
        return lines
    for label, s in summary["sets"].items():
        f = s["figures"]
        lines.append(f"{label}: success {_rate(s['success'])}, ISE x {_num(f['ise_x']['mean'])} y "
                     f"{_num(f['ise_y']['mean'])}, IADU {_num(f['iadu_force']['mean'])} N, coverage "
                     f"{_num(f['coverage_efficiency']['mean'])}, peak roll/pitch {_num(f['peak_roll_deg']['mean'])}/"
                     f"{_num(f['peak_pitch_deg']['mean'])} deg")
    return lines


def _replay(args, console: Console, context, out: Path) -> int:
    from flightops.montecarlo.replay import replay, same_row
    from flightops.montecarlo.runner import read_rows
    from flightops.montecarlo.studies import study

    out.mkdir(parents=True, exist_ok=True)
    path = out / f"{args.study}-run{args.replay}.mcap"
    result = replay(args.study, context, args.seed, args.replay, path)
    stored = None
    runs_file = out / "runs.csv"
    if runs_file.exists():
        rows = {r["run"]: r for r in read_rows(runs_file, study(args.study).columns)}
        stored = rows.get(args.replay)
    matches = None if stored is None else same_row(result["row"], stored)
    if result["log"] is None:
        console.say(f"run {args.replay} did not fly ({result.get('reason')}); no log written")
    else:
        console.say(f"run {args.replay} replayed -> {path} (review it: flightops review {path})")
        if args.live is not None:
            from flightops.commands.sim import show_live

            show_live(path, args.live, console)
    if matches is not None:
        console.say("the replay " + ("matches" if matches else "DOES NOT match") + f" row {args.replay} of {runs_file}")
    console.result({"run": args.replay, "log": result["log"], "row": result["row"], "matches_study_row": matches})
    return 0 if matches is not False else 1
