"""A Crazyflie fleet over the real protocol (issue 13): N simulated Crazyflies in one physics world.

The world's couplings (collisions, downwash) are unit-tested on the physics cores alone (no cflib).
The flights are the real chain: ``python -m flightops fly NAME.fleet.json --link crazyflie:udp://...``
in a subprocess (stock cflib, one link and one executor thread per vehicle, in real time) against
:class:`~flightops.sim.crazyflie.fleet_server.SimulatedCrazyflieFleet` in this process (one physics
world, one thread stepping every vehicle), whose TRUE positions the test samples after every
physics step. The real-time flights share an xdist group so they never run beside each other.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from fleet_plans import plan_lab_fleet, plan_paper_sil_crazyflie_fleet
from crazyflie_flights import QUIET_FLIGHT, fly_command, run_fly
from fleet_flights import (REALTIME_FLEET, FleetTruth, assert_one_stop_held_the_others,
                           assert_the_fleet_flew_the_mission, fleet_link, fly_fleet, manifest_homes)
from flightops.fly.fleet import ARM_LEAD
from flightops.setpoints import Setpoint
from flightops.sim.crazyflie.fleet_server import SimulatedCrazyflieFleet
from flightops.sim.crazyflie.supervisor import SupervisorState
from flightops.sim.faults import FaultPlan, Window
from flightops.sim.fleet_world import Body, FleetWorld, collisions, downwash_forces
from flightops.sim.quadrotor import build_quadrotor
from flightops.sim.vehicles import CrashReason
from flightops.vehicle.profiles import get_profile

ROOT = Path(__file__).resolve().parent.parent
RADIUS = get_profile("crazyflie21").body_radius

realtime = REALTIME_FLEET


# --- the world, without cflib ------------------------------------------------------------------------
def _hover(core, x, y, z):
    core.command_position(Setpoint(0.0, np.array([x, y, z], float), np.zeros(3), np.zeros(3), 0.0, -1))


def _run(world, seconds, dt=0.002):
    steps = int(round(seconds / dt))
    t0 = world.physics[0].t
    for k in range(steps):
        world.step(dt, t0 + k * dt)


def test_two_vehicles_flown_into_each_other_both_crash_and_the_collision_is_logged():
    a = build_quadrotor("crazyflie21", 0, 500.0, None, start=(-0.3, 0.0, 0.0))
    b = build_quadrotor("crazyflie21", 1, 500.0, None, start=(0.3, 0.0, 0.0))
    world = FleetWorld([a, b], [RADIUS, RADIUS])
    _hover(a, -0.3, 0.0, 0.5)
    _hover(b, 0.3, 0.0, 0.5)
    _run(world, 2.0)
    assert not world.collisions and not a.state.crashed and not b.state.crashed  # apart: no collision
    _hover(a, 0.0, 0.0, 0.5)  # both to the same point
    _hover(b, 0.0, 0.0, 0.5)
    _run(world, 2.0)
    assert len(world.collisions) == 1
    hit = world.collisions[0]
    assert hit.vehicles == (0, 1) and hit.distance < 2 * RADIUS
    for core in (a, b):
        assert core.state.crashed and core.state.crash_reason == CrashReason.COLLISION and not core.state.armed
    _run(world, 1.5)  # motors off: they fall
    assert a.state.position[2] < 0.05 and b.state.position[2] < 0.05


def test_no_collision_between_vehicles_standing_on_the_ground_nor_between_distant_ones():
    assert collisions([Body(np.zeros(3), 0.0, RADIUS), Body(np.array([0.05, 0, 0]), 0.0, RADIUS)]) == []
    far = 2 * RADIUS + 0.01
    assert collisions([Body(np.array([0, 0, 1.0]), 0.3, RADIUS), Body(np.array([far, 0, 1.0]), 0.3, RADIUS)]) == []
    near = 2 * RADIUS - 0.01
    assert len(collisions([Body(np.array([0, 0, 1.0]), 0.3, RADIUS),
                           Body(np.array([near, 0, 1.0]), 0.3, RADIUS)])) == 1


def test_downwash_force_is_below_the_upper_vehicle_only_and_decays():
    upper = Body(np.array([0.0, 0.0, 1.0]), 0.3, RADIUS)

    def on(position, thrust=0.3):
        return downwash_forces([Body(np.array([0.0, 0.0, 1.0]), thrust, RADIUS),
                                Body(np.array(position, float), 0.28, RADIUS)])

    forces = on([0.0, 0.0, 0.7])
    assert forces[1, 2] < 0 and np.all(forces[1, :2] == 0) and np.all(forces[0] == 0)  # the upper feels nothing
    assert on([0.0, 0.0, 0.4])[1, 2] > forces[1, 2]  # further below: weaker
    assert on([0.1, 0.0, 0.7])[1, 2] > forces[1, 2]  # off the axis: weaker
    assert on([0.0, 0.0, 0.7], thrust=0.6)[1, 2] == pytest.approx(2 * forces[1, 2])  # scales with the thrust
    assert on([2 * RADIUS + 0.01, 0.0, 0.7])[1, 2] == 0  # outside the cylinder
    assert on([0.0, 0.0, -0.01])[1, 2] == 0  # more than 1 m below
    assert on([0.0, 0.0, 0.7], thrust=0.0)[1, 2] == 0  # motors off
    assert downwash_forces([upper])[0, 2] == 0


def _lower_dip(with_upper_above: bool) -> tuple[float, float]:
    lower = build_quadrotor("crazyflie21", 0, 500.0, None, start=(0.0, 0.0, 0.0))
    upper = build_quadrotor("crazyflie21", 1, 500.0, None, start=(0.4, 0.0, 0.0))
    world = FleetWorld([lower, upper], [RADIUS, RADIUS])
    _hover(lower, 0.0, 0.0, 0.5)
    _hover(upper, 0.4, 0.0, 0.9)
    _run(world, 3.0)
    if with_upper_above:
        _hover(upper, 0.0, 0.0, 0.9)
    heights, force = [], 0.0
    for k in range(1000):
        world.step(0.002, lower.t)
        heights.append(lower.state.position[2])
        force = min(force, world.forces[0, 2])
    assert not world.collisions
    return min(heights[250:]), force


def test_downwash_pushes_the_lower_vehicle_down():
    alone, no_force = _lower_dip(with_upper_above=False)
    below, force = _lower_dip(with_upper_above=True)
    assert no_force == 0 and force < -0.005  # N: ~4 % of a Crazyflie's weight 0.4 m below another
    assert below < alone - 0.005, (below, alone)


# --- the fleet over cflib ----------------------------------------------------------------------------
@pytest.fixture(scope="module")
def planned(tmp_path_factory):
    return plan_lab_fleet(tmp_path_factory.mktemp("cffleet"))


@pytest.fixture(scope="module")
def paper_sil(tmp_path_factory):
    return plan_paper_sil_crazyflie_fleet(tmp_path_factory.mktemp("cfsil"))


def _flies_to_the_end(planned: Path, tmp_path: Path, **expected) -> None:
    manifest = json.loads(planned.read_text())
    with SimulatedCrazyflieFleet(manifest_homes(planned), port=0) as fleet:
        truth = FleetTruth(fleet, manifest["vertical_separation_m"])
        result = fly_fleet(planned, fleet, tmp_path)
        assert result.returncode == 0, f"physics overruns {fleet.overruns}\n" + result.stderr[-3000:]
        finals = [np.asarray(v.physics.state.position) for v in fleet.vehicles]
        assert not fleet.world.collisions and not fleet.errors
        assert all(not v.physics.state.crashed and not v.bridge.motors_running for v in fleet.vehicles)
    print(f"physics overruns {fleet.overruns}")
    assert_the_fleet_flew_the_mission(planned, result, finals, truth, **expected)


@realtime
def test_three_crazyflies_fly_the_lab_fleet_end_to_end_over_cflib(planned, tmp_path):
    _flies_to_the_end(planned, tmp_path)


@realtime
def test_three_crazyflies_fly_a_paper_sil_sized_fleet_end_to_end_over_cflib(paper_sil, tmp_path):
    """paper_sil's 10 x 10 x 5 m area for three Crazyflies (``fleet_plans.py``: 9 targets, 50 s): its arrival
    distance is 0.3 m and its take-off height 1.0 m."""
    _flies_to_the_end(paper_sil, tmp_path, target_within=0.3, flew_above=1.2)


@pytest.fixture(scope="module")
def four(tmp_path_factory):
    """The lab for four Crazyflies at the default homes: the deconfliction starts vehicle 4 later (7.5 s)."""
    manifest = plan_lab_fleet(tmp_path_factory.mktemp("cffour"), vehicles=4)
    offsets = [v["start_offset_s"] for v in json.loads(manifest.read_text())["vehicles"]]
    assert offsets[:3] == [0.0, 0.0, 0.0] and offsets[3] > 2.0, offsets
    return manifest


@realtime
def test_a_vehicle_that_connects_late_holds_back_the_later_ones_so_the_plans_start_offsets_hold(four, tmp_path):
    """Vehicle 1's link is slow for its first 8 s (every datagram 25 ms late each way, from before the ground
    starts), so its connect (cflib's table-of-contents download, one request at a time) ends late and with it the
    preflight gate of vehicles 1-3: vehicle 4, planned to start its offset after them, must arm that long after
    the gate all the same (it armed ~3 s early when each vehicle's clock began with its own connect)."""
    manifest = json.loads(four.read_text())
    offset = manifest["vehicles"][3]["start_offset_s"]
    with SimulatedCrazyflieFleet(manifest_homes(four), port=0) as fleet:
        truth = FleetTruth(fleet, manifest["vertical_separation_m"])
        fleet.vehicles[0].set_faults(FaultPlan(latency=0.025, delay_during=Window(0.0, 8.0)))
        result = fly_fleet(four, fleet, tmp_path)
        finals = [np.asarray(v.physics.state.position) for v in fleet.vehicles]
        assert not fleet.world.collisions
    assert result.returncode == 0, result.stderr[-3000:]
    arming = [e for e in result.report["events"] if e["kind"] == "arming"]
    assert [e["vehicle"] for e in arming] == [4] and arming[0]["late_s"] < 0.1, arming
    flights = {e["vehicle"]: e["t"] for e in result.report["events"] if e["kind"] == "start" and "vehicle" in e}
    assert flights[4] == pytest.approx(max(0.0, offset - ARM_LEAD), abs=0.1)  # it connected early
    assert_the_fleet_flew_the_mission(four, result, finals, truth)  # which checks the starts' offsets


@realtime
def test_a_link_cut_on_one_crazyflie_holds_the_others(planned, tmp_path):
    with SimulatedCrazyflieFleet(manifest_homes(planned), port=0) as fleet:
        truth = FleetTruth(fleet, 0.5)
        # vehicle 2's link is cut for good once it is up and flying its route: it lands on its own
        truth.up_callbacks[1] = (0.6, lambda: fleet.vehicles[1].set_faults(FaultPlan(cuts=(Window(0.0, 60.0),))))
        result = fly_fleet(planned, fleet, tmp_path)
        stopped = fleet.vehicles[1].physics.state
        others = [fleet.vehicles[k].physics.state for k in (0, 2)]
    assert_one_stop_held_the_others(result, stopped=2, count=3)
    assert stopped.position[2] < 0.05 and all(o.position[2] < 0.05 and not o.crashed for o in others)


@realtime
def test_one_crazyflie_that_does_not_answer_means_nobody_arms(planned, tmp_path):
    with SimulatedCrazyflieFleet(manifest_homes(planned)[:2], port=0) as fleet:
        import socket

        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as silent:  # a port where nothing answers
            silent.bind(("127.0.0.1", 0))
            port = silent.getsockname()[1]
            link = fleet_link(fleet) + f",udp://127.0.0.1:{port}"
            result = run_fly(fly_command(planned, link, tmp_path / "logs", *QUIET_FLIGHT, "--connect-timeout", "3"),
                             timeout=110.0)
        assert result.returncode == 2, result.stderr[-2000:]
        assert f"vehicle 3 (udp://127.0.0.1:{port})" in result.stderr and "nobody" in result.stderr
        assert "Traceback" not in result.stderr
        for v in fleet.vehicles:  # the two that answered were never armed, never left the ground
            assert SupervisorState.FLYING not in [state for _, state in v.supervisor.transitions]
            assert v.physics.state.position[2] < 0.01 and not v.bridge.motors_running


def test_fleet_link_uris_brace_ranges_comma_lists_and_shell_expanded_words():
    from flightops.commands.fly import join_link_words
    from flightops.fly.fleet_links import expand_link_uris

    assert expand_link_uris("radio://0/80/2M/E7E7E7E7E{1..3}") == [f"radio://0/80/2M/E7E7E7E7E{k}" for k in (1, 2, 3)]
    assert expand_link_uris("udp://127.0.0.1:{19850..19851}") == ["udp://127.0.0.1:19850", "udp://127.0.0.1:19851"]
    assert expand_link_uris("udp://a:1,udp://b:2") == ["udp://a:1", "udp://b:2"]
    assert expand_link_uris("radio://0/80/2M/E7E7E7E7{E1,E2}") == ["radio://0/80/2M/E7E7E7E7E1",
                                                                     "radio://0/80/2M/E7E7E7E7E2"]
    words = ["fly", "x.fleet.json", "--link", "crazyflie:udp://a:1", "crazyflie:udp://a:2", "--json"]
    assert join_link_words(words) == ["fly", "x.fleet.json", "--link", "crazyflie:udp://a:1,crazyflie:udp://a:2",
                                      "--json"]
    assert expand_link_uris("udp://a:1,crazyflie:udp://a:2") == ["udp://a:1", "udp://a:2"]


def test_the_fleet_command_line_serves_n_vehicles_at_their_homes(planned, tmp_path):
    done = subprocess.run([sys.executable, "-m", "flightops", "sim", "crazyflie", "--count", "3", "--port", "0",
                           "--fleet", str(planned), "--duration", "0.5", "--json"],
                          capture_output=True, text=True, cwd=tmp_path, timeout=60)
    assert done.returncode == 0, done.stderr
    out = json.loads(done.stdout.strip().splitlines()[-1])
    assert out["homes"] == [list(h) for h in manifest_homes(planned)] and len(set(out["uris"])) == 3
    assert out["collisions"] == [] and out["errors"] == []
    bad = subprocess.run([sys.executable, "-m", "flightops", "sim", "crazyflie", "--count", "2", "--homes", "0,0",
                          "--duration", "0"], capture_output=True, text=True, cwd=tmp_path, timeout=60)
    assert bad.returncode == 2 and "--homes" in bad.stderr and "Traceback" not in bad.stderr
