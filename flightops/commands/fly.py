"""``flightops fly SETPOINTS.csv --link LINK``: fly a setpoint file on a vehicle, logged to MCAP.

Also ``flightops fly NAME.mission.json``: a mission split into battery sorties, flown sortie
after sortie (:mod:`flightops.fly.sorties`), and ``flightops fly NAME.plan``: a QGroundControl
plan in PX4's AUTO.MISSION.
"""

from __future__ import annotations

import argparse
import signal

from flightops.console import Console
from flightops.fly.executor import CONTROL_MODES
from flightops.fly.preflight import FlightLimits


def register(subparsers, common: argparse.ArgumentParser) -> None:
    parser = subparsers.add_parser(
        "fly", parents=[common], help="fly a setpoint file (simulator, Crazyflie or PX4), logged to logs/",
        description="Fly SETPOINTS.csv over a vehicle link with preflight checks and failsafes. Ctrl-C lands; "
                    "a second Ctrl-C stops the motors. Exit code 0 only for a mission flown to the end and landed; "
                    "2 bad input (nothing connected); 3 the vehicle could not be reached or refused (arming, a "
                    "mode), or the link was lost for good; 4 preflight refused (nothing armed); 5 landed early "
                    "(a failsafe or Ctrl-C); 6 emergency stop.")
    parser.add_argument("setpoints", metavar="SETPOINTS.csv",
                        help="a setpoint file from flightops plan; a mission manifest NAME.mission.json (a "
                             "mission split into battery sorties: flown sortie after sortie, landing for a battery "
                             "swap between them); a fleet manifest NAME.fleet.json (every vehicle at once with the fleet failsafe: --link sim on one simulated clock, or --link crazyflie:URI1,URI2,... / crazyflie:radio://0/80/2M/E7E7E7E7E{1..N}, px4:udpin://0.0.0.0:14540,14541,... (MAVSDK) or mavlink:udpin:0.0.0.0:14540,14541,... (pymavlink), one per vehicle, in real time); or a QGroundControl NAME.plan (flightops plan --export qgc) to "
                             "fly in PX4's AUTO.MISSION over a px4:/mavlink: link")
    parser.add_argument("--link", default="sim",
                        help="sim (default), crazyflie:URI (radio://0/80/2M/E7E7E7E7E7, udp://127.0.0.1:19850), "
                             "px4:URL (MAVSDK, udpin://0.0.0.0:14540) or mavlink:URL (pymavlink, udpin:0.0.0.0:14540)")
    parser.add_argument("--control", choices=CONTROL_MODES, default="nlhinf",
                        help="nlhinf: our outer loop on the ground (default); onboard: the vehicle's position "
                             "controller tracks full-state setpoints; uploaded: the trajectory flies from the "
                             "vehicle's memory (Crazyflie)")
    parser.add_argument("--rate", type=float, default=None, metavar="HZ", help="outer-loop rate (default 100 Hz)")
    parser.add_argument("--log", default="logs", metavar="DIR", help="where the MCAP log goes (default logs/)")
    parser.add_argument("--vehicle", default=None, help="vehicle profile (default: the setpoint file's)")
    parser.add_argument("--controller", choices=("nlhinf", "pid"), default="nlhinf",
                        help="the ground outer loop for --control nlhinf (pid: the baseline, for comparison)")
    parser.add_argument("--seed", type=int, default=0, help="simulator seed (--link sim)")
    parser.add_argument("--uncertainty", choices=("none", "table1"), default="none",
                        help="simulated vehicle uncertainty (--link sim; default none)")
    parser.add_argument("--duration", type=float, default=None, metavar="S",
                        help="fly only the first S seconds of the file, then land")
    parser.add_argument("--connect-timeout", type=float, default=10.0, metavar="S")
    parser.add_argument("--anchor", choices=("plan", "start", "geo"), default=None,
                        help="where the plan sits in the vehicle's frame: 'start' (the vehicle's resting spot is the "
                             "first setpoint's ground projection; the default for PX4, whose local frame starts "
                             "where its estimator did), 'geo' (the plan where it was planned on Earth: the setpoint "
                             "file's home_geo against the vehicle's GPS_GLOBAL_ORIGIN; PX4 with GNSS) or 'plan' (the "
                             "vehicle's frame is the plan's: motion capture, the simulators; the default for the others)")
    defaults = FlightLimits()
    parser.add_argument("--geofence-margin", type=float, default=defaults.geofence_margin, metavar="M",
                        help=f"geofence = workspace + this margin (default {defaults.geofence_margin} m)")
    parser.add_argument("--tracking-bound", type=float, default=defaults.tracking_error_bound, metavar="M",
                        help=f"tracking error that triggers HOLD then LAND (default {defaults.tracking_error_bound} m)")
    parser.add_argument("--stale-bound", type=float, default=defaults.stale_state_bound, metavar="S",
                        help=f"state age that triggers HOLD (default {defaults.stale_state_bound} s)")
    parser.add_argument("--stall-bound", type=float, default=defaults.loop_stall_bound, metavar="S",
                        help=f"control-loop cycle lateness that triggers HOLD (default {defaults.loop_stall_bound} s)")
    parser.add_argument("--px4-param", action="append", default=[], metavar="NAME=VALUE",
                        help="set a PX4 parameter before the preflight checks (repeatable), e.g. COM_OBL_RC_ACT=4: "
                             "a flight is refused unless a lost ground station ends in PX4 landing the vehicle")
    parser.add_argument("--accept-px4-failsafes", action="store_true",
                        help="fly although PX4's offboard-loss action is not Land (a pilot with RC takes over): the "
                             "refusal becomes an event in the log")
    parser.add_argument("--steady-bound", type=float, default=None, metavar="M",
                        help="the position estimate's std at rest that preflight accepts (default 0.05 m; 0.3 m on "
                             "PX4 links, whose estimate is the vehicle's own GNSS and barometer)")
    parser.add_argument("--battery-min", type=float, default=None, metavar="V", help="refuse to take off below this")
    parser.add_argument("--battery-land", type=float, default=None, metavar="V", help="land below this in flight")
    parser.add_argument("--no-wait", action="store_true",
                        help="a mission manifest: fly the next sortie at once instead of waiting for the operator "
                             "to swap the battery and press Enter (for the simulator)")
    parser.add_argument("--from-sortie", type=int, default=1, metavar="K",
                        help="a mission manifest: start at sortie K (resume a mission that stopped)")
    parser.add_argument("--live", nargs="?", const="spawn", default=None, metavar="WHERE",
                        help="stream the flight to a rerun viewer as it flies, with the review's layout: a viewer "
                             "started here (no value, or 'spawn'), 'web' (the web viewer, for a browser), or the "
                             "address of one already open (HOST:PORT or rerun+http://HOST:PORT/proxy)")
    parser.set_defaults(func=run)


#: the link schemes a fleet takes one URI per vehicle of (the shell may expand a brace into several words)
FLEET_SCHEMES = ("crazyflie:", "px4:", "mavlink:")


def join_link_words(argv: list[str]) -> list[str]:
    """``fly ... --link crazyflie:U1 crazyflie:U2 ...`` (the shell expanded a brace) -> one comma list; the same
    for ``px4:`` and ``mavlink:``."""
    out, k = [], 0
    while k < len(argv):
        out.append(argv[k])
        if argv[k] == "--link" and k + 1 < len(argv) and argv[k + 1].startswith(FLEET_SCHEMES):
            scheme = argv[k + 1].partition(":")[0] + ":"
            words = [argv[k + 1]]
            k += 2
            while k < len(argv) and argv[k].startswith(scheme):
                words.append(argv[k])
                k += 1
            out.append(",".join(words))
            continue
        k += 1
    return out


def limits_from(args: argparse.Namespace) -> FlightLimits:
    from dataclasses import replace

    from flightops.errors import InputError

    for name in ("geofence_margin", "tracking_bound", "stale_bound", "stall_bound"):
        value = getattr(args, name)
        if not value > 0:
            raise InputError(f"--{name.replace('_', '-')}", "", "a positive number", value)
    limits = replace(FlightLimits(), geofence_margin=args.geofence_margin, tracking_error_bound=args.tracking_bound,
                     stale_state_bound=args.stale_bound, loop_stall_bound=args.stall_bound)
    if args.steady_bound is not None:
        if not args.steady_bound > 0:
            raise InputError("--steady-bound", "", "a positive number", args.steady_bound)
        limits = replace(limits, steady_position_std=args.steady_bound)
    if args.battery_min is not None:
        limits = replace(limits, battery_min_v=args.battery_min)
    if args.battery_land is not None:
        limits = replace(limits, battery_land_v=args.battery_land)
    return limits


def _with_signals(stoppable, console: Console, fly):
    """Run ``fly()`` with Ctrl-C / SIGTERM routed to ``stoppable.request_stop()``."""
    previous = {}
    count = [0]

    def on_signal(signum, frame):
        count[0] += 1
        stoppable.request_stop()
        console.warn("landing (Ctrl-C again stops the motors)" if count[0] == 1 else "emergency stop")

    for sig in (signal.SIGINT, signal.SIGTERM):
        previous[sig] = signal.signal(sig, on_signal)
    try:
        return fly()
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def _report(report, console: Console) -> int:
    from flightops.fly.session import summary_lines

    for line in summary_lines(report):
        console.say(line)
    console.result(report.as_dict())
    return report.outcome.exit_code


def run(args: argparse.Namespace, console: Console) -> int:
    from flightops.fly.session import prepare_flight, run_flight

    if args.setpoints.endswith(".plan"):
        return _run_mission(args, console)
    if args.setpoints.endswith(".mission.json"):
        return _run_sorties(args, console)
    if args.setpoints.endswith(".fleet.json"):
        return _run_fleet(args, console)
    session = prepare_flight(_request(args, args.setpoints))
    session.executor.announce = console.say
    _say_where_live(session, console)
    return _report(_with_signals(session.executor, console, lambda: run_flight(session)), console)


def _say_where_live(session, console: Console) -> None:
    live = getattr(session.recorder, "live", None)
    if live is not None:
        where = live.web_url or live.url or "a rerun viewer started here"
        console.say(f"live: streaming the flight to {where}")


def _request(args: argparse.Namespace, setpoints: str):
    from flightops.fly.links.px4_failsafes import parse_overrides
    from flightops.fly.session import FlightRequest

    return FlightRequest(setpoints=setpoints, link=args.link, control=args.control, rate_hz=args.rate,
                         log_dir=args.log, vehicle=args.vehicle, controller=args.controller, seed=args.seed,
                         uncertainty=args.uncertainty, limits=limits_from(args),
                         connect_timeout=args.connect_timeout, duration=args.duration, anchor=args.anchor,
                         px4_params=parse_overrides(args.px4_param), accept_px4_failsafes=args.accept_px4_failsafes,
                         live=args.live)


def _run_sorties(args: argparse.Namespace, console: Console) -> int:
    """A mission manifest: every sortie validated first, then flown in turn (:mod:`flightops.fly.sorties`)."""
    import sys

    from flightops.errors import InputError
    from flightops.fly.session import prepare_flight, run_flight, summary_lines
    from flightops.fly.sorties import check_first_sortie, fly_sorties, read_manifest

    manifest = read_manifest(args.setpoints)
    check_first_sortie(manifest, args.from_sortie)
    if not args.no_wait and args.from_sortie < len(manifest.sorties) and not sys.stdin.isatty():
        raise InputError("--no-wait", "", "a terminal to confirm each battery swap on, or --no-wait to fly the "
                         "sorties back to back", "standard input is not a terminal")
    limits_from(args)  # the options' errors before anything flies (read_manifest checked every file)

    def fly_one(sortie):
        session = prepare_flight(_request(args, str(sortie.setpoints)))
        session.executor.announce = console.say
        report = _with_signals(session.executor, console, lambda: run_flight(session))
        for line in summary_lines(report):
            console.say("  " + line)
        return report

    def wait(sortie) -> bool:
        console.say(f"land done: swap the battery, then press Enter to fly sortie {sortie.index} of "
                    f"{len(manifest.sorties)} (Ctrl-C or 'q' to stop here)")
        try:
            return input().strip().lower() not in ("q", "quit", "n", "no")
        except (EOFError, KeyboardInterrupt):
            return False

    result = fly_sorties(manifest, fly_one, None if args.no_wait else wait, args.from_sortie, console.say)
    console.say(f"mission {manifest.mission}: {result.outcome.value}; "
                f"{len(result.reports)} of {len(manifest.sorties)} sorties flown here"
                + (f", resume with --from-sortie {result.resume_from}" if result.resume_from else ""))
    console.result(result.as_dict())
    return result.outcome.exit_code


def _run_fleet(args: argparse.Namespace, console: Console) -> int:
    """A fleet manifest: every vehicle at once, in the in-process simulator on one clock or over one
    Crazyflie link each in real time (:mod:`flightops.fly.fleet`)."""
    from flightops.errors import InputError
    from flightops.fly.fleet import FleetFlight, FleetOptions, read_fleet_manifest

    from flightops.fly.links.px4_failsafes import parse_overrides

    for name in ("duration", "live"):
        if getattr(args, name) is not None:
            raise InputError(f"--{name}", "", "not given for a fleet manifest", getattr(args, name))
    px4 = args.link.startswith(("px4:", "mavlink:"))
    if args.anchor is not None and not (px4 and args.anchor in ("start", "geo")):
        raise InputError("--anchor", "", "start or geo, for a fleet of PX4 vehicles (px4:URL,... or mavlink:URL,...; "
                         "start anchors each plan at its vehicle's home)", args.anchor)
    manifest = read_fleet_manifest(args.setpoints)
    options = FleetOptions(link=args.link, log_dir=args.log, seed=args.seed, uncertainty=args.uncertainty,
                           rate_hz=args.rate, control=args.control, controller=args.controller,
                           limits=limits_from(args), connect_timeout=args.connect_timeout, anchor=args.anchor,
                           px4_params=parse_overrides(args.px4_param), accept_px4_failsafes=args.accept_px4_failsafes)
    flight = FleetFlight(manifest, options, say=console.say)
    report = _with_signals(flight, console, flight.run)
    for line in report.summary_lines():
        console.say(line)
    console.result(report.as_dict())
    return report.outcome.exit_code


def _run_mission(args: argparse.Namespace, console: Console) -> int:
    from flightops.fly.mission_flight import MissionRequest, fly_mission_file

    request = MissionRequest(plan=args.setpoints, link=args.link, log_dir=args.log,
                             vehicle=args.vehicle or "px4_x500", limits=limits_from(args),
                             connect_timeout=args.connect_timeout)
    holder = {}

    class _Deferred:
        def request_stop(self):
            if "supervisor" in holder:
                holder["supervisor"].request_stop()

    return _report(_with_signals(_Deferred(), console, lambda: fly_mission_file(
        request, on_supervisor=lambda s: holder.__setitem__("supervisor", s))), console)
