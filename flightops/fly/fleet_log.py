"""The fleet log: JSON lines, one record a line, readable to the point of a crash.

``NAME-STAMP-fleet-sim/fleet.jsonl`` beside the vehicles' own MCAP logs. The first record is the
manifest (``{"kind": "manifest", "t": 0, "document": ...}``), then the fleet's events in the order
they happened, each ``{"kind": ..., "t": fleet time s, ...}``: ``start``, ``takeoff``, ``mission``,
``stop`` (a vehicle held or landed on its own), ``hold``, ``resume``, ``land``, ``landed``,
``interrupt``, ``separation`` (per pair, at the end: the least distances flown and when) and ``end``.
Each record is written whole with one ``write`` on a file opened for appending and flushed to the
disk (fsync) at once, so a crash loses at most the record being written, and :func:`read_fleet_log`
skips a torn last line. JSON lines, not MCAP: the fleet's records are few and a person reads them.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

FLEET_LOG_FORMAT = "flightops-fleet-log/1"


def _plain(value):
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if hasattr(value, "tolist"):
        return _plain(value.tolist())
    return value


class FleetLog:
    """Append records to ``path`` (created with its folder)."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._fd = os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o644)

    def write(self, kind: str, t: float, **fields) -> None:
        if self._fd is None:
            return
        record = {"kind": kind, "t": round(float(t), 4), **_plain(fields)}
        os.write(self._fd, (json.dumps(record, allow_nan=False) + "\n").encode())
        os.fsync(self._fd)

    def close(self) -> None:
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None


def read_fleet_log(path: str | Path) -> list[dict]:
    """The records of a fleet log; a torn last line (a crash while writing it) is left out."""
    records = []
    for line in Path(path).read_text().splitlines():
        try:
            records.append(json.loads(line))
        except json.JSONDecodeError:
            break
    return records
