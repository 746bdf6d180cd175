"""`flightops montecarlo`: the command end to end, resume, replay, a real Dask cluster, bad input."""

import json
import os
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from flightops.cli import main
from flightops.flightlog import read_log
from flightops.montecarlo import studies
from flightops.montecarlo.runner import read_rows, run_study
from flightops.world import load_mission
from tests import montecarlo_missions as mm

ROOT = Path(__file__).resolve().parents[1]


def cli(*args, cwd=None):
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return subprocess.run([sys.executable, "-m", "flightops", "montecarlo", *map(str, args)], capture_output=True,
                          text=True, cwd=cwd or ROOT, env=env, timeout=240)


def quick_risk(spec):
    return replace(studies.make_context("risk", spec, studies.StudyOptions()), hold=0.3, pass_length=1.2)


def test_risk_study_writes_figures_summary_report_and_a_fitted_spec_and_replays_a_run(tmp_path):
    spec = mm.write(tmp_path)
    out = tmp_path / "risk"
    done = cli("risk", spec, "--runs", 4, "--seed", 3, "-o", out, "--workers", 1, "--json")
    assert done.returncode == 0, done.stderr
    summary = json.loads(done.stdout)
    assert summary["runs"] == 4 and set(summary["lambda"]) >= {"estimate", "ci_low", "ci_high"}
    for name in ("runs.csv", "study.json", "summary.json", "report.md", "fig3_collision_probability.png"):
        assert (out / name).stat().st_size > 0, name
    assert (out / "fig3_collision_probability.png").read_bytes()[:4] == b"\x89PNG"
    assert "Fig. 3" in (out / "report.md").read_text()
    fitted = summary["meta"]["fitted_spec"]
    if summary["lambda"]["estimate"] is not None and summary["lambda"]["estimate"] > 0:
        loaded = load_mission(fitted)
        assert loaded.planner.risk_lambda == pytest.approx(summary["lambda"]["estimate"])
        assert loaded.planner.allowable_risk == pytest.approx(summary["allowable_risk"]["recommended"])
    # replay run 2 alone: the same row, and a flight log the review can read
    replayed = cli("risk", spec, "--seed", 3, "-o", out, "--replay", 2, "--json")
    assert replayed.returncode == 0, replayed.stderr
    result = json.loads(replayed.stdout)
    assert result["matches_study_row"] is True
    log = read_log(result["log"])
    assert log.mission["run"] == 2 and log.mission["study"] == "risk"
    assert len(log.state) == len(log.command) > 100 and log.setpoints_csv is not None
    assert np.all(np.isfinite(log.state.position))
    # a different seed in the same folder is refused, with the file and field named
    wrong = cli("risk", spec, "--runs", 6, "--seed", 4, "-o", out, "--resume")
    assert wrong.returncode == 2 and "study.json: seed" in wrong.stderr and len(wrong.stderr.splitlines()) == 1


def test_robustness_success_coverage_and_controllers_on_a_small_mission(tmp_path):
    spec = mm.write(tmp_path)
    out = tmp_path / "robustness"
    done = cli("robustness", spec, "--runs", 2, "-o", out, "--workers", 2, "--json")
    assert done.returncode == 0, done.stderr
    summary = json.loads(done.stdout)
    figures = summary["sets"]["proposed"]["figures"]
    assert figures["ise_x"]["n"] == 2 and figures["plan_distance_m"]["mean"] > 0
    assert summary["ga"]["convergence_generation"]["n"] == 2
    for name in ("fig4_ga_cost.png", "fig5_distance_time.png", "fig6_ise.png", "fig7_iadu.png",
                 "fig13_peak_attitude.png"):
        assert (out / name).read_bytes()[:4] == b"\x89PNG", name
    text = (out / "report.md").read_text()
    assert "250 generations" in text and "±15°" in text
    for study, extra, sets in (("success", ["--risks", "0.3"], ["plain-prm", "paper@0.3", "risk-aware@0.3"]),
                               ("coverage", [], ["proposed", "ideal", "plain-prm"]),
                               ("controllers", [], ["nlhinf", "pid"])):
        assert main(["montecarlo", study, str(spec), "--runs", "1", "-o", str(tmp_path / study), "--workers", "1",
                     *extra]) == 0
        stored = json.loads((tmp_path / study / "summary.json").read_text())
        assert list(stored["sets"]) == sets
        rows = read_rows(tmp_path / study / "runs.csv", studies.study(study).columns)
        assert [r["set"] for r in rows] == sets and len({r["planner_seed"] for r in rows if r["set"] != "ideal"}) == 1
    ideal = [r for r in read_rows(tmp_path / "coverage" / "runs.csv", studies.study("coverage").columns)
             if r["set"] == "ideal"][0]
    assert ideal["success"] is True and ideal["coverage_efficiency"] > 0  # no uncertainty, no disturbance


def test_an_interrupted_study_resumes_where_it_stopped(tmp_path):
    spec = load_mission(mm.write(tmp_path))
    context = quick_risk(spec)
    study = studies.study("risk")

    def interrupt(done, total):
        if done > 2.5:  # during the second batch of two: the first batch's rows are on disk
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_study(study, context, 4, 8, tmp_path / "cut", workers=1, max_batch=2, progress=interrupt)
    assert len(read_rows(tmp_path / "cut" / "runs.csv", study.columns)) == 2
    seen = []
    resumed = run_study(study, context, 4, 8, tmp_path / "cut", resume=True, workers=1, max_batch=2,
                        progress=lambda done, total: seen.append(done))
    assert seen[0] == 2 and seen[-1] == 4
    fresh = run_study(study, context, 4, 8, tmp_path / "fresh", workers=1, max_batch=4)
    assert resumed == fresh


def test_a_dask_cluster_gives_the_local_results(tmp_path, monkeypatch):
    distributed = pytest.importorskip("distributed")
    monkeypatch.setenv("PYTHONPATH", str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    spec = load_mission(mm.write(tmp_path))
    context = quick_risk(spec)
    study = studies.study("risk")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                                  silence_logs=40) as cluster:
        remote = run_study(study, context, 4, 6, tmp_path / "cluster", cluster=cluster.scheduler_address, max_batch=2)
    local = run_study(study, context, 4, 6, tmp_path / "local", workers=1)
    assert remote == local


def test_bad_input_is_one_line_and_exit_2(tmp_path, capsys):
    spec = mm.write(tmp_path)
    done = cli("success", spec, "-o", tmp_path / "never", "--physics-rate", "300")
    assert done.returncode == 2 and "--physics-rate" in done.stderr and len(done.stderr.splitlines()) == 1
    for args, needle in ((["--runs", "0"], "--runs"), (["--risks", "0.1,x"], "--risks"),
                         (["--target-probability", "1.5"], "--target-probability"),
                         (["--physics-rate", "550"], "whole multiple")):
        capsys.readouterr()
        assert main(["montecarlo", "success", str(spec), "-o", str(tmp_path / "never"), *args]) == 2
        err = capsys.readouterr().err
        assert needle in err and len(err.splitlines()) == 1, err
    assert main(["montecarlo", "robustness", str(tmp_path / "nope.yaml"), "-o", str(tmp_path / "never")]) == 2
    assert "nope.yaml" in capsys.readouterr().err
    assert not (tmp_path / "never").exists()


def test_the_latency_study_flies_each_latency_on_the_same_vehicles_with_one_design(tmp_path):
    """Latency the design did not expect degrades the flight: the same Table I vehicles (paired samples),
    the same NLH∞ design, 0 and 80 ms of position-source latency."""
    spec = mm.write(tmp_path)
    out = tmp_path / "latency"
    assert main(["montecarlo", "latency", str(spec), "--runs", "2", "-o", str(out), "--workers", "1",
                 "--latencies", "0,0.08"]) == 0
    stored = json.loads((out / "summary.json").read_text())
    assert list(stored["sets"]) == ["latency@0ms", "latency@80ms"]
    rows = read_rows(out / "runs.csv", studies.study("latency").columns)
    by = {(r["set"], r["sample"]): r for r in rows}
    for sample in (0, 1):
        quick, late = by[("latency@0ms", sample)], by[("latency@80ms", sample)]
        assert quick["mass_kg"] == late["mass_kg"] and quick["planner_seed"] == late["planner_seed"]
        assert late["rms_error_m"] > 1.2 * quick["rms_error_m"], (quick["rms_error_m"], late["rms_error_m"])
    bad = cli("latency", spec, "--latencies", "0,fast", "-o", tmp_path / "bad")
    assert bad.returncode == 2 and "--latencies" in bad.stderr and not (tmp_path / "bad" / "runs.csv").exists()
