"""``flightops sim px4 --firmware BUILD``: serve real PX4 on our physics until ``--duration``, Ctrl-C or SIGTERM."""

from __future__ import annotations

import math
import signal
import threading
import time

from flightops.errors import InputError

#: the imitation's own options, which mean nothing to real PX4: (attribute, option, default)
_IMITATION_ONLY = (("refuse_arming", "--refuse-arming", False), ("refuse_mode", "--refuse-mode", []),
                   ("record_setpoints", "--record-setpoints", None), ("offboard_proof", "--offboard-proof", 1.0),
                   ("tick_hz", "--tick-hz", 250.0), ("physics_rate", "--physics-rate", 500.0),
                   ("system_id", "--system-id", 1))


def _check_firmware_options(args) -> None:
    for attribute, option, default in _IMITATION_ONLY:
        if getattr(args, attribute, default) != default:
            raise InputError(option, "", "an option of the imitation only (real PX4 has its own pre-arm checks, "
                             "modes, rates and system id: set its parameters with --param)", getattr(args, attribute))


def build_firmware_px4(args):
    """The :class:`~.bridge.FirmwarePx4` the ``sim px4`` options describe (not yet started)."""
    from flightops.sim.px4.cli import config_from, fault_plan_from
    from flightops.sim.px4_firmware.bridge import FirmwarePx4

    _check_firmware_options(args)
    config, start = config_from(args)
    return FirmwarePx4(args.firmware, port=config.port, host=config.host, listen=config.listen, profile=args.profile,
                       seed=args.seed, uncertainty=args.uncertainty, start=start[:2],
                       heading=math.radians(args.heading), origin=config.origin, faults=fault_plan_from(args),
                       params=dict(config.params), keep_log=True)


def serve_firmware_px4(args, console=None) -> int:
    from flightops.sim.peer_options import check_duration

    duration = check_duration(args)
    peer = build_firmware_px4(args)
    say = console.say if console is not None else print
    say(f"booting PX4 SITL ({peer.build}) on our physics ({peer.profile.name}); it is ready in about 20 s")
    peer.start()
    where = (f"listening on {args.host}:{args.port}" if args.listen else f"sending to {args.host}:{args.port}")
    say(f"PX4 instance {peer.instance} ready for take-off, {where} (connect with --link "
        f"px4:udpin://0.0.0.0:{args.port}); its console: {peer.console_path}, its ULogs kept in "
        f"{peer.log_folder}; Ctrl-C stops it")
    stop = threading.Event()
    previous = signal.getsignal(signal.SIGTERM) if threading.current_thread() is threading.main_thread() else None
    if previous is not None:
        signal.signal(signal.SIGTERM, lambda *_: stop.set())
    started = time.monotonic()
    try:
        stop.wait(None if math.isinf(duration) else duration)
    except KeyboardInterrupt:
        say("stopping")
    finally:
        snapshot = peer.snapshot()
        counters = peer.ground_counters
        peer.stop()
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)
    summary = {"firmware": str(peer.build), "instance": peer.instance, "served_s": round(time.monotonic() - started, 3),
               "steps": snapshot.steps, "actuator_messages": snapshot.actuator_messages,
               "lockstep_misses": snapshot.lockstep_misses, "overruns": snapshot.overruns,
               "crashed": snapshot.crashed, "errors": peer.errors()}
    if counters is not None:
        summary["wire"] = vars(counters)
    if console is not None:
        console.result(summary)
    else:
        say(str(summary))
    return 0


def build_firmware_px4_fleet(args):
    """The :class:`~.fleet.FirmwarePx4Fleet` the ``sim px4 --count N --firmware BUILD`` options describe (not yet
    started; InputError for a missing build, bad homes or too few free PX4 instances)."""
    from flightops.sim.px4.cli import MAX_FLEET, config_from, fault_plan_from, fleet_origin
    from flightops.sim.px4.fleet_server import DEFAULT_SPACING
    from flightops.sim.px4_firmware.fleet import FirmwarePx4Fleet
    from flightops.sim.peer_options import fleet_homes

    _check_firmware_options(args)
    from flightops.sim.px4_firmware.process import find_build

    build = find_build(args.firmware)
    homes = fleet_homes(args, MAX_FLEET // 2, "PX4 SITL's instances 1-9 (one for each vehicle's relay, whose onboard "
                                              "port is not a ground port)", spacing=DEFAULT_SPACING)
    config, _ = config_from(args)
    if args.port + len(homes) - 1 > 65535:
        raise InputError("--port", "", f"a first port with {len(homes) - 1} ports above it", args.port)
    plan = fault_plan_from(args)
    return FirmwarePx4Fleet(build, homes, port=config.port, host=config.host, listen=config.listen,
                            profile=args.profile, seed=args.seed, uncertainty=args.uncertainty,
                            origin=fleet_origin(args, config.origin), faults={k: plan for k in range(len(homes))},
                            params=dict(config.params), heading=math.radians(args.heading), keep_log=True)


def serve_firmware_px4_fleet(args, console=None) -> int:
    """``flightops sim px4 --count N --firmware BUILD``: N real PX4s in one world until ``--duration``, Ctrl-C or
    SIGTERM."""
    from flightops.sim.peer_options import check_duration, serve_fleet_until_stopped

    duration = check_duration(args)
    fleet = build_firmware_px4_fleet(args)
    say = console.say if console is not None else print
    say(f"booting {len(fleet.vehicles)} PX4 SITL instances ({fleet.build}, instances "
        f"{', '.join(map(str, fleet.instances))}) on our physics ({fleet.profile.name}); ready in about 20-40 s")

    def introduce():
        for k, (v, home) in enumerate(zip(fleet.vehicles, fleet.homes)):
            yield (f"PX4 instance {v.instance} (vehicle {k + 1} of {len(fleet.vehicles)}, MAVLink system "
                   f"{v.instance + 1}) ready for take-off at home ({home[0]:g}, {home[1]:g}), sending to "
                   f"{args.host}:{fleet.ports[k]}; its console: {v.console_path}, its ULogs kept in "
                   f"{v.log_folder}")
        yield (f"fly it with --link {fleet.link_spec('px4', '0.0.0.0')} (MAVSDK) or --link "
               f"{fleet.link_spec('mavlink', '0.0.0.0')} (pymavlink)")

    served = serve_fleet_until_stopped(fleet, duration, say, f"{args.host}:{fleet.ports[0]}..{fleet.ports[-1]}",
                                       introduce)
    summary = {"firmware": str(fleet.build), "instances": fleet.instances, "ports": fleet.ports,
               "homes": [list(h) for h in fleet.homes], **served, "boot_overruns": fleet.boot_overruns,
               "vehicles": [{"steps": s.steps, "actuator_messages": s.actuator_messages,
                             "lockstep_misses": s.lockstep_misses, "crashed": s.crashed}
                            for s in (v.snapshot() for v in fleet.vehicles)],
               "errors": fleet.errors + fleet.errors_of_vehicles()}
    if console is not None:
        console.result(summary)
    else:
        say(str(summary))
    return 0
