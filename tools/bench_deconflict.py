"""Benchmark the deconfliction alone: the pruned search against the plain one, on one fleet's flights.

The fleet is the 4x scene of "Real areas" (``missions/paper_sil.yaml`` tiled 4 x 4 by
``flightops.planning.scenes.tiled_document``, as ``tools/bench_fleet.py``) with ``--vehicles`` vehicles at the
default homes, seed 0. Its flights (each vehicle's sorties, as :func:`~flightops.planning.fleet.plan_fleet` hands
them to :func:`~flightops.planning.deconfliction.deconflict`) are captured once (cached in ``--cache``) and then
deconflicted by both searches in this process: ``prune=False`` (every offset, the whole fleet's check each time)
and ``prune=True`` (:mod:`flightops.planning.ground_conflicts`). Prints each one's time, outcome (the offsets, or
the refusal's first line) and the ratio; ``--json`` prints them as one JSON object. Run with ``nice``::

    nice .venv/bin/python tools/bench_deconflict.py [--vehicles 4] [--json]
"""

from __future__ import annotations

import argparse
import json
import pickle
import sys
import time
from pathlib import Path
from unittest import mock

import yaml

from flightops.errors import PlanningError
from flightops.planning import deconfliction as dc
from flightops.planning.fleet import plan_fleet
from flightops.planning.scenes import tiled_document
from flightops.world import load_mission

ROOT = Path(__file__).resolve().parents[1]


class _Captured(Exception):
    pass


def captured_flights(vehicles: int, folder: Path) -> tuple:
    """(args, kwargs) of the fleet's deconflict call, planned once and cached under ``folder``."""
    cache = folder / f"deconflict_4x_{vehicles}.pickle"
    if cache.exists():
        return pickle.loads(cache.read_bytes())
    document = tiled_document(yaml.safe_load((ROOT / "missions" / "paper_sil.yaml").read_text()), 4)
    document["vehicles"] = vehicles
    folder.mkdir(parents=True, exist_ok=True)
    scene = folder / f"paper_sil_4x_{vehicles}.yaml"
    scene.write_text(yaml.safe_dump(document))
    seen = {}

    def capture(*args, rescue=None, **kwargs):  # the offsets alone: the holds' rescue is not compared
        seen["call"] = (args, kwargs)
        raise _Captured

    with mock.patch.object(dc, "deconflict", capture):
        try:
            plan_fleet(load_mission(scene), seed=0)
        except _Captured:
            pass
    cache.write_bytes(pickle.dumps(seen["call"]))
    return seen["call"]


def timed(args, kwargs, prune: bool) -> dict:
    started = time.perf_counter()
    try:
        offsets, approach = dc.deconflict(*args, **{**kwargs, "prune": prune})
        outcome = {"offsets_s": offsets, "closest_horizontal_m": approach.horizontal}
    except PlanningError as error:
        outcome = {"refused": str(error)}
    return {"seconds": time.perf_counter() - started, **outcome}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--vehicles", type=int, default=4)
    parser.add_argument("--cache", type=Path, default=Path("/tmp/flightops_bench_deconflict"))
    parser.add_argument("--json", action="store_true")
    parser.add_argument("--pruned-only", action="store_true", help="skip the plain search (minutes on a refusal)")
    options = parser.parse_args(argv)
    args, kwargs = captured_flights(options.vehicles, options.cache)
    pruned = timed(args, kwargs, True)
    plain = pruned if options.pruned_only else timed(args, kwargs, False)
    same = plain.get("offsets_s") == pruned.get("offsets_s") and ("refused" in plain) == ("refused" in pruned)
    result = {"vehicles": options.vehicles, "plain": None if options.pruned_only else plain, "pruned": pruned,
              "same_outcome": None if options.pruned_only else same,
              "ratio": None if options.pruned_only else plain["seconds"] / max(pruned["seconds"], 1e-9)}
    if options.json:
        print(json.dumps(result))
    else:
        for name in ("plain", "pruned"):
            r = result[name]
            if r is None:
                continue
            what = r["offsets_s"] if "offsets_s" in r else r["refused"]
            print(f"{name}: {r['seconds']:.2f} s: {what}", file=sys.stderr)
        if not options.pruned_only:
            print(f"same outcome: {same}; plain / pruned = {result['ratio']:.1f}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
