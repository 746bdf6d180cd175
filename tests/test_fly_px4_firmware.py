"""``flightops fly`` against real PX4 flying our physics (``flightops sim px4 --firmware``), with the shipped bounds.

Marked ``px4_sitl``: they run where ``FLIGHTOPS_PX4_SITL`` points at a PX4 SITL build and skip elsewhere
(CI has none). The chain is the real one: ``python -m flightops fly`` in a subprocess, stock pymavlink or
MAVSDK over UDP, PX4's own EKF2, commander, position and attitude controllers, land detector and
failsafes, on sensors made from our physics (:mod:`flightops.sim.px4_firmware`); the test reads the TRUE
state from the physics.

What they pin (issue 11): paper_sil for the x500 flies to the end and lands in each mode over both
links, the tracking error within 0.10 m RMS and every target of eq. 4 reached; PX4's offboard-loss
failsafe lands a vehicle whose ground station is killed; a cut link ends on the ground; the imitation's
tracking is within 30 % of real PX4's on the same plan and physics.
"""

from __future__ import annotations

import json
import signal
import socket
import subprocess
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from log_figures import mission_rms_of_truth
from px4_sitl import fly_cli, plan_paper_sil_x500

pytestmark = [pytest.mark.px4_sitl, pytest.mark.timeout(900)]

REPO = Path(__file__).resolve().parents[1]
RMS_BOUND = 0.10
#: the fastest true descent a landing may have (m/s); PX4's MPC_LAND_SPEED is 0.7
DESCENT_BOUND = 1.0
NOMINAL_PHASES = ["CONNECT", "PREFLIGHT", "ARM", "TAKEOFF", "MISSION", "LAND", "DISARM", "DONE"]
PAPER_SIL_START = (-4.0, -4.0)


@pytest.fixture(scope="module")
def paper_sil(tmp_path_factory):
    return plan_paper_sil_x500(tmp_path_factory.mktemp("paper_sil_px4_firmware"))


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


@dataclass
class TruthSample:
    wall: float
    position: np.ndarray
    velocity: np.ndarray
    armed: bool
    crashed: bool


class Px4OnOurPhysics:
    """Real PX4 on our physics at a free port, with its true state sampled at 20 Hz (wall clock)."""

    def __init__(self, build: str, **options):
        from flightops.sim.px4_firmware.bridge import FirmwarePx4

        self.port = _free_udp_port()
        options.setdefault("start", PAPER_SIL_START)
        self.vehicle = FirmwarePx4(build, port=self.port, **options)
        self.samples: list[TruthSample] = []
        self._stop = threading.Event()

    def __enter__(self) -> "Px4OnOurPhysics":
        self.vehicle.start()
        self._thread = threading.Thread(target=self._sample, daemon=True)
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        self.vehicle.stop()

    def _sample(self) -> None:
        while not self._stop.wait(0.05):
            s = self.vehicle.snapshot()
            self.samples.append(TruthSample(time.time(), s.position, s.velocity, s.armed, s.crashed))

    def link(self, kind: str) -> str:
        return f"px4:udpin://0.0.0.0:{self.port}" if kind == "px4" else f"mavlink:udpin:0.0.0.0:{self.port}"

    def peak_descent_rate(self, since: float = 0.0) -> float:
        """The fastest true descent (m/s) from wall time ``since`` on (paper_sil itself descends at 1.22 m/s)."""
        return max((-s.velocity[2] for s in self.samples if s.wall >= since), default=0.0)

    def wait_airborne(self, process: subprocess.Popen, height: float = 1.0, timeout: float = 120.0) -> None:
        """Block until the vehicle is ``height`` m up, with ``process`` (the flight) still running."""
        deadline = time.monotonic() + timeout
        while not self.samples or self.samples[-1].position[2] < height:
            assert process.poll() is None and time.monotonic() < deadline, f"never got {height} m up"
            time.sleep(0.05)

    def wait_disarmed_on_ground(self, timeout: float = 30.0) -> TruthSample:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if self.samples and not self.samples[-1].armed and self.samples[-1].position[2] < 0.05:
                return self.samples[-1]
            time.sleep(0.1)
        raise AssertionError(f"not disarmed on the ground within {timeout} s: {self.samples[-1:]}\n"
                             f"{self.vehicle.console_tail()}")


_fly = fly_cli


def _review(log_path):
    from flightops.review import review_logs

    return review_logs([log_path]).metrics[0]


def _landing_began(report) -> float:
    """Wall time (s since the epoch) at which the flight's LAND phase began."""
    from flightops.flightlog import read_log
    from log_figures import phase_interval

    log = read_log(report["log"])
    offset = float(np.median(log.state.log_time_ns * 1e-9 - log.state.t))
    return phase_interval(log, "LAND")[0] + offset


def _truth_rms(report, vehicle: Px4OnOurPhysics) -> float:
    from flightops.flightlog import read_log

    log = read_log(report["log"])
    wall = np.array([s.wall for s in vehicle.samples])
    positions = np.array([s.position for s in vehicle.samples])
    # the physics' frame is the plan's (the vehicle rests below the plan's start), whatever anchor PX4's
    # local frame needed
    rms, used = mission_rms_of_truth(log, wall, positions)
    assert used > 100
    return rms


#: PX4's position gains for ``--control onboard``: its defaults (MPC_XY_P 0.95, MPC_XY_VEL_P_ACC 1.8) suit a
#: GNSS-positioned vehicle and tracked paper_sil at 0.105-0.107 m RMS (2026-12-22, both links); an x500 on
#: RTK-grade positioning takes stiffer ones, set as a user would, through the link: 0.060 m
ONBOARD_GAINS = ("--px4-param", "MPC_XY_P=1.5", "--px4-param", "MPC_XY_VEL_P_ACC=3.0")


@pytest.mark.parametrize("kind, control", [("mavlink", "nlhinf"), ("px4", "nlhinf"), ("mavlink", "onboard"),
                                           ("px4", "onboard")])
def test_real_px4_on_our_physics_flies_paper_sil_to_the_end(px4_sitl_path, paper_sil, tmp_path, kind, control):
    gains = ONBOARD_GAINS if control == "onboard" else ()
    with Px4OnOurPhysics(px4_sitl_path, seed=3) as vehicle:
        process, report = _fly(paper_sil / "paper_sil.setpoints.csv", vehicle.link(kind), tmp_path, "--control",
                               control, *gains)
        assert process.returncode == 0, f"{process.stderr[-3000:]}\n--- PX4:\n{vehicle.vehicle.console_tail()}"
        rest = vehicle.wait_disarmed_on_ground()
    assert report["outcome"] == "completed" and report["failsafes"] == [], report["failsafes"]
    assert [p["phase"] for p in report["phases"]] == NOMINAL_PHASES
    assert report["mission_time_flown_s"] >= report["mission_duration_s"] > 100.0
    assert report["tracking_rms_m"] <= RMS_BOUND, report["tracking_rms_m"]
    assert _truth_rms(report, vehicle) <= RMS_BOUND + 0.05  # what it did: the estimate's error on top
    assert not rest.crashed and not any(s.crashed for s in vehicle.samples)
    assert vehicle.peak_descent_rate(since=_landing_began(report)) < DESCENT_BOUND
    targets = _review(report["log"])["targets"]
    assert targets["reached"] == targets["total"] > 0, targets


def test_the_imitation_tracks_within_30_percent_of_real_px4(px4_sitl_path, paper_sil, tmp_path):
    """The same plan, the same ground loop, the same physics core and vehicle, on our imitation of PX4 and on
    real PX4: the TRUE tracking errors (what each vehicle did) agree within 30 %, so a result against the
    imitation means something. Measured 2026-12-22 before the imitation had PX4's current attitude loop
    (tests/test_px4_attitude_response.py) and EKF2's error (flightops/sim/px4/estimator.py): 0.028 m
    against 0.049 m, 43 % apart; after: 0.044 m against real PX4's 0.047-0.054 m (two seeds)."""
    from flightops.sim.px4.server import Px4PeerConfig, SimulatedPx4
    from flightops.sim.quadrotor import build_quadrotor
    from flightops.vehicle.profiles import get_profile

    setpoints = paper_sil / "paper_sil.setpoints.csv"
    with Px4OnOurPhysics(px4_sitl_path, seed=5) as vehicle:
        process, real = _fly(setpoints, vehicle.link("mavlink"), tmp_path / "real", "--control", "nlhinf")
        assert process.returncode == 0, process.stderr[-3000:]
        theirs = _truth_rms(real, vehicle)
    profile = get_profile("px4_x500")
    port = _free_udp_port()
    imitation = SimulatedPx4(build_quadrotor(profile, 5, 500.0, "none", start=(*PAPER_SIL_START, 0.0)), profile,
                             Px4PeerConfig(port=port, seed=5))
    samples = []
    stop = threading.Event()

    def sample():
        while not stop.wait(0.05):
            truth = imitation.truth()
            samples.append(TruthSample(time.time(), np.array(truth.position), np.array(truth.velocity), True, False))

    with imitation:
        sampler = threading.Thread(target=sample, daemon=True)
        sampler.start()
        process, ours_report = _fly(setpoints, f"mavlink:udpin:0.0.0.0:{port}", tmp_path / "imitation", "--control",
                                    "nlhinf")
        stop.set()
        sampler.join(timeout=2.0)
    assert process.returncode == 0, process.stderr[-3000:]
    shadow = Px4OnOurPhysics.__new__(Px4OnOurPhysics)
    shadow.samples = samples
    ours = _truth_rms(ours_report, shadow)
    assert theirs <= RMS_BOUND + 0.05
    assert abs(ours - theirs) <= 0.3 * theirs, (ours, theirs)


def test_ctrl_c_on_real_px4_lands_it(px4_sitl_path, paper_sil, tmp_path):
    """SIGINT to ``flightops fly`` in the air: our landing, confirmed by PX4's land detector; exit 5."""
    with Px4OnOurPhysics(px4_sitl_path, seed=7) as vehicle:
        process = subprocess.Popen([sys.executable, "-m", "flightops", "fly", str(paper_sil / "paper_sil.setpoints.csv"),
                                    "--link", vehicle.link("mavlink"), "--log", str(tmp_path), "--json",
                                    "--px4-param", "COM_OBL_RC_ACT=4"], cwd=REPO, stdout=subprocess.PIPE,
                                   stderr=subprocess.PIPE, text=True)
        try:
            vehicle.wait_airborne(process)
            time.sleep(3.0)
            process.send_signal(signal.SIGINT)
            out, err = process.communicate(timeout=120)
        finally:
            if process.poll() is None:
                process.kill()
                process.wait()
        rest = vehicle.wait_disarmed_on_ground()
    assert process.returncode == 5, err[-3000:]
    report = json.loads(out)
    assert "interrupt" in [e["failsafe"] for e in report["failsafes"]] and report["outcome"] == "landed_early"
    # the first second of the landing stops the mission's own descent (up to 1.22 m/s in paper_sil)
    assert not rest.crashed and vehicle.peak_descent_rate(since=_landing_began(report) + 1.0) < DESCENT_BOUND
    assert _review(report["log"])["complete_log"]


@pytest.mark.parametrize("how", ["killed", "cut"])
def test_a_lost_ground_station_leaves_real_px4_to_land_itself(px4_sitl_path, paper_sil, tmp_path, how):
    """The ground station SIGKILLed in the air (no goodbye), or the link cut for good: PX4's offboard-loss
    failsafe (COM_OF_LOSS_T, then COM_OBL_RC_ACT 4: Land, set through --px4-param and checked before the
    flight) lands it softly, and the log up to the loss is readable."""
    from flightops.flightlog import read_log
    from flightops.sim.faults import FaultPlan, Window

    faults = FaultPlan(cuts=(Window(12.0),)) if how == "cut" else None
    with Px4OnOurPhysics(px4_sitl_path, seed=8, faults=faults) as vehicle:
        process = subprocess.Popen([sys.executable, "-m", "flightops", "fly", str(paper_sil / "paper_sil.setpoints.csv"),
                                    "--link", vehicle.link("mavlink"), "--log", str(tmp_path), "--px4-param",
                                    "COM_OBL_RC_ACT=4"], cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                                   text=True)
        try:
            if how == "killed":
                vehicle.wait_airborne(process)
                time.sleep(3.0)
                process.send_signal(signal.SIGKILL)
                lost = time.time()
            else:
                deadline = time.monotonic() + 120.0
                while vehicle.vehicle.fault_time() is None or vehicle.vehicle.fault_time() < 12.0:
                    assert process.poll() is None and time.monotonic() < deadline, "never got 12 s into the flight"
                    time.sleep(0.05)
                lost = time.time()
            process.wait(timeout=200)
            rest = vehicle.wait_disarmed_on_ground(timeout=90.0)
        finally:
            if process.poll() is None:
                process.kill()
                process.wait()
        highest = max(s.position[2] for s in vehicle.samples)
    assert highest > 1.0 and not rest.crashed
    # PX4's failsafe acts COM_OF_LOSS_T (1 s) after the loss; the mission's own descent may run until then
    assert vehicle.peak_descent_rate(since=lost + 1.5) < DESCENT_BOUND
    logs = sorted(Path(tmp_path).glob("*.mcap"))
    assert logs, "no log written"
    log = read_log(logs[-1])
    assert len(log.state) > 100
    if how == "cut":
        assert process.returncode != 0


@pytest.mark.parametrize("kind", ["mavlink", "px4"])
def test_the_qgc_export_flies_in_real_px4s_auto_mission(px4_sitl_path, paper_sil, tmp_path, kind):
    """paper_sil's QGroundControl export, uploaded (over pymavlink or MAVSDK) and flown by PX4 itself
    (AUTO.MISSION): every item reached, landed at home below the workspace's ceiling all the way."""
    import yaml

    plan = paper_sil / "paper_sil.plan"
    items = json.loads(plan.read_text())["mission"]["items"]
    spec = yaml.safe_load((paper_sil / "paper_sil_x500.yaml").read_text())
    ceiling = spec["workspace"]["center"][2] + spec["workspace"]["half_extents"][2]
    with Px4OnOurPhysics(px4_sitl_path, seed=9) as vehicle:
        process, report = _fly(plan, vehicle.link(kind), tmp_path, timeout=600.0)
        assert process.returncode == 0, f"{process.stderr[-3000:]}\n--- PX4:\n{vehicle.vehicle.console_tail()}"
        rest = vehicle.wait_disarmed_on_ground()
    assert report["outcome"] == "completed" and report["failsafes"] == []
    assert report["link"]["mission_items"] == len(items) == report["link"]["mission_items_reached"]
    assert not rest.crashed and np.linalg.norm(rest.position[:2] - PAPER_SIL_START) < 1.0
    assert max(s.position[2] for s in vehicle.samples) < ceiling


def test_a_push_through_the_geofence_lands_real_px4_where_it_is(px4_sitl_path, paper_sil, tmp_path):
    """A 12 N push west for 1.5 s early in the mission (more than the x500's tilt-limited authority) carries
    the vehicle past the fence (the workspace's x = -5 m plus the 0.3 m default margin): the executor's
    geofence failsafe lands it, PX4 confirms the landing, exit 5."""
    from flightops.sim.faults import FaultPlan, Push

    faults = FaultPlan(pushes=(Push((-12.0, 0.0, 0.0), start=12.0, duration=1.5),))
    with Px4OnOurPhysics(px4_sitl_path, seed=10, faults=faults) as vehicle:
        process, report = _fly(paper_sil / "paper_sil.setpoints.csv", vehicle.link("mavlink"), tmp_path)
        rest = vehicle.wait_disarmed_on_ground()
    assert process.returncode == 5, process.stderr[-3000:]
    assert "geofence" in [e["failsafe"] for e in report["failsafes"]], report["failsafes"]
    assert report["outcome"] == "landed_early"
    assert not rest.crashed and min(s.position[0] for s in vehicle.samples) < -5.3
    assert vehicle.peak_descent_rate(since=_landing_began(report) + 1.0) < DESCENT_BOUND
    assert _review(report["log"])["complete_log"]


@pytest.mark.parametrize("kind", ["mavlink", "px4"])
def test_real_px4_flies_the_plan_at_its_home_geo_with_the_geo_anchor(px4_sitl_path, paper_sil, tmp_path, kind):
    """Our physics' world is the mission's (its origin at paper_sil's home_geo); PX4's estimator starts
    where the vehicle boots, at the plan's start, and says so in GPS_GLOBAL_ORIGIN. ``--anchor geo``
    places the plan by it: the offset is the boot spot's to within PX4's first fixes, and the hop flies
    where it was planned (the truth, not the estimate, is checked)."""
    from flightops.sim.px4.geo import GeoOrigin

    home = GeoOrigin(47.397742, 8.545594, 488.0)  # missions/paper_sil.yaml's home_geo
    with Px4OnOurPhysics(px4_sitl_path, seed=9, origin=home) as vehicle:
        process, report = _fly(paper_sil / "paper_sil.setpoints.csv", vehicle.link(kind), tmp_path, "--control",
                               "nlhinf", "--anchor", "geo", "--duration", "8")
        assert process.returncode == 0, f"{process.stderr[-3000:]}\n--- PX4:\n{vehicle.vehicle.console_tail()}"
        rest = vehicle.wait_disarmed_on_ground()
    assert report["link"]["extra"]["anchor"] == "geo"
    offset = report["link"]["extra"]["anchor_offset_m"]
    assert offset[:2] == pytest.approx([4.0, 4.0], abs=0.1) and abs(offset[2]) < 0.3, offset
    assert _truth_rms(report, vehicle) <= RMS_BOUND + 0.05
    assert not rest.crashed
