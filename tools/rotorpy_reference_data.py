"""Write the RotorPy reference trajectories our physics core is checked against in CI (tests/data).

RotorPy (the bench extra) integrates its own multirotor model with scipy's RK45 at tight tolerance;
this tool flies it through a few cases with constant rotor-speed commands and keeps the states, so
that ``tests/test_rotorpy_reference.py`` compares our RK4 against an external model on every run,
without RotorPy installed. Both models are the same rigid body with the same rotors, so the parts
RotorPy has and ours has differently are switched off on both sides: drag (RotorPy's is quadratic
parasitic plus rotor H-force, ours the paper's linear K_xi, K_eta), the rotors' spin-up reaction
torque (RotorPy has none) and RotorPy's motor noise.

Cases (2 s each, 2 ms steps, the state kept every 10 ms):

- ``hover``, ``thrust_step`` (+5 % rotor speed), ``torque_step`` (a differential command: torque
  about all three axes through the inertia's products) on the ``crazyflie21`` profile;
- ``table1_vehicle``: the ``paper`` profile (Table I is its uncertainty) with one draw of mass
  and inertia (seed 11 of :func:`flightops.sim.randomness.vehicle_rngs`), a differential command.
  (Not ``px4_x500``: its rotors speed up faster than they slow down; RotorPy has one time constant.)

    python tools/rotorpy_reference_data.py -o tests/data/rotorpy_reference.json.gz
"""

from __future__ import annotations

import argparse
import gzip
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from flightops.vehicle import dynamics as dyn  # noqa: E402
from flightops.vehicle.profiles import PROFILES  # noqa: E402

STEP = 0.002
STEPS = 1000
KEEP_EVERY = 5
START_HEIGHT = 10.0
#: rotor-speed commands per case, as factors of the hover speed (rotors in ROTOR_AZIMUTHS order)
CASES = {
    "hover": ("crazyflie21", None, [1.0, 1.0, 1.0, 1.0]),
    "thrust_step": ("crazyflie21", None, [1.05, 1.05, 1.05, 1.05]),
    "torque_step": ("crazyflie21", None, [1.004, 0.998, 1.001, 0.997]),
    "table1_vehicle": ("paper", 11, [1.003, 0.999, 1.002, 0.998]),
}


def vehicle(profile_name: str, seed: int | None) -> tuple[float, np.ndarray]:
    """Mass (kg) and inertia (3, 3) of the case's vehicle: the profile's, or one Table I draw."""
    profile = PROFILES[profile_name]
    if seed is None:
        return float(profile.mass), np.array(profile.inertia, dtype=float)
    from flightops.sim.randomness import vehicle_rngs
    from flightops.sim.uncertainty import UncertaintyModel

    draw = UncertaintyModel.table1().sample(profile, vehicle_rngs(seed, 1)[0])
    return draw.mass, np.array(draw.inertia, dtype=float)


def rotorpy_parameters(profile, mass: float, inertia: np.ndarray) -> dict:
    """RotorPy's quadrotor parameters for our profile: same rotors, drag and noise off."""
    r = profile.rotors
    return {"mass": mass, "Ixx": inertia[0, 0], "Iyy": inertia[1, 1], "Izz": inertia[2, 2], "Ixy": inertia[0, 1],
            "Ixz": inertia[0, 2], "Iyz": inertia[1, 2], "num_rotors": 4,
            "rotor_pos": {f"r{i + 1}": r.positions[i] for i in range(4)},
            "rotor_directions": dyn.ROTOR_DIRECTIONS.astype(int), "rI": np.zeros(3), "c_Dx": 0.0, "c_Dy": 0.0,
            "c_Dz": 0.0, "k_eta": r.thrust_coefficient, "k_m": r.thrust_coefficient * r.torque_ratio, "k_d": 0.0,
            "k_z": 0.0, "k_h": 0.0, "k_flap": 0.0, "tau_m": r.time_constant_up, "rotor_speed_min": 0.0,
            "rotor_speed_max": 1e5, "motor_noise_std": 0.0}


def fly_rotorpy(profile_name: str, seed: int | None, factors) -> dict:
    """One case flown by RotorPy: its inputs and the states kept (t, x, v, q as w x y z, w, rotor speeds)."""
    from rotorpy.vehicles.multirotor import Multirotor

    profile = PROFILES[profile_name]
    if profile.rotors.time_constant_up != profile.rotors.time_constant_down:
        raise SystemExit(f"{profile_name}: RotorPy has one motor time constant, the profile two")
    mass, inertia = vehicle(profile_name, seed)
    hover = float(np.sqrt(mass * dyn.GRAVITY / 4.0 / profile.rotors.thrust_coefficient))
    command = hover * np.asarray(factors, dtype=float)
    quad = Multirotor(rotorpy_parameters(profile, mass, inertia), control_abstraction="cmd_motor_speeds", aero=False,
                      integrator_kwargs={"method": "RK45", "rtol": 1e-9, "atol": 1e-11})
    state = {"x": np.array([0.0, 0.0, START_HEIGHT]), "v": np.zeros(3), "q": np.array([0.0, 0.0, 0.0, 1.0]),
             "w": np.zeros(3), "wind": np.zeros(3), "rotor_speeds": np.full(4, hover)}
    rows = []
    for k in range(STEPS + 1):
        if k % KEEP_EVERY == 0:
            q = state["q"]
            rows.append([k * STEP, *state["x"], *state["v"], q[3], q[0], q[1], q[2], *state["w"], *state["rotor_speeds"]])
        if k < STEPS:
            state = quad.step(state, {"cmd_motor_speeds": command}, STEP)
    return {"profile": profile_name, "table1_seed": seed, "mass": mass, "inertia": inertia.tolist(),
            "rotor_speed_command": command.tolist(), "start": [0.0, 0.0, START_HEIGHT], "step": STEP,
            "columns": ["t", "x", "y", "z", "vx", "vy", "vz", "qw", "qx", "qy", "qz", "wx", "wy", "wz",
                        "rotor1", "rotor2", "rotor3", "rotor4"],
            "states": [[float(f"{v:.12g}") for v in row] for row in rows]}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("-o", "--output", required=True, help="a .json.gz file")
    args = parser.parse_args(argv)
    import rotorpy

    cases = {name: fly_rotorpy(*spec) for name, spec in CASES.items()}
    document = {"made_by": "tools/rotorpy_reference_data.py", "rotorpy": getattr(rotorpy, "__version__", "3.0.0"),
                "cases": cases}
    with gzip.open(args.output, "wt", encoding="utf-8") as out:
        json.dump(document, out)
    print(f"wrote {args.output}: {', '.join(cases)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
