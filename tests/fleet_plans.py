"""Fleet plans the fleet-flying tests share, planned by the CLI (``flightops plan``) from a shipped mission spec.

- :func:`plan_lab_fleet`: ``missions/crazyflie_lab.yaml`` for several Crazyflies;
- :func:`plan_x500_lab_fleet`: the same lab for PX4 x500s, every length, speed and acceleration scaled by
  :data:`X500_LAB_SCALE` (so its times are the lab's): an x500's body radius (0.41 m) is six Crazyflies', and
  in the 2 m lab its roadmap does not connect;
- :func:`plan_short_paper_sil_fleet`: ``missions/paper_sil.yaml`` (10 x 10 x 5 m) for x500s with a larger
  sensor radius, so that a fleet of two covers it in about half a minute (or as shipped: 16 targets, 63 s);
- :func:`plan_paper_sil_crazyflie_fleet`: the same area for three Crazyflies at 1 m/s (9 targets, 50 s).
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parent.parent
#: the x500 lab is the Crazyflie lab this many times larger (and faster)
X500_LAB_SCALE = 3.0
#: m: paper_sil's sensor radius is 2.5 m (16 targets, a fleet of two x500s flies 63 s); 6.0 m gives 3 targets (29 s;
#: the two pass 1.24 m apart 1.5 s in, against the bound 1.12 m)
SHORT_PAPER_SIL_SENSOR = 6.0
#: m: paper_sil's sensor radius for three Crazyflies: 9 targets (3, 2 and 4), 50 s (the shipped 2.5 m: 16, 68 s;
#: 6.0 m: one target each)
CRAZYFLIE_PAPER_SIL_SENSOR = 3.5


def plan_fleet(out: Path, spec: dict, name: str) -> Path:
    """Plan ``spec`` into ``out`` (``flightops plan``); the fleet manifest ``out / name.fleet.json``."""
    (out / f"{name}.yaml").write_text(yaml.safe_dump(spec))
    done = subprocess.run([sys.executable, "-m", "flightops", "plan", str(out / f"{name}.yaml"), "-o", str(out)],
                          capture_output=True, text=True, cwd=out)
    assert done.returncode == 0, done.stderr
    return out / f"{spec['name']}.fleet.json"


def _shipped(name: str) -> dict:
    return yaml.safe_load((ROOT / "missions" / f"{name}.yaml").read_text())


def plan_lab_fleet(out: Path, vehicles: int = 3) -> Path:
    """Plan the lab mission with ``vehicles`` vehicles into ``out`` (``flightops plan``); the fleet manifest."""
    spec = _shipped("crazyflie_lab")
    spec["vehicles"] = vehicles
    return plan_fleet(out, spec, "lab3")


def plan_x500_lab_fleet(out: Path, vehicles: int = 2, fleet: dict | None = None) -> Path:
    """The lab for ``vehicles`` x500s (module docstring), with PX4 SITL's home_geo; the fleet manifest. ``fleet``:
    the spec's ``fleet`` section (lengths as given, not scaled)."""
    s = X500_LAB_SCALE
    spec = _shipped("crazyflie_lab")
    spec.update(name="x500_lab", vehicles=vehicles,
                home_geo={"latitude": 47.397742, "longitude": 8.545594, "altitude": 488.0})
    spec["workspace"] = {key: [c * s for c in value] for key, value in spec["workspace"].items()}
    spec["start"] = [c * s for c in spec["start"]]
    for obstacle in spec["obstacles"]:
        obstacle.update(points=[[x * s, y * s] for x, y in obstacle["points"]], sigma=obstacle["sigma"] * s,
                        top=obstacle["top"] * s)
    spec["sensor"]["radius"] *= s
    spec["arrival"]["distance"] *= s
    spec["vehicle"] = {"profile": "px4_x500", "max_speed": spec["vehicle"]["max_speed"] * s,
                       "max_acceleration": spec["vehicle"]["max_acceleration"] * s,
                       "max_tilt_deg": spec["vehicle"]["max_tilt_deg"]}
    for key in ("neighbour_distance", "safety_margin"):
        spec["planner"][key] *= s
    if fleet is not None:
        spec["fleet"] = {**spec.get("fleet", {}), **fleet}
    return plan_fleet(out, spec, "x500_lab")


def plan_short_paper_sil_fleet(out: Path, vehicles: int = 2, short: bool = True) -> Path:
    """paper_sil for ``vehicles`` x500s, with fewer targets (module docstring) unless not ``short``; the fleet
    manifest."""
    spec = _shipped("paper_sil")
    spec["vehicles"] = vehicles
    spec["vehicle"]["profile"] = "px4_x500"
    if short:
        spec["sensor"]["radius"] = SHORT_PAPER_SIL_SENSOR
    return plan_fleet(out, spec, "paper_sil_short" if short else "paper_sil_fleet")


def plan_paper_sil_crazyflie_fleet(out: Path, vehicles: int = 3) -> Path:
    """paper_sil's 10 x 10 x 5 m area, obstacles and arrival rule for ``vehicles`` Crazyflie 2.1s at the lab's
    tilt, at 1 m/s and 1 m/s^2 (paper_sil's 2 m/s is its x500-sized vehicle's), with the sensor radius
    :data:`CRAZYFLIE_PAPER_SIL_SENSOR`; the fleet manifest."""
    spec = _shipped("paper_sil")
    spec["vehicles"] = vehicles
    spec["vehicle"] = {"profile": "crazyflie21", "max_speed": 1.0, "max_acceleration": 1.0,
                       "max_tilt_deg": _shipped("crazyflie_lab")["vehicle"]["max_tilt_deg"]}
    spec["sensor"]["radius"] = CRAZYFLIE_PAPER_SIL_SENSOR
    return plan_fleet(out, spec, "paper_sil_crazyflies")
