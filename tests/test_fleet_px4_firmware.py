"""A fleet of real PX4s (issue 13): the imitation fleet's flights (``test_fleet_px4.py``) against N PX4 SITL processes.

Marked ``px4_sitl``: they run where ``FLIGHTOPS_PX4_SITL`` points at a PX4 SITL build and skip elsewhere (CI has
none). The chain is the imitation fleet's: ``python -m flightops fly NAME.fleet.json --link px4:udpin://...,...``
(stock MAVSDK) or ``mavlink:udpin:...`` (stock pymavlink) in a subprocess, one link and one executor thread per
vehicle; but each vehicle is real PX4 (its EKF2 on GNSS, barometer and magnetometer, its commander, position
and attitude controllers, land detector, failsafes) on our physics, all of them in one world
(:class:`~flightops.sim.px4_firmware.fleet.FirmwarePx4Fleet`: collisions, downwash, one lockstep clock), whose
TRUE positions the test samples on the world's thread.
"""

from __future__ import annotations

import glob
import json
import os
import socket
import subprocess
import sys
import signal
import tempfile
import time
from pathlib import Path

import pytest

from crazyflie_flights import fly_command
from fleet_flights import (REALTIME_FLEET, FleetTruth, assert_a_cut_holds_the_other_and_ctrl_c_lands_both,
                           assert_the_px4_fleet_flew_the_mission, manifest_homes)
from fleet_plans import plan_short_paper_sil_fleet, plan_x500_lab_fleet

pytestmark = [pytest.mark.px4_sitl, pytest.mark.timeout(600), REALTIME_FLEET]

REPO = Path(__file__).resolve().parents[1]
#: quick landings (PX4's land detector trigger and disarm after landing: 1 s, 2 s by default)
QUICK_LANDING = {"LNDMC_TRIG_TIME": 0.3, "COM_DISARM_LAND": 0.3}
#: what every flight is given: PX4's offboard loss must land, and the loaded machine's bounds (test_fleet_px4.py)
FLY_OPTIONS = ("--px4-param", "COM_OBL_RC_ACT=4", "--stall-bound", "1.0", "--stale-bound", "0.5")
#: m the TRUE separation flown may fall below the planned bound: two vehicles' tracking error (each PX4's position
#: is its EKF2's, from GNSS; measured 0.024-0.028 m below it twice in 7 flights under load: docs/fleet.md, "A fleet of
#: real PX4s")
SEPARATION_TOLERANCE = 0.15
#: s a fleet flight may take before the test stops it (52-80 s measured: a loaded host slows the world, and every PX4
#: with it, to 0.64-0.99 of real time over a flight: docs/fleet.md)
FLIGHT_BOUND = 240.0
#: (m, s): vehicle 1's link is cut this long after it first climbs this high (TRUE height). The hold must come
#: 4.6-7.5 s into vehicle 2's mission, where its plan moves more than 1.5 m in the 2.5 s after it. Measured on real
#: PX4: the executor stops a vehicle 1.5-2.6 s into a cut on link_lost, but within 0.5 s on tracking_error when the cut
#: catches it fast (1.7 m/s: its state, no longer measured, drifts from the plan); so the imitation's (2.35 m, 1.5 s)
#: held once 8.6 s in (1.4 m), and (2.0 m, 0 s) twice 3.4-3.5 s in (0.3 m). Vehicle 1 passes 2.35 m ~4.3 s in,
#: slowing to its dwell at 5 s: cut 0.2 s after, the hold came 4.8-7.4 s in while vehicle 2 started with vehicle 1.
#: With the per-pair vertical separations vehicle 2 starts 1.0 s later (its mission time is the fleet's less 1 s),
#: and that cut held it 4.0 s into its mission (0.75 m planned: the check failed); so the cut comes 1.0 s later,
#: in vehicle 1's dwell
CUT_WHEN = (2.35, 1.2)
#: m from home (horizontally) a landed vehicle's TRUE position may be (its estimate is GNSS-grade)
AT_HOME = 0.3


@pytest.fixture(scope="module")
def lab(tmp_path_factory):
    return plan_x500_lab_fleet(tmp_path_factory.mktemp("x500lab_firmware"))


@pytest.fixture(scope="module", params=["short", "shipped"])
def paper_sil(request, tmp_path_factory):
    """paper_sil for two x500s: the imitation's short flight (3 targets), and with the shipped sensor (16)."""
    return plan_short_paper_sil_fleet(tmp_path_factory.mktemp("paper_sil_firmware"), short=request.param == "short")


def _free_ground_ports(count: int) -> int:
    """A first UDP port with ``count`` free ports from it (the ground station listens there), away from PX4's."""
    for base in range(24540, 30000, 10):
        probes = []
        try:
            for port in range(base, base + count):
                probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                probes.append(probe)
                probe.bind(("127.0.0.1", port))
            return base
        except OSError:
            continue
        finally:
            for probe in probes:
                probe.close()
    raise RuntimeError("no free UDP ports for the ground station")


def _fleet(build, manifest: Path, faults=None, seed: int = 3):
    from flightops.sim.px4.cli import manifest_origin
    from flightops.sim.px4.geo import GeoOrigin
    from flightops.sim.px4_firmware.fleet import FirmwarePx4Fleet

    origin = manifest_origin(str(manifest), GeoOrigin())  # the plan frame's home on Earth, as the command line's
    return FirmwarePx4Fleet(build, manifest_homes(manifest), port=_free_ground_ports(len(manifest_homes(manifest))),
                            seed=seed, origin=origin, params=QUICK_LANDING, faults=faults)


def _fly(manifest: Path, fleet, kind: str, tmp_path: Path):
    """``flightops fly`` of the fleet to its end; a flight that does not end within the bound is stopped (SIGINT,
    then killed) and the test fails with what it said and the fleet's events."""
    from crazyflie_flights import FlyResult, _environment, _result

    command = fly_command(manifest, fleet.link_spec(kind), tmp_path / "logs", *FLY_OPTIONS)
    started = time.monotonic()
    process = subprocess.Popen(command, cwd=REPO, env=_environment(), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                               text=True)
    try:
        stdout, stderr = process.communicate(timeout=FLIGHT_BOUND)
    except subprocess.TimeoutExpired:
        process.send_signal(signal.SIGINT)
        try:
            stdout, stderr = process.communicate(timeout=30.0)
        except subprocess.TimeoutExpired:
            process.kill()
            stdout, stderr = process.communicate()
        events = [line for path in (tmp_path / "logs").glob("*/fleet.jsonl") for line in path.read_text().splitlines()]
        snapshots = [v.snapshot() for v in fleet.vehicles]
        raise AssertionError(f"the fleet's flight did not end within {FLIGHT_BOUND:g} s (world at {fleet.time:.1f} s, "
                             f"{fleet.overruns} overruns); vehicles: "
                             + "; ".join(f"z {s.position[2]:.2f} armed {s.armed}" for s in snapshots)
                             + "\n" + stderr[-3000:] + "\nevents:\n" + "\n".join(events[-20:]))
    result: FlyResult = _result(process.returncode, stdout, stderr, time.monotonic() - started)
    return result


def _disarmed(fleet) -> bool:
    return not any(v.snapshot().armed for v in fleet.vehicles)


def _flies_to_the_end(build: str, manifest: Path, kind: str, tmp_path: Path) -> dict:
    """Two real PX4s at ``manifest``'s homes fly it over ``kind`` to the end; the figures measured."""
    document = json.loads(manifest.read_text())
    with _fleet(build, manifest) as fleet:
        truth = FleetTruth(fleet, document["vertical_separation_m"])
        boot_overruns, steps0 = fleet.overruns, fleet.time
        result = _fly(manifest, fleet, kind, tmp_path)
        overruns = fleet.overruns - boot_overruns
        assert result.returncode == 0, (f"world overruns {overruns}\n" + result.stderr[-3000:]
                                        + "\n--- PX4 1:\n" + fleet.vehicles[0].console_tail())
        finals = [v.physics.state for v in fleet.vehicles]
        lockstep = [(v.snapshot().steps, v.snapshot().actuator_messages, v.snapshot().lockstep_misses)
                    for v in fleet.vehicles]
        assert not fleet.world.collisions and not fleet.errors and not fleet.errors_of_vehicles()
        assert all(v.snapshot().firmware_alive for v in fleet.vehicles)
        world_s = fleet.time - steps0
    assert _disarmed(fleet)
    figures = assert_the_px4_fleet_flew_the_mission(manifest, kind, result, finals, truth, fleet.profile.body_radius,
                                                    SEPARATION_TOLERANCE, AT_HOME)
    figures.update(world_overruns=overruns, world_pace=round(world_s / result.elapsed, 3), lockstep=lockstep,
                   tracking_rms_m=[round(v["flights"][0]["tracking_rms_m"], 3) for v in result.report["vehicles"]])
    print(f"two real PX4s, {manifest.name} over {kind}: {figures}; load {os.getloadavg()[0]:.1f}")
    return figures


@pytest.mark.parametrize("kind", ["px4", "mavlink"])
def test_two_real_px4s_fly_the_lab_fleet_end_to_end(px4_sitl_path, lab, tmp_path, kind):
    """Over MAVSDK (``px4``) and pymavlink (``mavlink``)."""
    _flies_to_the_end(px4_sitl_path, lab, kind, tmp_path)


def test_two_real_px4s_fly_a_paper_sil_sized_fleet_end_to_end_over_pymavlink(px4_sitl_path, paper_sil, tmp_path):
    """The imitation fleet's paper_sil-sized flight (``test_fleet_px4.py``): ``missions/paper_sil.yaml``'s
    10 x 10 x 5 m area, its obstacles and its route speeds, shared by two x500s (``fleet_plans.py``); and the
    shipped mission's 16 targets (the two fly 63 s)."""
    _flies_to_the_end(px4_sitl_path, paper_sil, "mavlink", tmp_path)


def test_a_link_cut_on_one_real_px4_holds_the_other_and_ctrl_c_lands_both(px4_sitl_path, lab, tmp_path):
    """The imitation fleet's test (``test_fleet_px4.py``, which says why the cut comes where it does): vehicle 1's
    link is cut for 3 s while it dwells at its second target; its PX4 loses the offboard stream, the executor its
    state: it stops on its own failsafe, vehicle 2 holds where it is, then Ctrl-C lands both. A cut earlier in the
    mission, where the two routes cross, ends in a collision: PX4's offboard-loss landing (COM_OBL_RC_ACT 4) took
    vehicle 2 straight down 0.82 m beside vehicle 1 below it (measured: docs/fleet.md)."""
    with _fleet(px4_sitl_path, lab, seed=5) as fleet:
        figures = assert_a_cut_holds_the_other_and_ctrl_c_lands_both(lab, fleet, tmp_path, FLY_OPTIONS,
                                                                     lambda: [v.physics.state for v in fleet.vehicles],
                                                                     cut_when=CUT_WHEN)
        assert not fleet.errors_of_vehicles()
    print(f"link cut on real PX4 1: {figures}")


def _px4_workdirs() -> set[str]:
    return set(glob.glob(os.path.join(tempfile.gettempdir(), "flightops-px4-*")))


def test_the_fleet_command_line_boots_n_px4s_and_refuses_a_missing_build_or_taken_instances(px4_sitl_path, lab):
    port = _free_ground_ports(2)
    done = subprocess.run([sys.executable, "-m", "flightops", "sim", "px4", "--count", "2", "--firmware", px4_sitl_path,
                           "--fleet", str(lab), "--port", str(port), "--duration", "2", "--json"],
                          capture_output=True, text=True, cwd=REPO, timeout=180)
    assert done.returncode == 0, done.stderr
    out = json.loads(done.stdout.strip().splitlines()[-1])
    assert out["homes"] == [list(h) for h in manifest_homes(lab)] and out["ports"] == [port, port + 1]
    assert len(set(out["instances"])) == 2 and out["collisions"] == [] and out["errors"] == []
    assert all(v["actuator_messages"] > 100 for v in out["vehicles"])  # every PX4 ran in lockstep with the world

    def refused(*options: str, named: str) -> None:
        before = _px4_workdirs()
        bad = subprocess.run([sys.executable, "-m", "flightops", "sim", "px4", "--count", "2", *options,
                              "--port", str(port), "--duration", "1"], capture_output=True, text=True, cwd=REPO,
                             timeout=60)
        assert bad.returncode == 2 and named in bad.stderr and "Traceback" not in bad.stderr, bad.stderr
        assert _px4_workdirs() == before  # no PX4 was started

    refused("--firmware", str(REPO / "no-such-build"), named="--firmware")
    from flightops.sim.px4_firmware.process import free_instances, instance_ports

    holders = []
    try:  # every free instance's simulator port but one taken: two vehicles cannot have two instances
        for instance in free_instances((port, port + 1))[1:]:
            holder = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            holder.bind(("127.0.0.1", instance_ports(instance)["simulator_tcp"]))
            holders.append(holder)
        refused("--firmware", px4_sitl_path, named="--count")
    finally:
        for holder in holders:
            holder.close()
