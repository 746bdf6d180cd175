"""``flightops sim px4`` and ``python -m flightops.sim.px4``: serve a simulated PX4 on UDP.

:func:`add_arguments` adds the options to a parser (the ``sim`` verb's ``px4`` sub-command, or
this package's ``__main__``); :func:`serve_px4` runs the vehicle until ``--duration`` is over or
Ctrl-C, then prints what happened (one JSON object with ``--json``). The vehicle and fault options
are the ones both simulated vehicles share (:mod:`flightops.sim.peer_options`; fault times in
seconds after the first arming); the PX4's own faults are ``--refuse-arming`` and ``--refuse-mode``.
``--count N`` (with ``--homes`` or ``--fleet``) serves N vehicles in one physics world on PX4 SITL's
instance ports (:func:`serve_px4_fleet`, :mod:`flightops.sim.px4.fleet_server`).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from dataclasses import replace

from flightops.atomic import write_atomic
from flightops.errors import InputError
from flightops.sim.faults import FaultPlan
from flightops.sim.peer_options import (add_fault_arguments, add_fleet_arguments, add_vehicle_arguments,
                                        check_duration, fault_plan_from_args, fleet_homes, fleet_setpoint_files,
                                        parse_numbers, parse_xy, serve_fleet_until_stopped)
from flightops.sim.px4.geo import GeoOrigin
from flightops.sim.px4.modes import mode_named
from flightops.sim.px4.parameters import PX4_PARAMETERS
from flightops.sim.px4.server import Px4PeerConfig, SimulatedPx4
from flightops.sim.quadrotor import build_quadrotor
from flightops.vehicle.profiles import get_profile


def add_arguments(parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """The simulated PX4's options (connection, vehicle, parameters, faults)."""
    link = parser.add_argument_group("connection")
    link.add_argument("--port", type=int, default=14540,
                      help="the ground station's UDP port (default 14540, PX4 SITL's offboard port)")
    link.add_argument("--host", default="127.0.0.1", help="the ground station's address (default 127.0.0.1)")
    link.add_argument("--listen", action="store_true",
                      help="bind --port ourselves and answer whoever sends (for udpout:// clients); by default "
                           "the vehicle sends to --host:--port, as PX4 SITL does, for udpin:// clients")
    link.add_argument("--system-id", type=int, default=1, help="MAVLink system id (default 1)")
    link.add_argument("--firmware", metavar="BUILD_DIR",
                      help="fly the real PX4: a PX4 SITL build folder (PX4-Autopilot/build/px4_sitl_default) "
                           "run on our physics through PX4's simulator interface (TCP 4560+i) instead of "
                           "the imitation; --param then sets any PX4 parameter")
    vehicle = add_vehicle_arguments(parser)
    vehicle.add_argument("--profile", default="px4_x500", help="vehicle profile (default px4_x500)")
    vehicle.add_argument("--mission", metavar="SPEC",
                         help="a mission spec (or 'default'): start on the ground below its start point (--start "
                              "overrides it), with the local origin at its home_geo")
    vehicle.add_argument("--origin", metavar="LAT,LON,ALT",
                         help="the local origin on Earth (deg, deg, m AMSL; default PX4 SITL's Zurich home)")
    vehicle.add_argument("--param", action="append", default=[], metavar="NAME=VALUE",
                         help="set a PX4 parameter (repeatable), e.g. COM_OBL_RC_ACT=5")
    vehicle.add_argument("--tick-hz", type=float, default=250.0, help="commander and physics tick (default 250)")
    vehicle.add_argument("--offboard-proof", type=float, default=1.0, metavar="S",
                         help="seconds of setpoint stream before OFFBOARD is granted (default 1.0)")
    vehicle.add_argument("--record-setpoints", metavar="PATH",
                         help="write every decoded setpoint (monotonic time, kind, tag) as JSON at exit")
    add_fleet_arguments(parser, "PX4 SITL's instances 0..N-1: vehicle k sends to --port + k and is MAVLink system "
                                "--system-id + k")
    faults = add_fault_arguments(parser, "the first arming")
    faults.add_argument("--refuse-arming", action="store_true", help="fail the pre-arm checks")
    faults.add_argument("--refuse-mode", action="append", default=[], metavar="MODE",
                        help="reject DO_SET_MODE to MODE (OFFBOARD, AUTO.MISSION, ...)")
    return parser


def fault_plan_from(args) -> FaultPlan:
    """The :class:`FaultPlan` the options describe."""
    refused = []
    for name in args.refuse_mode:
        mode = mode_named(name)
        if mode is None:
            raise InputError("--refuse-mode", "", "a PX4 mode name such as OFFBOARD or AUTO.MISSION", name)
        refused.append(mode.name)
    return fault_plan_from_args(args, refuse_arming=args.refuse_arming, refuse_modes=tuple(refused))


def config_from(args) -> tuple[Px4PeerConfig, tuple[float, float, float]]:
    """The peer's configuration and its starting point (m, ENU, on the ground)."""
    start = (0.0, 0.0, 0.0)
    origin = GeoOrigin()
    if args.mission:
        from flightops.world import load_mission

        spec = load_mission(args.mission)
        start = (float(spec.start[0]), float(spec.start[1]), 0.0)
        if spec.home_geo is not None:
            origin = GeoOrigin(spec.home_geo.latitude, spec.home_geo.longitude, spec.home_geo.altitude)
    if args.start:
        x, y = parse_xy(args.start)
        start = (x, y, 0.0)
    if args.origin:
        origin = GeoOrigin(*parse_numbers(args.origin, "--origin", "LAT,LON,ALT: three numbers", 3))
    known = {spec.name for spec in PX4_PARAMETERS}
    params = []
    for item in args.param:
        name, _, value = item.partition("=")
        if getattr(args, "firmware", None):
            if not name or not name.replace("_", "").isalnum() or name.upper() != name:
                raise InputError("--param", name, "NAME=NUMBER with a PX4 parameter name such as COM_OBL_RC_ACT", item)
        elif name not in known:
            raise InputError("--param", name, f"one of {', '.join(sorted(known))}", item)
        try:
            params.append((name, float(value)))
        except ValueError:
            raise InputError("--param", name, "NAME=NUMBER", item) from None
    if not 0 < args.port < 65536:
        raise InputError("--port", "", "a UDP port 1..65535", args.port)
    config = Px4PeerConfig(port=args.port, host=args.host, listen=args.listen, system_id=args.system_id,
                           tick_hz=args.tick_hz, origin=origin, params=tuple(params),
                           offboard_proof_time=args.offboard_proof, record_setpoints=bool(args.record_setpoints),
                           seed=args.seed)
    return config, start


def serve_px4(args, console=None) -> int:
    """Run the simulated PX4 the options describe until --duration or Ctrl-C."""
    if getattr(args, "firmware", None):
        from flightops.sim.px4_firmware.serve import serve_firmware_px4, serve_firmware_px4_fleet

        if getattr(args, "count", None) is not None:
            return serve_firmware_px4_fleet(args, console)
        for option in ("homes", "fleet"):
            if getattr(args, option, None) is not None:
                raise InputError(f"--{option}", "", "given with --count N", getattr(args, option))
        return serve_firmware_px4(args, console)
    faults = fault_plan_from(args)
    if getattr(args, "count", None) is not None:
        return serve_px4_fleet(args, faults, console)
    for option in ("homes", "fleet"):
        if getattr(args, option, None) is not None:
            raise InputError(f"--{option}", "", "given with --count N", getattr(args, option))
    config, start = config_from(args)
    duration = check_duration(args)
    _check_physics_rate(args)
    profile = get_profile(args.profile, "--profile")
    model = build_quadrotor(profile, args.seed, args.physics_rate, args.uncertainty, start=start,
                            heading=math.radians(args.heading))
    peer = SimulatedPx4(model, profile, config, faults)
    say = console.say if console is not None else (lambda text: print(text, file=sys.stderr))
    with peer:
        where = (f"listening on {config.host}:{config.port}" if config.listen
                 else f"sending to {config.host}:{config.port} from port {peer.transport.local_address[1]}")
        say(f"simulated PX4 ({getattr(profile, 'name', args.profile)}) {where}; Ctrl-C stops it")
        t0 = time.monotonic()
        try:
            while time.monotonic() - t0 < duration:
                time.sleep(min(0.2, max(0.0, duration - (time.monotonic() - t0))))
        except KeyboardInterrupt:
            say("stopping")
    if args.record_setpoints:
        rows = [{"decoded": s.decoded, "kind": s.kind, "tag": s.tag} for s in peer.setpoint_log]
        write_atomic(args.record_setpoints, json.dumps(rows).encode())
    summary = {"vehicle": profile.name, "events": [text for _, text in peer.events], "received": dict(peer.received_messages),
               "unknown_messages": dict(peer.unknown_messages), "unsupported_commands": peer.commands.unsupported,
               "tick_overruns": peer.tick_overruns, "wire": vars(peer.wire)}
    if getattr(args, "json", False):
        print(json.dumps(summary))
    else:
        say(f"{len(summary['events'])} events, {sum(summary['received'].values())} messages received")
    return 0


def _check_physics_rate(args) -> None:
    if not (math.isfinite(args.physics_rate) and args.physics_rate >= 500):
        raise InputError("--physics-rate", "", "at least 500 Hz", args.physics_rate)


#: the most vehicles ``--count`` serves: PX4 SITL's onboard ports are 14540 + instance for instances 0-9 (from 10 on
#: they share 14549, ``px4-rc.mavlink``), and 14550 is the ground control station's
MAX_FLEET = 10


def serve_px4_fleet(args, faults: FaultPlan, console=None) -> int:
    """Serve ``--count`` simulated PX4s in one physics world (:mod:`flightops.sim.px4.fleet_server`) until
    Ctrl-C, SIGTERM or ``--duration``."""
    from flightops.sim.px4.fleet_server import DEFAULT_SPACING, SimulatedPx4Fleet

    if args.record_setpoints:
        raise InputError("--record-setpoints", "", "not given with --count (a single vehicle's option)",
                         args.record_setpoints)
    homes = fleet_homes(args, MAX_FLEET, "PX4 SITL's onboard ports 14540-14549", spacing=DEFAULT_SPACING)
    config, _ = config_from(args)
    if args.port + len(homes) - 1 > 65535:
        raise InputError("--port", "", f"a first port with {len(homes) - 1} ports above it", args.port)
    if not 1 <= args.system_id <= 255 - len(homes):
        raise InputError("--system-id", "", f"a MAVLink system id 1..{255 - len(homes)} (vehicle k is --system-id + k)",
                         args.system_id)
    config = replace(config, origin=fleet_origin(args, config.origin))
    duration = check_duration(args)
    _check_physics_rate(args)
    profile = get_profile(args.profile, "--profile")
    fleet = SimulatedPx4Fleet(homes, config, profile=profile, physics_rate_hz=args.physics_rate,
                              uncertainty=args.uncertainty, faults={k: faults for k in range(len(homes))},
                              heading=math.radians(args.heading))
    say = console.say if console is not None else (lambda text: print(text, file=sys.stderr))

    def introduce():
        for k, (v, home) in enumerate(zip(fleet.vehicles, homes)):
            where = (f"listening on {config.host}:{v.config.port}" if config.listen else
                     f"sending to {config.host}:{v.config.port} from port {v.transport.local_address[1]}")
            yield (f"simulated PX4 {k + 1} of {len(homes)} ({profile.name}, system id {v.system_id}) {where}, home "
                   f"({home[0]:g}, {home[1]:g})")
        yield (f"fly it with --link {fleet.link_spec('px4', '0.0.0.0')} (MAVSDK) or --link "
               f"{fleet.link_spec('mavlink', '0.0.0.0')} (pymavlink)")

    served = serve_fleet_until_stopped(fleet, duration, say, f"{config.host}:{fleet.ports[0]}..{fleet.ports[-1]}",
                                       introduce)
    summary = {"ports": fleet.ports, "system_ids": [v.system_id for v in fleet.vehicles],
               "homes": [list(h) for h in homes], **served,
               "vehicles": [{"events": [text for _, text in v.events], "received": dict(v.received_messages),
                             "wire": vars(v.wire)} for v in fleet.vehicles],
               "errors": fleet.errors + [f"vehicle {k + 1}: {type(v.error).__name__}: {v.error}"
                                         for k, v in enumerate(fleet.vehicles) if v.error is not None]}
    if getattr(args, "json", False):
        print(json.dumps(summary))
    return 0


def fleet_origin(args, default: GeoOrigin) -> GeoOrigin:
    """The fleet world's origin on Earth: ``--origin`` or ``--mission``'s (already in ``default``), else a
    ``--fleet`` manifest's plan frame's."""
    if args.fleet is not None and not (args.origin or args.mission):
        return manifest_origin(args.fleet, default)
    return default


def manifest_origin(manifest: str, default: GeoOrigin) -> GeoOrigin:
    """The world's origin on Earth for a fleet manifest: its setpoint files' home_geo (the plan frame's), if
    they carry one (the vehicles' GPS origins are then their homes on Earth as planned)."""
    from flightops.setpoints import read_setpoints

    for path in fleet_setpoint_files(manifest)[:1]:
        home_geo = read_setpoints(path).meta.home_geo
        if home_geo is not None:
            return GeoOrigin(*(float(v) for v in home_geo))
    return default


def main(argv: list[str] | None = None) -> int:
    parser = add_arguments(argparse.ArgumentParser(prog="python -m flightops.sim.px4",
                                                   description="A simulated PX4 multicopter on MAVLink/UDP."))
    args = parser.parse_args(argv)
    try:
        return serve_px4(args)
    except InputError as exc:
        print(f"flightops sim px4: {exc}", file=sys.stderr)
        return exc.exit_code
    except Exception as exc:  # FlightopsError and friends: one line, no traceback
        from flightops.errors import FlightopsError

        if isinstance(exc, FlightopsError):
            print(f"flightops sim px4: {exc}", file=sys.stderr)
            return exc.exit_code
        raise
