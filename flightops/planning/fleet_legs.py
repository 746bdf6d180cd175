"""The legs from each fleet vehicle's home to every target and back, for the allocation (:func:`.fleet.plan_fleet`, step 3).

Each leg is a whole route plan (the roadmap's shortest path, shortcut, the Theorem 1 trajectory with its
clearance check: :func:`~flightops.planning.planner.route_plan`), and the allocation needs one from every
home to every target and one back, for every vehicle whose home or limits differ: ``2 N T`` plans. On the
4x scene of "Real areas" (251 targets) four vehicles' 2008 legs were 86 % of the fleet's planning.

The legs are independent of each other, so with ``workers > 1`` they are planned in forked worker
processes. Each worker runs the same code on the same inputs as the serial loop, so a leg's duration is
the same number whichever process planned it and in whatever order; only the time differs. A process
that is itself a worker (a Monte Carlo run planning its fleet) plans them serially, as does a platform
without ``fork``.
"""

from __future__ import annotations

import multiprocessing
import os
from concurrent.futures import ProcessPoolExecutor
from typing import Callable, Hashable, Sequence

#: fewer legs than this are planned in this process: forking costs more than it saves
MIN_PARALLEL_LEGS = 32

_JOB: tuple[Callable[[Hashable], float], list] | None = None  # set before forking; the workers read it


def _plan_one(index: int) -> float:
    plan_leg, keys = _JOB
    return plan_leg(keys[index])


def default_workers() -> int:
    """The cores this process may run on."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not Linux
        return max(1, os.cpu_count() or 1)


def _parallel_allowed(workers: int, count: int) -> bool:
    return (workers > 1 and count >= MIN_PARALLEL_LEGS and multiprocessing.parent_process() is None
            and "fork" in multiprocessing.get_all_start_methods())


def leg_durations(keys: Sequence[Hashable], plan_leg: Callable[[Hashable], float], workers: int = 1,
                  progress: Callable[[int, int], None] | None = None) -> dict:
    """``{key: plan_leg(key)}`` for every distinct key, planned by up to ``workers`` processes.

    ``plan_leg`` may be a closure: the workers are forked, so they inherit it and only the keys' indices
    and the durations cross between processes. ``progress(done, total)`` is called as legs finish.
    """
    global _JOB
    unique = list(dict.fromkeys(keys))
    total = len(unique)
    durations: dict = {}
    if not _parallel_allowed(workers, total):
        for done, key in enumerate(unique, 1):
            durations[key] = plan_leg(key)
            if progress is not None:
                progress(done, total)
        return durations
    _JOB = (plan_leg, unique)
    try:
        chunk = max(1, total // (8 * workers))
        with ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("fork")) as pool:
            for done, (key, duration) in enumerate(zip(unique, pool.map(_plan_one, range(total), chunksize=chunk)),
                                                   1):
                durations[key] = duration
                if progress is not None:
                    progress(done, total)
    finally:
        _JOB = None
    return durations
