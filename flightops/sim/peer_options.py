"""The command-line options both simulated vehicles share: ``flightops sim crazyflie`` and ``flightops sim px4``.

:func:`add_vehicle_arguments` adds the physics core's and the run's options, :func:`add_fault_arguments`
the fault injection (each peer adds its own faults to the group it returns);
:func:`fault_plan_from_args` reads them into a :class:`~flightops.sim.faults.FaultPlan` and
:func:`parse_xy` reads ``--start``. Each peer keeps only what is its own: the connection
(``--host``/``--port`` mean different things on the two), and its vehicle-specific options.

The options, their syntax and the older aliases kept for scripts (``--loss-start``, ``--log-stall``,
the PX4's ``--battery-sag START:VOLTS[:RAMP]`` and ``--disturbance START:DURATION:FX,FY,FZ``) are
described once, in ``docs/fault-injection.md``.

A fleet (``--count N`` in one physics world) has the same three options on both
(:func:`add_fleet_arguments`, read by :func:`fleet_homes`), and both serve until Ctrl-C, SIGTERM or
``--duration`` the one way (:func:`serve_until_stopped`).
"""

from __future__ import annotations

import argparse
import json
import math
import signal
import threading

from flightops.errors import InputError
from flightops.sim.faults import BatterySag, FaultPlan, Push, Window

_WINDOW = "START:DURATION, seconds >= 0, e.g. 5:2"
_SAG = "VOLTS[@START[:RAMP]] (or START:VOLTS[:RAMP]), values >= 0, e.g. 1.0@5:2"
_PUSH = "FX,FY,FZ[@START[:DURATION]] (or START:DURATION:FX,FY,FZ), N and s, e.g. 0.2,0,0@5:1"


class _Occurrences(argparse.Action):
    """Appends ``(option as typed, value)``, so an error names what the user wrote (an alias or not)."""

    def __call__(self, parser, namespace, values, option_string=None):
        setattr(namespace, self.dest, [*(getattr(namespace, self.dest) or []), (option_string, values)])


def finite_number(text: str) -> float:
    """An argparse type: a finite number (argparse names the option and exits 2 otherwise)."""
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"expected a finite number, got {text!r}")
    return value


def add_vehicle_arguments(parser: argparse.ArgumentParser, title: str = "vehicle"):
    """The physics core and the run: --seed, --uncertainty, --start, --heading, --physics-rate, --duration, --json.

    Returns the argument group, for the peer's own vehicle options.
    """
    group = parser.add_argument_group(title)
    group.add_argument("--seed", type=int, default=0,
                       help="seed of the physics core: its parameters, gusts and sensor noise (default 0)")
    group.add_argument("--uncertainty", choices=("none", "table1"), default="none",
                       help="the nominal vehicle with its sensor noise (default), or the paper's Table I "
                            "parameter spread, gusts and noise")
    group.add_argument("--start", default=None, metavar="X,Y",
                       help="where the vehicle rests on the ground, m world ENU (default 0,0; write --start=-1,2 "
                            "for a negative X)")
    group.add_argument("--heading", type=finite_number, default=0.0, metavar="DEG",
                       help="the vehicle's yaw on the ground, degrees from +x (east) towards +y (default 0)")
    group.add_argument("--physics-rate", type=float, default=500.0, metavar="HZ",
                       help="physics steps per second (default 500)")
    group.add_argument("--duration", type=float, default=None, metavar="S",
                       help="stop after this many seconds (default: run until Ctrl-C)")
    if not any(action.dest == "json" for action in parser._actions):
        group.add_argument("--json", action="store_true", help="print the summary as one JSON object on stdout")
    return group


def add_fault_arguments(parser: argparse.ArgumentParser, clock: str):
    """The fault options of the module docstring; ``clock`` says when fault time starts. Returns the group."""
    group = parser.add_argument_group(f"fault injection (times in seconds after {clock})")
    group.add_argument("--loss", default=None, metavar="RATE[@START[:DURATION]]",
                       help="drop each datagram, either direction, with this probability")
    group.add_argument("--loss-start", type=float, default=None, metavar="S", help="alias: --loss RATE@S")
    group.add_argument("--latency", default=None, metavar="S[@START[:DURATION]]",
                       help="delay every datagram S seconds, each direction")
    group.add_argument("--jitter", default=None, metavar="S",
                       help="plus a uniform delay in [0, S] seconds (while the latency is on)")
    group.add_argument("--cut", action=_Occurrences, default=[], metavar="START:DURATION",
                       help="cut the link (repeatable)")
    group.add_argument("--stall", "--log-stall", dest="stall", action=_Occurrences, default=[],
                       metavar="START:DURATION",
                       help="stop the state stream while the link stays up: a stale estimate (repeatable)")
    group.add_argument("--battery-sag", action=_Occurrences, default=[], metavar="VOLTS[@START[:RAMP]]",
                       help="lower the battery voltage by VOLTS, reached over RAMP seconds (repeatable)")
    group.add_argument("--disturbance", action=_Occurrences, default=[], metavar="FX,FY,FZ[@START[:DURATION]]",
                       help="push with this force, N world ENU (repeatable)")
    group.add_argument("--fault-seed", type=int, default=None, metavar="N",
                       help="seed of the loss and jitter draws (default: --seed)")
    return group


# ---------------------------------------------------------------------- the syntax of one option


def parse_numbers(text: str, option: str, expected: str, count: int | None = None) -> list[float]:
    """Finite numbers separated by commas or colons (``count`` of them, if given); InputError naming ``option``."""
    try:
        values = [float(part) for part in text.replace(",", ":").split(":")]
    except ValueError:
        raise InputError(option, "", expected, text) from None
    if (count is not None and len(values) != count) or not all(math.isfinite(v) for v in values):
        raise InputError(option, "", expected, text)
    return values


def _timed(text: str, option: str, expected: str) -> tuple[str, float, float | None]:
    """``VALUE[@START[:SPAN]]`` -> (VALUE, START (0 by default), SPAN or None)."""
    value, at, timing = text.partition("@")
    if not at:
        return value, 0.0, None
    parts = parse_numbers(timing, option, expected)
    if len(parts) > 2:
        raise InputError(option, "", expected, text)
    return value, parts[0], parts[1] if len(parts) == 2 else None


def _built(option: str, expected: str, text: str, make):
    try:
        return make()
    except InputError:
        raise InputError(option, "", expected, text) from None


def parse_window(text: str, option: str = "--cut") -> Window:
    """``START:DURATION`` (s) -> :class:`Window`."""
    start, duration = parse_numbers(text, option, _WINDOW, 2)
    return _built(option, _WINDOW, text, lambda: Window(start, duration))


def parse_timed_value(text: str, option: str, what: str) -> tuple[float, Window]:
    """``VALUE[@START[:DURATION]]`` -> (VALUE, its window); ``what`` says what VALUE is, for the message."""
    expected = f"{what}[@START[:DURATION]], e.g. 0.1@5:2"
    value, start, duration = _timed(text, option, expected)
    number = parse_numbers(value, option, expected, 1)[0]
    return number, _built(option, expected, text, lambda: Window(start, math.inf if duration is None else duration))


def parse_sag(text: str, option: str = "--battery-sag") -> BatterySag:
    """``VOLTS[@START[:RAMP]]``, or the PX4's older ``START:VOLTS[:RAMP]`` -> :class:`BatterySag`."""
    if "@" in text:
        volts, start, ramp = _timed(text, option, _SAG)
        values = [parse_numbers(volts, option, _SAG, 1)[0], start, ramp or 0.0]
    else:
        values = parse_numbers(text, option, _SAG)
        if len(values) == 1:
            values = [values[0], 0.0, 0.0]
        elif len(values) in (2, 3):  # START:VOLTS[:RAMP]
            values = [values[1], values[0], values[2] if len(values) == 3 else 0.0]
        else:
            raise InputError(option, "", _SAG, text)
    return _built(option, _SAG, text, lambda: BatterySag(values[0], start=values[1], ramp=values[2]))


def parse_push(text: str, option: str = "--disturbance") -> Push:
    """``FX,FY,FZ[@START[:DURATION]]``, or the PX4's older ``START:DURATION:FX,FY,FZ`` -> :class:`Push`."""
    if "@" in text:
        force, start, duration = _timed(text, option, _PUSH)
        values = parse_numbers(force, option, _PUSH, 3)
    else:
        values = parse_numbers(text, option, _PUSH)
        if len(values) == 3:
            start, duration = 0.0, None
        elif len(values) == 5:
            start, duration, values = values[0], values[1], values[2:]
        else:
            raise InputError(option, "", _PUSH, text)
    return _built(option, _PUSH, text,
                  lambda: Push(tuple(values), start=start, duration=math.inf if duration is None else duration))


def parse_xy(text: str, option: str = "--start") -> tuple[float, float]:
    """``X,Y`` (m) -> (x, y)."""
    x, y = parse_numbers(text, option, "X,Y: two finite numbers of metres", 2)
    return x, y


# ---------------------------------------------------------------------- the options -> a plan

_OPTION_OF_FIELD = {"loss": "--loss", "latency": "--latency", "jitter": "--jitter", "silent_after": "--silent-after"}


def fault_plan_from_args(args: argparse.Namespace, **specific) -> FaultPlan:
    """The :class:`FaultPlan` the fault options describe, with the peer's own faults ``specific``.

    InputError naming the option when one is malformed or out of range.
    """
    plan: dict = dict(specific)
    if args.loss is not None:
        plan["loss"], plan["loss_during"] = parse_timed_value(args.loss, "--loss", "RATE")
    if args.loss_start is not None:
        if args.loss is not None and "@" in args.loss:
            raise InputError("--loss-start", "", "--loss RATE@START or --loss-start, not both", args.loss_start)
        plan["loss_during"] = _built("--loss-start", "seconds >= 0", args.loss_start,
                                     lambda: Window(args.loss_start))
    if args.latency is not None:
        plan["latency"], plan["delay_during"] = parse_timed_value(args.latency, "--latency", "SECONDS")
    if args.jitter is not None:
        plan["jitter"] = parse_numbers(args.jitter, "--jitter", "SECONDS >= 0", 1)[0]
    plan["cuts"] = tuple(parse_window(text, option) for option, text in args.cut)
    plan["stalls"] = tuple(parse_window(text, option) for option, text in args.stall)
    plan["sags"] = tuple(parse_sag(text, option) for option, text in args.battery_sag)
    plan["pushes"] = tuple(parse_push(text, option) for option, text in args.disturbance)
    plan["seed"] = args.seed if args.fault_seed is None else args.fault_seed
    try:
        return FaultPlan(**plan)
    except InputError as exc:
        raise InputError(_OPTION_OF_FIELD.get(exc.field, "fault options"), "", exc.expected, exc.got) from None


def check_duration(args: argparse.Namespace) -> float:
    """``--duration`` in seconds (``inf`` when not given); InputError when negative."""
    if args.duration is None:
        return math.inf
    if not args.duration >= 0:
        raise InputError("--duration", "", "seconds >= 0", args.duration)
    return float(args.duration)


# ---------------------------------------------------------------------- a fleet in one world


def add_fleet_arguments(parser: argparse.ArgumentParser, ports: str):
    """``--count``, ``--homes``, ``--fleet``; ``ports`` says where vehicle k is reached. Returns the group."""
    group = parser.add_argument_group("a fleet (N vehicles in one physics world: collisions and downwash)")
    group.add_argument("--count", type=int, default=None, metavar="N", help=f"serve N simulated vehicles ({ports})")
    group.add_argument("--homes", default=None, metavar="X,Y;X,Y;...",
                       help="each vehicle's home with --count, m world ENU (default: a row along x)")
    group.add_argument("--fleet", default=None, metavar="NAME.fleet.json",
                       help="with --count: the homes of a fleet manifest's vehicles (flightops plan)")
    return group


def fleet_homes(args: argparse.Namespace, max_count: int, why: str, spacing: float) -> list[tuple[float, float]]:
    """The homes ``--count`` N vehicles rest at: ``--homes``, a fleet manifest's (``--fleet``) or a row along x
    ``spacing`` m apart. InputError naming the option when one is wrong (``why``: what bounds the count)."""
    from flightops.sim.fleet_stepping import default_homes

    count = args.count
    if not 1 <= count <= max_count:
        raise InputError("--count", "", f"1 to {max_count} vehicles ({why})", count)
    if args.homes is not None and args.fleet is not None:
        raise InputError("--homes", "", "either --homes or --fleet", "both")
    if args.start is not None:
        raise InputError("--start", "", "not given with --count (use --homes)", args.start)
    if args.homes is not None:
        homes = [parse_xy(part, "--homes") for part in args.homes.split(";") if part.strip()]
    elif args.fleet is not None:
        homes = [(float(v["home"][0]), float(v["home"][1])) for v in _manifest_vehicles(args.fleet)]
    else:
        homes = default_homes(count, spacing)
    if len(homes) != count:
        raise InputError("--fleet" if args.fleet else "--homes", "", f"{count} homes (--count)", len(homes))
    return homes


def _manifest_vehicles(path: str) -> list[dict]:
    """A fleet manifest's vehicles, each with its home; InputError naming the file otherwise."""
    try:
        with open(path) as handle:
            vehicles = json.load(handle)["vehicles"]
        for v in vehicles:
            float(v["home"][0]), float(v["home"][1])
    except (OSError, ValueError, KeyError, TypeError, IndexError) as exc:
        raise InputError(path, "vehicles[].home", "a fleet manifest with each vehicle's home",
                         f"{type(exc).__name__}: {exc}") from None
    return vehicles


def fleet_setpoint_files(path: str) -> list[str]:
    """The setpoint files of a fleet manifest's vehicles' first sorties (beside the manifest)."""
    from pathlib import Path

    folder = Path(path).parent
    return [str(folder / v["sorties"][0]["setpoints"]) for v in _manifest_vehicles(path)
            if isinstance(v.get("sorties"), list) and v["sorties"] and isinstance(v["sorties"][0], dict)
            and isinstance(v["sorties"][0].get("setpoints"), str)]


def serve_fleet_until_stopped(fleet, duration: float, say, where: str, introduce) -> dict:
    """Start ``fleet`` (vehicles in one physics world: its ``world``, ``overruns``, ``start`` and ``stop``;
    FlightopsError naming ``where`` if its sockets cannot open), ``say`` the lines ``introduce()`` gives once it
    runs, serve until stopped (:func:`serve_until_stopped`) and say what happened. The summary every fleet's
    ``--json`` carries."""
    import time

    from flightops.errors import FlightopsError

    try:
        fleet.start()
    except OSError as exc:
        raise FlightopsError(f"cannot open {where}: {exc}") from exc
    started = time.monotonic()
    for line in introduce():
        say(line)
    say("one physics world (collisions, downwash); Ctrl-C to stop")
    serve_until_stopped(fleet, duration)
    collisions = fleet.world.collision_records()
    for c in collisions:
        say(f"collision: vehicles {c['vehicles'][0]} and {c['vehicles'][1]} at {c['t']:.2f} s")
    say(f"stopped after {time.monotonic() - started:.1f} s; {len(collisions)} collisions, "
        f"{fleet.overruns} physics overruns")
    return {"served_s": round(time.monotonic() - started, 3), "collisions": collisions,
            "physics_overruns": fleet.overruns}


def serve_until_stopped(served, duration: float) -> None:
    """Serve until Ctrl-C, SIGTERM (from the main thread) or ``duration`` s (inf: no end), then stop ``served``."""
    stop = threading.Event()
    previous = signal.getsignal(signal.SIGTERM) if threading.current_thread() is threading.main_thread() else None
    if previous is not None:
        signal.signal(signal.SIGTERM, lambda *_: stop.set())
    try:
        stop.wait(None if math.isinf(duration) else duration)
    except KeyboardInterrupt:
        pass
    finally:
        served.stop()
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


__all__ = ["add_fault_arguments", "add_fleet_arguments", "add_vehicle_arguments", "check_duration",
           "fault_plan_from_args", "fleet_homes", "fleet_setpoint_files", "parse_numbers", "parse_push", "parse_sag",
           "parse_timed_value", "parse_window", "parse_xy", "serve_fleet_until_stopped", "serve_until_stopped"]
