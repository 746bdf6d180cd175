"""Benchmark the tour solver against LKH (elkai) and fast-tsp, and the paper's GA alone.

Random 3-D instances of 30, 100, 250 and 500 targets plus a start in a 10 m cube, closed tours
(the planner's return-to-home). The peers get integer millimetres (elkai: LKH-3 is much worse on
float metres; fast-tsp takes uint16 only), and their tours are costed back in metres. Ours is
``solve_order`` as the planner calls it by default (``planner.tour.ga: auto``: the GA up to
``GA_AUTO_TARGETS`` targets, the nearest-neighbour tour above, then the compiled 2-opt / Or-opt
search); "GA alone" is ``local=False``, the paper's Alg. 7. Figures per size, all measured in the same run:
our gap to the best peer tour (%, mean and worst over the instances), the GA alone's gap, and
the times (s, median) of ours, elkai and fast-tsp. Goals (issue "Real areas"): within 1 % of the
LKH-quality reference at 100 targets in <= 100 ms, within 2 % at 500 in <= 2 s. Run with ``nice``::

    nice .venv/bin/python tools/bench_tour.py [--instances 5] [--json]
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from flightops.planning.planner import GA_AUTO_TARGETS  # noqa: E402
from flightops.planning.tour import solve_order, tour_cost  # noqa: E402

GOALS = {100: (1.0, 0.1), 500: (2.0, 2.0)}  # targets: (gap %, seconds)


def cycle_cost(distances, cycle):
    cycle = list(cycle)
    return float(sum(distances[a, b] for a, b in zip(cycle, cycle[1:] + cycle[:1])))


def main() -> int:
    import elkai
    import fast_tsp

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[30, 100, 250, 500])
    parser.add_argument("--instances", type=int, default=5)
    parser.add_argument("--fast-tsp-budget", type=float, default=1.0, help="fast-tsp's time budget, s")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()

    warm = np.random.default_rng(0).uniform(0, 10, (40, 3))
    solve_order(np.linalg.norm(warm[:, None] - warm[None], axis=2), np.random.default_rng(0))  # numba cache load

    figures = {}
    for n in args.sizes:
        gaps, ga_gaps, ours_t, elkai_t, fast_t = [], [], [], [], []
        for instance in range(args.instances):
            rng = np.random.default_rng(1000 * n + instance)
            points = rng.uniform(0.0, 10.0, (n + 1, 3))
            distances = np.linalg.norm(points[:, None] - points[None], axis=2)
            millimetres = np.rint(distances * 1000.0).astype(int)

            start = time.perf_counter()
            ours = solve_order(distances, np.random.default_rng(instance), return_home=True,
                               ga=n <= GA_AUTO_TARGETS)  # what the planner runs (planner.tour.ga: auto)
            ours_t.append(time.perf_counter() - start)
            ours_cost = tour_cost(distances, ours.order, True)
            ga = solve_order(distances, np.random.default_rng(instance), return_home=True, local=False)

            start = time.perf_counter()
            lkh = elkai.DistanceMatrix(millimetres.tolist()).solve_tsp(runs=10)
            elkai_t.append(time.perf_counter() - start)
            lkh_cost = cycle_cost(distances, lkh[:-1] if lkh[0] == lkh[-1] else lkh)

            start = time.perf_counter()
            fast = fast_tsp.find_tour(millimetres.tolist(), args.fast_tsp_budget)
            fast_t.append(time.perf_counter() - start)
            fast_cost = cycle_cost(distances, fast)

            reference = min(lkh_cost, fast_cost)
            gaps.append(100.0 * (ours_cost / reference - 1.0))
            ga_gaps.append(100.0 * (ga.cost / reference - 1.0))
        gap_goal, time_goal = GOALS.get(n, (None, None))
        figures[str(n)] = {
            "gap_percent_mean": statistics.mean(gaps), "gap_percent_worst": max(gaps),
            "ga_alone_gap_percent_mean": statistics.mean(ga_gaps),
            "ours_s": statistics.median(ours_t), "elkai_s": statistics.median(elkai_t),
            "fast_tsp_s": statistics.median(fast_t),
            "time_ratio_ours_to_elkai": statistics.median(ours_t) / statistics.median(elkai_t),
            "goal": None if gap_goal is None else {"gap_percent": gap_goal, "seconds": time_goal,
                                                   "met": max(gaps) <= gap_goal and max(ours_t) <= time_goal},
        }
    if args.json:
        print(json.dumps({"instances": args.instances, "sizes": figures}))
    else:
        print(f"tour: ours (GA up to {GA_AUTO_TARGETS} targets, then the compiled 2-opt/Or-opt search) against the better of elkai (LKH-3, 10 runs, mm) and "
              f"fast-tsp ({args.fast_tsp_budget:g} s budget), {args.instances} random 3-D instances per size")
        for n, f in figures.items():
            goal = f["goal"]
            goal_text = (f"; goal <= {goal['gap_percent']:g} % in <= {goal['seconds']:g} s: "
                         f"{'met' if goal['met'] else 'NOT met'}") if goal else ""
            print(f"  {n:>4} targets: gap mean {f['gap_percent_mean']:.2f} %, worst {f['gap_percent_worst']:.2f} % "
                  f"(the GA alone {f['ga_alone_gap_percent_mean']:.0f} %); time ours {1000 * f['ours_s']:.0f} ms, "
                  f"elkai {1000 * f['elkai_s']:.0f} ms, fast-tsp {1000 * f['fast_tsp_s']:.0f} ms "
                  f"(ours/elkai {f['time_ratio_ours_to_elkai']:.2f}x){goal_text}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
