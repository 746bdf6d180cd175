"""The mission spec loader: the shipped missions load; each kind of bad input gets one message."""

from pathlib import Path

import pytest
import yaml
from hypothesis import given, settings, strategies as st

from flightops.errors import InputError
from flightops.world import load_mission, parse_mission

MISSIONS = Path(__file__).resolve().parent.parent / "missions"


def _doc(name="paper_sil"):
    return yaml.safe_load((MISSIONS / f"{name}.yaml").read_text())


@pytest.mark.parametrize("path", [MISSIONS / "paper_sil.yaml", MISSIONS / "crazyflie_lab.yaml", "default"])
def test_shipped_missions_load(path):
    spec = load_mission(path)
    assert spec.workspace.contains(spec.start)
    assert all(len(o.points) >= 5 for o in spec.obstacles)
    assert spec.sensor_radius > 0


def test_paper_sil_matches_the_paper_scene():
    spec = load_mission(MISSIONS / "paper_sil.yaml")
    size = spec.workspace.upper - spec.workspace.lower
    assert size[0] == pytest.approx(10) and size[1] == pytest.approx(10)
    assert len(spec.obstacles) == 3
    lab = load_mission(MISSIONS / "crazyflie_lab.yaml")
    assert len(lab.obstacles) == 2
    assert (lab.workspace.upper - lab.workspace.lower)[:2] == pytest.approx([2, 2])


def _error(doc) -> InputError:
    with pytest.raises(InputError) as info:
        parse_mission(doc, "m.yaml")
    return info.value


def test_missing_field_names_it():
    doc = _doc()
    del doc["sensor"]["radius"]
    err = _error(doc)
    assert err.field == "sensor.radius" and "m.yaml" in str(err)


def test_mistyped_field():
    doc = _doc()
    doc["planner"]["nodes"] = "many"
    assert _error(doc).field == "planner.nodes"


def test_unknown_field_is_a_typo():
    doc = _doc()
    doc["planner"]["nodse"] = 10
    assert _error(doc).field == "planner.nodse"


def test_fewer_than_five_boundary_points():
    doc = _doc()
    doc["obstacles"][0]["points"] = doc["obstacles"][0]["points"][:4]
    err = _error(doc)
    assert err.field == "obstacles[0].points" and "at least 5" in err.expected


def test_obstacle_outside_workspace():
    doc = _doc()
    doc["obstacles"][1]["points"] = [[x + 20, y] for x, y in doc["obstacles"][1]["points"]]
    assert _error(doc).field == "obstacles[1].points"


def test_zero_sensor_radius():
    doc = _doc()
    doc["sensor"]["radius"] = 0
    assert _error(doc).field == "sensor.radius"


def test_start_outside_workspace():
    doc = _doc()
    doc["start"] = [0, 0, 50]
    assert _error(doc).field == "start"


def test_boolean_is_not_a_number():
    doc = _doc()
    doc["arrival"]["dwell"] = True
    assert _error(doc).field == "arrival.dwell"


def test_malformed_yaml_names_the_line(tmp_path):
    path = tmp_path / "bad.yaml"
    path.write_text("format: flightops-mission/1\nname: [unclosed\n")
    with pytest.raises(InputError) as info:
        load_mission(path)
    assert str(path) in str(info.value) and "line" in info.value.field


def test_missing_file(tmp_path):
    with pytest.raises(InputError, match="no such file"):
        load_mission(tmp_path / "nope.yaml")


def test_with_seed_changes_only_the_seed():
    spec = load_mission(MISSIONS / "paper_sil.yaml")
    other = spec.with_seed(99)
    assert other.planner.seed == 99 and other.document["planner"]["seed"] == 99
    assert spec.planner.seed == 7 and spec.document["planner"]["seed"] == 7


_scalars = st.one_of(st.none(), st.booleans(), st.integers(-10**6, 10**6), st.floats(allow_nan=True),
                     st.text(max_size=8))
_values = st.recursive(_scalars, lambda inner: st.one_of(st.lists(inner, max_size=6),
                                                          st.dictionaries(st.text(max_size=8), inner, max_size=4)),
                       max_leaves=20)


@settings(max_examples=300, deadline=None, derandomize=True)
@given(section=st.sampled_from(["format", "name", "workspace", "start", "obstacles", "sensor", "arrival", "vehicle",
                                "planner", "trajectory", "setpoints", "home_geo"]),
       value=_values)
def test_fuzzed_sections_raise_only_input_error(section, value):
    """Any value in any section either loads or raises InputError, never anything else."""
    doc = _doc()
    doc[section] = value
    try:
        parse_mission(doc, "fuzz.yaml")
    except InputError as err:
        assert str(err).startswith("fuzz.yaml")


@settings(max_examples=200, deadline=None, derandomize=True)
@given(text=st.text(max_size=200))
def test_fuzzed_text_raises_only_input_error(tmp_path_factory, text):
    path = tmp_path_factory.mktemp("fuzz") / "m.yaml"
    path.write_text(text)
    try:
        load_mission(path)
    except InputError:
        pass


def test_vehicle_radius_defaults_to_the_profile_and_the_margin_to_five_centimetres():
    from flightops.vehicle.profiles import PROFILES

    spec = load_mission("default")
    assert spec.document["vehicle"]["radius"] == spec.vehicle.radius  # the default is echoed into plan files
    doc = _doc()
    doc["vehicle"].pop("radius", None)
    doc["planner"].pop("safety_margin", None)
    spec = parse_mission(doc, "m.yaml")
    assert spec.vehicle.radius == PROFILES["paper"].body_radius == pytest.approx(0.297)
    assert spec.planner.safety_margin == 0.05 and spec.planner.shortcut_path is True
    doc["vehicle"]["radius"] = 0.5
    doc["planner"]["safety_margin"] = 0.0
    doc["planner"]["shortcut_path"] = False
    spec = parse_mission(doc, "m.yaml")
    assert (spec.vehicle.radius, spec.planner.safety_margin, spec.planner.shortcut_path) == (0.5, 0.0, False)


@pytest.mark.parametrize("field, value", [("vehicle.radius", -0.1), ("vehicle.radius", "big"), ("vehicle.radius", 9.0),
                                          ("planner.safety_margin", -0.01), ("planner.safety_margin", True),
                                          ("planner.shortcut_path", "yes")])
def test_bad_radius_margin_or_shortcut_names_the_field(field, value):
    doc = _doc()
    section, key = field.split(".")
    doc[section][key] = value
    assert _error(doc).field == field


def test_hold_margin_defaults_and_is_checked():
    doc = _doc()
    assert parse_mission(doc, "m.yaml").hold_margin == 1.0
    doc["arrival"]["hold_margin"] = 0
    assert parse_mission(doc, "m.yaml").hold_margin == 0.0
    doc["arrival"]["hold_margin"] = -1
    assert _error(doc).field == "arrival.hold_margin"
