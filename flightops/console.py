"""Human and machine output for the CLI, and progress bars.

DESIGN.md's convention: a command that reports figures prints them for a person on stdout, or,
with ``--json``, as exactly one JSON object on stdout while the human text goes to stderr.
Long work shows a progress bar on a terminal and stays quiet when stderr is not one.
"""

from __future__ import annotations

import json
import math
import sys
from typing import Any, Iterable, Iterator, TypeVar

import numpy as np

T = TypeVar("T")


def _jsonable(value: Any) -> Any:
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        if value.dtype.kind in "iub" or (value.dtype.kind == "f" and np.isfinite(value).all()):
            return value.tolist()  # plain numbers already: no need to walk them one by one
        return _jsonable(value.tolist())
    if isinstance(value, (np.integer,)):
        return int(value)
    if isinstance(value, (np.floating, float)):
        value = float(value)
        return value if math.isfinite(value) else None
    if isinstance(value, np.bool_):
        return bool(value)
    if hasattr(value, "__fspath__"):
        return str(value)
    return value


def to_json(data: Any, indent: int | None = None) -> str:
    """JSON text for ``data``; numpy values become plain numbers, NaN and inf become null."""
    return json.dumps(_jsonable(data), indent=indent, sort_keys=False, allow_nan=False)


class Console:
    """Where a command's output goes, according to ``--json``."""

    def __init__(self, as_json: bool = False):
        self.as_json = as_json

    def say(self, text: str = "") -> None:
        """Human text: stdout normally, stderr under ``--json``."""
        stream = sys.stderr if self.as_json else sys.stdout
        print(text, file=stream, flush=True)

    def result(self, data: dict) -> None:
        """The command's figures as one JSON object on stdout (only under ``--json``)."""
        if self.as_json:
            sys.stdout.write(to_json(data) + "\n")
            sys.stdout.flush()

    def warn(self, text: str) -> None:
        print(f"warning: {text}", file=sys.stderr, flush=True)


def progress(iterable: Iterable[T], total: int | None = None, desc: str = "", unit: str = "it") -> Iterator[T]:
    """Wrap ``iterable`` in a progress bar when stderr is a terminal; otherwise pass it through."""
    if not sys.stderr.isatty():
        yield from iterable
        return
    from tqdm import tqdm

    yield from tqdm(iterable, total=total, desc=desc, unit=unit, file=sys.stderr, leave=False)
