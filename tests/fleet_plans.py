"""A fleet plan the fleet-flying tests share: missions/crazyflie_lab.yaml for several vehicles, planned by the CLI."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parent.parent


def plan_lab_fleet(out: Path, vehicles: int = 3) -> Path:
    """Plan the lab mission with ``vehicles`` vehicles into ``out`` (``flightops plan``); the fleet manifest."""
    spec = yaml.safe_load((ROOT / "missions" / "crazyflie_lab.yaml").read_text())
    spec["vehicles"] = vehicles
    (out / "lab3.yaml").write_text(yaml.safe_dump(spec))
    done = subprocess.run([sys.executable, "-m", "flightops", "plan", str(out / "lab3.yaml"), "-o", str(out)],
                          capture_output=True, text=True, cwd=out)
    assert done.returncode == 0, done.stderr
    return out / "crazyflie_lab.fleet.json"
