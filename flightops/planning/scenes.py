"""Larger scenes made from a small one, for the planner's scaling benchmarks and tests.

:func:`tiled_document` repeats a mission's x-y footprint ``k`` times in x and in y: the workspace
grows ``k x k`` (same height), each obstacle appears once per tile (its name suffixed with the
tile), the roadmap's node budget grows ``k^2`` (the same density of nodes), and everything else
(sensor radius, limits, link distance, seed) stays, so that how a stage's cost grows with the
area is what the benchmark sees. The start stays where it was, in the first tile.
"""

from __future__ import annotations

import copy
from typing import Any

import numpy as np


def tiled_document(document: dict[str, Any], k: int, *, name: str | None = None) -> dict[str, Any]:
    """The mission ``document`` (a parsed spec, as :func:`flightops.world.parse_mission` takes) tiled ``k x k``.

    Parameters
    ----------
    document : a mission document (``MissionSpec.document`` or a parsed YAML file).
    k : tiles per side, >= 1 (1 returns a copy).
    name : the tiled mission's name; default ``NAME_kx``.
    """
    if k < 1:
        raise ValueError(f"k: expected tiles per side >= 1, got {k}")
    out = copy.deepcopy(document)
    out["name"] = name or f"{document['name']}_{k}x"
    centre = np.asarray(document["workspace"]["center"], dtype=float)
    half = np.asarray(document["workspace"]["half_extents"], dtype=float)
    size = 2.0 * half[:2]
    lower = centre[:2] - half[:2]
    new_half = half.copy()
    new_half[:2] = half[:2] * k
    new_centre = centre.copy()
    new_centre[:2] = lower + new_half[:2]
    out["workspace"] = {"center": new_centre.tolist(), "half_extents": new_half.tolist()}
    obstacles = []
    for i in range(k):
        for j in range(k):
            shift = np.array([i * size[0], j * size[1]])
            for ob in document.get("obstacles") or []:
                tile = copy.deepcopy(ob)
                points = np.asarray(ob["points"], dtype=float)
                points[:, :2] = points[:, :2] + shift
                tile["points"] = points.tolist()
                base = ob.get("name", "obstacle")
                tile["name"] = base if k == 1 else f"{base}_{i}_{j}"
                obstacles.append(tile)
    out["obstacles"] = obstacles
    planner = out.setdefault("planner", {})
    planner["nodes"] = int(planner.get("nodes", 150)) * k * k
    return out
