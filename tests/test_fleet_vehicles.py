"""A fleet of vehicles of their own (issue 13): ``vehicles: [{home, profile, endurance, ...}]``.

Each vehicle its own profile, limits, endurance and swap time; the targets shared so that the makespan is
smallest; each pair's own separation; exports per vehicle and sortie; flown in the simulator with each
vehicle's own profile.
"""

import json
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import yaml

from flightops.errors import InputError
from flightops.planning import deconfliction as dc
from flightops.planning.fleet import plan_fleet
from flightops.planning.planner import clearance_check
from flightops.planning.trajectory import plan_trajectory
from flightops.setpoints import read_setpoints
from flightops.vehicle.profile_files import write_profile
from flightops.vehicle.profiles import PROFILES
from flightops.world import SEPARATION_MARGIN, load_mission, parse_mission

ROOT = Path(__file__).resolve().parent.parent
MISSIONS = ROOT / "missions"

#: paper_sil shared by a paper vehicle on a short battery, a faster PX4 x500 on a longer one, and a paper
#: vehicle with no battery limit (the spec's vehicle has none)
SIL_VEHICLES = [
    {"home": [-4, -4], "profile": "paper", "endurance": 50, "swap_time": 30},
    {"home": [-2.5, -4], "profile": "px4_x500", "max_speed": 3.0, "max_acceleration": 2.5, "endurance": 90,
     "swap_time": 60},
    {"home": [-4, -2.5], "profile": "paper"},
]


def _document(mission, vehicles, **sections):
    document = load_mission(MISSIONS / f"{mission}.yaml").document
    document["vehicles"] = vehicles
    for key, value in sections.items():
        document[key] = {**document.get(key, {}), **value}
    return document


def _spec(mission, vehicles, source=None, **sections):
    return parse_mission(_document(mission, vehicles, **sections), source or str(MISSIONS / f"{mission}.yaml"))


@pytest.fixture(scope="module")
def sil3():
    return plan_fleet(_spec("paper_sil", SIL_VEHICLES))


def _guards_profile(folder: Path) -> Path:
    """A Crazyflie 2.1 with propeller guards, as a profile file: heavier, a larger body."""
    return write_profile(replace(PROFILES["crazyflie21"], name="cf21_guards", mass=0.034, body_radius=0.09),
                         folder / "cf21_guards.yaml")


def _lab_mixed(folder: Path, **vehicle2) -> Path:
    """The lab mission for a stock Crazyflie and one with guards (a profile file), written into ``folder``."""
    _guards_profile(folder)
    document = yaml.safe_load((MISSIONS / "crazyflie_lab.yaml").read_text())
    document["vehicles"] = [{"home": [-0.8, -0.8], "profile": "crazyflie21"},
                            {"home": [0.8, -0.8], "profile": "cf21_guards.yaml", "max_speed": 0.6,
                             "max_acceleration": 0.8, **vehicle2}]
    path = folder / "lab_mixed.yaml"
    path.write_text(yaml.safe_dump(document))
    return path


def test_the_fleet_ends_sooner_than_its_first_vehicle_alone_and_shares_every_target_once(sil3):
    s = sil3.summary
    one = s["one_vehicle"]
    assert one["profile"] == "paper" and "vehicle 1's profile" in one["flown_by"]
    assert one["sorties"] >= 2  # vehicle 1 alone needs several batteries
    assert s["makespan_s"] < 0.5 * one["makespan_s"]
    assert s["profiles"] == ["paper", "px4_x500", "paper"]
    visited = np.concatenate([vp.targets for vp in sil3.vehicles])
    assert sorted(visited.tolist()) == list(range(len(sil3.base.targets)))
    assert s["makespan_s"] == pytest.approx(max(vp.offset + vp.span for vp in sil3.vehicles))
    # the shared roadmap keeps the largest body clear: it was planned for the x500's radius
    assert sil3.base.spec.vehicle.radius == pytest.approx(PROFILES["px4_x500"].body_radius)


def test_each_sortie_is_within_its_own_vehicles_battery_and_flies_its_own_limits(sil3):
    budgets = [vp.budget for vp in sil3.vehicles]
    assert budgets[:2] == pytest.approx([40.0, 72.0]) and budgets[2] is None  # endurance less the 20 % reserve
    for vp, entry in zip(sil3.vehicles, SIL_VEHICLES):
        speed_limit = entry.get("max_speed", 2.0)
        for table in vp.setpoints:
            assert table.meta.vehicle == entry["profile"] and table.meta.max_speed == speed_limit
            assert np.linalg.norm(table.velocity, axis=1).max() <= speed_limit * (1 + 1e-6)
            assert np.linalg.norm(table.acceleration, axis=1).max() <= entry.get("max_acceleration", 2.0) * (1 + 1e-6)
            if vp.budget is not None:
                assert table.duration <= vp.budget + 0.01
            assert np.allclose(table.position[0], vp.home) and np.allclose(table.position[-1], vp.home)
    # the x500 flies a sortie longer than the paper vehicle's battery allows: each has its own budget
    assert max(t.duration for t in sil3.vehicles[1].trajectories) > budgets[0]
    # ... faster than the spec's 2 m/s: its legs were planned with its own limits
    assert max(np.linalg.norm(t.velocity, axis=1).max() for t in sil3.vehicles[1].setpoints) > 2.05
    # and the same route with the paper vehicle's limits takes longer
    spec = sil3.base.spec
    waypoints, held = sil3.vehicles[1].routes[0]
    slow = plan_trajectory(waypoints, held >= 0, spec.hold_time, spec.trajectory.effort_weight, 2.0, 2.0,
                           clearance_check(spec, sil3.base.inflated), held)
    assert slow.duration > sil3.vehicles[1].trajectories[0].duration + 0.1


def test_each_pairs_separation_is_the_sum_of_its_bodies_plus_the_margin(sil3):
    r = {name: PROFILES[name].body_radius for name in ("paper", "px4_x500")}
    matrix = np.array(sil3.summary["pair_separations_m"])
    names = [v["profile"] for v in SIL_VEHICLES]
    for a in range(3):
        for b in range(3):
            expected = 0.0 if a == b else r[names[a]] + r[names[b]] + SEPARATION_MARGIN
            assert matrix[a, b] == pytest.approx(expected)
    assert sil3.summary["separation_m"] == pytest.approx(matrix.max())
    one_number = _spec("paper_sil", SIL_VEHICLES, fleet={"separation": 1.5})
    assert np.allclose(one_number.fleet.separations[~np.eye(3, dtype=bool)], 1.5)


def _tracks_of(fp, rate_hz):
    flights = [dc.Flight(home=np.asarray(vp.home[:2]), sorties=tuple((t.t, t.position) for t in vp.setpoints),
                         gap=vp.gap) for vp in fp.vehicles]
    offsets = [vp.offset for vp in fp.vehicles]
    times = dc.fleet_clock(flights, offsets, rate_hz)
    return times, np.stack([dc.vehicle_track(f, o, times) for f, o in zip(flights, offsets)])


def test_the_independent_check_finds_no_pair_within_its_own_separation(sil3):
    spec = sil3.base.spec
    times, tracks = _tracks_of(sil3, 200.0)  # twice the planned rate: between the planned samples too
    matrix = np.array(sil3.summary["pair_separations_m"])
    verticals = np.array(sil3.summary["pair_vertical_separations_m"])
    # each pair's default vertical separation: its two bodies' radii plus 0.3 m, at least 0.5 m
    from flightops.vehicle.profiles import PROFILES

    radii = [PROFILES[name].body_radius for name in ("paper", "px4_x500", "paper")]
    assert verticals[0, 1] == pytest.approx(radii[0] + radii[1] + 0.3) and verticals[0, 2] == pytest.approx(0.894)
    assert spec.fleet.vertical_separation == pytest.approx(verticals.max())
    slack = np.inf
    for a in range(3):  # plain numpy, every pair at every sample, each pair by its own bound
        for b in range(a + 1, 3):
            d = tracks[a] - tracks[b]
            close = np.abs(d[:, 2]) < verticals[a, b]
            horizontal = np.hypot(d[:, 0], d[:, 1])[close]
            assert not np.any(horizontal < matrix[a, b]), (a, b, horizontal.min())
            if len(horizontal):
                slack = min(slack, float(horizontal.min() - matrix[a, b]))
    checked = dc.closest_approach(times, tracks, matrix, verticals)
    assert checked.ok() and checked.conflicts == 0
    assert checked.horizontal - checked.required == pytest.approx(slack)


def test_the_check_weighs_each_pair_by_its_own_separation():
    times = np.linspace(0.0, 1.0, 11)
    still = lambda x, y: np.tile([x, y, 1.0], (len(times), 1))  # noqa: E731
    tracks = np.stack([still(0.0, 0.0), still(0.5, 0.0), still(0.0, 1.0)])  # 1-2 0.5 m apart, 1-3 1.0 m
    pairs = np.array([[0.0, 0.4, 1.2], [0.4, 0.0, 0.4], [1.2, 0.4, 0.0]])  # 1-3: two large bodies
    approach = dc.closest_approach(times, tracks, pairs, 0.5)
    assert approach.pair == (0, 2) and approach.required == pytest.approx(1.2) and not approach.ok()
    assert approach.conflicts == len(times)  # only the pair with the large separation breaks the rule
    assert dc.closest_approach(times, tracks, 0.4, 0.5).pair == (0, 1)  # one number: the nearest pair


@pytest.mark.parametrize("entry, field, expected", [
    ({"home": [0, 5]}, "vehicles[1].home", "a home inside the workspace"),
    ({"home": [0]}, "vehicles[1].home", "[x, y]"),
    ({"profile": "crazyflie21"}, "vehicles[1].home", "[x, y]"),
    ({"home": [0.8, -0.8], "profile": "crazyflie3"}, "vehicles[1].profile", "a vehicle profile"),
    ({"home": [0.8, -0.8], "profile": "missing.yaml"}, "vehicles[1].profile", "a vehicle profile file that exists"),
    ({"home": [0.8, -0.8], "endurance": 5}, "vehicles[1].endurance", "10 s to 10 h"),
    ({"home": [0.8, -0.8], "swap_time": -1}, "vehicles[1].swap_time", "a time between sorties"),
    ({"home": [0.8, -0.8], "reserve": 0.95}, "vehicles[1].reserve", "0-0.9"),
    ({"home": [0.8, -0.8], "max_speed": 0}, "vehicles[1].max_speed", "> 0"),
    ({"home": [0.8, -0.8], "max_acceleration": "fast"}, "vehicles[1].max_acceleration", "a number"),
    ({"home": [0.8, -0.8], "max_tilt_deg": 90}, "vehicles[1].max_tilt_deg", "<= 80"),
    ({"home": [0.8, -0.8], "radius": 6}, "vehicles[1].radius", "a body radius"),
    ({"home": [0.8, -0.8], "battery": 1}, "vehicles[1].battery", "a known field"),
    ("crazyflie21", "vehicles[1]", "a mapping of fields"),
])
def test_a_bad_vehicle_field_is_one_message_naming_the_file_the_field_and_the_expectation(entry, field, expected):
    vehicles = [{"home": [-0.8, -0.8], "profile": "crazyflie21"}, entry]
    with pytest.raises(InputError) as caught:
        parse_mission(_document("crazyflie_lab", vehicles), "fleet.yaml")
    text = str(caught.value)
    assert text.startswith(f"fleet.yaml: {field}: expected") and expected in text, text


@pytest.mark.parametrize("vehicles, sections, field", [
    ([{"home": [-0.8, -0.8]}], {}, "vehicles"),
    ([{"home": [-0.8, -0.8]}] * 17, {}, "vehicles"),
    ([{"home": [-0.8, -0.8]}, {"home": [0.8, -0.8]}], {"fleet": {"homes": [[0, 0], [0.5, 0]]}}, "fleet.homes"),
    ([{"home": [-0.8, -0.8]}, {"home": [0.8, -0.8]}], {"fleet": {"separation": 0}}, "fleet.separation"),
])
def test_a_bad_list_of_vehicles_is_named(vehicles, sections, field):
    with pytest.raises(InputError) as caught:
        parse_mission(_document("crazyflie_lab", vehicles, **sections), "fleet.yaml")
    assert str(caught.value).startswith(f"fleet.yaml: {field}: expected"), str(caught.value)


def test_a_bad_profile_file_is_named_by_its_own_file_and_field(tmp_path):
    bad = _guards_profile(tmp_path)
    bad.write_text(bad.read_text().replace("mass: 0.034", "mass: -1"))
    vehicles = [{"home": [-0.8, -0.8]}, {"home": [0.8, -0.8], "profile": "cf21_guards.yaml"}]
    spec_path = tmp_path / "fleet.yaml"
    spec_path.write_text(yaml.safe_dump(_document("crazyflie_lab", vehicles)))
    with pytest.raises(InputError) as caught:
        load_mission(spec_path)
    assert "cf21_guards.yaml" in str(caught.value) and "mass" in str(caught.value)


def test_the_defaults_of_an_entry_are_the_specs_vehicle(tmp_path):
    _guards_profile(tmp_path)
    vehicles = [{"home": [-0.8, -0.8]}, {"home": [0.8, -0.8], "profile": "cf21_guards.yaml", "endurance": 30}]
    spec_path = tmp_path / "fleet.yaml"
    spec_path.write_text(yaml.safe_dump(_document("crazyflie_lab", vehicles, vehicle={"radius": 0.08})))
    spec = load_mission(spec_path)
    first, second = spec.fleet.members
    assert first.profile == "crazyflie21" and first.radius == 0.08  # the spec's profile: the spec's radius
    assert second.profile == str((tmp_path / "cf21_guards.yaml").resolve()) and second.radius == 0.09  # its own profile's body
    assert (first.max_speed, first.endurance, second.endurance) == (0.8, None, 30.0)
    assert spec.fleet.pair_separation(0, 1) == pytest.approx(0.069 + 0.09 + SEPARATION_MARGIN)
    assert spec.document["vehicles"][1]["profile"] == second.profile  # echoed, resolved


def _plan_cli(spec_path, out, *args):
    return subprocess.run([sys.executable, "-m", "flightops", "plan", str(spec_path), "-o", str(out), *args],
                          capture_output=True, text=True, cwd=ROOT)


def test_a_bad_field_exits_2_and_writes_nothing(tmp_path):
    spec_path = tmp_path / "bad.yaml"
    spec_path.write_text(yaml.safe_dump(_document("crazyflie_lab", [{"home": [-0.8, -0.8]},
                                                                    {"home": [0.8, -0.8], "endurance": "long"}])))
    run = _plan_cli(spec_path, tmp_path / "out")
    assert run.returncode == 2 and "bad.yaml: vehicles[1].endurance: expected" in run.stderr
    assert "Traceback" not in run.stderr and not (tmp_path / "out").exists()


def test_the_crazyflie_export_is_one_poly7_per_vehicle_and_sortie_that_flies_its_setpoints(tmp_path):
    from flightops.export.crazyflie import evaluate_poly7, read_poly7_csv

    spec_path = _lab_mixed(tmp_path, endurance=15.0, swap_time=5.0)  # the guarded one flies two sorties
    out = tmp_path / "out"
    run = _plan_cli(spec_path, out, "--export", "crazyflie", "--json")
    assert run.returncode == 0, run.stderr
    summary = json.loads(run.stdout)
    manifest = json.loads((out / "crazyflie_lab.fleet.json").read_text())
    assert summary["fleet"]["profiles"] == ["crazyflie21", str((tmp_path / "cf21_guards.yaml").resolve())]
    assert [v["profile"] for v in manifest["vehicles"]] == summary["fleet"]["profiles"]
    assert manifest["one_vehicle"] == summary["fleet"]["one_vehicle"]
    assert manifest["one_vehicle"]["makespan_s"] > manifest["makespan_s"]
    exported = []
    for v in manifest["vehicles"]:
        for sortie in v["sorties"]:
            poly = sortie["exports"]["crazyflie"]
            assert poly == sortie["setpoints"].replace(".setpoints.csv", ".poly7.csv")
            table = read_setpoints(out / sortie["setpoints"])
            durations, coeffs = read_poly7_csv((out / poly).read_text())
            assert abs(durations.sum() - table.duration) < 1.0 / table.meta.rate_hz  # to the last sample
            assert np.abs(evaluate_poly7(durations, coeffs, table.t) - table.position).max() < 1e-6
            exported.append(poly)
    assert len(manifest["vehicles"][1]["sorties"]) == 2 and len(exported) >= 3
    assert sorted(p.name for p in out.glob("*.poly7.csv")) == sorted(exported)
    # each sortie's start on the fleet clock: the vehicle's offset, then its own gap after each sortie
    second = manifest["vehicles"][1]
    first, then = second["sorties"]
    assert first["setpoints_start_s"] == pytest.approx(second["start_offset_s"])
    assert then["setpoints_start_s"] == pytest.approx(first["setpoints_start_s"] + first["duration_s"] + second["gap_s"])
    # a 5 s swap is less than the turnaround: landing 2 s, its tail, detection and the next preflight 2.2 s,
    # take-off 3 s (deconfliction.gap_between)
    assert second["gap_s"] == pytest.approx(7.2) and second["sortie_budget_s"] == pytest.approx(12.0)


def test_a_qgc_export_of_paths_that_cross_is_refused_saying_why_and_nothing_is_written(tmp_path):
    spec_path = _lab_mixed(tmp_path)
    run = _plan_cli(spec_path, tmp_path / "out", "--export", "crazyflie", "--export", "qgc", "--home", "47.4,8.5,488")
    assert run.returncode == 2 and "Traceback" not in run.stderr
    assert "--export qgc: expected a fleet whose vehicles' paths keep their separations whatever the timing" in run.stderr
    assert "vehicles 1 and 2's paths come" in run.stderr and "carries none" in run.stderr
    assert not (tmp_path / "out").exists()


def test_a_qgc_export_of_paths_apart_is_one_plan_per_vehicle_from_its_own_home(tmp_path):
    from flightops.export.qgc import MAV_CMD_NAV_LAND, MAV_CMD_NAV_TAKEOFF, MAV_CMD_NAV_WAYPOINT, enu_to_geodetic

    vehicles = [{"home": [-4, -4], "profile": "paper"},
                {"home": [4, 4], "profile": "px4_x500", "max_speed": 3.0, "max_acceleration": 2.5}]
    spec_path = tmp_path / "sil.yaml"
    spec_path.write_text(yaml.safe_dump(_document("paper_sil", vehicles, sensor={"radius": 3.5})))
    out = tmp_path / "out"
    run = _plan_cli(spec_path, out, "--export", "qgc")
    assert run.returncode == 0, run.stderr
    manifest = json.loads((out / "paper_sil.fleet.json").read_text())
    spec = load_mission(spec_path)
    fp = plan_fleet(spec)  # the same plan (same spec and seed), for its routes
    points = [dc.path_points(vp.home, [w for w, _ in vp.routes], float(spec.start[2]), 0.02) for vp in fp.vehicles]
    assert dc.paths_apart(points, spec.fleet.separations, spec.fleet.vertical_separation, 0.02) is None
    for v, vp in zip(manifest["vehicles"], fp.vehicles):
        (sortie,) = v["sorties"]
        document = json.loads((out / sortie["exports"]["qgc"]).read_text())
        items = document["mission"]["items"]
        lat, lon = enu_to_geodetic(np.array([v["home"][0]]), np.array([v["home"][1]]), spec.home_geo.latitude,
                                   spec.home_geo.longitude)
        assert items[0]["command"] == MAV_CMD_NAV_TAKEOFF and items[-1]["command"] == MAV_CMD_NAV_LAND
        for item in (items[0], items[-1]):
            assert item["params"][4] == pytest.approx(lat[0]) and item["params"][5] == pytest.approx(lon[0])
        waypoints = [i for i in items if i["command"] == MAV_CMD_NAV_WAYPOINT]
        assert len(waypoints) == len(vp.routes[0][0]) - 1
        assert document["mission"]["cruiseSpeed"] == v["max_speed_mps"]
    assert sorted(p.name for p in out.glob("*.plan")) == ["paper_sil.v1.plan", "paper_sil.v2.plan"]


def test_the_timing_free_check_finds_crossing_paths():
    across = [np.array([[-1.0, 0.0, 1.0], [1.0, 0.0, 1.0]])]
    along = [np.array([[0.0, -1.0, 1.2], [0.0, 1.0, 1.2]])]
    above = [np.array([[0.0, -1.0, 2.0], [0.0, 1.0, 2.0]])]
    points = [dc.path_points((-5.0, 0.0), across, 1.0, 0.02), dc.path_points((5.0, 5.0), along, 1.2, 0.02)]
    meeting = dc.paths_apart(points, 0.4, 0.5, 0.02)
    assert meeting.pair == (0, 1) and meeting.horizontal < 0.02 and meeting.vertical == pytest.approx(0.2, abs=0.03)
    points[1] = dc.path_points((5.0, 5.0), above, 2.0, 0.02)  # 1 m higher: apart, but its column at home ...
    assert dc.paths_apart(points, 0.4, 0.5, 0.02) is None
    points[1] = dc.path_points((-5.0, 0.3), above, 2.0, 0.02)  # ... 0.3 m from the other's home is not
    assert dc.paths_apart(points, 0.4, 0.5, 0.02).pair == (0, 1)


def test_flown_in_the_simulator_each_vehicle_flies_its_own_profile_and_lands_at_its_home(tmp_path):
    from flightops.flightlog.reader import read_log
    from flightops.fly.fleet import FleetFlight, FleetOptions, read_fleet_manifest

    spec_path = _lab_mixed(tmp_path, endurance=15.0, swap_time=8.0)  # the guarded one flies two sorties
    run = _plan_cli(spec_path, tmp_path / "out")
    assert run.returncode == 0, run.stderr
    manifest = read_fleet_manifest(tmp_path / "out" / "crazyflie_lab.fleet.json")
    assert manifest.swap_time == 120.0 and manifest.vehicles[1].swap_time == 8.0  # vehicle 1's is the default
    report = FleetFlight(manifest, FleetOptions(log_dir=str(tmp_path / "logs"), seed=0)).run()
    d = report.as_dict()
    assert d["outcome"] == "completed", report.summary_lines()
    for v, home in zip(d["vehicles"], ([-0.8, -0.8], [0.8, -0.8])):
        assert v["outcome"] == "completed" and v["home_distance_m"] < 0.1 and v["final_position"][2] < 0.05
        assert np.allclose(v["home"][:2], home)
    names = [read_log(v["logs"][0]).vehicle["profile"] for v in d["vehicles"]]
    assert names == ["crazyflie21", "cf21_guards"]
    assert read_log(d["vehicles"][1]["logs"][1]).vehicle["profile_file"] == str((tmp_path / "cf21_guards.yaml").resolve())
    # the guarded one's second sortie began its own 8 s gap after its first ended (not the manifest's 120 s)
    second = d["vehicles"][1]
    planned = json.loads((tmp_path / "out" / "crazyflie_lab.fleet.json").read_text())["vehicles"][1]["sorties"]
    assert second["sorties_flown"] == 2
    flown = second["mission_starts_s"][1] - second["mission_starts_s"][0]
    assert flown == pytest.approx(planned[1]["setpoints_start_s"] - planned[0]["setpoints_start_s"], abs=0.1)  # 10 ms steps
    separation = d["separation"]
    (pair,) = separation["pairs"]
    assert pair["planned_bound_m"] == pytest.approx(0.069 + 0.09 + SEPARATION_MARGIN)
    assert pair["horizontal_m"] >= pair["planned_bound_m"] - 0.08  # the tracking tolerance of test_fleet_fly
    assert all(t["closest_m"] <= 0.1 for t in d["targets"])


def test_a_vehicle_left_without_a_target_is_refused_by_name_and_nothing_is_written(tmp_path):
    vehicles = [{"home": [-4, -4]}, {"home": [4, -4], "endurance": 10}]  # an 8 s battery, far from most targets
    fp = plan_fleet(_spec("paper_sil", vehicles))
    assert fp.summary["idle_vehicles"] == [{"vehicle": 2, "why": "the fleet ends soonest without it"}]
    assert len(fp.vehicles[1].targets) == 0 and fp.summary["targets_per_vehicle"][0] == len(fp.base.targets)
    spec_path = tmp_path / "sil.yaml"
    spec_path.write_text(yaml.safe_dump(_document("paper_sil", vehicles)))
    run = _plan_cli(spec_path, tmp_path / "out")
    assert run.returncode == 2 and "sil.yaml: vehicle 2 would fly no target" in run.stderr
    assert "Traceback" not in run.stderr and not (tmp_path / "out").exists()


def test_the_fleet_study_refuses_a_list_of_vehicles(tmp_path):
    spec_path = tmp_path / "lab.yaml"
    spec_path.write_text(yaml.safe_dump(_document("crazyflie_lab", [{"home": [-0.8, -0.8]}, {"home": [0.8, -0.8]}])))
    run = subprocess.run([sys.executable, "-m", "flightops", "montecarlo", "fleet", str(spec_path), "-o",
                          str(tmp_path / "mc"), "--runs", "1"], capture_output=True, text=True, cwd=ROOT)
    assert run.returncode == 2 and "lab.yaml: vehicles: expected a number of vehicles" in run.stderr
    assert not (tmp_path / "mc").exists()


def test_a_manifests_pair_separations_are_read_and_checked(tmp_path):
    from flightops.fly.fleet import read_fleet_manifest

    spec_path = _lab_mixed(tmp_path)
    assert _plan_cli(spec_path, tmp_path / "out").returncode == 0
    path = tmp_path / "out" / "crazyflie_lab.fleet.json"
    manifest = read_fleet_manifest(path)
    assert manifest.pair_separation(0, 1) == pytest.approx(0.069 + 0.09 + SEPARATION_MARGIN)
    document = json.loads(path.read_text())
    for bad in ([[0, 0.5], [0.4, 0]], [[0, 0], [0, 0]], [[0, 0.5]], "far"):
        document["pair_separations_m"] = bad
        path.write_text(json.dumps(document))
        with pytest.raises(InputError) as caught:
            read_fleet_manifest(path)
        assert "crazyflie_lab.fleet.json: pair_separations_m: expected a symmetric 2 x 2 matrix" in str(caught.value)


def test_the_review_counts_near_misses_by_each_pairs_own_bound():
    from flightops.review.fleet import separation_flown

    grid = np.arange(5) * 0.1
    positions = np.stack([np.tile([0.0, 0.0, 1.0], (5, 1)), np.tile([0.6, 0.0, 1.0], (5, 1)),
                          np.tile([0.0, 0.6, 1.0], (5, 1))])
    bounds = [[0, 0.5, 0.8], [0.5, 0, 0.5], [0.8, 0.5, 0]]  # 1-3 two large bodies: 0.6 m is a near miss
    flown = separation_flown(grid, positions, 0.8, 0.5, pair_bounds=bounds)
    assert [m["vehicles"] for m in flown["near_misses"]] == [[1, 3]]
    assert [p["planned_bound_m"] for p in flown["pairs"]] == [0.5, 0.8, 0.5]
    one_bound = separation_flown(grid, positions, 0.8, 0.5)  # one bound for every pair: 1-2 (0.6 m) misses too
    assert [m["vehicles"] for m in one_bound["near_misses"]] == [[1, 2], [1, 3]]


def test_the_review_measures_each_pair_by_its_own_vertical_separation_and_draws_each_bound():
    """Vehicle 3 passes 0.7 m above vehicle 1 and 0.6 m from it horizontally: a near miss of their rule (two large
    bodies: 0.8 m bound, 1.1 m vertically), not of the Crazyflie pairs' (0.5 m, 0.5 m): the largest vertical
    separation for every pair would also count vehicle 2, 0.7 m below vehicle 3 and 0.4 m from it."""
    from flightops.review.fleet import _bound_lines, separation_flown, separation_series, summary_lines

    grid = np.arange(5) * 0.1
    positions = np.stack([np.tile([0.0, 0.0, 1.0], (5, 1)), np.tile([0.6, 0.4, 1.0], (5, 1)),
                          np.tile([0.6, 0.0, 1.7], (5, 1))])
    bounds = [[0, 0.5, 0.8], [0.5, 0, 0.5], [0.8, 0.5, 0]]
    verticals = [[0, 0.5, 1.1], [0.5, 0, 0.5], [1.1, 0.5, 0]]
    flown = separation_flown(grid, positions, 0.8, 1.1, pair_bounds=bounds, pair_verticals=verticals)
    assert [m["vehicles"] for m in flown["near_misses"]] == [[1, 3]]
    assert [p["vertical_separation_m"] for p in flown["pairs"]] == [0.5, 1.1, 0.5]
    assert [p["horizontal_m"] for p in flown["pairs"][:2]] == pytest.approx([0.721, 0.6], abs=1e-3)
    assert flown["pairs"][2]["horizontal_m"] is None  # 2-3 are 0.7 m apart vertically: apart by their rule
    largest = separation_flown(grid, positions, 0.8, 1.1, pair_bounds=bounds)  # one vertical separation for all
    assert [m["vehicles"] for m in largest["near_misses"]] == [[1, 3], [2, 3]]
    series = separation_series(grid, positions, flown)
    assert np.isnan(series[(2, 3)]).all() and np.allclose(series[(1, 3)], 0.6)
    assert sorted(bound for _, bound in _bound_lines(flown).values()) == [0.5, 0.8]
    assert list(_bound_lines(separation_flown(grid, positions, 0.5, 0.5))) == ["bound"]
    text = "\n".join(summary_lines({"mission": "m", "vehicles": 3, "separation": flown}))
    assert "each pair's own vertical separation" in text and "(bound 0.800 m, within 1.1 m vertically)" in text


def test_after_the_shortest_swap_a_later_sortie_begins_at_its_planned_time_on_the_fleet_clock(tmp_path):
    """swap_time 0: the gap is the turnaround alone (landing, its detection, the next preflight, take-off). It
    counted no preflight nor landing detection, so the second sortie began 1.1 s late (6.1 s flown in a 5.0 s
    gap); every sortie's setpoints now begin at its planned ``setpoints_start_s`` (10 ms steps)."""
    from flightops.fly.fleet import FleetFlight, FleetOptions, read_fleet_manifest

    spec_path = _lab_mixed(tmp_path, endurance=15.0, swap_time=0.0)
    run = _plan_cli(spec_path, tmp_path / "out")
    assert run.returncode == 0, run.stderr
    path = tmp_path / "out" / "crazyflie_lab.fleet.json"
    planned = json.loads(path.read_text())["vehicles"]
    report = FleetFlight(read_fleet_manifest(path), FleetOptions(log_dir=None, seed=0)).run()
    d = report.as_dict()
    assert d["outcome"] == "completed", report.summary_lines()
    zero = d["vehicles"][0]["mission_starts_s"][0]  # fleet time 0 of the plan: vehicle 1's setpoints begin
    assert len(planned[1]["sorties"]) == 2 and planned[1]["gap_s"] < 8.0  # the turnaround, not a swap
    for v, plan in zip(d["vehicles"], planned):
        flown = [t - zero for t in v["mission_starts_s"]]
        assert flown == pytest.approx([s["setpoints_start_s"] for s in plan["sorties"]], abs=0.1)
