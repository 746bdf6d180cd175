"""A mission split into battery sorties: read its manifest, fly the sorties in turn.

``flightops plan`` writes ``NAME.mission.json`` (format ``flightops-mission-manifest/1``) beside
one setpoint file per sortie when a mission does not fit one battery (``vehicle.endurance``).
:func:`read_manifest` validates all of it before anything connects: the format, every sortie's
setpoint file (read and checked as ``flightops fly`` checks one) and that each file belongs to
the manifest's plan (``plan_hash``). :func:`fly_sorties` flies them one after another, each a
whole flight with its own log (take-off, mission, landing), and between two sorties waits for
the operator to swap the battery and say go -- or, with ``wait=None`` (``--no-wait``, for the
simulator), flies the next at once. A sortie that does not end in ``COMPLETED`` ends the
mission there; the report says which sortie to resume from (``--from-sortie``).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from flightops.errors import InputError
from flightops.fly.manifest_file import load_manifest
from flightops.fly.phases import Outcome
from flightops.setpoints import MANIFEST_FORMAT, read_setpoints


@dataclass(frozen=True)
class ManifestSortie:
    index: int
    setpoints: Path
    duration: float


@dataclass(frozen=True)
class Manifest:
    path: Path
    mission: str
    plan_hash: str
    sorties: tuple[ManifestSortie, ...]


def read_manifest(path: str | Path) -> Manifest:
    """The manifest at ``path``, with every sortie's setpoint file read and checked.

    Raises
    ------
    InputError
        Naming the manifest (or the sortie's file) and the field.
    """
    path = Path(path)
    source = str(path)
    document = load_manifest(path, "mission manifest", MANIFEST_FORMAT)
    entries = document.get("sorties")
    if not isinstance(entries, list) or not entries:
        raise InputError(source, "sorties", "a non-empty list of sorties", entries)
    plan_hash = str(document.get("plan_hash", ""))
    sorties = []
    for k, entry in enumerate(entries):
        field = f"sorties[{k}]"
        if not isinstance(entry, dict) or not isinstance(entry.get("setpoints"), str):
            raise InputError(source, f"{field}.setpoints", "a setpoint file name", entry)
        if entry.get("index") != k + 1:
            raise InputError(source, f"{field}.index", f"{k + 1} (the sorties in order)", entry.get("index"))
        file = path.parent / entry["setpoints"]
        table = read_setpoints(file)  # its own InputError names the file and the line
        if plan_hash and table.meta.extra.get("plan_hash") != plan_hash:
            raise InputError(str(file), "plan_hash", f"{plan_hash} (the manifest's plan)",
                             table.meta.extra.get("plan_hash"))
        sorties.append(ManifestSortie(index=k + 1, setpoints=file, duration=float(table.duration)))
    return Manifest(path=path, mission=str(document.get("mission", "")), plan_hash=plan_hash,
                    sorties=tuple(sorties))


@dataclass
class SortiesReport:
    """The sorties flown (their flight reports) and how the mission ended."""

    reports: list
    total: int
    first: int

    @property
    def outcome(self) -> Outcome:
        if len(self.reports) < self.total - self.first + 1:
            last = self.reports[-1].outcome if self.reports else Outcome.NOT_FLOWN
            return last if last is not Outcome.COMPLETED else Outcome.LANDED_EARLY
        return self.reports[-1].outcome if self.reports else Outcome.NOT_FLOWN

    @property
    def resume_from(self) -> int | None:
        """The sortie to fly next (``--from-sortie``), or None when all are done."""
        done = self.first - 1 + sum(1 for r in self.reports if r.outcome is Outcome.COMPLETED)
        return done + 1 if done < self.total else None

    def as_dict(self) -> dict:
        return {"outcome": self.outcome.name.lower(), "outcome_text": self.outcome.value,
                "exit_code": self.outcome.exit_code, "sorties": self.total, "first_sortie": self.first,
                "resume_from": self.resume_from, "flights": [r.as_dict() for r in self.reports]}


def check_first_sortie(manifest: Manifest, first: int) -> None:
    """InputError unless ``first`` (``--from-sortie``) is a sortie of ``manifest``."""
    if not 1 <= first <= len(manifest.sorties):
        raise InputError("--from-sortie", "", f"a sortie of 1..{len(manifest.sorties)}", first)


def fly_sorties(manifest: Manifest, fly_one: Callable[[ManifestSortie], object],
                wait: Callable[[ManifestSortie], bool] | None, first: int = 1,
                say: Callable[[str], None] = lambda text: None) -> SortiesReport:
    """Fly sorties ``first``.. of ``manifest`` in turn.

    Parameters
    ----------
    fly_one : flies one sortie and returns its :class:`~flightops.fly.executor.FlightReport`.
    wait : called before every sortie after the first flown here; returns False to stop (the
        operator said no). None flies the next sortie at once.
    first : the 1-based sortie to start from.
    """
    check_first_sortie(manifest, first)
    report = SortiesReport(reports=[], total=len(manifest.sorties), first=first)
    for sortie in manifest.sorties[first - 1:]:
        if report.reports and wait is not None and not wait(sortie):
            say(f"stopped before sortie {sortie.index}; resume with --from-sortie {sortie.index}")
            break
        say(f"sortie {sortie.index} of {report.total}: {sortie.setpoints.name} ({sortie.duration:.0f} s)")
        flight = fly_one(sortie)
        report.reports.append(flight)
        if flight.outcome is not Outcome.COMPLETED:
            say(f"sortie {sortie.index} ended: {flight.outcome.value}; the mission stops here "
                f"(resume with --from-sortie {report.resume_from})")
            break
    return report
