"""Set-up for the end-to-end Crazyflie flights (``test_fly_crazyflie.py``).

A flight here is the real chain: ``python -m flightops fly`` in a subprocess (its own process, so
its control loop has its own interpreter), stock cflib inside it, UDP over loopback, and a
:class:`~flightops.sim.crazyflie.SimulatedCrazyflie` in the test's process flying the simulator's
physics core (``crazyflie21`` profile, onboard attitude and position controllers). The test reads
the vehicle's TRUE state from the peer (never the link's report of it), arms faults on the peer
when the vehicle is up, and reads the flight log the executor wrote.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from flightops.flightlog import read_log
from flightops.setpoints import SetpointMeta, SetpointTable, read_setpoints, write_setpoints
from flightops.sim.crazyflie import FaultPlan, SimulatedCrazyflie
from flightops.sim.crazyflie.setpoint import SetpointKind
from flightops.sim.crazyflie.supervisor import SupervisorState
from log_figures import mission_rms_at_setpoints

REPO = Path(__file__).resolve().parents[1]
LAB_MISSION = REPO / "missions" / "crazyflie_lab.yaml"

#: Bounds that keep a loaded test machine from tripping failsafes nobody injected: a cycle may
#: start up to 1 s late and a state may be 0.3 s old before the executor reacts (defaults 0.1 s).
LOADED_MACHINE = ("--stall-bound", "1.0", "--stale-bound", "0.3")
#: for the flights that must fire no failsafe at all: with 4 test workers on 2 cores a process may be
#: starved for 0.3 s now and then (seen once in a CI run), which is not what these flights test
QUIET_FLIGHT = ("--stall-bound", "1.0", "--stale-bound", "0.5")


@dataclass(frozen=True)
class PlannedMission:
    """A mission planned into a folder: its setpoint file, its plan, its first setpoint (m, ENU)."""

    setpoints: Path
    plan: Path
    first: np.ndarray


def plan_lab_mission(out_dir: Path) -> PlannedMission:
    """Plan ``missions/crazyflie_lab.yaml`` with the planner's API into ``out_dir``."""
    from flightops.planning.outputs import plan_to_files

    summary = plan_to_files(str(LAB_MISSION), str(out_dir))
    setpoints = Path(summary["files"]["setpoints"])
    table = read_setpoints(setpoints)
    return PlannedMission(setpoints, Path(summary["files"]["plan"]), table.position[0].copy())


def _rest_to_rest(a, b, duration: float) -> list[list[float]]:
    """Cubic coefficients (3 x 4, ascending in local time) of a rest-to-rest move from a to b."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    d = b - a
    return np.column_stack([a, 0 * a, 3 * d / duration**2, -2 * d / duration**3]).tolist()


def write_hold_rich_trajectory(out_dir: Path, first) -> PlannedMission:
    """A 6.6 s trajectory of seven pieces, four moves with a hold between each (a plan and its setpoints).

    Short enough for the suite, and with holds often enough to be split for a small trajectory
    memory. The setpoint file is the plan sampled at 100 Hz, so the executor supervises the very
    trajectory the vehicle flies; the workspace is the lab's.
    """
    a = np.asarray(first, float)
    corners = [a, a + [0.3, 0.0, 0.2], a + [0.3, 0.3, 0.2], a + [0.0, 0.3, 0.1], a]
    segments, t0 = [], 0.0
    for k in range(4):
        segments.append({"t0": t0, "duration": 1.2, "kind": "move", "target": -1,
                         "coeffs": _rest_to_rest(corners[k], corners[k + 1], 1.2)})
        t0 += 1.2
        if k < 3:
            hold = np.column_stack([corners[k + 1], np.zeros((3, 3))]).tolist()
            segments.append({"t0": t0, "duration": 0.6, "kind": "hold", "target": k, "coeffs": hold})
            t0 += 0.6
    rate = 100.0
    t = np.arange(0.0, t0 + 1e-9, 1.0 / rate)
    position, velocity, acceleration = (np.zeros((len(t), 3)) for _ in range(3))
    for k, time_s in enumerate(t):
        segment = next(s for s in reversed(segments) if s["t0"] <= time_s + 1e-12)
        c = np.asarray(segment["coeffs"])
        tau = min(time_s - segment["t0"], segment["duration"])
        position[k] = c @ [1, tau, tau**2, tau**3]
        velocity[k] = c @ [0, 1, 2 * tau, 3 * tau**2]
        acceleration[k] = c @ [0, 0, 2, 6 * tau]
    meta = SetpointMeta("hold_rich", "crazyflie21", rate, workspace_center=(0.0, 0.0, 1.1),
                        workspace_half_extents=(1.0, 1.0, 0.9), max_speed=1.0, max_acceleration=2.0)
    table = SetpointTable(t, position, velocity, acceleration, np.zeros(len(t)), np.full(len(t), -1), meta)
    out_dir.mkdir(parents=True, exist_ok=True)
    setpoints = write_setpoints(out_dir / "hold_rich.setpoints.csv", table)
    plan = out_dir / "hold_rich.plan.json"
    plan.write_text(json.dumps({"format": "flightops-plan/1", "name": "hold_rich", "segments": segments}))
    return PlannedMission(Path(setpoints), plan, position[0].copy())


@dataclass
class TruthSample:
    """The peer's true state at one instant (vehicle clock s; m, m/s world ENU)."""

    time: float
    position: np.ndarray
    velocity: np.ndarray
    supervisor: SupervisorState
    motors_running: bool
    crashed: bool
    wall: float = 0.0  # the host's wall clock (s since the epoch) when sampled


class SimulatedVehicle:
    """A simulated Crazyflie on a free loopback port, its truth sampled, faults armed when it is up.

    Parameters
    ----------
    first_setpoint
        The mission's first setpoint (m): the vehicle rests on the ground below it.
    faults
        Applied (its times counting from then) once the true height first exceeds ``arm_height``
        m: the lab mission's first setpoint is at 0.4 m and its first leg climbs, so above 0.5 m
        the executor is flying the mission.
    """

    def __init__(self, first_setpoint, faults: FaultPlan | None = None, arm_height: float = 0.5,
                 **peer_options):
        self.streamed: list = []  # (monotonic time, decoded setpoint) of every streamed setpoint
        self._lock = threading.Lock()
        self.peer = SimulatedCrazyflie(port=0, start=(float(first_setpoint[0]), float(first_setpoint[1])),
                                       decode_observer=self._observe, **peer_options)
        self.faults = faults
        self.arm_height = arm_height
        self.faults_armed_at: float | None = None
        self.samples: list[TruthSample] = []
        self.trajectories: list = []  # every distinct trajectory object the high-level commander flew
        self._stop = threading.Event()
        self._sampler = threading.Thread(target=self._sample, name="truth-sampler", daemon=True)

    def __enter__(self) -> "SimulatedVehicle":
        self.peer.start()
        self._sampler.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._sampler.join(timeout=5.0)
        self.peer.stop()

    @property
    def uri(self) -> str:
        return self.peer.uri

    def _observe(self, when, setpoint) -> None:
        with self._lock:
            self.streamed.append((when, setpoint))

    def streamed_setpoints(self) -> list:
        with self._lock:
            return [setpoint for _, setpoint in self.streamed]

    def _sample(self) -> None:
        while not self._stop.is_set():
            snapshot = self.peer.snapshot()
            truth = self.peer.physics.state
            sample = TruthSample(snapshot.time, np.array(truth.position), np.array(truth.velocity),
                                 snapshot.supervisor_state, snapshot.motors_running, bool(truth.crashed), time.time())
            self.samples.append(sample)
            trajectory = self.peer.high_level.trajectory
            if trajectory is not None and (not self.trajectories or self.trajectories[-1] is not trajectory):
                self.trajectories.append(trajectory)
            if self.faults is not None and self.faults_armed_at is None and sample.position[2] > self.arm_height:
                self.peer.set_faults(self.faults)
                self.faults_armed_at = sample.time
            self._stop.wait(0.02)

    def supervisor_states(self) -> list[SupervisorState]:
        """The supervisor's states in the order it entered them (from the peer's own record)."""
        return [state for _, state in self.peer.supervisor.transitions]

    def max_height(self) -> float:
        return max((s.position[2] for s in self.samples), default=0.0)

    def truth(self) -> TruthSample:
        return self.samples[-1]

    def wait_at_rest_on_ground(self, timeout: float = 20.0) -> TruthSample:
        """Wait until the true state is on the floor, still, motors off; return it (AssertionError if not)."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if self.samples:
                s = self.samples[-1]
                if s.position[2] < 0.02 and np.linalg.norm(s.velocity) < 0.05 and not s.motors_running:
                    return s
            time.sleep(0.05)
        raise AssertionError(f"the vehicle is not at rest on the ground: {self.samples[-1] if self.samples else None}")

    def thrust_ever_commanded(self) -> bool:
        """Whether any streamed setpoint could have spun the motors (thrust, position or velocity)."""
        for setpoint in self.streamed_setpoints():
            if setpoint.kind in (SetpointKind.POSITION, SetpointKind.VELOCITY):
                return True
            if setpoint.kind == SetpointKind.ATTITUDE and setpoint.thrust_command > 0:
                return True
        return False


# --- the flightops fly subprocess ---------------------------------------------------------------------
def fly_command(setpoints, link: str, log_dir, *options: str) -> list[str]:
    return [sys.executable, "-m", "flightops", "fly", str(setpoints), "--link", link, "--log", str(log_dir),
            "--json", *options]


def _environment(**overrides: str) -> dict:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(REPO) + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    env.update(overrides)
    return env


@dataclass
class FlyResult:
    """What a ``flightops fly`` run gave: exit code, its ``--json`` report (None if none), stderr."""

    returncode: int
    report: dict | None
    stderr: str
    elapsed: float
    failsafes: list[str] = field(default_factory=list)
    phases: list[str] = field(default_factory=list)


def _result(returncode: int, stdout: str, stderr: str, elapsed: float) -> FlyResult:
    report = None
    text = stdout.strip()
    if text:
        report = json.loads(text.splitlines()[-1])
    result = FlyResult(returncode, report, stderr, elapsed)
    if report is not None and "failsafes" in report:
        result.failsafes = [f["failsafe"] for f in report["failsafes"]]
        result.phases = [p["phase"] for p in report["phases"]]
    return result


def run_fly(command: list[str], timeout: float = 150.0, **env: str) -> FlyResult:
    """Run ``flightops fly`` to its end (timeout generous: the machine may be loaded); ``env`` adds variables."""
    started = time.monotonic()
    done = subprocess.run(command, cwd=REPO, env=_environment(**env), capture_output=True, text=True,
                          timeout=timeout)
    return _result(done.returncode, done.stdout, done.stderr, time.monotonic() - started)


def run_fly_with_signals(command: list[str], vehicle: SimulatedVehicle, signals: tuple[int, ...],
                         after_height: float = 0.5, gap: float = 0.3, timeout: float = 150.0) -> FlyResult:
    """Start ``flightops fly``; once the vehicle is above ``after_height`` m, send ``signals`` ``gap`` s apart."""
    started = time.monotonic()
    process = subprocess.Popen(command, cwd=REPO, env=_environment(), stdout=subprocess.PIPE,
                               stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + timeout
        while vehicle.max_height() <= after_height:
            if process.poll() is not None or time.monotonic() > deadline:
                if process.poll() is None:
                    process.kill()
                _, stderr = process.communicate()
                raise AssertionError(f"the flight ended (exit {process.returncode}) or stalled before reaching "
                                     f"{after_height} m; its stderr:\n{stderr}")
            time.sleep(0.02)
        for k, sig in enumerate(signals):
            if k:
                time.sleep(gap)
            process.send_signal(sig)
        stdout, stderr = process.communicate(timeout=max(1.0, deadline - time.monotonic()))
    finally:
        if process.poll() is None:
            process.kill()
            process.communicate()
    return _result(process.returncode, stdout, stderr, time.monotonic() - started)


# --- what the log says -------------------------------------------------------------------------------
def tracking_rms_from_log(path) -> tuple[float, int]:
    """RMS (m) of |true-vs-reference position| over the MISSION phase at the logged setpoints, from the log alone.

    The pairing of the executor's own running figure (each setpoint with the state it had), so the
    two can be compared; :func:`log_figures.mission_rms_at_states` is the review's pairing.
    """
    return mission_rms_at_setpoints(read_log(path))


def logged_failsafes(path) -> list[str]:
    """The failsafe names in the log's events, in order."""
    log = read_log(path)
    return [text.split(":")[0] for kind, text in zip(log.events.kind, log.events.text) if kind == "failsafe"]


def logged_phases(path) -> list[str]:
    return [str(m) for m in read_log(path).mode.mode]


def interrupt(*names: str) -> tuple[int, ...]:
    return tuple(getattr(signal, name) for name in names)
