"""A fleet plan (issue 13, first slice): allocation, deconfliction and its check, outputs, spec fields."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from flightops.errors import InputError, PlanningError
from flightops.planning import deconfliction as dc
from flightops.planning.fleet import plan_fleet
from flightops.planning.sorties import budget
from flightops.setpoints import read_setpoints
from flightops.world import load_mission, parse_mission

ROOT = Path(__file__).resolve().parent.parent
MISSIONS = ROOT / "missions"


def _document(mission, vehicles, fleet=None, **vehicle):
    document = load_mission(MISSIONS / f"{mission}.yaml").document
    document["vehicles"] = vehicles
    if fleet is not None:
        document["fleet"] = fleet
    document["vehicle"].update(vehicle)
    return document


def _fleet(mission, vehicles, fleet=None, **vehicle):
    return plan_fleet(parse_mission(_document(mission, vehicles, fleet, **vehicle), f"{mission}.yaml"))


@pytest.fixture(scope="module")
def lab3():
    return _fleet("crazyflie_lab", 3)


@pytest.fixture(scope="module")
def sil2():
    return _fleet("paper_sil", 2)


@pytest.fixture(scope="module")
def lab_batteries():
    return _fleet("crazyflie_lab", 2, endurance=25.0, swap_time=20.0)


@pytest.mark.parametrize("name", ["lab3", "sil2", "lab_batteries"])
def test_the_fleet_ends_sooner_than_one_vehicle_and_shares_every_target_once(name, request):
    fp = request.getfixturevalue(name)
    spec = fp.base.spec
    s = fp.summary
    assert s["makespan_s"] < 0.75 * s["one_vehicle"]["makespan_s"]
    visited = np.concatenate([vp.targets for vp in fp.vehicles])
    assert sorted(visited.tolist()) == list(range(len(fp.base.targets)))
    for vp in fp.vehicles:
        held = set()
        for table in vp.setpoints:  # each flight takes off from its home and lands there
            assert np.allclose(table.position[0], vp.home) and np.allclose(table.position[-1], vp.home)
            assert table.meta.extra["fleet_vehicle"] == f"{vp.index}/{len(fp.vehicles)}"
            held |= set(table.target[table.target >= 0].tolist())
            if spec.vehicle.endurance is not None:
                assert table.duration <= budget(spec.vehicle.endurance, spec.vehicle.reserve) + 0.01
        assert held == set(vp.targets.tolist())
    assert s["makespan_s"] == pytest.approx(max(vp.offset + vp.span for vp in fp.vehicles))
    assert s["total_distance_m"] == pytest.approx(sum(vp.distance for vp in fp.vehicles))


def test_a_vehicle_out_of_battery_flies_sorties(lab_batteries):
    fp = lab_batteries
    assert fp.summary["one_vehicle"]["sorties"] >= 2  # the one vehicle needs several batteries
    assert all(len(vp.trajectories) >= 1 for vp in fp.vehicles)


def _brute_force(times, tracks, separation, vertical):
    """Every pair, every sample, in plain Python: (smallest horizontal distance while vertically close, pair, time)."""
    best = (np.inf, None, None)
    for a in range(len(tracks)):
        for b in range(a + 1, len(tracks)):
            for k in range(len(times)):
                d = tracks[a][k] - tracks[b][k]
                if abs(d[2]) < vertical and np.hypot(d[0], d[1]) < best[0]:
                    best = (float(np.hypot(d[0], d[1])), (a, b), float(times[k]))
    return best


def test_the_check_finds_a_known_closest_approach_and_a_seeded_violation():
    times = np.linspace(0.0, 10.0, 1001)
    one = np.column_stack([times - 5.0, np.zeros_like(times), np.full_like(times, 1.0)])
    two = np.column_stack([5.0 - times, np.full_like(times, 0.4), np.full_like(times, 1.2)])
    above = np.tile([0.0, 0.0, 1.8], (len(times), 1))  # over both at t = 5, but 0.6 m and 0.8 m higher
    tracks = np.stack([one, two, above])
    approach = dc.closest_approach(times, tracks, 0.3, 0.5)
    assert approach.pair == (0, 1) and approach.time == pytest.approx(5.0)
    assert approach.horizontal == pytest.approx(0.4) and approach.vertical == pytest.approx(0.2)
    assert approach.ok(0.3) and approach.conflicts == 0
    assert approach.min_distance == pytest.approx(np.hypot(0.4, 0.2))
    horizontal, pair, time = _brute_force(times, tracks, 0.3, 0.5)
    assert approach.horizontal == pytest.approx(horizontal) and approach.pair == pair and approach.time == time
    tight = dc.closest_approach(times, tracks, 0.5, 0.5)  # the same fleet, a larger separation: a violation
    assert not tight.ok(0.5) and tight.conflicts > 0 and tight.pair == (0, 1)
    # with a 0.9 m vertical rule the vehicle above counts too: vehicle 1 passes right under it at t = 5
    under = dc.closest_approach(times, tracks, 0.3, 0.9)
    assert under.pair == (0, 2) and under.horizontal == pytest.approx(0.0, abs=1e-9) and under.time == pytest.approx(5.0)


@pytest.mark.parametrize("seed", range(3))
def test_the_check_agrees_with_brute_force_on_random_walks(seed):
    rng = np.random.default_rng(seed)
    times = np.arange(200) * 0.05
    tracks = np.cumsum(rng.normal(0.0, 0.1, (4, len(times), 3)), axis=1) + rng.uniform(-1, 1, (4, 1, 3))
    approach = dc.closest_approach(times, tracks, 0.4, 0.5)
    horizontal, pair, time = _brute_force(times, list(tracks), 0.4, 0.5)
    assert approach.horizontal == pytest.approx(horizontal) and approach.pair == pair and approach.time == time


def test_the_offsets_deconflict_a_fleet_that_would_otherwise_meet():
    homes = [[-0.8, -0.8], [0.8, -0.8], [-0.8, 0.8], [0.8, 0.8]]
    fp = _fleet("crazyflie_lab", 4, {"homes": homes})
    spec = fp.base.spec
    flights = [dc.Flight(home=np.array(h), sorties=tuple((t.t, t.position) for t in vp.setpoints), gap=vp.gap)
               for h, vp in zip(homes, fp.vehicles)]
    offsets = [vp.offset for vp in fp.vehicles]
    sep, vsep = spec.fleet.separation, spec.fleet.vertical_separation
    assert any(o > 0 for o in offsets)
    together = dc.check_fleet(flights, [0.0] * 4, sep, vsep, spec.setpoint_rate)
    assert not together.ok(sep)  # all at once they would meet
    checked = dc.check_fleet(flights, offsets, sep, vsep, spec.setpoint_rate)
    assert checked.ok(sep) and checked.conflicts == 0
    assert fp.summary["closest_approach"]["horizontal_m"] == pytest.approx(checked.horizontal)


def test_every_deconflicted_plan_passes_the_check(lab3, sil2, lab_batteries):
    for fp in (lab3, sil2, lab_batteries):
        spec = fp.base.spec
        flights = [dc.Flight(home=np.asarray(spec.fleet.homes[k]),
                             sorties=tuple((t.t, t.position) for t in vp.setpoints), gap=vp.gap)
                   for k, vp in enumerate(fp.vehicles)]
        checked = dc.check_fleet(flights, [vp.offset for vp in fp.vehicles], spec.fleet.separation,
                                 spec.fleet.vertical_separation, 200.0)  # twice the planned rate: between samples too
        assert checked.ok(spec.fleet.separation), checked.describe()


def test_a_fleet_that_cannot_be_deconflicted_names_the_pair_the_time_and_the_place():
    with pytest.raises(PlanningError) as caught:
        _fleet("crazyflie_lab", 2, {"homes": [[-0.8, -0.8], [-0.6, -0.8]]})
    text = str(caught.value)
    assert "crazyflie_lab.yaml" in text and "vehicles 1 and 2" in text and "t = " in text
    assert "m apart horizontally" in text and "at (" in text and "fleet.homes" in text


@pytest.mark.parametrize("change, field", [
    ({"vehicles": 0}, "vehicles"), ({"vehicles": 17}, "vehicles"), ({"vehicles": "two"}, "vehicles"),
    ({"vehicles": 2.5}, "vehicles"), ({"vehicles": 1, "fleet": {"separation": 1.0}}, "fleet"),
    ({"fleet": {"separation": 0}}, "fleet.separation"), ({"fleet": {"separation": "far"}}, "fleet.separation"),
    ({"fleet": {"vertical_separation": -0.1}}, "fleet.vertical_separation"),
    ({"fleet": {"homes": [[0, 0]]}}, "fleet.homes"), ({"fleet": {"homes": [[0, 0], [0, 5]]}}, "fleet.homes[1]"),
    ({"fleet": {"homes": [[0, 0], [0, "y"]]}}, "fleet.homes"), ({"fleet": {"spacing": 1}}, "fleet.spacing"),
])
def test_bad_fleet_fields_give_one_clear_message(change, field):
    document = _document("crazyflie_lab", 2)
    document.update(change)
    with pytest.raises(InputError) as caught:
        parse_mission(document, "fleet.yaml")
    text = str(caught.value)
    assert "fleet.yaml" in text and field in text


def test_a_spec_of_one_vehicle_is_what_it_was():
    plain = load_mission(MISSIONS / "paper_sil.yaml")
    document = load_mission(MISSIONS / "paper_sil.yaml").document
    document["vehicles"] = 1
    one = parse_mission(document, str(MISSIONS / "paper_sil.yaml"))
    assert one.vehicles == 1 and one.fleet is None and one.document == plain.document


def test_the_defaults(lab3):
    spec = lab3.base.spec
    assert spec.fleet.separation == pytest.approx(2 * 0.069 + 0.3) and spec.fleet.vertical_separation == 0.5
    homes = np.asarray(spec.fleet.homes)
    assert np.allclose(homes[0], spec.start[:2]) and np.allclose(homes[1] - homes[0], [2 * spec.fleet.separation, 0])


def test_plan_writes_one_file_per_vehicle_and_sortie_and_the_fleet_manifest_or_nothing(tmp_path):
    spec_path = tmp_path / "lab.yaml"
    spec_path.write_text(yaml.safe_dump(_document("crazyflie_lab", 2, endurance=25.0, swap_time=20.0)))
    out = tmp_path / "out"
    run = subprocess.run([sys.executable, "-m", "flightops", "plan", str(spec_path), "-o", str(out), "--json"],
                         capture_output=True, text=True, cwd=ROOT)
    assert run.returncode == 0, run.stderr
    summary = json.loads(run.stdout)["fleet"]
    manifest = json.loads((out / "crazyflie_lab.fleet.json").read_text())
    assert manifest["format"] == "flightops-fleet-manifest/1" and len(manifest["vehicles"]) == 2
    assert manifest["makespan_s"] == summary["makespan_s"] < summary["one_vehicle"]["makespan_s"]
    assert not (out / "crazyflie_lab.setpoints.csv").exists()  # no one-vehicle file to fly by mistake
    files = [s["setpoints"] for v in manifest["vehicles"] for s in v["sorties"]]
    assert sorted(p.name for p in out.glob("*.setpoints.csv")) == sorted(files)
    for file in files:
        table = read_setpoints(out / file)  # each one a valid setpoint file
        assert table.meta.extra["plan_hash"] == manifest["plan_hash"]
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump(_document("crazyflie_lab", 2, None) | {"fleet": {"homes": [[0, 0], [0.1, 0]]}}))
    failed = subprocess.run([sys.executable, "-m", "flightops", "plan", str(bad), "-o", str(tmp_path / "none")],
                            capture_output=True, text=True, cwd=ROOT)
    assert failed.returncode != 0 and "vehicles 1 and 2" in failed.stderr and "Traceback" not in failed.stderr
    assert not (tmp_path / "none").exists()
