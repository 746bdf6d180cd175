"""Flying a Crazyflie fleet over cflib and checking what it did: shared by the imitation's and the firmware's tests
(and :class:`FleetTruth` and the fleets' xdist group by the PX4 fleet's, ``test_fleet_px4.py``).

The flights are the real chain: ``python -m flightops fly NAME.fleet.json --link crazyflie:udp://...`` in a
subprocess (stock cflib, one link and one executor thread per vehicle, in real time) against a fleet of
simulated vehicles in the test's process (:class:`~flightops.sim.crazyflie.fleet_server.SimulatedCrazyflieFleet`
or :class:`~flightops.sim.crazyflie_firmware.fleet.FirmwareCrazyflieFleet`: one physics world), whose TRUE
positions :class:`FleetTruth` samples after the world's steps.
"""

from __future__ import annotations

import json
import math
import threading
from pathlib import Path

import numpy as np
import pytest

from crazyflie_flights import QUIET_FLIGHT, fly_command, run_fly

#: the real-time fleet flights (Crazyflie imitation and firmware, PX4) share one group: never two beside each other
REALTIME_FLEET = pytest.mark.xdist_group("realtime_fleet")

#: m the true separation flown may fall below the planned bound: two vehicles' tracking error over a
#: real-time link on a loaded machine (each tracks the lab mission within ~0.03 m quiet, 0.06 m loaded)
SEPARATION_TOLERANCE = 0.08
#: m from home (horizontally) a landed vehicle's TRUE position may be: its estimate says within 0.01 m, but the
#: truth was seen 0.101 m off once (vehicle 3, whose home is 0.05 m inside the workspace's edge), so 0.15 m
AT_HOME = 0.15
#: s of world time between two samples of the true positions (at the lab mission's 0.8 m/s two vehicles
#: close at most 16 mm between samples)
TRUTH_PERIOD = 0.01


class FleetTruth:
    """The fleet's TRUE positions (its world's physics cores') every :data:`TRUTH_PERIOD` s of world time,
    pairwise separation by the plan's rule (horizontal, while within ``vertical`` m vertically; where and when:
    ``min_at``) and the least 3D distance; ``latest`` the last sample; ``up_callbacks`` run once when a vehicle
    first climbs above a height (to arm a fault on it)."""

    def __init__(self, fleet, vertical: float):
        self.vertical = vertical
        self.min_horizontal = math.inf
        self.min_at: tuple[float, int, int] | None = None  # (world time s, vehicle a, vehicle b), 1-based
        self.min_distance = math.inf  # m, 3D, vertically apart or not
        self.latest: list[np.ndarray] = []
        self.max_heights = [0.0] * len(fleet.vehicles)
        self._lock = threading.Lock()
        self.up_callbacks: dict[int, tuple[float, object]] = {}  # vehicle -> (height, callback), run once
        self._next = 0.0
        fleet.add_observer(self._observe)

    def _observe(self, t, fleet) -> None:
        if t < self._next:
            return
        self._next = t + TRUTH_PERIOD
        positions = [np.array(core.state.position, dtype=float) for core in fleet.world.physics]
        self.latest = positions
        for k, p in enumerate(positions):
            self.max_heights[k] = max(self.max_heights[k], float(p[2]))
            armed = self.up_callbacks.get(k)
            if armed is not None and p[2] > armed[0]:
                del self.up_callbacks[k]
                armed[1]()
        for a in range(len(positions)):
            for b in range(a + 1, len(positions)):
                d = positions[a] - positions[b]
                self.min_distance = min(self.min_distance, float(np.linalg.norm(d)))
                if abs(d[2]) < self.vertical:
                    horizontal = float(math.hypot(d[0], d[1]))
                    if horizontal < self.min_horizontal:
                        self.min_horizontal, self.min_at = horizontal, (t, a + 1, b + 1)


def manifest_homes(manifest: Path) -> list[tuple[float, float]]:
    return [tuple(v["home"][:2]) for v in json.loads(manifest.read_text())["vehicles"]]


def fleet_link(fleet) -> str:
    """The ``--link`` of a fleet served on loopback: ``crazyflie:udp://127.0.0.1:P1,udp://...``."""
    ports = [int(u.rsplit(":", 1)[1]) for u in fleet.uris]
    return "crazyflie:" + ",".join(f"udp://127.0.0.1:{p}" for p in ports)


def fly_fleet(planned: Path, fleet, tmp_path: Path, *options, timeout: float = 110.0):
    return run_fly(fly_command(planned, fleet_link(fleet), tmp_path / "logs", *QUIET_FLIGHT, *options), timeout=timeout)


def assert_the_fleet_flew_the_mission(planned: Path, result, finals, truth: FleetTruth) -> None:
    """Every vehicle completed, covered the targets between them, landed at home; the separation flown (true)
    kept the planned bound within :data:`SEPARATION_TOLERANCE`; the fleet log is whole. ``finals``: the
    true positions at the end."""
    manifest = json.loads(planned.read_text())
    homes = manifest_homes(planned)
    report = result.report
    assert report["outcome"] == "completed" and report["link"] == "crazyflie"
    for v, final, home in zip(report["vehicles"], finals, homes):
        assert v["outcome"] == "completed"
        off = math.hypot(final[0] - home[0], final[1] - home[1])
        assert off < AT_HOME and final[2] < 0.03, (v["index"], off, final)
        assert v["loop"][0]["cycles"] > 1000
    assert all(t["closest_m"] <= 0.15 for t in report["targets"])
    assert min(truth.max_heights) > 0.6  # every one flew its route (above the 0.4 m take-off height)
    bound = manifest["separation_m"]
    assert truth.min_horizontal >= bound - SEPARATION_TOLERANCE, (truth.min_horizontal, bound)
    print("true landing offsets from home " + ", ".join(f"{math.hypot(f[0] - h[0], f[1] - h[1]):.3f} m"
                                                       for f, h in zip(finals, homes)))
    print(f"separation flown (true) {truth.min_horizontal:.3f} m, planned bound {bound:.3f} m; loops "
          + "; ".join(f"{v['loop'][0]['achieved_rate_hz']:.1f} Hz p99 {v['loop'][0]['jitter_p99_s'] * 1e3:.1f} ms "
                      f"late {v['loop'][0]['late_cycles']}" for v in report["vehicles"]))
    log_dir = Path(report["log_dir"])
    kinds = [json.loads(line)["kind"] for line in (log_dir / "fleet.jsonl").read_text().splitlines()]
    assert kinds[0] == "manifest" and kinds[-1] == "end" and kinds.count("landed") == len(homes)


def assert_one_stop_held_the_others(result, stopped: int, count: int) -> None:
    """Vehicle ``stopped`` (1-based) stopped on its own failsafe, every other one held after it, the fleet did
    not complete. A vehicle may hold more than once (it holds again when another stops later)."""
    report = result.report
    assert report is not None, result.stderr[-3000:]
    stop = next(e for e in report["events"] if e["kind"] == "stop")
    assert stop["vehicle"] == stopped, report["events"]
    holds = [e for e in report["events"] if e["kind"] == "hold"]
    others = sorted(set(range(1, count + 1)) - {stopped})
    assert sorted({e["vehicle"] for e in holds}) == others and all(e["t"] >= stop["t"] for e in holds), holds
    assert result.returncode != 0 and report["vehicles"][stopped - 1]["outcome"] != "completed"
