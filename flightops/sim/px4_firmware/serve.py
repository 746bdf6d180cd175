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


def build_firmware_px4(args):
    """The :class:`~.bridge.FirmwarePx4` the ``sim px4`` options describe (not yet started)."""
    from flightops.sim.px4.cli import config_from, fault_plan_from
    from flightops.sim.px4_firmware.bridge import FirmwarePx4

    for attribute, option, default in _IMITATION_ONLY:
        if getattr(args, attribute, default) != default:
            raise InputError(option, "", "an option of the imitation only (real PX4 has its own pre-arm checks, "
                             "modes, rates and system id: set its parameters with --param)", getattr(args, attribute))
    config, start = config_from(args)
    return FirmwarePx4(args.firmware, port=config.port, host=config.host, listen=config.listen, profile=args.profile,
                       seed=args.seed, uncertainty=args.uncertainty, start=start[:2],
                       heading=math.radians(args.heading), origin=config.origin, faults=fault_plan_from(args),
                       params=dict(config.params))


def serve_firmware_px4(args, console=None) -> int:
    from flightops.sim.peer_options import check_duration

    duration = check_duration(args)
    peer = build_firmware_px4(args)
    say = console.say if console is not None else print
    say(f"booting PX4 SITL ({peer.build}) on our physics ({peer.profile.name}); it is ready in about 20 s")
    peer.start()
    where = (f"listening on {args.host}:{args.port}" if args.listen else f"sending to {args.host}:{args.port}")
    say(f"PX4 instance {peer.instance} ready for take-off, {where} (connect with --link "
        f"px4:udpin://0.0.0.0:{args.port}); its console: {peer.console_path}; Ctrl-C stops it")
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
