"""``flightops plan`` and ``flightops demo`` through the real command line."""

import json
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parent.parent
MISSIONS = ROOT / "missions"


def _run(*args, cwd=ROOT):
    return subprocess.run([sys.executable, "-m", "flightops", *map(str, args)], cwd=cwd, capture_output=True,
                          text=True, timeout=240)


def test_plan_writes_every_file_and_a_json_summary(tmp_path):
    out = tmp_path / "out"
    result = _run("plan", MISSIONS / "crazyflie_lab.yaml", "-o", out, "--export", "crazyflie", "--export", "qgc",
                  "--home", "50.0,8.0,100", "--plot", "--json")
    assert result.returncode == 0, result.stderr
    summary = json.loads(result.stdout)
    for key in ("targets", "waypoints", "distance_m", "duration_s", "min_clearance_m", "timings", "files",
                "plan_hash"):
        assert key in summary
    assert summary["min_clearance_m"] > 0
    names = sorted(p.name for p in out.iterdir())
    assert names == sorted(["crazyflie_lab.plan.json", "crazyflie_lab.setpoints.csv", "crazyflie_lab.poly7.csv",
                            "crazyflie_lab.plan", "crazyflie_lab.png"])
    assert set(summary["files"].values()) == {str(out / n) for n in names}
    plan = json.loads((out / "crazyflie_lab.plan.json").read_text())
    assert plan["format"] == "flightops-plan/1" and plan["plan_hash"] == summary["plan_hash"]
    assert f"# plan_hash: {summary['plan_hash']}" in (out / "crazyflie_lab.setpoints.csv").read_text()
    assert "planned crazyflie_lab" in result.stderr  # the human text goes to stderr under --json


def test_same_spec_and_seed_give_byte_identical_files(tmp_path):
    outputs = []
    for run in ("a", "b"):
        out = tmp_path / run
        result = _run("plan", "default", "-o", out, "--seed", "11", "--export", "crazyflie", "--export", "qgc",
                      "--home", "47.4,8.5,400", "--plot")
        assert result.returncode == 0, result.stderr
        outputs.append(out)
    first, second = outputs
    files = sorted(p.name for p in first.iterdir())
    assert files == sorted(p.name for p in second.iterdir()) and len(files) == 5
    for name in files:
        a, b = (first / name).read_bytes(), (second / name).read_bytes()
        if name.endswith(".plan.json"):
            da, db = json.loads(a), json.loads(b)
            da.pop("timings"), db.pop("timings")  # the only field allowed to differ
            assert da == db
            assert a.split(b'"timings"')[0] == b.split(b'"timings"')[0]
        else:
            assert a == b, name
    assert json.loads((first / "demo.plan.json").read_text())["seed"] == 11


def test_demo_plans_flies_logs_and_reviews_the_embedded_mission(tmp_path):
    out = tmp_path / "demo"
    result = _run("demo", "-o", out, "--json")
    assert result.returncode == 0, result.stderr
    summary = json.loads(result.stdout)
    assert summary["plan"]["mission"] == "demo" and summary["out_dir"] == str(out)
    assert {"demo.plan.json", "demo.setpoints.csv", "demo.png", "demo.rrd", "logs", "review"} <= \
        {p.name for p in out.iterdir()}
    assert summary["flight"]["outcome"] == "completed" and summary["flight"]["failsafes"] == []
    assert Path(summary["log"]).parent == out / "logs" and Path(summary["log"]).stat().st_size > 10_000
    review = summary["review"]
    assert review["targets"]["reached"] == review["targets"]["total"] == summary["plan"]["targets"]
    assert (out / "review" / "metrics.json").exists()
    assert summary["html"] == str(out / "demo.html") and "Flight review: " in (out / "demo.html").read_text()
    assert str(out) in result.stderr


def _spec(tmp_path, edit, name="paper_sil"):
    doc = yaml.safe_load((MISSIONS / f"{name}.yaml").read_text())
    edit(doc)
    path = tmp_path / "spec.yaml"
    path.write_text(yaml.safe_dump(doc))
    return path


def _wall(doc):
    # A wall across the whole workspace (its fitted ellipse reaches beyond both side walls).
    ys = [-4.8, -2.5, 0.0, 2.5, 4.8]
    doc["obstacles"] = [{"name": "wall", "top": 9.0, "sigma": 0.0,
                         "points": [[0.4 * (1 - (y / 7.0) ** 2) ** 0.5, y] for y in ys]
                         + [[-0.4 * (1 - (y / 7.0) ** 2) ** 0.5, y] for y in ys[1:4]]}]
    doc["planner"]["max_augmentation_rounds"] = 20


BAD = {
    "malformed_yaml": (None, "line"),
    "missing_field": (lambda d: d["sensor"].pop("radius"), "sensor.radius"),
    "mistyped_field": (lambda d: d["planner"].update(nodes="many"), "planner.nodes"),
    "few_points": (lambda d: d["obstacles"][0].update(points=d["obstacles"][0]["points"][:4]), "obstacles[0].points"),
    "outside_workspace": (lambda d: d["obstacles"][1]["points"][0].__setitem__(0, 9.0), "obstacles[1].points"),
    "start_in_obstacle": (lambda d: d.update(start=[-1.0, 1.5, 1.0]), "start"),
    "sensor_radius_zero": (lambda d: d["sensor"].update(radius=0), "sensor.radius"),
    "not_an_ellipse": (lambda d: d["obstacles"][0].update(points=[[1.543, -1.175], [1, 0], [1.543, 1.175],
                                                                   [-1.543, -1.175], [-1, 0], [-1.543, 1.175]]),
                       "obstacles[0].points"),  # both branches of a hyperbola
    "disconnected": (_wall, "obstacles: the free space looks disconnected"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_input_is_one_message_exit_2_and_nothing_written(tmp_path, case):
    edit, field = BAD[case]
    if edit is None:
        spec = tmp_path / "spec.yaml"
        spec.write_text("format: flightops-mission/1\nname: x\nworkspace: {center: [0, 0, 1]\n")
    else:
        spec = _spec(tmp_path, edit)
    out = tmp_path / "out"
    result = _run("plan", spec, "-o", out, "--plot")
    assert result.returncode == 2, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in result.stderr
    assert field in lines[0] and str(spec) in lines[0]
    assert not out.exists()
    assert result.stdout == ""


def test_qgc_export_without_a_home_is_an_input_error(tmp_path):
    spec = _spec(tmp_path, lambda d: d.pop("home_geo"))
    out = tmp_path / "out"
    result = _run("plan", spec, "-o", out, "--export", "qgc")
    assert result.returncode == 2 and "home_geo" in result.stderr and "--home" in result.stderr
    assert not out.exists()
    result = _run("plan", spec, "-o", out, "--export", "qgc", "--home", "north,east")
    assert result.returncode == 2 and "--home" in result.stderr
    assert not out.exists()
