"""Post-flight review: metrics, a rerun recording with its blueprint, and PNG plots.

:func:`review_logs` is what ``flightops review`` calls; :mod:`flightops.review.metrics` holds the
metric definitions as pure functions over arrays (reused by the simulator and Monte Carlo).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

from flightops.atomic import write_atomic
from flightops.console import to_json


@dataclass(frozen=True)
class ReviewResult:
    """What a review produced: the metrics per flight, the recording and the report files."""

    metrics: list[dict]
    rrd: Path | None
    report_files: list[Path]


def _names(paths: list[Path]) -> list[str]:
    names, seen = [], {}
    for path in paths:
        base = path.stem
        seen[base] = seen.get(base, 0) + 1
        names.append(base if seen[base] == 1 else f"{base}_{seen[base]}")
    return names


def is_ulog(path) -> bool:
    """A PX4 ULog by its name (``.ulg``), as PX4 and Flight Review name them."""
    return Path(path).suffix.lower() == ".ulg"


def load_flights(paths) -> list:
    """Read each log (our MCAP or a PX4 ULog). A ULog given beside an MCAP log is taken for the
    vehicle's own record of the same flight: it is put on the first MCAP log's mission time and
    plan frame (:func:`flightops.flightlog.alignment.aligned`), so the two overlay."""
    from flightops.flightlog.alignment import aligned
    from flightops.flightlog.reader import read_log
    from flightops.flightlog.ulog import read_ulog

    logs = [read_ulog(p) if is_ulog(p) else read_log(p) for p in paths]
    ground = next((log for p, log in zip(paths, logs) if not is_ulog(p)), None)
    if ground is None:
        return logs
    return [aligned(log, ground) if is_ulog(p) else log for p, log in zip(paths, logs)]


def write_rrd_atomically(rrd, write):
    """Call ``write(path)`` with a temporary file beside ``rrd`` (or None without ``rrd``), then rename it
    to ``rrd``: a crash never leaves a half-written recording. Returns ``rrd`` as a Path (or None)."""
    rrd_path = Path(rrd) if rrd is not None else None
    tmp = None
    if rrd_path is not None:
        rrd_path.parent.mkdir(parents=True, exist_ok=True)
        tmp = rrd_path.with_name(f".{rrd_path.name}.{os.getpid()}.tmp")
    try:
        write(tmp)
        if tmp is not None:
            os.replace(tmp, rrd_path)
    finally:
        if tmp is not None and tmp.exists():
            tmp.unlink()
    return rrd_path


def review_logs(paths, rrd=None, *, spawn: bool = False, report_dir=None, viewer: str | None = None,
                html=None) -> ReviewResult:
    """Review one or more flight logs (overlaid in one recording and one metrics table).

    Parameters
    ----------
    paths
        Flight logs: ours (``.mcap``) and PX4 ULogs (``.ulg``), see :func:`load_flights`.
    rrd
        The rerun recording to write (``.rrd``); None writes none (with ``spawn`` the viewer
        still gets the recording).
    spawn
        Start a rerun viewer and stream the recording to it.
    viewer
        Stream the recording to a viewer already open (HOST:PORT or a rerun gRPC URL).
    html
        Write the review as one self-contained HTML page there (:mod:`flightops.review.html`).
    report_dir
        Write ``metrics.json`` and PNG plots there.

    Raises
    ------
    InputError
        A log is missing, empty, not MCAP (or ULog) or not a flight log, or a ULog does not match
        the MCAP log beside it. Nothing is written then.
    """
    from flightops.review.analysis import analyse

    paths = [Path(p) for p in paths]
    flights = [analyse(log, name) for log, name in zip(load_flights(paths), _names(paths))]
    rrd_path = None
    if rrd is not None or spawn or viewer is not None:
        from flightops.review.recording import write_recording

        rrd_path = write_rrd_atomically(rrd, lambda tmp: write_recording(flights, tmp, spawn=spawn, viewer=viewer))
    files: list[Path] = []
    table = [f.metrics for f in flights]
    pngs = None
    if report_dir is not None or html is not None:
        from flightops.review.plots import plot_pngs

        pngs = plot_pngs(flights)
    if report_dir is not None:
        folder = Path(report_dir)
        files.append(write_atomic(folder / "metrics.json", to_json({"flights": table}, indent=2) + "\n"))
        files.extend(write_atomic(folder / name, data) for name, data in pngs.items())
    if html is not None:
        from flightops.review.html import render_html

        files.append(write_atomic(Path(html), render_html(flights, table, pngs)))
    return ReviewResult(metrics=table, rrd=rrd_path, report_files=files)
