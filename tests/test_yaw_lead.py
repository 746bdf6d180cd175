"""The yaw lead (control/command.py): the commanded yaw never leads the measured heading by more than 30°.

Without it, a vehicle whose yaw torque exceeds the rotors' yaw authority sees its yaw error sweep
through ±180°, its yaw demand reverse every half turn, and its roll and pitch upset. Two Table I
vehicles on paper_sil are such vehicles (base seed 2024, indices 11 and 19).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from flightops.control.command import YAW_LEAD, bounded_yaw
from flightops.planning.planner import plan
from flightops.sim import closed_loop
from flightops.sim.closed_loop import fly
from flightops.sim.randomness import vehicle_rng
from flightops.sim.uncertainty import UncertaintyModel
from flightops.vehicle.dynamics import euler_from_quaternion
from flightops.vehicle.profiles import PROFILES
from flightops.world import load_mission

ROOT = Path(__file__).resolve().parents[1]
SPUN = [11, 19]  # vehicle indices (base seed 2024) whose Table I yaw torque exceeds the yaw authority at hover


def test_bounded_yaw_wraps_and_bounds():
    deg = np.radians
    setpoint = deg(np.array([0.0, 0.0, 0.0, 170.0, 179.0, 10.0]))
    measured = deg(np.array([10.0, 100.0, -100.0, -170.0, -60.0, 10.0]))
    expected = deg(np.array([0.0, 70.0, -70.0, 170.0, -90.0, 10.0]))  # -60 - 30: 179 is 121° the other way
    got = bounded_yaw(setpoint, measured)
    assert np.allclose(np.angle(np.exp(1j * (got - expected))), 0.0, atol=1e-12)
    # within the lead the setpoint passes untouched (bit for bit: nominal flights are unchanged)
    assert got[0] == setpoint[0] and got[3] == setpoint[3]


@pytest.fixture(scope="module")
def paper_sil():
    mission = load_mission(ROOT / "missions" / "paper_sil.yaml")
    return mission, plan(mission).setpoints


def spun_flights(mission, table):
    return fly(table, PROFILES["paper"], "nlhinf", rngs=[vehicle_rng(2024, i) for i in SPUN],
               uncertainty=UncertaintyModel.table1(), arrival_distance=mission.arrival_distance,
               dwell=mission.dwell_time, max_tilt=mission.vehicle.max_tilt)


def test_spun_vehicles_fly_the_mission_with_the_yaw_lead(paper_sil):
    mission, table = paper_sil
    result = spun_flights(mission, table)
    m = result.metrics
    assert not m.crashed.any()
    assert np.degrees(m.peak_tilt).max() < 30.0  # true tilt; commands stay within 15° (upset: 40-80°)
    assert np.median(m.ise[:, :2].sum(axis=1)) < 5.0  # m²s; the PID baseline's median on 50 seeds is 4.8
    # the mechanism: the heading turns away (the torque wins), but the command stays within the lead
    heading = np.stack([euler_from_quaternion(q)[:, 2] for q in result.quaternion])
    lead = np.abs(np.angle(np.exp(1j * (result.command_yaw - heading))))
    assert np.degrees(lead[:, 1:]).max() < np.degrees(YAW_LEAD) + 10.0  # + what the heading turns in one period
    assert np.degrees(np.abs(heading)).max(axis=1).min() > 90.0


def test_without_the_yaw_lead_the_same_vehicles_are_upset(paper_sil, monkeypatch):
    """The check the fix is measured against: no heading given, the setpoint's yaw is commanded as is (the
    loop of separate calls, whose heading can be taken away; the compiled one measures its own)."""
    mission, table = paper_sil
    monkeypatch.setattr(closed_loop, "CompiledLoop", closed_loop.StepwiseLoop)
    monkeypatch.setattr(closed_loop, "heading", lambda batch: None)
    m = spun_flights(mission, table).metrics
    assert np.degrees(m.peak_tilt).max() > 35.0
