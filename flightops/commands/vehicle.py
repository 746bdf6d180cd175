"""``flightops vehicle show|check PROFILE``: a vehicle profile as the YAML file you edit, and its check.

``show`` prints a shipped profile (or a file) as a profile file, the start of your own vehicle's;
``check`` validates a file (every field: :mod:`flightops.vehicle.profile_files`) and prints what
the figures imply: hover thrust and its command, thrust-to-weight ratio, yaw torque authority, the
inner loop's kind and bandwidth.
"""

from __future__ import annotations

import argparse

from flightops.console import Console


def register(subparsers, common: argparse.ArgumentParser) -> None:
    parser = subparsers.add_parser(
        "vehicle", parents=[common], help="a vehicle profile as a YAML file (show), validated with its figures (check)",
        description="show: print a vehicle profile (paper, crazyflie21, px4_x500, or a .yaml file) as the YAML "
                    "profile file a mission spec (vehicle.profile) or --vehicle takes; check: validate a profile "
                    "file and print the figures it implies.")
    parser.add_argument("action", choices=("show", "check"))
    parser.add_argument("profile", metavar="PROFILE", help="a vehicle profile name or a profile file (.yaml)")
    parser.set_defaults(func=run)


def figures(profile) -> dict:
    """What a profile's figures imply, for a person checking a file they wrote."""
    import math

    from flightops.control.inner_model import hold_delay, horizontal_model

    hover = profile.weight
    yaw_authority = 2.0 * profile.rotors.torque_ratio * (profile.rotors.thrust_max - profile.rotors.thrust_min)
    inner = horizontal_model(profile, hold_delay(100.0, profile.sensor.latency))
    return {"name": profile.name, "mass_kg": profile.mass, "hover_thrust_n": hover,
            "hover_command": float(profile.thrust_map.to_command(hover)), "thrust_to_weight": profile.thrust_max / hover,
            "yaw_torque_authority_nm": yaw_authority, "inner_loop": profile.inner.kind,
            "inner_bandwidth_rad_s": float(inner.bandwidth()), "latency_s": profile.sensor.latency,
            "body_radius_m": profile.body_radius, "tip_angle_deg": math.degrees(profile.tip_angle)}


def run(args: argparse.Namespace, console: Console) -> int:
    from flightops.vehicle.profile_files import profile_text
    from flightops.vehicle.profiles import get_profile

    profile = get_profile(args.profile, "PROFILE")
    if args.action == "show":
        if args.json:
            from flightops.vehicle.profile_files import profile_to_dict

            console.result(profile_to_dict(profile))
        else:
            print(profile_text(profile, f"flightops vehicle profile {profile.name}: edit it and give it to "
                                        "vehicle.profile in a mission spec or to --vehicle"), end="")
        return 0
    f = figures(profile)
    console.say(f"{args.profile}: a valid vehicle profile ({f['name']})")
    console.say(f"  hover {f['hover_thrust_n']:.3g} N (command {f['hover_command']:.4g}), thrust/weight "
                f"{f['thrust_to_weight']:.2f}, yaw torque authority {f['yaw_torque_authority_nm']:.3g} N·m")
    console.say(f"  inner loop {f['inner_loop']}, bandwidth {f['inner_bandwidth_rad_s']:.1f} rad/s; position "
                f"source latency {1000 * f['latency_s']:.0f} ms; body radius {f['body_radius_m']:.3f} m")
    console.result(f)
    return 0
