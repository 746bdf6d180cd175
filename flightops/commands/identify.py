"""``flightops identify LOG.mcap [LOG ...] -o FILE.yaml [--vehicle NAME_OR_FILE] [--plot PNG] [--seed N]``.

Fits a vehicle profile to flown flight logs (:mod:`flightops.identify`): the base profile (the one
the logs name, or ``--vehicle``) with its mass, translational drag, roll/pitch inertia and
latency replaced by the fitted figures, written as a YAML profile file that ``--vehicle`` and a
mission spec's ``vehicle.profile`` take. Prints each figure with its nominal value and 95 %
interval (``--json``: one object). Nothing is written unless everything succeeded: the profile is
read back through the profile-file validation first, and the profile and the plot are written
together (:class:`~flightops.atomic.AtomicOutputs`).
"""

from __future__ import annotations

import argparse
import re
from pathlib import Path

import numpy as np

from flightops.console import Console
from flightops.errors import InputError


def register(subparsers, common: argparse.ArgumentParser) -> None:
    parser = subparsers.add_parser(
        "identify", parents=[common], help="fit a vehicle profile (mass, drag, inner loop, latency) to flight logs",
        description="Fit the mass (thrust map trusted), translational drag, inner-loop attitude response (as an "
                    "effective roll/pitch inertia) and latency of a vehicle to flight logs flown by the ground outer "
                    "loop, each with a bootstrap 95 % interval, and write the base profile with those fields "
                    "replaced as a YAML profile file.")
    parser.add_argument("logs", nargs="+", metavar="LOG", help="flight logs (.mcap) of one vehicle, fitted together")
    parser.add_argument("-o", "--output", required=True, metavar="FILE.yaml", help="the profile file to write")
    parser.add_argument("--vehicle", default=None, metavar="NAME_OR_FILE",
                        help="the base profile (a shipped name or a profile file; default: the one the logs name)")
    parser.add_argument("--plot", default=None, metavar="PNG",
                        help="write the fit plot (measured against model acceleration and attitude) here")
    parser.add_argument("--seed", type=int, default=0, help="seed of the bootstrap intervals (default 0)")
    parser.set_defaults(func=run)


def base_profile(logs, vehicle: str | None):
    """``--vehicle``'s profile, or the one every log names (an InputError if they name none or differ)."""
    from flightops.vehicle.profiles import get_profile

    if vehicle:
        return get_profile(vehicle, "--vehicle")
    names = []
    for log in logs:
        file = log.vehicle.get("profile_file")  # a profile file that flew (fly records it), if it is still there
        name = file if file and Path(file).is_file() else log.vehicle.get("profile")
        if not name:
            raise InputError(log.path, "metadata vehicle.profile", "a log that names the vehicle profile it flew "
                             "(or give --vehicle)", None)
        names.append(str(name))
    if len(set(names)) > 1:
        raise InputError(", ".join(log.path for log in logs), "metadata vehicle.profile",
                         "flights of one vehicle profile (or give --vehicle)", sorted(set(names)))
    return get_profile(names[0], f"{logs[0].path}: metadata vehicle.profile (or give --vehicle)")


def profile_name(output: str, base_name: str) -> str:
    """The new profile's name: the output file's stem where it makes a valid name, else ``BASE_identified``."""
    stem = re.sub(r"[^A-Za-z0-9_.-]", "_", Path(output).stem)[:64]
    return stem or f"{base_name}_identified"


def format_table(identification) -> str:
    """parameter | nominal | identified | 95 % CI | unit, one line per figure."""

    def number(value) -> str:
        if value is None or not np.isfinite(value):
            return "-"
        return f"{round(float(value), 6) + 0.0:.4g}"  # +0.0: no "-0"

    lines = [f"{'parameter':18s} {'nominal':>10s} {'identified':>11s}   {'95 % CI':24s} unit"]
    for e in identification.estimates:
        ci = f"[{number(e.low)}, {number(e.high)}]" if np.isfinite(e.low) else "-"
        lines.append(f"{e.name:18s} {number(e.nominal):>10s} {number(e.value):>11s}   {ci:24s} {e.unit}"
                     + (f"   ({e.note})" if e.note else ""))
    return "\n".join(lines)


def _header(identification, profile) -> str:
    m, lat = identification["mass"], identification["latency"]
    return "\n".join([
        f"flightops identify: profile {profile.name}, base {identification.base.name}, fitted to "
        f"{len(identification.logs)} flight log(s), {identification.flight_s:.0f} s of flight:",
        *(f"  {path}" for path in identification.logs),
        f"mass {m.value:.4g} kg (95 % CI {m.low:.4g}-{m.high:.4g}, thrust map trusted), drag "
        + ", ".join(f"{v:.3g}" for v in profile.drag_translational)
        + f" N/(m/s), roll/pitch inertia x{identification.attitude.inertia_scale:.3f}, "
        f"latency {lat.value * 1e3:.1f} ms (95 % CI {lat.low * 1e3:.1f}-{lat.high * 1e3:.1f})",
        "flightops identify --help and docs/identify.md say what each figure is.",
    ])


def run(args: argparse.Namespace, console: Console) -> int:
    import yaml

    from flightops.atomic import AtomicOutputs
    from flightops.flightlog import read_log
    from flightops.identify import identified_profile, identify
    from flightops.identify.fit_plot import fit_plot_png
    from flightops.vehicle.profile_files import parse_profile, profile_text

    output = Path(args.output)
    if output.suffix.lower() not in (".yaml", ".yml"):
        raise InputError("-o", "", "a profile file name ending in .yaml (what --vehicle recognises as a file)",
                         args.output)
    if args.plot is not None and Path(args.plot).suffix.lower() != ".png":
        raise InputError("--plot", "", "a file name ending in .png", args.plot)
    logs = [read_log(path, channels=("state", "command", "setpoint")) for path in args.logs]
    base = base_profile(logs, args.vehicle)
    identification = identify(logs, base, seed=args.seed)
    profile = identified_profile(identification, name=profile_name(args.output, base.name))
    png = fit_plot_png(identification) if args.plot is not None else None
    # The profile is read back through the file format's own validation before anything is written,
    # and both files are written together (AtomicOutputs): a failure leaves nothing behind.
    text = profile_text(profile, _header(identification, profile))
    try:
        parse_profile(yaml.safe_load(text), str(output))
    except InputError as exc:  # an identified profile the file format refuses (it cannot lift itself)
        raise InputError(str(output), exc.field, exc.expected, exc.got) from None
    outputs = AtomicOutputs()
    outputs.add(output, text)
    if png is not None:
        outputs.add(args.plot, png)
    outputs.commit()
    console.say(format_table(identification))
    console.say(f"fitted over {identification.flight_s:.0f} s of flight in {len(identification.segments)} stretch(es); "
                f"residuals {identification.translation.rms:.3f} m/s^2 (acceleration), "
                f"{np.degrees(identification.attitude.rms):.2f} deg (attitude)")
    console.say(f"profile: {output}" + (f"  plot: {args.plot}" if args.plot else ""))
    console.result({**identification.as_dict(), "profile": str(output), "profile_name": profile.name,
                    "plot": args.plot})
    return 0
