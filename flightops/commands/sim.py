"""``flightops sim SETPOINTS.csv``: fly a setpoint file in the in-process simulator and print the metrics.

The first positional may later also name a protocol peer (``flightops sim crazyflie ...``,
``flightops sim px4 ...``), written in ``flightops/sim/crazyflie/`` and ``flightops/sim/px4/``.
Those are dispatched by :data:`PEER_MODULES` below: a peer module defines
``run_peer(argv: list[str], console) -> int`` and parses its own options from ``argv`` (everything
after the peer's name), so its options never clash with this verb's.
"""

from __future__ import annotations

import argparse
import importlib
import io
from pathlib import Path

from flightops.commands.rates import check_loop_rates
from flightops.console import Console
from flightops.errors import InputError

#: Protocol peers: first positional -> module with run_peer(argv, console). <- add peers here.
PEER_MODULES = {"crazyflie": "flightops.sim.crazyflie.serve", "px4": "flightops.sim.px4.serve"}


def _add_file_options(parser: argparse.ArgumentParser) -> None:
    from flightops.vehicle import PROFILE_NAMES

    parser.add_argument("--vehicle", default=None, metavar="PROFILE",
                        help=f"vehicle profile ({', '.join(PROFILE_NAMES)}) or a profile file (.yaml) "
                             "(default: the setpoint file's 'vehicle' metadata)")
    parser.add_argument("--controller", choices=("nlhinf", "pid"), default="nlhinf", help="outer loop (default nlhinf)")
    parser.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    parser.add_argument("--uncertainty", choices=("table1", "none"), default="table1",
                        help="Table I parameter uncertainty, disturbances and noise, or none (default table1)")
    parser.add_argument("--rate", type=float, default=100.0, metavar="HZ", help="outer-loop rate, Hz (default 100)")
    parser.add_argument("--physics-rate", type=float, default=500.0, metavar="HZ", help="physics rate, Hz (default 500)")
    parser.add_argument("--mission", default=None, metavar="SPEC.yaml",
                        help="mission spec for obstacles and arrival criteria (default: missions/<mission>.yaml)")
    parser.add_argument("--log", default="logs", metavar="DIR",
                        help="write the flight's MCAP log there for flightops review (default logs/; '' for none)")
    parser.add_argument("--live", nargs="?", const="spawn", default=None, metavar="WHERE",
                        help="show the flight in a rerun viewer once it is simulated (faster than real time), with the review's "
                             "layout: a viewer started here (no value) or one already open (HOST:PORT or "
                             "rerun+http://HOST:PORT/proxy); needs --log")
    parser.add_argument("--plot", nargs="?", const="", default=None, metavar="PNG",
                        help="write a PNG of desired vs flown position and the commands (default: beside the file)")


def register(subparsers, common: argparse.ArgumentParser) -> None:
    parser = subparsers.add_parser(
        "sim", parents=[common], help="fly a setpoint file in the simulator and print ISE, IADU, errors, collisions",
        description="Fly SETPOINTS.csv in the in-process simulator (6-DOF, Table I uncertainty) with the NLH∞ or "
                    "PID outer loop and print the flight metrics.")
    parser.add_argument("source", metavar="SETPOINTS.csv", help="a setpoint file (or a peer name: crazyflie, px4)")
    _add_file_options(parser)
    # Options written after the positional land here and are parsed again by run(); for a peer
    # they are the peer's own arguments.
    parser.add_argument("rest", nargs=argparse.REMAINDER, help=argparse.SUPPRESS)
    parser.set_defaults(func=run)


def run(args: argparse.Namespace, console: Console) -> int:
    if args.source in PEER_MODULES:
        try:
            module = importlib.import_module(PEER_MODULES[args.source])
        except ModuleNotFoundError:
            raise InputError("flightops sim", args.source, "a protocol peer built into this flightops", "none") from None
        return int(module.run_peer(list(args.rest), console) or 0)
    if args.rest:
        again = argparse.ArgumentParser(prog="flightops sim", add_help=False)
        again.add_argument("--json", action="store_true", default=args.json)
        _add_file_options(again)
        again.set_defaults(**{k: v for k, v in vars(args).items() if k not in ("rest", "func", "source")})
        extra = again.parse_args(args.rest)
        for key, value in vars(extra).items():
            setattr(args, key, value)
        console.as_json = args.json
    return fly_file(args, console)


def _find_mission(name: str, setpoints: Path):
    from flightops.world import load_mission

    if name == "demo":
        return load_mission("default")
    for folder in (Path.cwd() / "missions", setpoints.resolve().parent, setpoints.resolve().parent.parent / "missions"):
        candidate = folder / f"{name}.yaml"
        if candidate.is_file():
            return load_mission(candidate)
    return None


def fly_file(args, console: Console) -> int:
    from flightops.setpoints import read_setpoints
    from flightops.sim.closed_loop import fly
    from flightops.sim.uncertainty import UncertaintyModel
    from flightops.vehicle.profiles import get_profile
    from flightops.world import load_mission

    path = Path(args.source)
    table = read_setpoints(path)
    profile = get_profile(args.vehicle, "--vehicle") if args.vehicle else get_profile(
        table.meta.vehicle, f"{path}: metadata vehicle (or give --vehicle)")
    check_loop_rates(args.physics_rate, args.rate, "--rate")
    check_live(args.live, bool(args.log))
    mission = load_mission(args.mission) if args.mission else _find_mission(table.meta.mission, path)
    if mission is None:
        console.warn(f"no mission spec for '{table.meta.mission}' (missions/{table.meta.mission}.yaml): "
                     "flying without collision checks; pass --mission SPEC.yaml")
        obstacles, arrival, dwell, tilt = None, 0.3, 1.0, None
    else:
        obstacles, arrival, dwell = mission.obstacles, mission.arrival_distance, mission.dwell_time
        tilt = mission.vehicle.max_tilt
    result = fly(table, profile, args.controller, n=1, seed=args.seed, uncertainty=UncertaintyModel.named(args.uncertainty),
                 physics_rate_hz=args.physics_rate, control_rate_hz=args.rate, obstacles=obstacles,
                 arrival_distance=arrival, dwell=dwell, max_tilt=tilt, record=args.plot is not None or bool(args.log))
    summary = {"setpoints": str(path), "vehicle": profile.name, "controller": args.controller, "seed": args.seed,
               "uncertainty": args.uncertainty, "rate_hz": args.rate, "physics_rate_hz": args.physics_rate,
               "mission": None if mission is None else mission.name, **result.metrics.summary(0),
               "gamma": result.gamma, "gamma_opt": result.gamma_opt,
               "events": [{"t": e.t, "kind": e.kind, "message": e.message} for e in result.events]}
    if args.log:
        from flightops.fly.recording import log_path_for, read_plan_json
        from flightops.sim.recording import write_sim_log

        log = log_path_for(args.log, table.meta.mission, "insim")
        log.parent.mkdir(parents=True, exist_ok=True)
        plan_json = read_plan_json(path.with_name(path.name.replace(".setpoints.csv", ".plan.json")))
        write_sim_log(result, log, mission={"name": table.meta.mission, "setpoints": str(path),
                                            "plan_hash": table.meta.extra.get("plan_hash", "")},
                      plan_json=plan_json, setpoints_csv=path.read_text())
        summary["log"] = str(log)
        if args.live is not None:
            show_live(log, args.live, console)
    if args.plot is not None:
        out = Path(args.plot) if args.plot else path.with_suffix(".sim.png")
        write_plot(result, out, f"{path.name}: {profile.name}, {args.controller}, seed {args.seed}")
        summary["plot"] = str(out)
    _say(console, summary)
    console.result(summary)
    return 0


def check_live(live: str | None, has_log: bool) -> None:
    """``--live`` of a simulated flight: spawn or a viewer's address, and a log to show."""
    from flightops.review.live import grpc_url

    if live is None:
        return
    if not has_log:
        raise InputError("--live", "", "a flight that is logged (--log DIR)", "no log")
    if live != "spawn":
        grpc_url(live)  # raises with the expectation for anything else (web needs a process that stays up)


def show_live(log: Path, live: str, console: Console) -> None:
    """Send a simulated flight's review recording to the viewer ``--live`` names."""
    from flightops.review import review_logs

    review_logs([log], None, spawn=live == "spawn", viewer=None if live == "spawn" else live)
    console.say(f"live: sent {log.name} to {'a rerun viewer started here' if live == 'spawn' else live}")


def _say(console: Console, s: dict) -> None:
    console.say(f"{s['setpoints']}: {s['vehicle']} with {s['controller']}, uncertainty {s['uncertainty']}, seed {s['seed']}")
    console.say(f"  ISE x/y/z        {s['ise']['x']:.4f} / {s['ise']['y']:.4f} / {s['ise']['z']:.4f} m^2 s")
    console.say(f"  IADU force       {s['iadu']['total_force']:.2f} N  (roll {s['iadu']['roll']:.3f} rad, "
                f"pitch {s['iadu']['pitch']:.3f} rad, thrust {s['iadu']['thrust']:.2f} N)")
    console.say(f"  error RMS / max  {s['rms_error']:.3f} / {s['max_error']:.3f} m")
    console.say(f"  peak tilt        {s['peak_tilt_deg']:.1f} deg (commanded roll {s['peak_roll_command_deg']:.1f}, "
                f"pitch {s['peak_pitch_command_deg']:.1f} deg)")
    if s["collisions_checked"]:
        console.say(f"  collisions       {'YES, first at %.2f s' % s['first_collision'] if s['collided'] else 'none'}")
    else:
        console.say("  collisions       not checked (no mission spec)")
    console.say(f"  targets reached  {s['targets']['reached']} of {s['targets']['total']} (eq. 4)")
    console.say(f"  time, distance   {s['flight_time']:.1f} s, {s['distance']:.1f} m")
    if s["gamma"] is not None:
        console.say(f"  H-inf gamma      {s['gamma']:.4g} (smallest feasible {s['gamma_opt']:.4g})")
    for e in s["events"]:
        console.say(f"  event            {e['t']:.2f} s {e['kind']}: {e['message']}")
    if "plot" in s:
        console.say(f"  plot             {s['plot']}")
    if "log" in s:
        console.say(f"  log              {s['log']}  (flightops review {s['log']})")


def write_plot(result, path: Path, title: str) -> None:
    """A PNG of desired vs flown position per axis and the commands (roll, pitch, thrust)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from flightops.atomic import write_atomic

    t = result.time
    fig, axes = plt.subplots(3, 2, figsize=(12, 8), sharex=True)
    for k, name in enumerate("xyz"):
        ax = axes[k, 0]
        ax.plot(t, result.setpoint_position[:, k], "k--", lw=1, label="desired")
        ax.plot(t, result.position[0, :, k], "C0", lw=1, label="flown")
        ax.set_ylabel(f"{name} [m]")
        ax.grid(alpha=0.3)
    axes[0, 0].legend(loc="best")
    axes[0, 0].set_title("position")
    axes[0, 1].plot(t, np.degrees(result.command_roll[0]), "C1", lw=1)
    axes[0, 1].set_ylabel("roll cmd [deg]")
    axes[1, 1].plot(t, np.degrees(result.command_pitch[0]), "C2", lw=1)
    axes[1, 1].set_ylabel("pitch cmd [deg]")
    axes[2, 1].plot(t, result.command_thrust[0], "C3", lw=1)
    axes[2, 1].set_ylabel("thrust cmd [N]")
    axes[0, 1].set_title("commands")
    for ax in axes[:, 1]:
        ax.grid(alpha=0.3)
    axes[2, 0].set_xlabel("t [s]")
    axes[2, 1].set_xlabel("t [s]")
    fig.suptitle(title)
    fig.tight_layout()
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=90)
    plt.close(fig)
    write_atomic(path, buffer.getvalue())
