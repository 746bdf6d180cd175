"""A PX4 fleet over the real protocols (issue 13): N simulated PX4s in one physics world.

The flights are the real chain: ``python -m flightops fly NAME.fleet.json --link px4:udpin://...,...`` (stock
MAVSDK) or ``--link mavlink:udpin:...,...`` (stock pymavlink) in a subprocess (one link and one executor thread
per vehicle, in real time) against :class:`~flightops.sim.px4.fleet_server.SimulatedPx4Fleet` in this process
(one physics world, one thread ticking every vehicle), whose TRUE positions the test samples on the world's
thread (every 10 ms of world time). Each simulated PX4's local frame starts at its own home, as a real PX4's
does, so every plan must be anchored at its own vehicle's home to come out where the manifest puts it. The real-time flights share the
fleets' xdist group, so they never run beside each other.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from crazyflie_flights import fly_command, run_fly
from fleet_plans import plan_short_paper_sil_fleet, plan_x500_lab_fleet
from fleet_flights import (REALTIME_FLEET, FleetTruth, assert_a_cut_holds_the_other_and_ctrl_c_lands_both,
                           assert_the_px4_fleet_flew_the_mission, manifest_homes)
from flightops.sim.faults import FaultPlan
from flightops.sim.px4 import modes
from flightops.sim.px4.fleet_server import SimulatedPx4Fleet
from flightops.sim.px4.server import Px4PeerConfig
from flightops.sim.vehicles import CrashReason

REPO = Path(__file__).resolve().parents[1]
#: quick landings on the simulated PX4s: the land detector and the disarm after a landing (PX4: 1 s, 2 s)
QUICK_LANDING = (("LNDMC_TRIG_TIME", 0.3), ("COM_DISARM_LAND", 0.3))
#: what every fleet flight here is given: PX4's offboard loss must land (the fleet writes it to each vehicle),
#: and bounds a loaded machine does not trip by itself (a state 0.5 s old, a cycle 1 s late: defaults 0.1 s)
FLY_OPTIONS = ("--px4-param", "COM_OBL_RC_ACT=4", "--stall-bound", "1.0", "--stale-bound", "0.5")
#: m the TRUE separation flown may fall below the planned bound: two vehicles' tracking error over a real-time
#: link (measured under load: see docs/fleet.md, "A PX4 fleet")
SEPARATION_TOLERANCE = 0.15
#: m from home (horizontally) a landed vehicle's TRUE position may be
AT_HOME = 0.3

realtime = REALTIME_FLEET
pytestmark = pytest.mark.timeout(240)


def _fleet(manifest: Path, **options) -> SimulatedPx4Fleet:
    return SimulatedPx4Fleet(manifest_homes(manifest), Px4PeerConfig(port=0, params=QUICK_LANDING), **options)


@pytest.fixture(scope="module")
def lab(tmp_path_factory):
    return plan_x500_lab_fleet(tmp_path_factory.mktemp("x500lab"))


@pytest.fixture(scope="module")
def paper_sil(tmp_path_factory):
    return plan_short_paper_sil_fleet(tmp_path_factory.mktemp("paper_sil"))


# --- the world, without a ground station ---------------------------------------------------------------
def test_two_px4s_taking_off_too_close_collide_in_the_one_world_and_both_fall():
    fleet = SimulatedPx4Fleet([(0.0, 0.0), (0.6, 0.0)], Px4PeerConfig(port=0))  # 0.6 m < two x500 radii 0.82 m
    for _ in range(50):  # on the ground side by side: no collision
        fleet.step()
    assert not fleet.world.collisions
    for v in fleet.vehicles:  # stepped, never started: no socket; the commander straight away
        v.commander.request_arm(True, False, time.monotonic())
        v.commander.request_mode(modes.AUTO_TAKEOFF, time.monotonic())
    for _ in range(500):
        fleet.step()
    assert len(fleet.world.collisions) == 1 and fleet.world.collisions[0].vehicles == (0, 1)
    for v in fleet.vehicles:
        truth = v.true_state()
        assert truth.crashed and truth.crash_reason == CrashReason.COLLISION
        assert truth.position[2] < 0.05 and np.all(truth.motor_thrusts < 1e-6)  # motors off: they fell


def test_the_worlds_downwash_reaches_each_px4s_physics():
    fleet = SimulatedPx4Fleet([(0.0, 0.0), (3.0, 0.0)], Px4PeerConfig(port=0))
    forces = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, -3.0]])
    fleet.world.interact = lambda t, states: forces  # a unit test of the wiring: the world's own forces are
    fleet.step()                                     # tested in test_fleet_crazyflie.py
    assert np.array_equal(fleet.vehicles[1].external_force, forces[1])
    assert np.array_equal(fleet.vehicles[1]._push, forces[1]) and not fleet.vehicles[0]._push.any()


def test_fleet_vehicles_follow_px4_sitls_instances_and_their_gps_origins_are_their_homes():
    fleet = SimulatedPx4Fleet([(0.0, 0.0), (30.0, 40.0)], Px4PeerConfig(port=14540))
    assert [v.config.port for v in fleet.vehicles] == [14540, 14541]
    assert [v.system_id for v in fleet.vehicles] == [1, 2]
    assert fleet.link_spec("px4", "0.0.0.0") == "px4:udpin://0.0.0.0:14540,14541"
    origins = [v.geo.to_global(v.local_origin) for v in fleet.vehicles]
    north = (origins[1][0] - origins[0][0]) * math.pi / 180 * 6371000.0
    east = (origins[1][1] - origins[0][1]) * math.pi / 180 * 6371000.0 * math.cos(math.radians(origins[0][0]))
    assert north == pytest.approx(40.0, abs=0.01) and east == pytest.approx(30.0, abs=0.01)


# --- flights over MAVSDK and pymavlink ----------------------------------------------------------------
def _fly(manifest, fleet, kind, tmp_path, *options):
    return run_fly(fly_command(manifest, fleet.link_spec(kind), tmp_path / "logs", *FLY_OPTIONS, *options),
                   timeout=200.0)


def _flies_to_the_end(manifest: Path, kind: str, tmp_path) -> dict:
    """Fly ``manifest`` over ``kind`` against a fleet at its homes; the figures measured."""
    document = json.loads(manifest.read_text())
    with _fleet(manifest) as fleet:
        truth = FleetTruth(fleet, document["vertical_separation_m"])
        result = _fly(manifest, fleet, kind, tmp_path)
        assert result.returncode == 0, f"physics overruns {fleet.overruns}\n" + result.stderr[-3000:]
        finals = [v.true_state() for v in fleet.vehicles]
        overruns = fleet.overruns
        assert not fleet.world.collisions and not fleet.errors and not any(v.error for v in fleet.vehicles)
        assert not any(v.armed for v in fleet.vehicles)
    figures = assert_the_px4_fleet_flew_the_mission(manifest, kind, result, finals, truth, fleet.profile.body_radius,
                                                    SEPARATION_TOLERANCE, AT_HOME)
    figures["physics_overruns"] = overruns
    print(f"{manifest.name} over {kind}: {figures}")
    return figures


@realtime
def test_two_px4s_fly_the_lab_fleet_end_to_end_over_mavsdk(lab, tmp_path):
    _flies_to_the_end(lab, "px4", tmp_path)


@realtime
def test_two_px4s_fly_a_paper_sil_sized_fleet_end_to_end_over_pymavlink(paper_sil, tmp_path):
    _flies_to_the_end(paper_sil, "mavlink", tmp_path)


@realtime
def test_a_link_cut_on_one_px4_holds_the_other_and_ctrl_c_lands_both(lab, tmp_path):
    """Vehicle 1's link is cut (3 s) while it dwells at its second target (5-7 s into the lab mission) and vehicle 2
    flies east at 0.8-1.3 m/s, the two 4.1-4.3 m apart: vehicle 1 stops on its own failsafe, so vehicle 2 holds where
    it is (its TRUE position stays near where it was, where its plan moves it on); then Ctrl-C lands both, straight
    down.

    Earlier in the mission the two routes cross 0.6-0.9 m apart vertically (the plan's 0.5 m rule); a vehicle stopped
    there lands below the other's held column, and the other, landing straight down (Ctrl-C, or the fleet's landing),
    came down 0.81 m beside it: two x500s (0.41 m radius) collided. Not what this test is about: see docs/fleet.md."""
    with _fleet(lab) as fleet:
        assert_a_cut_holds_the_other_and_ctrl_c_lands_both(lab, fleet, tmp_path, FLY_OPTIONS,
                                                           lambda: [v.true_state() for v in fleet.vehicles])


@realtime
def test_links_given_in_the_wrong_order_are_refused_and_nobody_arms(lab, tmp_path):
    """Anchoring each plan at its vehicle's resting spot alone would fly vehicle 1's plan from vehicle 2's home;
    the vehicles' GPS origins (their homes on Earth) tell, and the fleet is refused before anyone arms."""
    with _fleet(lab) as fleet:
        ports = list(reversed(fleet.ports))
        link = "mavlink:udpin:127.0.0.1:" + ",".join(str(p) for p in ports)
        result = run_fly(fly_command(lab, link, tmp_path / "logs", *FLY_OPTIONS), timeout=120.0)
        armed = ["Armed by external command" in [text for _, text in v.events] for v in fleet.vehicles]
        heights = [v.true_state().position[2] for v in fleet.vehicles]
    assert result.returncode == 2, result.stderr[-3000:]
    assert "nobody took off" in result.stderr and "GPS origin" in result.stderr and "Traceback" not in result.stderr
    assert armed == [False, False] and max(heights) < 0.01


def test_a_wrong_number_of_links_is_refused_before_anything_connects(lab, tmp_path):
    for link in ("px4:udpin://0.0.0.0:14540", "mavlink:udpin:0.0.0.0:14540,14541,14542",
                 "px4:udpin://0.0.0.0:14540,udpin://0.0.0.0:14540"):
        done = subprocess.run([sys.executable, "-m", "flightops", "fly", str(lab), "--link", link, "--log",
                               str(tmp_path / "logs")], capture_output=True, text=True, cwd=REPO, timeout=60)
        assert done.returncode == 2 and "--link" in done.stderr and "Traceback" not in done.stderr, done.stderr
    assert not (tmp_path / "logs").exists()  # nothing connected, nothing written


def test_px4_fleet_link_urls_comma_lists_bare_ports_and_brace_ranges():
    from flightops.commands.fly import join_link_words
    from flightops.fly.fleet_links import expand_link_uris

    assert expand_link_uris("udpin://0.0.0.0:14540,14541", "px4") == ["udpin://0.0.0.0:14540", "udpin://0.0.0.0:14541"]
    assert expand_link_uris("udpin://0.0.0.0:{14540..14542}", "px4") == [f"udpin://0.0.0.0:{p}"
                                                                          for p in (14540, 14541, 14542)]
    assert expand_link_uris("udpin:0.0.0.0:14540,udpin:0.0.0.0:14545", "mavlink") == ["udpin:0.0.0.0:14540",
                                                                                      "udpin:0.0.0.0:14545"]
    words = ["fly", "x.fleet.json", "--link", "px4:udpin://0.0.0.0:14540", "px4:udpin://0.0.0.0:14541", "--json"]
    assert join_link_words(words)[3] == "px4:udpin://0.0.0.0:14540,px4:udpin://0.0.0.0:14541"
    assert expand_link_uris(join_link_words(words)[3].partition(":")[2], "px4") == ["udpin://0.0.0.0:14540",
                                                                                     "udpin://0.0.0.0:14541"]


def test_the_fleet_command_line_serves_n_px4s_at_the_manifests_homes_and_refuses_bad_counts(lab, tmp_path):
    from flightops.console import Console
    from flightops.errors import InputError
    from flightops.sim.px4.serve import run_peer

    done = subprocess.run([sys.executable, "-m", "flightops", "sim", "px4", "--count", "2", "--fleet", str(lab),
                           "--port", "24540", "--duration", "0.5", "--json"], capture_output=True, text=True, cwd=REPO,
                          timeout=60)
    assert done.returncode == 0, done.stderr
    out = json.loads(done.stdout.strip().splitlines()[-1])
    assert out["homes"] == [list(h) for h in manifest_homes(lab)] and out["ports"] == [24540, 24541]
    assert out["system_ids"] == [1, 2] and out["collisions"] == [] and out["errors"] == []
    bad = subprocess.run([sys.executable, "-m", "flightops", "sim", "px4", "--count", "2", "--homes", "0,0",
                          "--duration", "0"], capture_output=True, text=True, cwd=REPO, timeout=60)
    assert bad.returncode == 2 and "--homes" in bad.stderr and "Traceback" not in bad.stderr, bad.stderr
    for options, named in ((("--count", "0"), "--count"), (("--count", "11"), "--count"),
                           (("--homes", "0,0;3,0"), "--homes"), (("--count", "2", "--start", "1,1"), "--start"),
                           (("--count", "2", "--homes", "0,0;a,b"), "--homes"),
                           (("--count", "2", "--fleet", str(tmp_path / "missing.fleet.json")), "missing.fleet.json"),
                           (("--count", "2", "--port", "65535"), "--port")):
        with pytest.raises(InputError) as refused:
            run_peer([*options, "--duration", "0"], Console())
        assert named in str(refused.value), (options, str(refused.value))


def test_the_fleet_gives_each_vehicle_its_own_fault_plan():
    fleet = SimulatedPx4Fleet([(0.0, 0.0), (3.0, 0.0)], Px4PeerConfig(port=0),
                              faults={1: FaultPlan(refuse_arming=True)})
    assert [v.commander.preflight_ok for v in fleet.vehicles] == [True, False]
