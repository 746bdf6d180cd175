"""Typed reading of one YAML document's mappings, with errors that name the file and the field.

Shared by the mission spec (:mod:`flightops.world`) and the vehicle profile files
(:mod:`flightops.vehicle.profile_files`): every value is checked for its type and range as it is
read, an unknown field is refused, and :attr:`SpecReader.document` collects what was read with the
defaults filled in (echoed into plan files).
"""

from __future__ import annotations

import math
import re
from typing import Any

import numpy as np

from flightops.errors import InputError

#: The default of a field that must be present.
REQUIRED = object()


def _frozen(values: Any) -> np.ndarray:
    array = np.array(values, dtype=float)
    array.flags.writeable = False
    return array


class SpecReader:
    """Typed access to one mapping of the spec, with messages that name file and field."""

    def __init__(self, source: str, mapping: Any, path: str, allowed: tuple[str, ...]):
        self.source = source
        self.path = path
        if not isinstance(mapping, dict):
            raise InputError(source, path or "(top level)", "a mapping of fields", mapping)
        unknown = [k for k in mapping if k not in allowed]
        if unknown:
            where = f"{path}.{unknown[0]}" if path else str(unknown[0])
            raise InputError(source, where, "a known field (one of: " + ", ".join(allowed) + ")", "unknown field")
        self.mapping = mapping
        self.document: dict = {}

    def _name(self, key: str) -> str:
        return f"{self.path}.{key}" if self.path else key

    def _get(self, key: str, default: Any) -> Any:
        if key in self.mapping and self.mapping[key] is not None:
            return self.mapping[key]
        if default is REQUIRED:
            raise InputError(self.source, self._name(key), "this field to be present", "nothing")
        return default

    def number(self, key: str, default: Any = None, *, low: float | None = None, high: float | None = None,
               low_open: bool = False, what: str | None = None) -> float:
        value = self._get(key, default)
        expectation = what or range_text("a number", low, high, low_open)
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise InputError(self.source, self._name(key), expectation, value)
        if low is not None and (value < low or (low_open and value <= low)):
            raise InputError(self.source, self._name(key), expectation, value)
        if high is not None and value > high:
            raise InputError(self.source, self._name(key), expectation, value)
        self.document[key] = float(value)
        return float(value)

    def integer(self, key: str, default: Any = None, *, low: int | None = None, high: int | None = None) -> int:
        value = self._get(key, default)
        expectation = range_text("an integer", low, high, False)
        if isinstance(value, bool) or not isinstance(value, int):
            raise InputError(self.source, self._name(key), expectation, value)
        if (low is not None and value < low) or (high is not None and value > high):
            raise InputError(self.source, self._name(key), expectation, value)
        self.document[key] = int(value)
        return int(value)

    def boolean(self, key: str, default: Any = None) -> bool:
        value = self._get(key, default)
        if not isinstance(value, bool):
            raise InputError(self.source, self._name(key), "true or false", value)
        self.document[key] = value
        return value

    def text(self, key: str, default: Any = None, *, pattern: str | None = None, choices: tuple[str, ...] | None = None,
             what: str | None = None) -> str:
        value = self._get(key, default)
        if choices is not None:
            expectation = what or "one of " + ", ".join(choices)
            if value not in choices:
                raise InputError(self.source, self._name(key), expectation, value)
        elif not isinstance(value, str) or (pattern is not None and not re.fullmatch(pattern, value)):
            raise InputError(self.source, self._name(key), what or "a string", value)
        self.document[key] = value
        return value

    def vector(self, key: str, length: int, default: Any = None, *, positive: bool = False) -> np.ndarray:
        value = self._get(key, default)
        kind = "positive numbers" if positive else "numbers"
        expectation = f"a list of {length} {kind}"
        if not isinstance(value, (list, tuple)) or len(value) != length:
            raise InputError(self.source, self._name(key), expectation, value)
        for item in value:
            if isinstance(item, bool) or not isinstance(item, (int, float)) or not math.isfinite(item):
                raise InputError(self.source, self._name(key), expectation, value)
            if positive and item <= 0:
                raise InputError(self.source, self._name(key), expectation, value)
        self.document[key] = [float(v) for v in value]
        return _frozen(value)

    def child(self, key: str, allowed: tuple[str, ...], required: bool = True) -> "SpecReader":
        value = self.mapping.get(key)
        if value is None:
            if required:
                raise InputError(self.source, self._name(key), "this section to be present", "nothing")
            value = {}
        reader = SpecReader(self.source, value, self._name(key), allowed)
        self.document[key] = reader.document
        return reader



def range_text(kind: str, low: float | None, high: float | None, low_open: bool) -> str:
    if low is not None and high is not None:
        return f"{kind} {'>' if low_open else '>='} {low:g} and <= {high:g}"
    if low is not None:
        return f"{kind} {'>' if low_open else '>='} {low:g}"
    if high is not None:
        return f"{kind} <= {high:g}"
    return kind
