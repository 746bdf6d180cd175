"""The simulated PX4's attitude loop against real PX4's, on a recorded flight (tests/data).

Real PX4 SITL (PX4 main, 2026-08) on our physics flew paper_sil under our outer loop; the file holds
40 s of the attitude and thrust commands it received and the attitude it flew (tests/data/README.md).
Replayed open loop into the imitation's inner loop (the x500 profile on the physics core, behind
PX4's attitude reference model), the imitation must fly the same attitude. Before the imitation had
PX4's current gains (MC_ROLL_P 4.0, not 6.5), its allocator's torque scale and the reference model,
the same replay was 1.35 deg RMS away (a resonant loop at 8 rad/s where PX4's is critically damped);
now 0.08 deg, and 0.30 deg without the reference model.
"""

from __future__ import annotations

import gzip
from pathlib import Path

import numpy as np
import pytest

from flightops.sim.px4.attitude_reference import AttitudeReference
from flightops.sim.quadrotor import build_quadrotor
from flightops.vehicle.dynamics import euler_from_quaternion
from flightops.vehicle.profiles import GRAVITY, get_profile

DATA = Path(__file__).parent / "data" / "px4_attitude_response.csv.gz"
TICK = 0.004  # the simulated PX4's tick (250 Hz), as real PX4's attitude loop in lockstep


def _recording() -> dict[str, np.ndarray]:
    with gzip.open(DATA, "rt") as f:
        names = f.readline().strip().split(",")
        table = np.loadtxt(f, delimiter=",")
    return {name: table[:, k] for k, name in enumerate(names)}


def _replay(data, reference: bool) -> np.ndarray:
    """The imitation's roll and pitch (rad) at the recording's times, flown on its commands."""
    profile = get_profile("px4_x500")
    model = build_quadrotor(profile, 1, 500.0, "none", heading=float(data["yaw"][0]))
    weight = profile.mass * GRAVITY
    for k in range(500):  # off the ground and at rest in the air first: 1 s up, 1 s braking
        model.command_attitude(0.0, 0.0, weight * (1.5 if k < 250 else 0.5), yaw=float(data["yaw"][0]))
        model.advance(TICK)
    filtered = AttitudeReference() if reference else None
    t, flown, k = data["t"], [], 0
    for i in range(int(t[-1] / TICK)):
        now = i * TICK
        while k + 1 < len(t) and t[k + 1] <= now:
            k += 1
        roll, pitch, yaw = float(data["roll_cmd"][k]), float(data["pitch_cmd"][k]), float(data["yaw_cmd"][k])
        if filtered is not None:
            roll, pitch, yaw = filtered.update(roll, pitch, yaw, TICK)
        model.command_attitude(roll, pitch, float(data["thrust_cmd_n"][k]), yaw=yaw)
        model.advance(TICK)
        flown.append((now + TICK, *euler_from_quaternion(np.asarray(model.state.quaternion).reshape(1, 4))[0, :2]))
    flown = np.array(flown)
    return np.column_stack([np.interp(t, flown[:, 0], flown[:, j]) for j in (1, 2)])


@pytest.fixture(scope="module")
def recording():
    return _recording()


def _rms_deg(recording, flown) -> float:
    real = np.column_stack([recording["roll"], recording["pitch"]])
    settled = recording["t"] > 1.0
    return float(np.degrees(np.sqrt(np.mean((flown[settled] - real[settled]) ** 2))))


def test_the_imitation_flies_real_px4s_attitude_on_its_commands(recording):
    commanded = np.degrees(np.sqrt(np.mean(recording["roll_cmd"] ** 2 + recording["pitch_cmd"] ** 2) / 2))
    assert commanded > 2.0  # the recording exercises the loop (3.5 deg RMS per axis)
    assert _rms_deg(recording, _replay(recording, reference=True)) < 0.15


def test_without_px4s_reference_model_the_replay_departs(recording):
    """The check can fail: the same inner loop without the 50 rad/s reference model leads real PX4."""
    assert _rms_deg(recording, _replay(recording, reference=False)) > 0.2
