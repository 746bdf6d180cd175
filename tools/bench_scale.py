"""Benchmark the planner as the area grows: the whole ``flightops plan`` on tiled scenes and a survey site.

Scenes: ``missions/paper_sil.yaml`` tiled k x k (``flightops.planning.scenes.tiled_document``: the
workspace and the node budget x k^2, the obstacles repeated per tile, the same sensor radius) for
k = 1, 2, 4, 6, and ``missions/survey_100m.yaml`` (100 x 100 x 10 m, 30 obstacles, 99 % coverage,
battery sorties). Each plan is the whole command in a fresh interpreter (start-up, imports,
planning, writing the files), timed by wall clock, its peak memory the child's ``ru_maxrss``;
the per-stage times are the command's own (``--json``). The baseline in the same run is the same
scene planned with the paper's tour (``planner.tour: {ga: true, local_search: false}``, Alg. 7's
GA alone): its tour length against ours, and its tour-stage time. Goals (issue "Real areas"): 4x
in < 5 s, 6x in < 15 s, memory < 1 GB, the 100 m site in < 60 s. Run with ``nice``::

    nice .venv/bin/python tools/bench_scale.py [--tiles 1 2 4 6] [--json]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import yaml  # noqa: E402

from flightops.planning.scenes import tiled_document  # noqa: E402
from flightops.world import load_mission  # noqa: E402

GOALS_S = {4: 5.0, 6: 15.0, "survey_100m": 60.0}
MEMORY_GOAL_MB = 1024.0


def run_plan(spec_path: Path, out_dir: Path) -> dict:
    """``flightops plan`` in a fresh interpreter -> its summary, wall time (s) and peak memory (MB)."""
    start = time.perf_counter()
    child = subprocess.Popen([sys.executable, "-m", "flightops", "plan", str(spec_path), "-o", str(out_dir), "--json"],
                             cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL)
    output = child.stdout.read()
    _, status, usage = os.wait4(child.pid, 0)
    wall = time.perf_counter() - start
    child.stdout.close()
    if os.waitstatus_to_exitcode(status) != 0:
        raise RuntimeError(f"flightops plan {spec_path} failed")
    summary = json.loads(output)
    return {"summary": summary, "wall_s": wall, "peak_mb": usage.ru_maxrss / 1024.0}


def scene_row(label, document: dict, folder: Path) -> dict:
    spec_path = folder / f"{label}.yaml"
    spec_path.write_text(yaml.safe_dump(document))
    ours = run_plan(spec_path, folder / f"{label}-ours")
    paper_doc = json.loads(json.dumps(document))
    paper_doc.setdefault("planner", {})["tour"] = {"ga": True, "local_search": False}
    paper_doc.get("sensor", {}).pop("min_coverage", None)  # the same targets as ours without coverage targets
    if "min_coverage" in document.get("sensor", {}):
        ours_plain_doc = json.loads(json.dumps(document))
        ours_plain_doc["sensor"].pop("min_coverage")
        plain_path = folder / f"{label}-plain.yaml"
        plain_path.write_text(yaml.safe_dump(ours_plain_doc))
        plain = run_plan(plain_path, folder / f"{label}-plain")["summary"]
    else:
        plain = ours["summary"]
    paper_path = folder / f"{label}-paper.yaml"
    paper_path.write_text(yaml.safe_dump(paper_doc))
    paper = run_plan(paper_path, folder / f"{label}-paper")
    s, p = ours["summary"], paper["summary"]
    goal = GOALS_S.get(label)
    return {
        "scene": label, "nodes": s["roadmap_nodes"], "obstacles": len(document.get("obstacles") or []),
        "targets": s["targets"], "wall_s": ours["wall_s"], "peak_mb": ours["peak_mb"],
        "stages_s": {k: v for k, v in s["timings"].items() if k != "total"}, "planning_s": s["timings"]["total"],
        "coverage": s.get("coverage"), "sorties": s.get("sorties"), "duration_s": s["duration_s"],
        "tour_cost_m": plain["tour_cost_m"], "tour_method": plain.get("tour_method"),
        "paper_tour_cost_m": p["tour_cost_m"], "paper_tour_stage_s": p["timings"]["tour"],
        "paper_tour_ratio": p["tour_cost_m"] / plain["tour_cost_m"],
        "goal_s": goal, "meets_goal": None if goal is None else (ours["wall_s"] < goal and ours["peak_mb"] < MEMORY_GOAL_MB),
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tiles", type=int, nargs="+", default=[1, 2, 4, 6])
    parser.add_argument("--no-survey", action="store_true")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()

    base = load_mission(ROOT / "missions" / "paper_sil.yaml").document
    rows = []
    with tempfile.TemporaryDirectory() as folder:
        folder = Path(folder)
        run_plan(ROOT / "missions" / "paper_sil.yaml", folder / "warm")  # the numba cache, compiled once
        for k in args.tiles:
            rows.append(scene_row(k, tiled_document(base, k), folder))
        if not args.no_survey:
            survey = yaml.safe_load((ROOT / "missions" / "survey_100m.yaml").read_text())
            rows.append(scene_row("survey_100m", survey, folder))
    if args.json:
        print(json.dumps({"rows": rows, "memory_goal_mb": MEMORY_GOAL_MB}))
        return 0
    stages = list(rows[0]["stages_s"])
    print("flightops plan (whole command, fresh interpreter) as the area grows; paper = the GA alone for the tour")
    print("| scene | nodes | obstacles | targets | " + " | ".join(stages) + " | planning | command | peak MB | "
          "tour vs paper GA | goal |")
    print("|---" * (len(stages) + 9) + "|")
    for r in rows:
        goal = "" if r["goal_s"] is None else f"< {r['goal_s']:g} s: {'met' if r['meets_goal'] else 'NOT met'}"
        name = f"{r['scene']}x" if isinstance(r["scene"], int) else r["scene"]
        print(f"| {name} | {r['nodes']} | {r['obstacles']} | {r['targets']} | "
              + " | ".join(f"{r['stages_s'][k]:.2f}" for k in stages)
              + f" | {r['planning_s']:.2f} | {r['wall_s']:.2f} | {r['peak_mb']:.0f} | "
                f"{1 / r['paper_tour_ratio']:.2f}x of the GA's length (GA stage {r['paper_tour_stage_s']:.1f} s) | {goal} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
