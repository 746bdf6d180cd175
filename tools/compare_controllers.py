"""NLH∞ against the PID baseline on a setpoint file over many seeds with Table I uncertainty; a markdown table.

    python tools/compare_controllers.py --setpoints FILE.setpoints.csv --mission SPEC.yaml [--seeds 50]
        [--seed 2024] [--rate 100] [--no-envelope-column] [--no-obstacles] [--json]

Plan the setpoint file first (``python -m flightops plan missions/paper_sil.yaml -o /tmp/p``).
Without --setpoints it flies a hand-made tour through the paper_sil scene. Each seed is one
vehicle with its own Table I parameters, disturbances, gusts, noise and true obstacles; every
controller flies the same vehicles (the same seeds give the same draws). Figures are medians with
the 10th-90th percentile range. Columns: NLH∞ (default design, 15° command envelope), PID
(PX4 defaults), and, unless --no-envelope-column, NLH∞ without the envelope (only the mission's
tilt limit), to show what the envelope costs. A nominal flight (no uncertainty, no noise) of
each controller gives the oscillation check (distance flown over the plan's length) and the
nominal peak commands.

Crashed seeds are explained with their numbers: the yaw torque drawn against the yaw authority
of the rotors at that vehicle's hover, and the tilt its disturbance and the plan need.
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from flightops.setpoints import read_setpoints  # noqa: E402
from flightops.control.mission_design import MissionDesignInputs, mission_design  # noqa: E402
from flightops.sim.closed_loop import fly  # noqa: E402
from flightops.sim.randomness import split_streams, vehicle_rng  # noqa: E402
from flightops.sim.trajectories import waypoint_tour  # noqa: E402
from flightops.sim.uncertainty import UncertaintyModel  # noqa: E402
from flightops.sim.vehicles import STREAMS, CrashReason  # noqa: E402
from flightops.vehicle.profiles import GRAVITY, PROFILES  # noqa: E402
from flightops.world import load_mission  # noqa: E402

TOUR = [[-4, -4, 1.0], [-4, 3.5, 1.5], [0.5, 4.2, 3.0], [4.2, 4.2, 3.0], [4.2, -4.0, 1.5], [-4, -4, 1.0]]


def band(values: np.ndarray, fmt: str) -> str:
    """Median [10th-90th percentile]."""
    v = np.asarray(values, dtype=float)
    p10, p50, p90 = np.percentile(v, [10, 50, 90])
    return f"{fmt.format(p50)} [{fmt.format(p10)}–{fmt.format(p90)}]"


def yaw_authority(profile, mass: float) -> float:
    """The largest yaw torque (N·m) the rotors give at hover of ``mass`` with no roll/pitch demand."""
    r = profile.rotors
    per_rotor = mass * GRAVITY / 4.0
    room = max(min(r.thrust_max - per_rotor, per_rotor - r.thrust_min), 0.0)
    return 4.0 * r.torque_ratio * room


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=50)
    parser.add_argument("--seed", type=int, default=2024, help="base seed")
    parser.add_argument("--vehicle", default=None, help="profile (default: the mission's)")
    parser.add_argument("--setpoints", default=None)
    parser.add_argument("--mission", default=str(ROOT / "missions" / "paper_sil.yaml"))
    parser.add_argument("--rate", type=float, default=100.0)
    parser.add_argument("--no-envelope-column", action="store_true")
    parser.add_argument("--no-obstacles", action="store_true", help="skip the collision checks")
    parser.add_argument("--json", action="store_true", help="print per-controller medians as one JSON object")
    args = parser.parse_args()
    mission = load_mission(args.mission)
    profile = PROFILES[args.vehicle or mission.vehicle.profile]
    if args.setpoints:
        table = read_setpoints(args.setpoints)
    else:
        table = waypoint_tour(TOUR, max_speed=mission.vehicle.max_speed * 0.75,
                              max_acceleration=mission.vehicle.max_acceleration * 0.75, hold=mission.dwell_time + 1.0,
                              vehicle=profile.name, mission=mission.name)
    plan_length = float(np.linalg.norm(np.diff(table.position, axis=0), axis=1).sum())
    design = mission_design(profile, args.rate, MissionDesignInputs.of_table(table, mission.arrival_distance))
    configs = {"NLH∞": ("nlhinf", design), "PID": ("pid", None)}
    if not args.no_envelope_column:
        configs["NLH∞, no 15° envelope"] = ("nlhinf", replace(design, command_tilt=None))
    common = dict(control_rate_hz=args.rate, arrival_distance=mission.arrival_distance, dwell=mission.dwell_time,
                  max_tilt=mission.vehicle.max_tilt, record=False)
    obstacles = None if args.no_obstacles else mission.obstacles
    runs, nominal, wall = {}, {}, {}
    for label, (controller, d) in configs.items():
        t0 = time.perf_counter()
        runs[label] = fly(table, profile, controller, n=args.seeds, seed=args.seed,
                          uncertainty=UncertaintyModel.table1(), obstacles=obstacles, design=d, **common)
        wall[label] = time.perf_counter() - t0
        nominal[label] = fly(table, profile, controller, n=1, seed=args.seed, uncertainty=None, design=d, **common)
    first = runs["NLH∞"]
    print(file=sys.stderr if args.json else sys.stdout, *[f"{args.seeds} seeds (base {args.seed}), {profile.name}, Table I uncertainty, {table.duration:.0f} s setpoints "
          f"({Path(args.setpoints).name if args.setpoints else 'hand-made tour'}, plan {plan_length:.1f} m), "
          f"outer loop {args.rate:g} Hz, physics 500 Hz, mission tilt limit {np.degrees(mission.vehicle.max_tilt):.0f}°; "
          f"NLH∞ gamma {first.gamma:.3g} (bisection optimum {first.gamma_opt:.3g}); median [10th–90th percentile]\n"])
    labels = list(configs)
    if args.json:
        import json

        out = {}
        for k, r in runs.items():
            x, nom = r.metrics, nominal[k].metrics
            out[k] = {"ise_xy_median": float(np.median(x.ise[:, :2].sum(1))),
                      "ise_xy_p90": float(np.percentile(x.ise[:, :2].sum(1), 90)),
                      "iadu_force_median": float(np.median(x.iadu_force.sum(1))),
                      "peak_command_deg_median": float(np.degrees(np.median(np.maximum(x.peak_roll_command,
                                                                                         x.peak_pitch_command)))),
                      "crashed": float(np.mean(x.crashed)), "collided": float(np.mean(x.collided)),
                      "nominal_ise_xy": float(nom.ise[0, :2].sum()),
                      "nominal_distance_over_plan": float(nom.distance[0] / plan_length)}
        print(json.dumps({"seeds": args.seeds, "profile": profile.name, "gamma": first.gamma,
                          "gamma_opt": first.gamma_opt, "controllers": out}))
        return
    print("| metric | " + " | ".join(labels) + " |")
    print("|---|" + "---|" * len(labels))
    m = {k: r.metrics for k, r in runs.items()}
    rows = [
        ("ISE x+y [m²s]", lambda x: x.ise[:, :2].sum(1), "{:.3f}"),
        ("ISE z [m²s]", lambda x: x.ise[:, 2], "{:.3f}"),
        ("IADU force [N]", lambda x: x.iadu_force.sum(1), "{:.0f}"),
        ("IADU roll+pitch [rad]", lambda x: x.iadu_roll + x.iadu_pitch, "{:.1f}"),
        ("RMS error [m]", lambda x: x.rms_error, "{:.3f}"),
        ("max error [m]", lambda x: x.max_error, "{:.3f}"),
        ("peak roll/pitch cmd [°]",
         lambda x: np.degrees(np.maximum(x.peak_roll_command, x.peak_pitch_command)), "{:.1f}"),
        ("peak true tilt [°]", lambda x: np.degrees(x.peak_tilt), "{:.1f}"),
        ("distance / plan", lambda x: x.distance / plan_length, "{:.3f}"),
    ]
    for label, get, fmt in rows:
        print(f"| {label} | " + " | ".join(band(get(m[k]), fmt) for k in labels) + " |")
    shares = [
        ("roll & pitch cmd within ±15° (share of seeds)",
         lambda x: np.mean(np.maximum(x.peak_roll_command, x.peak_pitch_command) <= np.radians(15) + 1e-9)),
        ("collided (share of seeds)", lambda x: np.mean(x.collided) if x.collisions_checked else float("nan")),
        ("crashed (share of seeds)", lambda x: np.mean(x.crashed)),
        ("targets reached (share)", lambda x: np.mean(x.targets_reached) if x.targets_reached.size else float("nan")),
    ]
    for label, get in shares:
        print(f"| {label} | " + " | ".join(f"{get(m[k]):.2f}" for k in labels) + " |")
    nm = {k: r.metrics for k, r in nominal.items()}
    print("| nominal: ISE x+y [m²s] | " + " | ".join(f"{nm[k].ise[0, :2].sum():.3f}" for k in labels) + " |")
    print("| nominal: distance / plan | " + " | ".join(f"{nm[k].distance[0] / plan_length:.3f}" for k in labels) + " |")
    print("| nominal: peak roll/pitch cmd [°] | " + " | ".join(
        f"{np.degrees(max(nm[k].peak_roll_command[0], nm[k].peak_pitch_command[0])):.1f}" for k in labels) + " |")
    print("| nominal: IADU force [N] | " + " | ".join(f"{nm[k].iadu_force[0].sum():.0f}" for k in labels) + " |")
    print("| wall time, all seeds [s] | " + " | ".join(f"{wall[k]:.1f}" for k in labels) + " |")
    # what each seed needs: the plan's largest horizontal acceleration plus its disturbance, as a tilt
    model = UncertaintyModel.table1()
    planned = float(np.max(np.linalg.norm(table.acceleration[:, :2], axis=1)))
    samples = [model.sample(profile, split_streams(vehicle_rng(args.seed, i), STREAMS)["parameters"])
               for i in range(args.seeds)]
    need = np.degrees(np.arctan([(planned + np.linalg.norm(s.force[:2]) / s.mass) / GRAVITY for s in samples]))
    yaw_need = np.array([abs(s.torque[2]) for s in samples])
    yaw_have = np.array([yaw_authority(profile, s.mass) for s in samples])
    print(f"\nTilt a seed needs at the plan's largest acceleration ({planned:.2f} m/s²) with its disturbance aligned: "
          f"{band(need, '{:.1f}')}°; {np.mean(need <= 15.0):.2f} of the seeds need at most 15°.")
    print(f"Seeds whose yaw torque exceeds the rotors' yaw authority at hover: {int(np.sum(yaw_need > yaw_have))} "
          f"of {args.seeds}.")
    for label in labels:
        x = m[label]
        for i in np.flatnonzero(x.crashed):
            print(f"- {label}, seed index {i}: {CrashReason(int(x.crash_reason[i])).name.lower()}; yaw torque "
                  f"{yaw_need[i]:.3f} N·m vs authority {yaw_have[i]:.3f} N·m; tilt needed {need[i]:.1f}°")


if __name__ == "__main__":
    main()
