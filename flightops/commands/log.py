"""``flightops log info LOG``, ``flightops log recover BROKEN.mcap -o FIXED.mcap`` and
``flightops log convert FLIGHT.ulg -o FLIGHT.mcap``."""

from __future__ import annotations

import argparse

from flightops.console import Console


def register(subparsers, common: argparse.ArgumentParser) -> None:
    parser = subparsers.add_parser("log", help="inspect or recover a flight log (MCAP)",
                                   description="Inspect a flight log, or rewrite a truncated one as a valid file.")
    verbs = parser.add_subparsers(dest="log_command", metavar="ACTION", required=True)
    info = verbs.add_parser("info", parents=[common], help="channels, message counts, duration and metadata")
    info.add_argument("log", help="a flight log (.mcap) or a PX4 ULog (.ulg)")
    info.set_defaults(func=run_info)
    recover = verbs.add_parser("recover", parents=[common], help="rewrite a truncated log (a killed writer) as a valid one",
                               description="Keep every complete record of a truncated flight log and write a valid, "
                                           "indexed MCAP file; report what was lost.")
    recover.add_argument("log", help="the broken flight log (.mcap)")
    recover.add_argument("-o", "--output", required=True, help="the recovered log to write (.mcap)")
    recover.set_defaults(func=run_recover)
    convert = verbs.add_parser("convert", parents=[common], help="write a PX4 ULog as a flight log (MCAP)",
                               description="Read a PX4 ULog (.ulg) and write it as an MCAP flight log with Foxglove "
                                           "channels, in our frames (ENU, FLU), for Foxglove, rerun and flightops review.")
    convert.add_argument("log", help="the PX4 ULog (.ulg)")
    convert.add_argument("-o", "--output", required=True, help="the flight log to write (.mcap)")
    convert.set_defaults(func=run_convert)


def _recovery_dict(recovery) -> dict:
    return {"complete": recovery.complete, "file_bytes": recovery.file_bytes,
            "readable_bytes": recovery.readable_bytes, "lost_bytes": recovery.lost_bytes,
            "messages": recovery.messages, "last_log_time_ns": recovery.last_log_time_ns,
            "lost_chunk_ns": recovery.lost_chunk_ns, "reason": recovery.reason}


def run_info(args: argparse.Namespace, console: Console) -> int:
    from flightops.flightlog import read_log
    from flightops.flightlog.ulog import read_ulog
    from flightops.review import is_ulog

    log = read_ulog(args.log) if is_ulog(args.log) else read_log(args.log)
    summary = {"log": args.log, "mission": log.mission.get("name", ""), "vehicle": log.vehicle.get("profile", ""),
               "controller": log.controller.get("name", ""), "duration_s": log.duration,
               "topics": log.topics, "attachments": sorted(log.attachments),
               "metadata": sorted(log.metadata), "recovery": _recovery_dict(log.recovery)}
    console.say(f"{args.log}: mission {summary['mission'] or '?'}, vehicle {summary['vehicle'] or '?'}, "
                f"controller {summary['controller'] or '?'}, {log.duration:.2f} s of state")
    for topic, count in sorted(log.topics.items()):
        console.say(f"  {topic:18s} {count:8d} messages")
    console.say(f"  attachments: {', '.join(summary['attachments']) or 'none'}")
    console.say(f"  {log.recovery.describe()}")
    console.result(summary)
    return 0


def run_recover(args: argparse.Namespace, console: Console) -> int:
    from flightops.flightlog import recover_log

    recovery = recover_log(args.log, args.output)
    console.say(f"{args.log}: {recovery.describe()}")
    console.say(f"wrote {args.output}")
    console.result({"input": args.log, "output": args.output, **_recovery_dict(recovery)})
    return 0


def run_convert(args: argparse.Namespace, console: Console) -> int:
    from flightops.flightlog import read_log
    from flightops.flightlog.convert import ulog_to_mcap

    path = ulog_to_mcap(args.log, args.output)
    log = read_log(path)
    console.say(f"{args.log}: {len(log.state)} states, {len(log.setpoint)} setpoints, {len(log.command)} attitude "
                f"setpoints, {len(log.mode)} mode changes, {len(log.events)} events over {log.duration:.1f} s")
    console.say(f"wrote {path}")
    console.result({"input": args.log, "output": str(path), "topics": log.topics, "duration_s": log.duration})
    return 0
