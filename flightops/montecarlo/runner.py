"""Run a Monte Carlo study's independent runs: locally on a process pool, or on a Dask cluster.

A study is a :class:`Study`: a name, a function that does run ``k`` from nothing but
``(context, seed, k)`` and returns one flat row of numbers and strings, and a list of result
columns. Reproducibility comes from the seed tree: run ``k`` of study ``S`` with seed ``s``
draws from ``numpy.random.default_rng(SeedSequence([s, crc32(S), k]))``, whatever machine, process
or order it runs in — so a local run, a cluster run and a ``--replay K`` agree exactly.

A study may also give a *batch* function that does several runs at once (the flights of a batch
share one vectorised simulator, :func:`flightops.sim.multi.fly_tables`). It must return, for
each index, exactly the row the run would have alone: run ``k``'s randomness comes from its own
index only, and every operation is row by row. The runner then sends batches of contiguous
indices to the workers (:func:`split_batches`), and a batch's rows are written when it ends.

Rows are appended to ``runs.csv`` as they finish (flushed at once), so an interrupted study
resumes where it stopped: ``resume=True`` reads the file and runs only the missing indices (a
batch cut short by the interruption is run again whole).
"""

from __future__ import annotations

import csv
import math
import os
import sys
import time
import zlib
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterable, Sequence

import numpy as np
from threadpoolctl import threadpool_limits

from flightops.errors import InputError

RUNS_FILE = "runs.csv"


#: ``batch(context, seed, indices, report) -> rows``: ``report(done)`` tells how many run
#: equivalents (a float, 0..len(indices)) of this batch are done so far.
BatchFunction = Callable[[Any, int, list, Callable[[float], None]], list]


@dataclass(frozen=True)
class Study:
    """One Monte Carlo study.

    run: ``run(context, seed, index) -> dict`` of the run's results (flat: numbers, bools,
    strings); must be a module-level function so it pickles to worker processes and clusters.
    None if the study has only a batch function (a run alone is then a batch of one).
    columns: the result keys, in CSV order (``run`` is prepended).
    batch: optional ``batch(context, seed, indices, report) -> [row per index]``, module level;
    row ``i`` must equal what run ``indices[i]`` gives alone (see the module docstring).
    max_batch: the largest batch the runner forms.
    """

    name: str
    run: Callable[[Any, int, int], dict] | None
    columns: tuple[str, ...]
    batch: BatchFunction | None = None
    max_batch: int = 64


def run_generator(study_name: str, seed: int, index: int) -> np.random.Generator:
    """The random generator of run ``index`` of ``study_name`` under ``seed``."""
    return np.random.default_rng(np.random.SeedSequence([int(seed), zlib.crc32(study_name.encode()), int(index)]))


def _checked(study: Study, index: int, row: dict) -> dict:
    missing = [c for c in study.columns if c not in row]
    if missing:
        raise RuntimeError(f"study {study.name}: run {index} returned no {missing}")
    return {"run": index, **{c: row[c] for c in study.columns}}


def _call(study: Study, context: Any, seed: int, index: int) -> dict:
    if study.run is None:
        return _call_batch(study, context, seed, [index])[0]
    with threadpool_limits(limits=1):
        return _checked(study, index, study.run(context, seed, index))


def _call_batch(study: Study, context: Any, seed: int, indices: list[int], channel=None, tag: int = 0) -> list[dict]:
    """Run a batch (or, without a batch function, its runs one by one); ``channel`` gets (tag, done).

    The work runs with the BLAS library on one thread: a multi-threaded BLAS may split a product
    differently with another thread count, and a Dask worker or a pool process sets its own (Dask
    sets 1), so the same run would differ in its last bits between a local and a cluster run
    (seen on an AMD EPYC machine with OpenBLAS). The runs are parallel across processes anyway.
    """
    with threadpool_limits(limits=1):
        return _call_batch_here(study, context, seed, indices, channel, tag)


def _call_batch_here(study: Study, context: Any, seed: int, indices: list[int], channel, tag: int) -> list[dict]:
    indices = [int(k) for k in indices]

    def report(done: float) -> None:
        if channel is not None:
            channel.put((tag, float(done)))

    if study.batch is None:
        rows = []
        for j, k in enumerate(indices):
            rows.append(_call(study, context, seed, k))
            report(j + 1)
        return rows
    rows = study.batch(context, seed, indices, report)
    if len(rows) != len(indices):
        raise RuntimeError(f"study {study.name}: a batch of {len(indices)} runs returned {len(rows)} rows")
    return [_checked(study, k, row) for k, row in zip(indices, rows)]


def split_batches(indices: Sequence[int], workers: int, max_batch: int) -> list[list[int]]:
    """Contiguous batches of ``indices``: a multiple of ``workers`` of them, none above ``max_batch``.

    A multiple of the worker count keeps every worker busy to the end (as far as the runs cost
    alike); contiguous indices keep ``runs.csv`` in order and a resumed study's gaps few.
    """
    indices = list(indices)
    if not indices:
        return []
    workers = max(1, int(workers))
    count = workers * math.ceil(len(indices) / (workers * max(1, int(max_batch))))
    count = min(count, len(indices))
    return [[int(k) for k in part] for part in np.array_split(np.asarray(indices), count) if len(part)]


def read_rows(path: Path, columns: Sequence[str]) -> list[dict]:
    """The rows of a runs file, typed back to numbers where they are numbers."""
    if not path.exists():
        return []
    with path.open(newline="") as handle:
        reader = csv.DictReader(handle)
        expected = ["run", *columns]
        if reader.fieldnames != expected:
            raise InputError(str(path), "header", "the columns " + ",".join(expected) + " (a run file of this study)",
                             ",".join(reader.fieldnames or []))
        rows = []
        for line in reader:
            if None in line.values() or None in line:
                break  # a row cut short by a kill: ignore it, it will be run again
            rows.append({k: _typed(v) for k, v in line.items()})
    return rows


def _typed(text: str) -> Any:
    if text in ("True", "False"):
        return text == "True"
    try:
        value = int(text)
        return value
    except ValueError:
        pass
    try:
        return float(text)
    except ValueError:
        return text


class _RowWriter:
    """Appends rows to the runs file, one flushed line each."""

    def __init__(self, path: Path, columns: Sequence[str]):
        self.path = path
        new = not path.exists() or path.stat().st_size == 0
        if not new:
            _truncate_partial_last_line(path)
        self.handle = path.open("a", newline="")
        self.writer = csv.DictWriter(self.handle, fieldnames=["run", *columns])
        if new:
            self.writer.writeheader()
            self.handle.flush()

    def write(self, row: dict) -> None:
        self.writer.writerow({k: _format(v) for k, v in row.items()})
        self.handle.flush()
        os.fsync(self.handle.fileno())

    def close(self) -> None:
        self.handle.close()


def _format(value: Any) -> Any:
    if isinstance(value, (float, np.floating)):
        return repr(float(value))
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, np.bool_):
        return bool(value)
    return value


def _truncate_partial_last_line(path: Path) -> None:
    data = path.read_bytes()
    if data and not data.endswith(b"\n"):
        path.write_bytes(data[: data.rfind(b"\n") + 1])


def run_study(study: Study, context: Any, runs: int, seed: int, out_dir: str | Path, *, resume: bool = False,
              workers: int | None = None, cluster: str | None = None, max_batch: int | None = None,
              progress: Callable[[float, int], None] | None = None) -> list[dict]:
    """Run ``runs`` independent runs; return all rows (old and new), sorted by run index.

    Parameters
    ----------
    workers
        Local processes; default all cores. 1 runs in this process (no pickling).
    cluster
        The address of an existing Dask distributed scheduler (``tcp://host:8786``): the runs go
        there instead, with no other change.
    max_batch
        The largest batch for a study with a batch function (default ``study.max_batch``).
    progress
        Called with (runs done, total) as runs finish; with a batch function also during a
        batch (a fraction of a run, from the batch's own reports; locally only).
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    path = out / RUNS_FILE
    if path.exists() and not resume:
        raise InputError(str(path), "", "an empty output folder, or --resume to continue the study there",
                         "a previous study's runs")
    done_rows = read_rows(path, study.columns) if resume else []
    done = {row["run"] for row in done_rows}
    todo = [k for k in range(runs) if k not in done]
    writer = _RowWriter(path, study.columns)
    new_rows: list[dict] = []
    total = runs
    count = len(done & set(range(runs)))
    partial: dict[int, float] = {}
    if progress:
        progress(count, total)

    def on_partial(tag: int, value: float) -> None:
        partial[tag] = value
        if progress:
            progress(count + sum(partial.values()), total)

    try:
        for tag, rows in _execute(study, context, seed, todo, workers, cluster, max_batch, on_partial):
            partial.pop(tag, None)
            for row in rows:
                writer.write(row)
                new_rows.append(row)
            count += len(rows)
            if progress:
                progress(count + sum(partial.values()), total)
    finally:
        writer.close()
    rows = [r for r in done_rows if r["run"] < runs] + new_rows
    return sorted(rows, key=lambda r: r["run"])


def _execute(study: Study, context: Any, seed: int, indices: list[int], workers: int | None,
             cluster: str | None, max_batch: int | None,
             on_partial: Callable[[int, float], None]) -> Iterable[tuple[int, list[dict]]]:
    """(tag, rows) as each batch (or run) ends; ``on_partial(tag, done)`` during a batch (not on a cluster)."""
    if not indices:
        return
    limit = max_batch or study.max_batch
    if cluster:
        yield from _execute_dask(study, context, seed, indices, cluster, limit)
        return
    workers = workers or os.cpu_count() or 1
    batches = split_batches(indices, workers, limit) if study.batch else [[k] for k in indices]
    if workers <= 1:
        channel = _DirectChannel(on_partial)
        for tag, chunk in enumerate(batches):
            rows = _call_batch(study, context, seed, chunk, channel, tag) if study.batch else \
                [_call(study, context, seed, chunk[0])]
            yield tag, rows
        return
    if study.batch:
        yield from _execute_pool_batches(study, context, seed, batches, workers, on_partial)
        return
    # A bounded number of runs in flight keeps memory flat and results streaming in.
    with ProcessPoolExecutor(max_workers=workers) as pool:
        pending = {}
        queue = iter(enumerate(batches))
        for tag, chunk in queue:
            pending[pool.submit(_call, study, context, seed, chunk[0])] = tag
            if len(pending) >= 2 * workers:
                break
        while pending:
            finished, _ = wait(pending, return_when=FIRST_COMPLETED)
            for future in finished:
                tag = pending.pop(future)
                yield tag, [future.result()]
                nxt = next(queue, None)
                if nxt is not None:
                    pending[pool.submit(_call, study, context, seed, nxt[1][0])] = nxt[0]


class _DirectChannel:
    """The in-process stand-in for a queue: a report goes straight to ``on_partial``."""

    def __init__(self, on_partial: Callable[[int, float], None]):
        self.on_partial = on_partial

    def put(self, item: tuple[int, float]) -> None:
        self.on_partial(*item)


def _execute_pool_batches(study: Study, context: Any, seed: int, batches: list[list[int]], workers: int,
                          on_partial: Callable[[int, float], None]) -> Iterable[tuple[int, list[dict]]]:
    """Batches on a process pool, with their progress reports through a managed queue."""
    import multiprocessing
    import queue as queue_module

    with multiprocessing.Manager() as manager, ProcessPoolExecutor(max_workers=workers) as pool:
        channel = manager.Queue()
        pending = {}
        waiting = iter(enumerate(batches))
        for tag, chunk in waiting:
            pending[pool.submit(_call_batch, study, context, seed, chunk, channel, tag)] = tag
            if len(pending) >= 2 * workers:
                break
        while pending:
            finished, _ = wait(pending, timeout=0.5, return_when=FIRST_COMPLETED)
            while True:
                try:
                    tag, done = channel.get_nowait()
                except queue_module.Empty:
                    break
                if tag in pending.values():
                    on_partial(tag, done)
            for future in finished:
                tag = pending.pop(future)
                yield tag, future.result()
                nxt = next(waiting, None)
                if nxt is not None:
                    pending[pool.submit(_call_batch, study, context, seed, nxt[1], channel, nxt[0])] = nxt[0]


def _execute_dask(study: Study, context: Any, seed: int, indices: list[int], address: str,
                  max_batch: int) -> Iterable[tuple]:
    try:
        from distributed import Client, as_completed
    except ImportError:  # pragma: no cover - distributed is a dependency
        raise InputError("--cluster", "", "the 'distributed' package installed (pip install distributed)") from None
    try:
        client = Client(address, timeout=10)
    except (OSError, TimeoutError) as exc:
        raise InputError("--cluster", "", f"a reachable Dask scheduler at {address}", str(exc)) from None
    try:
        scattered = client.scatter(context, broadcast=True) if context is not None else None
        if study.batch:
            slots = max(1, sum(client.nthreads().values()))
            batches = split_batches(indices, slots, max_batch)
            futures = {client.submit(_call_batch, study, scattered, seed, chunk, None, tag, pure=False): tag
                       for tag, chunk in enumerate(batches)}
            for future in as_completed(list(futures)):
                yield futures[future], future.result()
        else:
            futures = {client.submit(_call, study, scattered, seed, k, pure=False): k for k in indices}
            for future in as_completed(list(futures)):
                yield futures[future], [future.result()]
    finally:
        client.close()


class ProgressBar:
    """Runs done, rate and time left: tqdm on a terminal, a line every 10 % otherwise."""

    def __init__(self, desc: str, enabled: bool = True):
        self.desc = desc
        self.enabled = enabled
        self.bar = None
        self.start = time.monotonic()
        self.first: float | None = None
        self.last_decile = -1

    def __call__(self, done: float, total: int) -> None:
        if not self.enabled:
            return
        if self.first is None:
            self.first = done  # runs already done (a resumed study) do not count for the rate
        if sys.stderr.isatty():
            if self.bar is None:
                from tqdm import tqdm

                self.bar = tqdm(total=total, initial=done, desc=self.desc, unit="run", file=sys.stderr,
                                bar_format="{l_bar}{bar}| {n:.1f}/{total} [{elapsed}<{remaining}, {rate_fmt}]")
            else:
                self.bar.update(done - self.bar.n)
            return
        decile = int(10 * done / max(total, 1))
        if decile != self.last_decile:
            self.last_decile = decile
            print(self.line(done, total), file=sys.stderr, flush=True)

    def line(self, done: float, total: int) -> str:
        """``desc: done/total runs, rate, time left`` (the non-terminal form)."""
        elapsed = time.monotonic() - self.start
        rate = (done - (self.first or 0.0)) / elapsed if elapsed > 0 else 0.0
        left = f", {(total - done) / rate:.0f} s left" if rate > 0 and done < total else ""
        return f"{self.desc}: {done:.0f}/{total} runs, {elapsed:.0f} s, {rate:.2f} runs/s{left}"

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def mean_ci(values: Sequence[float], confidence: float = 0.95) -> dict:
    """Mean with a Student-t confidence interval; std, median, 5/95 percentiles, min and max.

    Values that are not finite numbers (an empty cell of a run that did not fly) are left out.
    """
    from scipy import stats

    data = np.asarray([v for v in values if isinstance(v, (int, float)) and not isinstance(v, bool)
                       and math.isfinite(v)], dtype=float)
    if data.size == 0:
        return {"n": 0, "mean": None, "ci_low": None, "ci_high": None}
    mean = float(data.mean())
    if data.size > 1:
        sem = float(data.std(ddof=1) / math.sqrt(data.size))
        half = float(stats.t.ppf(0.5 + confidence / 2, data.size - 1) * sem)
    else:
        half = math.nan
    return {"n": int(data.size), "mean": mean, "ci_low": mean - half, "ci_high": mean + half,
            "std": float(data.std(ddof=1)) if data.size > 1 else 0.0, "median": float(np.median(data)),
            "p05": float(np.percentile(data, 5)), "p95": float(np.percentile(data, 95)),
            "min": float(data.min()), "max": float(data.max())}


def proportion_ci(successes: int, trials: int, confidence: float = 0.95) -> dict:
    """A proportion with its Wilson score interval (sound at 0 % and 100 %, unlike the normal one)."""
    from scipy import stats

    if trials == 0:
        return {"n": 0, "rate": None, "ci_low": None, "ci_high": None}
    z = float(stats.norm.ppf(0.5 + confidence / 2))
    p = successes / trials
    denom = 1 + z * z / trials
    centre = (p + z * z / (2 * trials)) / denom
    half = z * math.sqrt(p * (1 - p) / trials + z * z / (4 * trials * trials)) / denom
    # At 0 and n successes the bound is exactly 0 (or 1); the formula's rounding could put it a hair inside.
    low = 0.0 if successes == 0 else min(p, max(0.0, centre - half))
    high = 1.0 if successes == trials else max(p, min(1.0, centre + half))
    return {"n": trials, "successes": successes, "rate": p, "ci_low": low, "ci_high": high}
