"""Vehicle profiles as YAML files: the shipped three are files, a user's file is validated and flies."""

import math
from dataclasses import replace
from pathlib import Path

import pytest
import yaml

from flightops.cli import main
from flightops.errors import InputError
from flightops.vehicle.profile_files import (
    load_profile,
    parse_profile,
    profile_text,
    profile_to_dict,
    shipped_profile_path,
    write_profile,
)
from flightops.vehicle.profiles import PROFILES, get_profile
from flightops.world import load_mission

from same_fields import assert_same_fields as _same

ROOT = Path(__file__).resolve().parent.parent


@pytest.mark.parametrize("name", sorted(PROFILES))
def test_each_shipped_file_is_exactly_the_derived_profile(name):
    """The files are written from the derivations (tools/write_vehicle_profiles.py): run it after changing one."""
    _same(load_profile(shipped_profile_path(name)), PROFILES[name])
    assert get_profile(str(shipped_profile_path(name))).name == name


def test_a_changed_profile_round_trips_through_its_file(tmp_path):
    base = PROFILES["px4_x500"]
    mine = replace(base, name="my_x500", mass=2.4, inertia=base.inertia * 1.1,
                   rotors=replace(base.rotors, time_constant_up=0.02), sensor=replace(base.sensor, latency=0.012),
                   tip_angle=math.radians(45.0))
    path = write_profile(mine, tmp_path / "mine.yaml", "my own\nvehicle")
    assert path.read_text().startswith("# my own\n# vehicle\nformat: flightops-vehicle/1\n")
    loaded = load_profile(path)
    assert loaded.mass == 2.4 and loaded.sensor.latency == 0.012 and loaded.rotors.time_constant_up == 0.02
    assert loaded.tip_angle == pytest.approx(math.radians(45.0), abs=1e-15)
    _same(replace(loaded, tip_angle=mine.tip_angle), mine)


def _error(document) -> str:
    with pytest.raises(InputError) as info:
        parse_profile(document, "v.yaml")
    return str(info.value)


def _doc(**changes):
    doc = profile_to_dict(PROFILES["paper"])
    for dotted, value in changes.items():
        *parents, key = dotted.split("__")
        target = doc
        for p in parents:
            target = target[p]
        if value is KeyError:
            del target[key]
        else:
            target[key] = value
    return doc


@pytest.mark.parametrize("changes, field, expectation", [
    ({"masss": 1.0}, "masss", "a known field"),
    ({"mass": KeyError}, "mass", "this field to be present"),
    ({"mass": -1.0}, "mass", "a mass > 0"),
    ({"mass": "heavy"}, "mass", "a mass > 0"),
    ({"inertia": KeyError}, "inertia", "this field to be present"),
    ({"inertia": [[1e-3, 1e-4, 0], [0, 1e-3, 0], [0, 0, 2e-3]]}, "inertia", "symmetric positive-definite"),
    ({"inertia": [[1e-3, 0, 0], [0, -1e-3, 0], [0, 0, 2e-3]]}, "inertia", "symmetric positive-definite"),
    ({"drag_translational": [0.1, 0.1]}, "drag_translational", "a list of 3 numbers"),
    ({"drag_rotational": [0.1, -0.1, 0.1]}, "drag_rotational", "numbers >= 0"),
    ({"rotors__arm_length": 0.0}, "rotors.arm_length", "a length > 0"),
    ({"rotors__speed_max": 50.0}, "rotors.speed_max", "above speed_min"),
    ({"rotors__speed_max": 500.0}, "rotors.speed_max", "rotors that lift the vehicle"),
    ({"rotors__speed_min": 1000.0, "rotors__speed_max": 1100.0}, "rotors.speed_min", "below the weight"),
    ({"inner__kind": "betaflight"}, "inner.kind", "one of crazyflie, px4"),
    ({"thrust_map__hover_command": 0.0}, "thrust_map.hover_command", "hover thrust"),
    ({"thrust_map__kind": "crazyflie_pwm"}, "thrust_map.pwm_a", "crazyflie_pwm thrust map needs it"),
    ({"battery__cell_ocv": [3.7] * 11}, "battery.cell_ocv", "increasing"),
    ({"battery__cells": 0}, "battery.cells", "an integer >= 1"),
    ({"sensor__latency": 2.0}, "sensor.latency", "between 0 and 0.5 s"),
    ({"sensor__source_latency": 0.02}, "sensor.source_latency", "the part of the latency (0 s) before"),
    ({"tip_angle_deg": 120.0}, "tip_angle_deg", "<= 90 deg"),
    ({"format": "rotorpy"}, "format", "flightops-vehicle/1"),
    ({"name": "my vehicle!"}, "name", "a name of letters"),
])
def test_each_bad_field_gets_one_message_naming_file_and_field(changes, field, expectation):
    message = _error(_doc(**changes))
    assert message.startswith(f"v.yaml: {field}: expected") and expectation in message, message


def test_a_file_that_is_not_yaml_or_not_there_is_named(tmp_path):
    broken = tmp_path / "broken.yaml"
    broken.write_text("mass: [1, 2\n")
    with pytest.raises(InputError, match="broken.yaml: line"):
        load_profile(broken)
    with pytest.raises(InputError, match="missing.yaml.*no such file"):
        get_profile(str(tmp_path / "missing.yaml"))
    with pytest.raises(InputError, match="a vehicle profile .*or a profile file"):
        get_profile("crazyflie3")


def test_a_mission_spec_names_its_own_vehicle_file_relative_to_itself(tmp_path):
    heavy = replace(PROFILES["crazyflie21"], name="cf_heavy", mass=0.034, body_radius=0.09)
    (tmp_path / "vehicles").mkdir()
    write_profile(heavy, tmp_path / "vehicles" / "cf_heavy.yaml")
    doc = yaml.safe_load((ROOT / "missions" / "crazyflie_lab.yaml").read_text())
    doc["vehicle"]["profile"] = "vehicles/cf_heavy.yaml"
    doc["vehicle"].pop("radius", None)
    spec_path = tmp_path / "lab.yaml"
    spec_path.write_text(yaml.safe_dump(doc))
    spec = load_mission(spec_path)
    assert spec.vehicle.profile == str((tmp_path / "vehicles" / "cf_heavy.yaml").resolve())
    assert spec.vehicle.radius == 0.09  # the file's body radius is the default clearance
    assert get_profile(spec.vehicle.profile).mass == 0.034
    doc["vehicle"]["profile"] = "vehicles/nothing.yaml"
    spec_path.write_text(yaml.safe_dump(doc))
    with pytest.raises(InputError, match=r"lab.yaml: vehicle.profile: expected a vehicle profile file that exists"):
        load_mission(spec_path)
    (tmp_path / "vehicles" / "bad.yaml").write_text(profile_text(heavy).replace("mass: 0.034", "mass: -2"))
    doc["vehicle"]["profile"] = "vehicles/bad.yaml"
    spec_path.write_text(yaml.safe_dump(doc))
    with pytest.raises(InputError, match=r"bad.yaml: mass: expected a mass > 0"):
        load_mission(spec_path)


def test_the_commands_take_a_profile_file(tmp_path, capsys):
    assert main(["vehicle", "show", "paper"]) == 0
    text = capsys.readouterr().out
    (tmp_path / "p.yaml").write_text(text)
    _same(load_profile(tmp_path / "p.yaml"), PROFILES["paper"])
    assert main(["vehicle", "check", str(tmp_path / "p.yaml"), "--json"]) == 0
    import json

    checked = json.loads(capsys.readouterr().out)
    assert checked["thrust_to_weight"] == pytest.approx(2.5) and checked["hover_command"] == pytest.approx(0.4)
    # a stiffer inner loop in the file moves the synthesis: the file is what is designed for
    stiff = replace(PROFILES["paper"], name="paper_stiff",
                    inner=replace(PROFILES["paper"].inner, attitude_p=PROFILES["paper"].inner.attitude_p * 2))
    write_profile(stiff, tmp_path / "stiff.yaml")
    reports = []
    for path in (tmp_path / "p.yaml", tmp_path / "stiff.yaml"):
        assert main(["control", str(path), "--json", "-o", str(tmp_path / "plots")]) == 0
        reports.append(json.loads(capsys.readouterr().out))
    assert reports[0]["profile"] == "paper" and reports[1]["profile"] == "paper_stiff"
    assert reports[0]["axes"]["horizontal"]["gamma"] != reports[1]["axes"]["horizontal"]["gamma"]
    assert main(["vehicle", "check", str(tmp_path / "nothing.yaml")]) == 2


def test_a_flight_with_a_profile_file_flies_it_and_logs_where_it_came_from(tmp_path):
    """fly --vehicle FILE on the simulator: the vehicle flown is the file's, and the log names the file,
    which flightops identify then takes as its base profile."""
    from flightops.commands.identify import base_profile
    from flightops.flightlog import read_log
    from flightops.fly.session import FlightRequest, prepare_flight, run_flight

    from crazyflie_flights import plan_lab_mission

    mine = replace(PROFILES["crazyflie21"], name="cf_heavy", mass=0.032)
    path = write_profile(mine, tmp_path / "heavy.yaml")
    lab = plan_lab_mission(tmp_path / "lab")
    session = prepare_flight(FlightRequest(setpoints=str(lab.setpoints), link="sim", vehicle=str(path),
                                           log_dir=str(tmp_path / "logs"), duration=1.0))
    assert session.executor.controller.batch.profile.mass == 0.032  # the file's vehicle is what is flown
    report = run_flight(session)
    assert report.outcome.name == "COMPLETED", report.outcome
    log = read_log(report.log_path)
    assert log.vehicle["profile"] == "cf_heavy" and log.vehicle["profile_file"] == str(path.resolve())
    assert base_profile([log], None).mass == 0.032
