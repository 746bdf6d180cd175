"""``flightops control PROFILE``: the NLH∞ synthesis report of a vehicle profile at a loop rate.

For each axis (horizontal: x and y share a design; vertical): gamma against its bisection optimum,
the closed loop's slowest and least damped poles, and the margins of the loop broken at the robust
term (:mod:`flightops.control.margins`): phase and delay margins at every gain crossover, gain
margins at every phase crossover, the balanced disk margin; Bode and Nyquist plots as PNG.
The design is :func:`~flightops.control.mission_design.mission_design`, the one function
``flightops fly``, the simulator and the studies design with: ``--setpoints FILE`` reports exactly
the design a flight of that file flies (its mission's acceleration limit and d_arv / 3); without
it, ``--tolerance`` (e_max) and ``--max-acceleration`` (default half the tilt budget) say what to
design for.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

from flightops.console import Console


def register(subparsers, common: argparse.ArgumentParser) -> None:
    parser = subparsers.add_parser(
        "control", parents=[common], help="the NLH∞ design of a vehicle profile: gamma, poles, margins, Bode/Nyquist",
        description="Synthesise the NLH∞ outer loop for PROFILE at --rate and report gamma, the closed-loop poles "
                    "and the stability margins of the loop broken at the robust term (phase, delay, gain, disk), "
                    "with Bode and Nyquist plots (PNG) in --output.")
    parser.add_argument("profile", metavar="PROFILE", help="a vehicle profile (paper, crazyflie21, px4_x500) or a profile file (.yaml)")
    parser.add_argument("--rate", type=float, default=100.0, metavar="HZ", help="outer-loop rate (default 100 Hz)")
    parser.add_argument("--tolerance", type=float, default=None, metavar="M",
                        help="the tracking error the design tolerates, e_max (default 0.1 m)")
    parser.add_argument("--max-acceleration", type=float, default=None, metavar="M/S2",
                        help="the plan's largest acceleration, which the feed-forward spends of the tilt budget "
                             "(default: half of it)")
    parser.add_argument("--setpoints", default=None, metavar="FILE",
                        help="design for the mission of this setpoint file, as flightops fly and sim do "
                             "(its max_acceleration and arrival_distance / 3); --tolerance and --max-acceleration "
                             "override")
    parser.add_argument("-o", "--output", default=None, metavar="DIR",
                        help="where the PNG plots go (default control/PROFILE)")
    parser.set_defaults(func=run)


def _poles(eigenvalues) -> dict:
    import numpy as np

    ev = np.asarray(eigenvalues)
    damping = np.where(np.abs(ev) > 0, -ev.real / np.maximum(np.abs(ev), 1e-300), 1.0)
    slowest = ev[np.argmax(ev.real)]
    least = ev[np.argmin(damping)]
    return {"count": int(len(ev)), "slowest": [float(slowest.real), float(abs(slowest.imag))],
            "least_damped": [float(least.real), float(abs(least.imag))],
            "least_damping_ratio": float(damping.min()), "max_real_part": float(ev.real.max())}


def run(args: argparse.Namespace, console: Console) -> int:
    import numpy as np

    from dataclasses import replace

    from flightops.atomic import AtomicOutputs
    from flightops.control.margins import loop_at_input, loop_plots_png, margins
    from flightops.control.mission_design import MissionDesignInputs, mission_design
    from flightops.control.nlhinf import COMMAND_TILT, DEFAULT_POSITION_TOLERANCE, NLHinfDesign
    from flightops.errors import InputError
    from flightops.vehicle.profiles import GRAVITY, get_profile

    profile = get_profile(args.profile, "PROFILE")
    if not (math.isfinite(args.rate) and 10.0 <= args.rate <= 1000.0):
        raise InputError("--rate", "", "an outer-loop rate between 10 and 1000 Hz", args.rate)
    if args.tolerance is not None and not (math.isfinite(args.tolerance) and args.tolerance > 0):
        raise InputError("--tolerance", "", "a positive distance in m", args.tolerance)
    if args.max_acceleration is not None and not (math.isfinite(args.max_acceleration) and args.max_acceleration >= 0):
        raise InputError("--max-acceleration", "", "an acceleration >= 0 m/s^2", args.max_acceleration)
    if args.setpoints is not None:
        from flightops.setpoints import read_setpoints

        inputs = MissionDesignInputs.of_table(read_setpoints(args.setpoints))
    else:
        inputs = MissionDesignInputs(max_acceleration=0.5 * GRAVITY * math.tan(COMMAND_TILT),
                                     arrival_distance=3.0 * DEFAULT_POSITION_TOLERANCE)
    if args.max_acceleration is not None:
        inputs = replace(inputs, max_acceleration=args.max_acceleration)
    if args.tolerance is None:
        tolerance = inputs.position_tolerance
        design = mission_design(profile, args.rate, inputs)
    else:  # a what-if outside any mission: the tolerance as given, below the missions' floor too
        tolerance = args.tolerance
        design = NLHinfDesign.for_profile(profile, args.rate, max_acceleration=inputs.max_acceleration,
                                          position_tolerance=tolerance)
    horizontal, _, vertical = design.controllers()
    out_dir = Path(args.output or Path("control") / profile.name)
    outputs = AtomicOutputs()
    report = {"profile": profile.name, "rate_hz": args.rate, "tolerance_m": tolerance,
              "max_acceleration": inputs.max_acceleration, "setpoints": args.setpoints,
              "latency_s": profile.sensor.latency, "axes": {}, "files": {}}
    console.say(f"NLH∞ design of {profile.name} at {args.rate:g} Hz (e_max {tolerance:g} m); "
                f"the loop broken at the robust term u")
    console.say(f"  designed for the state {1000 * profile.sensor.latency:g} ms late (sensor.latency) and the "
                f"command hold's {500 / args.rate:g} ms; a delay margin is the delay the loop takes beyond them")
    for axis, controller in (("horizontal", horizontal), ("vertical", vertical)):
        loop = loop_at_input(controller)
        result = margins(loop)
        poles = _poles(np.linalg.eigvals(controller.closed_loop()[0]))
        report["axes"][axis] = {"gamma": controller.gamma, "gamma_opt": controller.gamma_opt, "poles": poles,
                                "margins": result.as_dict()}
        png = out_dir / f"{profile.name}_{axis}_loop.png"
        outputs.add(png, loop_plots_png(loop, result, f"{profile.name}, {axis} axis, {args.rate:g} Hz: gamma "
                                                      f"{controller.gamma:.3g} (optimum {controller.gamma_opt:.3g})"))
        report["files"][axis] = str(png)
        crossings = "; ".join(f"{pm:.1f} deg at {w:.2f} rad/s (delay margin {1000 * dm:.0f} ms)"
                              for w, pm, dm in result.gain_crossovers) or "none"
        gains = "; ".join(f"{g:+.1f} dB at {w:.2f} rad/s" for w, g in result.phase_crossovers) or "none"
        console.say(f"  {axis}: gamma {controller.gamma:.3g} (optimum {controller.gamma_opt:.3g}); "
                    f"closed loop {'stable' if result.stable else 'UNSTABLE'}, least damping ratio "
                    f"{poles['least_damping_ratio']:.2f}, slowest pole {poles['slowest'][0]:.3g} rad/s")
        console.say(f"    phase margin {crossings}")
        console.say(f"    gain margins {gains}")
        console.say(f"    disk margin alpha {result.disk_alpha:.3f}: gain {result.disk_gain_db[0]:.1f}/"
                    f"+{result.disk_gain_db[1]:.1f} dB, phase ±{result.disk_phase_deg:.1f} deg "
                    f"(at {result.disk_frequency:.2f} rad/s)")
    outputs.commit()
    for path in report["files"].values():
        console.say(f"  wrote {path}")
    console.result(report)
    return 0
