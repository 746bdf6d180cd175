"""Battery sorties (eq. 7's T(Pi) <= T_ad): the split, its legs, the manifest, and flying it."""

import itertools
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from flightops.errors import InputError, PlanningError
from flightops.planning.planner import plan, route_plan, roadmap_config
from flightops.planning.scenes import tiled_document
from flightops.planning.sorties import budget, split_order
from flightops.world import load_mission, parse_mission

ROOT = Path(__file__).resolve().parent.parent
MISSIONS = ROOT / "missions"


def _brute_force(out_legs, between, back, limit, overhead):
    count = len(out_legs)
    best = (np.inf, None)
    for mask in itertools.product([False, True], repeat=count - 1):  # a cut after position i
        cuts, first = [], 0
        for i, cut in enumerate(mask):
            if cut:
                cuts.append((first, i))
                first = i + 1
        cuts.append((first, count - 1))
        times = [out_legs[a] + sum(between[a:b]) + back[b] for a, b in cuts]
        if max(times) <= limit and sum(times) + overhead * len(cuts) < best[0]:
            best = (sum(times) + overhead * len(cuts), cuts)
    return best


@pytest.mark.parametrize("seed", range(8))
def test_split_is_the_brute_force_optimum(seed):
    rng = np.random.default_rng(seed)
    count = 9
    out_legs, back = rng.uniform(5, 40, count), rng.uniform(5, 40, count)
    between = rng.uniform(2, 20, count - 1)
    limit = float(np.max(out_legs + back)) + rng.uniform(5, 80)
    overhead = float(rng.choice([0.0, 30.0]))
    cuts = split_order(out_legs, between, back, limit, overhead=overhead)
    times = [out_legs[a] + between[a:b].sum() + back[b] for a, b in cuts]
    expected, _ = _brute_force(out_legs, between, back, limit, overhead)
    assert max(times) <= limit and sum(times) + overhead * len(cuts) == pytest.approx(expected, rel=1e-12)
    assert [a for a, _ in cuts][0] == 0 and cuts[-1][1] == count - 1
    assert all(b + 1 == a for (_, b), (a, _) in zip(cuts[:-1], cuts[1:]))


def test_a_target_beyond_one_battery_is_named():
    with pytest.raises(PlanningError) as caught:
        split_order(np.array([10.0, 70.0]), np.array([5.0]), np.array([10.0, 60.0]), 100.0, "far.yaml")
    assert "far.yaml" in str(caught.value) and "visited 2." in str(caught.value)
    assert "vehicle.endurance" in str(caught.value)


def _spec(endurance, k=2, reserve=None):
    document = tiled_document(load_mission(MISSIONS / "paper_sil.yaml").document, k)
    document["vehicle"]["endurance"] = endurance
    if reserve is not None:
        document["vehicle"]["reserve"] = reserve
    return parse_mission(document, "sorties.yaml")


@pytest.fixture(scope="module")
def split_plan():
    return plan(_spec(150.0))


def test_every_sortie_fits_the_battery_starts_and_ends_home_and_the_targets_are_shared_out(split_plan):
    p = split_plan
    limit = budget(150.0, 0.2)
    assert p.summary["sortie_budget_s"] == pytest.approx(limit)
    assert p.trajectory.duration > limit and len(p.sorties) >= 4
    visited = np.concatenate([s.targets for s in p.sorties])
    assert sorted(visited.tolist()) == list(range(len(p.targets)))  # each target once
    for s in p.sorties:
        assert s.duration <= limit + 1e-9
        table = s.setpoints
        assert np.allclose(table.position[0], p.spec.start) and np.allclose(table.position[-1], p.spec.start)
        assert table.meta.extra["sortie"] == f"{s.index}/{len(p.sorties)}"
        assert table.meta.extra["plan_hash"] == p.plan_hash
        held = set(table.target[table.target >= 0].tolist())
        assert held == set(s.targets.tolist())
    assert p.summary["mission_flight_time_s"] == pytest.approx(sum(s.duration for s in p.sorties))


def test_a_sorties_trajectory_is_its_legs_planned_alone(split_plan):
    # The split relies on it: the trajectory stops at every target, so legs add up.
    p = split_plan
    spec = p.spec
    config = roadmap_config(spec, p.inflated)
    nodes = np.asarray(p.targets.roadmap.nodes)
    sortie = max(p.sorties, key=lambda s: len(s.targets))
    visit = [0] + [int(k) + 1 for k in sortie.targets] + [0]
    legs = sum(route_plan(spec, p.tour, nodes, [a, b], config, p.inflated)[1].duration
               for a, b in zip(visit[:-1], visit[1:]))
    assert legs == pytest.approx(sortie.duration, rel=1e-9)


def test_a_mission_that_fits_one_battery_is_one_flight():
    p = plan(_spec(1000.0, k=1))
    assert p.sorties == () and p.summary["sorties"] == 1
    assert p.summary["sortie_durations_s"] == [pytest.approx(p.trajectory.duration, abs=1e-5)]


@pytest.mark.parametrize("field, value", [("endurance", 5), ("endurance", "long"), ("reserve", 0.95),
                                          ("swap_time", -1)])
def test_bad_battery_fields_are_named(field, value):
    document = load_mission(MISSIONS / "paper_sil.yaml").document
    document["vehicle"][field] = value
    with pytest.raises(InputError) as caught:
        parse_mission(document, "m.yaml")
    assert f"vehicle.{field}" in str(caught.value)


def test_plan_writes_the_sortie_files_and_manifest_and_fly_flies_them_in_turn(tmp_path):
    import yaml

    spec_path = tmp_path / "sorties.yaml"
    spec_path.write_text(yaml.safe_dump(_spec(100.0, k=1).document))
    out = tmp_path / "out"
    planned = subprocess.run([sys.executable, "-m", "flightops", "plan", str(spec_path), "-o", str(out), "--json"],
                             capture_output=True, text=True, cwd=ROOT)
    assert planned.returncode == 0, planned.stderr
    summary = json.loads(planned.stdout)
    (manifest_path,) = out.glob("*.mission.json")
    manifest = json.loads(manifest_path.read_text())
    assert summary["sorties"] == len(manifest["sorties"]) >= 2
    assert not list(out.glob("*_1x.setpoints.csv"))  # no whole-mission file to fly by mistake
    for entry in manifest["sorties"]:
        assert (out / entry["setpoints"]).exists()

    # without a terminal, waiting for the battery swap is refused before anything flies
    refused = subprocess.run([sys.executable, "-m", "flightops", "fly", str(manifest_path), "--log",
                              str(tmp_path / "logs")], capture_output=True, text=True, cwd=ROOT, stdin=subprocess.DEVNULL)
    assert refused.returncode == 2 and "--no-wait" in refused.stderr and not (tmp_path / "logs").exists()

    flown = subprocess.run([sys.executable, "-m", "flightops", "fly", str(manifest_path), "--no-wait", "--log",
                            str(tmp_path / "logs"), "--json"], capture_output=True, text=True, cwd=ROOT, timeout=600)
    assert flown.returncode == 0, flown.stderr
    report = json.loads(flown.stdout)
    assert report["outcome"] == "completed" and report["resume_from"] is None
    assert [f["outcome"] for f in report["flights"]] == ["completed"] * len(manifest["sorties"])
    logs = sorted((tmp_path / "logs").glob("*.mcap"))
    assert len(logs) == len(manifest["sorties"])  # one log per sortie

    # a manifest whose sortie file belongs to another plan is refused, naming the file
    other = out / manifest["sorties"][1]["setpoints"]
    other.write_text(other.read_text().replace(manifest["plan_hash"], "0" * 64))
    bad = subprocess.run([sys.executable, "-m", "flightops", "fly", str(manifest_path), "--no-wait", "--log",
                          str(tmp_path / "logs2")], capture_output=True, text=True, cwd=ROOT)
    assert bad.returncode == 2 and other.name in bad.stderr and "plan_hash" in bad.stderr
    assert not (tmp_path / "logs2").exists()


def test_a_split_plans_exports_are_one_per_sortie_each_flying_its_own_setpoints(split_plan, tmp_path):
    """``flightops plan --export crazyflie --export qgc`` of a plan split into sorties: one poly7 and one .plan per
    sortie, named as its setpoint file and listed in the mission manifest (it wrote the whole trajectory)."""
    import json

    from flightops.export.crazyflie import evaluate_poly7, read_poly7_csv
    from flightops.planning.outputs import render_files

    files, _ = render_files(split_plan, tmp_path, ("crazyflie", "qgc"), home=(47.4, 8.5, 488.0))
    assert len(split_plan.sorties) > 1
    names = {path.name for path, _ in files.values()}
    assert f"{split_plan.spec.name}.poly7.csv" not in names and f"{split_plan.spec.name}.plan" not in names
    manifest = json.loads(dict(files.values())[tmp_path / f"{split_plan.spec.name}.mission.json"])
    contents = {path.name: data for path, data in files.values()}
    for sortie, entry in zip(split_plan.sorties, manifest["sorties"]):
        poly = entry["exports"]["crazyflie"]
        assert poly == entry["setpoints"].replace(".setpoints.csv", ".poly7.csv")
        durations, coeffs = read_poly7_csv(contents[poly].decode())
        table = sortie.setpoints
        assert durations.sum() == pytest.approx(sortie.trajectory.duration, rel=1e-9)
        assert np.abs(evaluate_poly7(durations, coeffs, table.t) - table.position).max() < 1e-6
        mission = json.loads(contents[entry["exports"]["qgc"]])["mission"]["items"]
        waypoints = [item for item in mission if item.get("command") == 16]  # MAV_CMD_NAV_WAYPOINT
        assert len(waypoints) >= len(sortie.targets)
