"""What the end-to-end PX4 flight tests share: the planned missions, the CLI, the peer's truth, the log checks.

A flight here is ``flightops fly`` (the CLI in a subprocess, or ``prepare_flight``/``run_flight`` in the
test process when a fault must be injected into the executor) over stock MAVSDK or stock pymavlink
against :class:`flightops.sim.px4.server.SimulatedPx4` on a loopback port, in real time.
"""

from __future__ import annotations

import json
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from flightops.fly.preflight import FlightLimits
from flightops.sim.px4.server import SimulatedPx4
from log_figures import mission_rms_at_states, phase_interval
from px4_fixtures import start_vehicle, wait_for

REPO = Path(__file__).resolve().parents[1]
PAPER_SIL_START = (-4.0, -4.0, 0.0)  # the ground below missions/paper_sil.yaml's start
HOP_START = (-1.0, -1.0, 0.0)

#: The small mission whose QGroundControl export flies in AUTO.MISSION: take off at home to 1 m, one
#: target, back, land (5 mission items). Its home_geo is the simulated PX4's default origin.
HOP_SPEC = """\
format: flightops-mission/1
name: hop
workspace: {center: [0.0, 0.0, 1.5], half_extents: [2.0, 2.0, 1.0]}
start: [-1.0, -1.0, 1.0]
home_geo: {latitude: 47.397742, longitude: 8.545594, altitude: 488.0}
sensor: {radius: 3.0}
arrival: {distance: 0.3, dwell: 0.5}
vehicle: {profile: px4_x500, max_speed: 2.0, max_acceleration: 2.0, max_tilt_deg: 25}
planner: {seed: 1, nodes: 30, return_home: true}
setpoints: {rate_hz: 50}
"""

#: Limits for flights run in the test process: take-off and landing at 1 m/s (the defaults, 0.5 and
#: 0.3 m/s, make a flight three times longer) and 1 s of HOLD before a failsafe landing (default 2 s);
#: a 0.25 s state-age bound and a 0.3 s loop-stall bound (defaults 0.1 s: five missed 50 Hz messages, or
#: one late cycle, which a test process that also runs the simulated PX4 can see on a loaded machine).
#: Everything else is the default.
QUICK_LIMITS = FlightLimits(takeoff_speed=1.0, landing_speed=1.0, hold_before_land=1.0, stale_state_bound=0.25,
                            loop_stall_bound=0.3)
#: The same bound for the CLI (``--stale-bound``).
CLI_STALE_BOUND = "0.25"


def link_spec(kind: str, peer: SimulatedPx4) -> str:
    """The ``--link`` value for MAVSDK (``px4``) or pymavlink (``mavlink``) on the peer's port."""
    port = peer.config.port
    return f"px4:udpin://127.0.0.1:{port}" if kind == "px4" else f"mavlink:udpin:127.0.0.1:{port}"


def run_cli(*args: str, timeout: float = 120.0) -> subprocess.CompletedProcess:
    """``python -m flightops ARGS`` from the repository root (a bound against hangs, not a speed test)."""
    return subprocess.run([sys.executable, "-m", "flightops", *args], cwd=REPO, capture_output=True, text=True,
                          timeout=timeout)


def report_of(process: subprocess.CompletedProcess) -> dict:
    """The flight report ``flightops fly --json`` printed on stdout (one JSON object)."""
    assert process.stdout.strip(), process.stderr
    return json.loads(process.stdout)


@dataclass
class Sample:
    t: float
    position: np.ndarray
    velocity: np.ndarray
    crashed: bool
    armed: bool
    mode: str
    offboard_age: float


@dataclass
class TruthWatch:
    """Samples the peer's true state, mode and offboard-setpoint age at ~20 Hz on its own thread."""

    peer: SimulatedPx4
    samples: list[Sample] = field(default_factory=list)

    def __post_init__(self):
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="truth-watch", daemon=True)
        self._thread.start()

    def _run(self):
        while not self._stop.is_set():
            now = time.monotonic()
            truth = self.peer.truth()
            self.samples.append(Sample(now, np.array(truth.position), np.array(truth.velocity), bool(truth.crashed),
                                       self.peer.armed, self.peer.mode_name, self.peer.offboard.age(now)))
            self._stop.wait(0.05)

    def stop(self) -> list[Sample]:
        self._stop.set()
        self._thread.join(timeout=2.0)
        return self.samples

    def between(self, t0: float, t1: float) -> list[Sample]:
        return [s for s in self.samples if t0 <= s.t <= t1]


def assert_on_the_ground(peer: SimulatedPx4, watch: TruthWatch | None = None, timeout: float = 20.0) -> None:
    """The peer's true state: disarmed, resting on the floor, never crashed (and never fell faster than 3 m/s)."""
    assert wait_for(lambda: not peer.armed and peer.truth().position[2] < 0.05, timeout), \
        (peer.truth().position, peer.armed, peer.mode_name, list(peer.events)[-8:])
    truth = peer.truth()
    assert not truth.crashed
    assert np.linalg.norm(truth.velocity) < 0.05
    if watch is not None:
        samples = watch.stop()
        assert samples and not any(s.crashed for s in samples)
        assert min(s.velocity[2] for s in samples) > -3.0  # no free fall on the way down
    texts = [text for _, text in peer.events]
    assert not any("forced" in text for text in texts)  # the executor never forced a disarm in the air


def peer_events(peer: SimulatedPx4) -> list[str]:
    return [text for _, text in peer.events]


def disarmed_after_landing_detected(peer: SimulatedPx4) -> bool:
    """PX4's land detector came first: the last disarm follows a 'Landing detected'."""
    texts = peer_events(peer)
    disarms = [k for k, text in enumerate(texts) if text.startswith("Disarmed")]
    landings = [k for k, text in enumerate(texts) if text == "Landing detected"]
    return bool(disarms and landings and landings[-1] < disarms[-1])


def read_and_review(path) -> tuple[object, dict]:
    """The log read back whole, and its review metrics (``review_logs``, as ``flightops review``)."""
    from flightops.flightlog.reader import read_log
    from flightops.review import review_logs

    log = read_log(path)
    assert log.recovery.complete, log.recovery.describe()
    metrics = review_logs([path]).metrics[0]
    assert metrics["complete_log"] and metrics["samples"] == len(log.state) > 0
    return log, metrics


def quick(**changes) -> FlightLimits:
    return replace(QUICK_LIMITS, **changes)


__all__ = ["CLI_STALE_BOUND", "HOP_SPEC", "HOP_START", "PAPER_SIL_START", "QUICK_LIMITS", "REPO", "TruthWatch",
           "assert_on_the_ground", "disarmed_after_landing_detected", "link_spec", "mission_rms_at_states",
           "peer_events", "phase_interval", "quick", "read_and_review", "report_of", "run_cli", "start_vehicle",
           "wait_for"]
