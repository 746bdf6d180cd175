"""``flightops review LOG.mcap [B.mcap ...] [-o OUT.rrd] [--spawn] [--report DIR]``."""

from __future__ import annotations

import argparse
from pathlib import Path

from flightops.console import Console
from flightops.review.table import format_table

def register(subparsers, common: argparse.ArgumentParser) -> None:
    parser = subparsers.add_parser(
        "review", parents=[common], help="review flight logs in rerun, with metrics and plots",
        description="Turn one or more flight logs into a rerun recording (3D scene, time series, modes, events) "
                    "and a metrics table; several logs are overlaid for comparison.")
    parser.add_argument("logs", nargs="+", metavar="LOG",
                        help="flight logs (.mcap) and PX4 ULogs (.ulg), or one fleet flight's folder "
                             "(logs/NAME-STAMP-fleet-sim/ or its fleet.jsonl: every vehicle in one scene, fleet "
                             "metrics, fleet-separation.png); a ULog beside an MCAP log of the same flight "
                             "is time-aligned and put in its plan frame, so the two overlay")
    parser.add_argument("-o", "--output", default=None, metavar="OUT.rrd",
                        help="the rerun recording to write (default: the first log with .rrd)")
    parser.add_argument("--spawn", action="store_true", help="open the rerun viewer on the recording")
    parser.add_argument("--report", default=None, metavar="DIR", help="write metrics.json and PNG plots into DIR")
    parser.add_argument("--html", default=None, metavar="OUT.html",
                        help="write the review as one self-contained web page (metrics, plots, events, a 3D view of "
                             "planned against flown) that opens offline in any browser")
    parser.set_defaults(func=run)


def _run_fleet(args: argparse.Namespace, console: Console) -> int:
    from flightops.review.fleet import review_fleet, summary_lines

    if len(args.logs) != 1 or args.html is not None:
        from flightops.errors import InputError

        raise InputError(args.logs[0], "", "one fleet folder (or its fleet.jsonl) alone, without --html", args.logs)
    folder = Path(args.logs[0])
    folder = folder if folder.is_dir() else folder.parent
    rrd = args.output if args.output is not None else str(folder / "fleet.rrd")
    review, files = review_fleet(args.logs[0], rrd, spawn=args.spawn, report_dir=args.report)
    console.say(format_table(review.metrics["flights"]))
    for line in summary_lines(review.metrics):
        console.say(line)
    console.say(f"recording: {rrd}")
    console.say(f"report: {', '.join(str(p) for p in files)}")
    console.result({"fleet": review.metrics, "rrd": rrd, "report": [str(p) for p in files]})
    return 0


def run(args: argparse.Namespace, console: Console) -> int:
    from flightops.review import review_logs
    from flightops.review.fleet import is_fleet_log

    if any(is_fleet_log(p) for p in args.logs):
        return _run_fleet(args, console)

    rrd = args.output if args.output is not None else str(Path(args.logs[0]).with_suffix(".rrd"))
    result = review_logs(args.logs, rrd, spawn=args.spawn, report_dir=args.report, html=args.html)
    for metrics in result.metrics:
        if not metrics["complete_log"]:
            console.warn(f"{metrics['log']} is incomplete (its writer did not finish): reviewed what survives; "
                         f"'flightops log info' says what was lost")
    console.say(format_table(result.metrics))
    console.say(f"recording: {result.rrd}")
    if result.report_files:
        console.say(f"report: {', '.join(str(p) for p in result.report_files)}")
    console.result({"flights": result.metrics, "rrd": result.rrd,
                    "report": [str(p) for p in result.report_files]})
    return 0
