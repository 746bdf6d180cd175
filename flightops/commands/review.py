"""``flightops review LOG.mcap [B.mcap ...] [-o OUT.rrd] [--spawn] [--report DIR]``."""

from __future__ import annotations

import argparse
from pathlib import Path

from flightops.console import Console

#: The rows of the human metrics table: (label, getter over a flight's metrics dict, format).
_ROWS = (
    ("duration (s)", lambda m: m.get("duration_s"), "{:.2f}"),
    ("distance (m)", lambda m: m.get("distance_m"), "{:.2f}"),
    ("ISE x (m^2 s)", lambda m: m.get("ise_m2s", {}).get("x"), "{:.4f}"),
    ("ISE y (m^2 s)", lambda m: m.get("ise_m2s", {}).get("y"), "{:.4f}"),
    ("ISE z (m^2 s)", lambda m: m.get("ise_m2s", {}).get("z"), "{:.4f}"),
    ("RMS error (m)", lambda m: m.get("rms_error_m"), "{:.4f}"),
    ("max error (m)", lambda m: m.get("max_error_m"), "{:.4f}"),
    ("MISSION: RMS error (m)", lambda m: m.get("mission_phase", {}).get("rms_error_m"), "{:.4f}"),
    ("MISSION: max error (m)", lambda m: m.get("mission_phase", {}).get("max_error_m"), "{:.4f}"),
    ("IADU thrust (N)", lambda m: m.get("iadu", {}).get("thrust_N"), "{:.3f}"),
    ("IADU thrust (0..1)", lambda m: m.get("iadu", {}).get("thrust_normalised"), "{:.3f}"),
    ("IADU roll (rad)", lambda m: m.get("iadu", {}).get("roll_rad"), "{:.3f}"),
    ("IADU pitch (rad)", lambda m: m.get("iadu", {}).get("pitch_rad"), "{:.3f}"),
    ("peak tilt (deg)", lambda m: m.get("peak_tilt_deg"), "{:.2f}"),
    ("targets reached", lambda m: (f"{m['targets']['reached']}/{m['targets']['total']}" if "targets" in m else None),
     "{}"),
    ("coverage efficiency", lambda m: m.get("coverage", {}).get("efficiency"), "{:.4f}"),
    ("failsafes fired", lambda m: m.get("failsafes", {}).get("count"), "{}"),
    ("state delay p99 (ms)", lambda m: m.get("state_delay", {}).get("p99_ms"), "{:.1f}"),
    ("aligned: clock shift (s)", lambda m: m.get("aligned_to", {}).get("shift_s"), "{:.3f}"),
    ("log complete", lambda m: m.get("complete_log"), "{}"),
)


def register(subparsers, common: argparse.ArgumentParser) -> None:
    parser = subparsers.add_parser(
        "review", parents=[common], help="review flight logs in rerun, with metrics and plots",
        description="Turn one or more flight logs into a rerun recording (3D scene, time series, modes, events) "
                    "and a metrics table; several logs are overlaid for comparison.")
    parser.add_argument("logs", nargs="+", metavar="LOG",
                        help="flight logs (.mcap) and PX4 ULogs (.ulg); a ULog beside an MCAP log of the same flight "
                             "is time-aligned and put in its plan frame, so the two overlay")
    parser.add_argument("-o", "--output", default=None, metavar="OUT.rrd",
                        help="the rerun recording to write (default: the first log with .rrd)")
    parser.add_argument("--spawn", action="store_true", help="open the rerun viewer on the recording")
    parser.add_argument("--report", default=None, metavar="DIR", help="write metrics.json and PNG plots into DIR")
    parser.set_defaults(func=run)


def format_table(metrics: list[dict]) -> str:
    """The metrics as a text table, one column per flight."""
    names = [m["name"] for m in metrics]
    width = max([len(n) for n in names] + [10])
    lines = [f"{'':22s}" + "".join(f"{n:>{width + 2}s}" for n in names)]
    for label, get, fmt in _ROWS:
        cells = []
        for m in metrics:
            value = get(m)
            cells.append("-" if value is None else fmt.format(value))
        lines.append(f"{label:22s}" + "".join(f"{c:>{width + 2}s}" for c in cells))
    return "\n".join(lines)


def run(args: argparse.Namespace, console: Console) -> int:
    from flightops.review import review_logs

    rrd = args.output if args.output is not None else str(Path(args.logs[0]).with_suffix(".rrd"))
    result = review_logs(args.logs, rrd, spawn=args.spawn, report_dir=args.report)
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
