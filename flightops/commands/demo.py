"""``flightops demo``: the whole chain on the embedded default mission.

Plan the embedded mission (``flightops plan default --plot``), fly its setpoint file in the
in-process simulator with the NLH∞ outer loop (``flightops fly ... --link sim``), log the flight to
MCAP, review the log (``flightops review LOG --report``) into a rerun recording, a metrics table
and PNG plots, and say where every file is.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from flightops.console import Console
from flightops.world import DEFAULT_MISSION


def register(subparsers, common: argparse.ArgumentParser) -> None:
    parser = subparsers.add_parser(
        "demo", parents=[common], help="plan, fly in the simulator, log and review the embedded default mission",
        description="Plan the embedded default mission, fly it in the in-process simulator, log the flight to MCAP "
                    "and review it; say where the files are.")
    parser.add_argument("-o", "--output", default="demo-out", help="output folder (default: demo-out)")
    parser.add_argument("--seed", type=int, default=0, help="simulator seed (default 0)")
    parser.add_argument("--uncertainty", choices=("none", "table1"), default="none",
                        help="simulate Table I parameter uncertainty and disturbances (default none)")
    parser.set_defaults(func=run)


def run_demo(out_dir: str | Path, console: Console, seed: int = 0, uncertainty: str = "none") -> dict:
    """Plan, fly, log and review the embedded mission into ``out_dir``; return the figures.

    Returns
    -------
    dict
        ``plan`` (the plan summary), ``flight`` (the flight report), ``review`` (the metrics),
        and the paths of everything written.
    """
    from flightops.fly.session import FlightRequest, fly_file, summary_lines
    from flightops.planning.outputs import plan_to_files
    from flightops.review import review_logs

    out = Path(out_dir)
    console.say("demo 1/3: planning the embedded mission")
    summary = plan_to_files(DEFAULT_MISSION, out, plot=True, console=console)
    setpoints = next(path for path in summary["files"].values() if str(path).endswith(".setpoints.csv"))
    console.say("demo 2/3: flying it in the simulator (NLH∞ outer loop, 100 Hz)")
    report = fly_file(FlightRequest(setpoints=str(setpoints), link="sim", control="nlhinf", log_dir=str(out / "logs"),
                                    seed=seed, uncertainty=uncertainty))
    for line in summary_lines(report):
        console.say(line)
    console.say("demo 3/3: reviewing the log")
    review = review_logs([report.log_path], out / "demo.rrd", report_dir=out / "review", html=out / "demo.html")
    metrics = review.metrics[0]
    targets = metrics.get("targets", {})
    console.say(f"  review: {targets.get('reached', '?')} of {targets.get('total', '?')} targets reached (eq. 4), "
                f"coverage efficiency {metrics.get('coverage', {}).get('efficiency', float('nan')):.2f}, "
                f"ISE x/y/z {metrics['ise_m2s']['x']:.3f}/{metrics['ise_m2s']['y']:.3f}/{metrics['ise_m2s']['z']:.3f} m^2 s, "
                f"peak tilt {metrics.get('peak_tilt_deg', float('nan')):.1f} deg")
    console.say(f"demo: done. The plan and its picture are in {out}/, the flight log is {report.log_path},")
    console.say(f"      the rerun recording is {out / 'demo.rrd'} (open it with: rerun {out / 'demo.rrd'}),")
    console.say(f"      the metrics and plots are in {out / 'review'}/, and all of it on one page: {out / 'demo.html'}")
    return {"plan": summary, "flight": report.as_dict(), "review": metrics, "out_dir": str(out),
            "log": report.log_path, "recording": str(out / "demo.rrd"), "report_dir": str(out / "review"),
            "html": str(out / "demo.html")}


def run(args: argparse.Namespace, console: Console) -> int:
    result = run_demo(args.output, console, seed=args.seed, uncertainty=args.uncertainty)
    console.result(result)
    return int(result["flight"]["exit_code"])
