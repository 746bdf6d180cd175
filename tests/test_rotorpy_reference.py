"""Our physics core against RotorPy's, on trajectories RotorPy computed once (``tests/data/rotorpy_reference.json.gz``).

RotorPy is an external model (its own rigid body, rotor and integrator code, scipy's RK45 at
rtol 1e-9); ``tools/rotorpy_reference_data.py`` flew it and kept the states, so this runs in CI
without RotorPy. Each case replays the same constant rotor-speed command through our RK4 at the same
2 ms step, from the same state, with the parts the two models have differently switched off on our
side too (drag; the rotors' spin-up reaction torque, which RotorPy lacks), and compares every kept
state over the 2 s.
"""

from __future__ import annotations

import dataclasses
import gzip
import json
from pathlib import Path

import numpy as np
import pytest

from flightops.vehicle import dynamics as dyn
from flightops.vehicle.profiles import PROFILES

DATA = Path(__file__).parent / "data" / "rotorpy_reference.json.gz"
#: position m, velocity m/s, quaternion, body rates rad/s, rotor speeds (relative to the command). Measured
#: 2026-12-22: at most 7e-11 m, 2e-10 m/s, 8e-12, 5e-10 rad/s, 2e-10 (the data keep 12 digits); a 0.1 %
#: heavier vehicle is 1.5-2 cm off after 2 s
TOLERANCE = {"position": 1e-7, "velocity": 1e-7, "quaternion": 1e-8, "rates": 1e-7, "rotors": 1e-8}


def _cases() -> dict:
    with gzip.open(DATA, "rt", encoding="utf-8") as f:
        return json.load(f)["cases"]


CASES = _cases()


def _our_states(case: dict) -> np.ndarray:
    """Our RK4 through the case's command, states at RotorPy's kept times (rows as its columns)."""
    profile = PROFILES[case["profile"]]
    zero = np.zeros((1, 3))
    params = dyn.BatchParameters.from_profile(profile, mass=[case["mass"]], inertia=[case["inertia"]],
                                              drag_translational=zero, drag_rotational=zero)
    params = dataclasses.replace(params, spin_reaction=np.zeros(4))
    x = dyn.hover_state(profile, case["start"], mass=[case["mass"]])
    command = np.array(case["rotor_speed_command"], dtype=float)[None, :]
    kept = np.array(case["states"])
    keep_every = int(round((kept[1, 0] - kept[0, 0]) / case["step"]))
    rows = []
    for k in range(int(round(kept[-1, 0] / case["step"])) + 1):
        if k % keep_every == 0:
            rows.append([k * case["step"], *x[0, :17]])
        x = dyn.rk4_step(x, command, params, zero, zero, case["step"])
    return np.array(rows)


@pytest.mark.parametrize("name", sorted(CASES))
def test_our_dynamics_follow_rotorpys(name):
    case = CASES[name]
    theirs = np.array(case["states"])
    ours = _our_states(case)
    assert ours.shape == theirs.shape and np.allclose(ours[:, 0], theirs[:, 0])
    q_ours, q_theirs = ours[:, 7:11], theirs[:, 7:11]
    sign = np.sign(np.sum(q_ours * q_theirs, axis=1))[:, None]  # q and -q are one attitude
    errors = {
        "position": np.abs(ours[:, 1:4] - theirs[:, 1:4]).max(),
        "velocity": np.abs(ours[:, 4:7] - theirs[:, 4:7]).max(),
        "quaternion": np.abs(q_ours - sign * q_theirs).max(),
        "rates": np.abs(ours[:, 11:14] - theirs[:, 11:14]).max(),
        "rotors": (np.abs(ours[:, 14:18] - theirs[:, 14:18]) / np.abs(case["rotor_speed_command"])).max(),
    }
    assert all(errors[k] <= TOLERANCE[k] for k in TOLERANCE), errors
    if name != "hover":  # the case moved the vehicle, so agreeing meant something
        assert np.abs(theirs[-1, 1:7] - theirs[0, 1:7]).max() > 0.05
