"""Command line of the simulated Crazyflie: ``flightops sim crazyflie`` / ``python -m flightops.sim.crazyflie``.

``add_arguments(parser)`` adds the options to any argparse parser (the ``sim`` verb hooks it in);
``serve_crazyflie(args, console)`` serves until Ctrl-C, SIGTERM or ``--duration`` and returns the exit
code. The vehicle and fault options are the ones both simulated vehicles share
(:mod:`flightops.sim.peer_options`; fault times in seconds after start); the Crazyflie's own are
``--host``, ``--port``, ``--trajectory-memory``, ``--require-arming`` and the fault ``--silent-after N``
(stop answering after N replies).
"""

from __future__ import annotations

import argparse
import math
import sys
import time

from flightops.console import Console
from flightops.errors import FlightopsError, InputError
from flightops.sim.crazyflie.server import DEFAULT_PORT, SimulatedCrazyflie
from flightops.sim.faults import FaultPlan
from flightops.sim.peer_options import (add_fault_arguments, add_fleet_arguments, add_vehicle_arguments,
                                        check_duration, fault_plan_from_args as _shared_fault_plan, fleet_homes,
                                        parse_xy, serve_fleet_until_stopped, serve_until_stopped)


def add_arguments(parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    parser.add_argument("--port", type=int, default=DEFAULT_PORT,
                        help=f"UDP port (default {DEFAULT_PORT}; cflib's scan looks at 19850-19859; 0 = any free)")
    parser.add_argument("--host", default="127.0.0.1", help="address to bind (default 127.0.0.1)")
    parser.add_argument("--firmware", default=None, metavar="PATH",
                        help="fly the real Crazyflie firmware (its SITL binary cf2, or the folder holding it) on the "
                             "physics core instead of the imitation (flightops.sim.crazyflie_firmware)")
    vehicle = add_vehicle_arguments(parser)
    vehicle.add_argument("--trajectory-memory", type=int, default=4096, metavar="BYTES",
                         help="size of the trajectory memory (default 4096, a Crazyflie 2.1's: 31 poly4d pieces)")
    vehicle.add_argument("--require-arming", action="store_true",
                         help="wait for an arming request (Crazyflie Brushless) instead of arming itself")
    add_fleet_arguments(parser, "on --port, --port+1, ...")
    faults = add_fault_arguments(parser, "start")
    faults.add_argument("--silent-after", type=int, default=None, metavar="N",
                        help="stop answering after N replies (a vehicle that dies mid-connect)")
    return parser


def fault_plan_from_args(args: argparse.Namespace) -> FaultPlan:
    """The :class:`FaultPlan` the options describe; InputError naming the option when one is malformed."""
    return _shared_fault_plan(args, silent_after=args.silent_after)


#: the imitation's own options, which mean nothing to the real firmware: (attribute, option, default)
_IMITATION_ONLY = (("trajectory_memory", "--trajectory-memory", 4096), ("require_arming", "--require-arming", False),
                   ("silent_after", "--silent-after", None))


def _check_firmware_options(args: argparse.Namespace) -> None:
    """InputError for an option the real firmware cannot honour."""
    for attribute, option, default in _IMITATION_ONLY:
        if getattr(args, attribute, default) != default:
            raise InputError(option, "", "an option of the imitation only (the real firmware has its own "
                             "trajectory memory, arming and replies)", getattr(args, attribute))
    if args.physics_rate != 500.0:
        raise InputError("--physics-rate", "", "the default (the firmware's IMU runs the physics at 1 kHz)",
                         args.physics_rate)


def _build_peer(args: argparse.Namespace, plan: FaultPlan, start: tuple[float, float]):
    """The imitation, or with ``--firmware`` the real firmware on the physics core (not yet started)."""
    if getattr(args, "firmware", None):
        from flightops.sim.crazyflie_firmware.bridge import FirmwareCrazyflie

        _check_firmware_options(args)
        return FirmwareCrazyflie(args.firmware, port=args.port, host=args.host, faults=plan, seed=args.seed,
                                 uncertainty=args.uncertainty, start=start, heading=math.radians(args.heading))
    return SimulatedCrazyflie(port=args.port, host=args.host, physics_rate_hz=args.physics_rate, faults=plan,
                              seed=args.seed, uncertainty=args.uncertainty, start=start,
                              heading=math.radians(args.heading),
                              trajectory_memory_bytes=getattr(args, "trajectory_memory", 4096),
                              auto_arming=not args.require_arming)


def serve_crazyflie(args: argparse.Namespace, console: Console | None = None) -> int:
    """Serve one simulated Crazyflie (the imitation, or the real firmware with ``--firmware``) until Ctrl-C,
    SIGTERM or ``--duration``; exit code 0."""
    console = console or Console(as_json=getattr(args, "json", False))
    if not args.physics_rate > 0:
        raise InputError("--physics-rate", "", "a rate in Hz > 0", args.physics_rate)
    if not 0 <= args.port <= 65535:
        raise InputError("--port", "", "a UDP port 0-65535", args.port)
    duration = check_duration(args)
    if not 132 <= getattr(args, "trajectory_memory", 4096) <= 1 << 20:
        raise InputError("--trajectory-memory", "", "a size in bytes of at least one poly4d piece (132)",
                         args.trajectory_memory)
    plan = fault_plan_from_args(args)
    if getattr(args, "count", None) is not None:
        return serve_fleet(args, plan, duration, console)
    for option in ("homes", "fleet"):
        if getattr(args, option, None) is not None:
            raise InputError(f"--{option}", "", "given with --count N", getattr(args, option))
    start = parse_xy(args.start) if args.start else (0.0, 0.0)
    peer = _build_peer(args, plan, start)
    try:
        peer.start()
    except OSError as exc:
        raise FlightopsError(f"cannot listen on udp://{args.host}:{args.port}: {exc}") from exc
    what = f"the Crazyflie firmware {peer.binary}" if getattr(args, "firmware", None) else "simulated Crazyflie"
    started = time.monotonic()
    uri = peer.uri
    console.say(f"{what} on {uri} (connect with cflib; Ctrl-C to stop)")
    serve_until_stopped(peer, duration)
    counters = peer.link_counters()
    snapshot = peer.snapshot()
    state = getattr(snapshot, "supervisor_state", None)
    console.say(f"stopped: {counters.received} datagrams in, {counters.sent} out, "
                f"{counters.dropped_in + counters.dropped_out} dropped by faults, "
                f"{len(peer.errors())} errors" + (f"; supervisor {state.value}" if state is not None else ""))
    console.result({"uri": uri, "served_s": round(time.monotonic() - started, 3),
                    "datagrams_received": counters.received, "datagrams_sent": counters.sent,
                    "dropped_in": counters.dropped_in, "dropped_out": counters.dropped_out,
                    "physics_overruns": snapshot.overruns, "supervisor": state.value if state is not None else None,
                    "errors": peer.errors()})
    return 0


def _build_fleet(args: argparse.Namespace, plan: FaultPlan, homes: list[tuple[float, float]]):
    """The imitations, or with ``--firmware`` the real firmwares, in one physics world (not yet started)."""
    faults = {k: plan for k in range(len(homes))}
    if getattr(args, "firmware", None):
        from flightops.sim.crazyflie_firmware.fleet import FirmwareCrazyflieFleet

        _check_firmware_options(args)
        return FirmwareCrazyflieFleet(args.firmware, homes, port=args.port, host=args.host, seed=args.seed,
                                      uncertainty=args.uncertainty, faults=faults, heading=math.radians(args.heading))
    from flightops.sim.crazyflie.fleet_server import SimulatedCrazyflieFleet

    return SimulatedCrazyflieFleet(homes, port=args.port, host=args.host, physics_rate_hz=args.physics_rate,
                                   seed=args.seed, uncertainty=args.uncertainty, faults=faults,
                                   heading=math.radians(args.heading), trajectory_memory_bytes=args.trajectory_memory,
                                   auto_arming=not args.require_arming)


def serve_fleet(args: argparse.Namespace, plan: FaultPlan, duration: float, console: Console) -> int:
    """Serve ``--count`` simulated Crazyflies in one physics world until Ctrl-C, SIGTERM or ``--duration``."""
    homes = fleet_homes(args, 10, "cflib's scan range is 19850-19859", spacing=0.5)
    if args.port != 0 and args.port + len(homes) - 1 > 65535:
        raise InputError("--port", "", f"a first port with {len(homes)} ports above it", args.port)
    fleet = _build_fleet(args, plan, homes)
    what = f"the Crazyflie firmware {fleet.binary}" if getattr(args, "firmware", None) else "simulated Crazyflie"
    uris: list[str] = []  # while they serve (a port 0 is a free port then)

    def introduce():
        uris.extend(fleet.uris)
        return [f"{what}, vehicle {k + 1} of {len(homes)}, on {uri}, home ({home[0]:g}, {home[1]:g})"
                for k, (uri, home) in enumerate(zip(uris, homes))]

    summary = serve_fleet_until_stopped(fleet, duration, console.say,
                                        f"udp://{args.host}:{args.port}..{args.port + len(homes) - 1}", introduce)
    console.result({"uris": uris, "homes": [list(h) for h in homes], **summary,
                    "errors": fleet.errors + [e for v in fleet.vehicles for e in v.errors()]})
    return 0


def build_parser(prog: str = "python -m flightops.sim.crazyflie") -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog=prog,
                                     description="Serve a simulated Crazyflie that stock cflib connects to over UDP.")
    return add_arguments(parser)


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return serve_crazyflie(args, Console(as_json=args.json))
    except FlightopsError as exc:
        print(f"flightops sim crazyflie: {exc}", file=sys.stderr, flush=True)
        return exc.exit_code

