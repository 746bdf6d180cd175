"""``flightops montecarlo fleet``: N vehicles over Table I uncertainty, seeded (issue 13)."""

import csv
import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    out = tmp_path_factory.mktemp("mcfleet")
    done = subprocess.run([sys.executable, "-m", "flightops", "montecarlo", "fleet",
                           str(ROOT / "missions" / "crazyflie_lab.yaml"), "-o", str(out / "mc"), "--vehicles", "2,1",
                           "--runs", "2", "--seed", "4", "--json"], capture_output=True, text=True, cwd=ROOT)
    assert done.returncode == 0, done.stderr
    return out / "mc", json.loads(done.stdout)


def test_two_vehicles_end_sooner_than_one_in_every_run_and_keep_apart(study):
    folder, summary = study
    rows = list(csv.DictReader((folder / "runs.csv").open()))
    assert [(r["vehicles"], r["run"]) for r in rows] == [("1", "0"), ("1", "1"), ("2", "0"), ("2", "1")]
    by = {(r["vehicles"], r["run"]): r for r in rows}
    for run in ("0", "1"):
        one, two = by[("1", run)], by[("2", run)]
        assert one["planner_seed"] == two["planner_seed"]  # the same one-vehicle plan under both
        assert float(two["makespan_s"]) < float(one["makespan_s"])
        assert one["min_separation_m"] == ""  # one vehicle: no pair
        assert float(two["min_separation_m"]) >= float(two["separation_bound_m"]) - 0.08
        assert int(two["targets_reached"]) == int(two["targets"]) == int(one["targets"])
        # flown makespan follows the plan's within the take-off/landing the batch does not fly
        assert float(two["makespan_s"]) == pytest.approx(float(two["planned_makespan_s"]), abs=0.5)
    groups = summary["by_vehicles"]
    assert groups["2"]["makespan_s"]["mean"] < groups["1"]["makespan_s"]["mean"]
    assert groups["1"]["success"]["n"] == 2 and 0 <= groups["2"]["success"]["ci_low"] <= groups["2"]["success"]["rate"]
    assert "inter-vehicle physics" in summary["not_modelled"]
    assert (folder / "fleet.png").read_bytes()[:4] == b"\x89PNG"


def test_the_study_is_seeded(study, tmp_path):
    folder, _ = study
    done = subprocess.run([sys.executable, "-m", "flightops", "montecarlo", "fleet",
                           str(ROOT / "missions" / "crazyflie_lab.yaml"), "-o", str(tmp_path / "again"),
                           "--vehicles", "2", "--runs", "1", "--seed", "4", "--json"],
                          capture_output=True, text=True, cwd=ROOT)
    assert done.returncode == 0, done.stderr
    first = next(r for r in csv.DictReader((folder / "runs.csv").open()) if r["vehicles"] == "2")
    again = next(csv.DictReader((tmp_path / "again" / "runs.csv").open()))
    assert again == first


def test_a_bad_vehicles_list_is_one_message(tmp_path):
    done = subprocess.run([sys.executable, "-m", "flightops", "montecarlo", "fleet",
                           str(ROOT / "missions" / "crazyflie_lab.yaml"), "-o", str(tmp_path / "x"),
                           "--vehicles", "0,2"], capture_output=True, text=True, cwd=ROOT)
    assert done.returncode != 0 and "--vehicles" in done.stderr and "Traceback" not in done.stderr
    assert not (tmp_path / "x").exists()
