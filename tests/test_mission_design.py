"""One NLH∞ design per mission: what ``fly`` flies is what the simulator and the studies simulate."""

from pathlib import Path

import numpy as np
import pytest

import flightops.sim.closed_loop as closed_loop
from flightops.control.mission_design import (
    DEFAULT_ARRIVAL_DISTANCE,
    MIN_POSITION_TOLERANCE,
    MissionDesignInputs,
    mission_design,
)
from flightops.fly.session import FlightRequest, prepare_flight
from flightops.setpoints import read_setpoints
from flightops.vehicle.profiles import get_profile
from flightops.world import load_mission

from crazyflie_flights import plan_lab_mission
from same_fields import assert_same_fields as _same

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def lab(tmp_path_factory):
    return plan_lab_mission(tmp_path_factory.mktemp("lab"))


def test_the_setpoint_file_carries_the_missions_design_inputs(lab):
    spec = load_mission(ROOT / "missions" / "crazyflie_lab.yaml")
    table = read_setpoints(lab.setpoints)
    assert table.meta.arrival_distance == spec.arrival_distance == 0.1
    assert MissionDesignInputs.of_table(table) == MissionDesignInputs.of_spec(spec)
    # d_arv / 3 = 0.033 m is below the floor a real loop's delay allows (mission_design's docstring)
    assert MissionDesignInputs.of_table(table).position_tolerance == MIN_POSITION_TOLERANCE == 0.1
    assert MissionDesignInputs(1.0, 0.6).position_tolerance == pytest.approx(0.2)


def test_flown_simulated_and_studied_designs_are_one(lab, monkeypatch):
    """The executor's controller, the simulator's and a study's: the same design, bit for bit."""
    spec = load_mission(ROOT / "missions" / "crazyflie_lab.yaml")
    profile = get_profile("crazyflie21")
    session = prepare_flight(FlightRequest(setpoints=str(lab.setpoints), link="sim", log_dir=None))
    flown = session.executor.controller.batch.design

    simulated = []

    def spy(*args):
        simulated.append(mission_design(*args))
        return simulated[-1]

    monkeypatch.setattr(closed_loop, "mission_design", spy)
    table = read_setpoints(lab.setpoints).truncated(0.5)
    closed_loop.fly(table, profile, arrival_distance=spec.arrival_distance, record=False)
    studied = mission_design(profile, 100.0, MissionDesignInputs.of_spec(spec))
    assert len(simulated) == 1
    _same(flown, simulated[0])
    _same(flown, studied)
    _same(flown.controllers(), simulated[0].controllers())
    assert flown.horizontal.position_max == MissionDesignInputs.of_spec(spec).position_tolerance


def test_a_file_without_the_lines_is_designed_as_before(lab):
    from dataclasses import replace

    table = read_setpoints(lab.setpoints)
    bare = replace(table, meta=replace(table.meta, arrival_distance=None, max_acceleration=None))
    inputs = MissionDesignInputs.of_table(bare)
    assert inputs.arrival_distance == DEFAULT_ARRIVAL_DISTANCE
    planned = float(np.max(np.linalg.norm(table.acceleration[:, :2], axis=1)))
    assert inputs.max_acceleration == pytest.approx(planned) and planned <= table.meta.max_acceleration
    assert MissionDesignInputs.of_table(bare, arrival_distance=0.2).arrival_distance == 0.2


def test_the_control_report_of_a_setpoint_file_is_the_flown_design(lab, tmp_path, capsys):
    import json

    from flightops.cli import main

    assert main(["control", "crazyflie21", "--setpoints", str(lab.setpoints), "--json", "-o", str(tmp_path)]) == 0
    report = json.loads(capsys.readouterr().out)
    session = prepare_flight(FlightRequest(setpoints=str(lab.setpoints), link="sim", log_dir=None))
    horizontal, _, vertical = session.executor.controller.batch.design.controllers()
    assert report["axes"]["horizontal"]["gamma"] == horizontal.gamma
    assert report["axes"]["vertical"]["gamma"] == vertical.gamma
    assert report["tolerance_m"] == 0.1 and report["max_acceleration"] == 1.0
