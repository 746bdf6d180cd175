"""A fleet of real Crazyflie firmwares (issue 13): the imitation fleet's flights, against N SITL ``cf2`` processes.

Marked ``cf_firmware``: they run where ``FLIGHTOPS_CF_FIRMWARE`` points at a build and skip elsewhere (CI has
none). The chain is the imitation fleet's (``tests/fleet_flights.py``): ``python -m flightops fly
NAME.fleet.json --link crazyflie:udp://...`` in a subprocess with stock cflib, one link and one executor thread
per vehicle; but each vehicle is the real firmware (its own estimator, commander, controllers, supervisor) on
our physics, all of them in one world (:class:`~flightops.sim.crazyflie_firmware.fleet.FirmwareCrazyflieFleet`:
collisions, downwash), whose TRUE positions the test samples.
"""

from __future__ import annotations

import json
import os

import numpy as np
import pytest

from fleet_flights import (REALTIME_FLEET, FleetTruth, assert_one_stop_held_the_others,
                           assert_the_fleet_flew_the_mission, fly_fleet, manifest_homes)
from fleet_plans import plan_lab_fleet, plan_paper_sil_crazyflie_fleet
from flightops.sim.crazyflie_firmware.fleet import FirmwareCrazyflieFleet
from flightops.sim.faults import FaultPlan, Window

pytestmark = [pytest.mark.cf_firmware, pytest.mark.timeout(400), REALTIME_FLEET]


def fleet_size() -> int:
    """Vehicles per flight: ``FLIGHTOPS_CF_FIRMWARE_FLEET``, else the imitation's three on a host of 4 cores or more
    and two on fewer. Three firmwares with their cflib links, executors and world keep 2 cores 80-90 % busy (each
    ``cf2`` ~30 % of a core, the world's and the ``fly`` processes ~75 % together, saturated while the links
    connect), and on the 2-core machine the three flights passed 12 of 16 flights on a quiet host, the failures
    every vehicle at once diverging at lift-off or in a hover (docs/fleet.md); two firmwares pass there."""
    value = os.environ.get("FLIGHTOPS_CF_FIRMWARE_FLEET")
    if value:
        return int(value)
    return 3 if (os.cpu_count() or 1) >= 4 else 2


@pytest.fixture(scope="module")
def planned(tmp_path_factory):
    return plan_lab_fleet(tmp_path_factory.mktemp("fwfleet"), vehicles=fleet_size())


def _motors_still(fleet) -> bool:
    return all(max(v.snapshot().motor_commands) == 0 for v in fleet.vehicles)


@pytest.fixture(scope="module")
def paper_sil(tmp_path_factory):
    return plan_paper_sil_crazyflie_fleet(tmp_path_factory.mktemp("fwfleet_sil"), vehicles=fleet_size())


def _flies_to_the_end(firmware: str, planned, tmp_path, **expected) -> None:
    manifest = json.loads(planned.read_text())
    with FirmwareCrazyflieFleet(firmware, manifest_homes(planned), port=0, seed=4) as fleet:
        truth = FleetTruth(fleet, manifest["vertical_separation_m"])
        result = fly_fleet(planned, fleet, tmp_path, timeout=200.0)
        paces = [v.firmware_pace() for v in fleet.vehicles]  # a host too busy for the SITL shows here first
        assert result.returncode == 0, (f"physics overruns {fleet.overruns}, firmware clocks at "
                                        + ", ".join(f"{p:.2f}x" for p in paces) + "\n" + result.stderr[-3000:])
        finals = [np.asarray(v.physics.state.position) for v in fleet.vehicles]
        assert not fleet.world.collisions and not fleet.errors
        assert all(not v.physics.state.crashed for v in fleet.vehicles) and _motors_still(fleet)
    print(f"physics overruns {fleet.overruns}; firmware clocks " + ", ".join(f"{p:.2f}x" for p in paces))
    assert_the_fleet_flew_the_mission(planned, result, finals, truth, **expected)


def test_firmware_crazyflies_fly_the_lab_fleet_end_to_end_over_cflib(cf_firmware_path, planned, tmp_path):
    _flies_to_the_end(cf_firmware_path, planned, tmp_path)


def test_firmware_crazyflies_fly_a_paper_sil_sized_fleet_end_to_end_over_cflib(cf_firmware_path, paper_sil, tmp_path):
    """The imitation's paper_sil-sized fleet (``test_fleet_crazyflie.py``)."""
    _flies_to_the_end(cf_firmware_path, paper_sil, tmp_path, target_within=0.3, flew_above=1.2)


def test_a_link_cut_on_one_firmware_crazyflie_holds_the_others(cf_firmware_path, planned, tmp_path):
    with FirmwareCrazyflieFleet(cf_firmware_path, manifest_homes(planned), port=0, seed=5) as fleet:
        truth = FleetTruth(fleet, 0.5)
        # vehicle 2's link is cut for good once it is up and flying its route: the firmware's commander
        # watchdog levels it and stops its motors (docs/crazyflie.md: a sudden total cut while setpoints
        # stream ends in that fall, on a real Crazyflie too); the fleet rule holds the other, which lands
        truth.up_callbacks[1] = (0.6, lambda: fleet.vehicles[1].set_faults(FaultPlan(cuts=(Window(0.0, 60.0),))))
        result = fly_fleet(planned, fleet, tmp_path, timeout=200.0)
        stopped = fleet.vehicles[1].physics.state
        others = [v.physics.state for k, v in enumerate(fleet.vehicles) if k != 1]
        assert not fleet.world.collisions
    assert_one_stop_held_the_others(result, stopped=2, count=len(fleet.vehicles))
    assert stopped.position[2] < 0.05 and all(o.position[2] < 0.05 and not o.crashed for o in others)


def test_the_fleet_command_line_serves_n_firmwares_at_their_homes(cf_firmware_path, planned, tmp_path):
    import subprocess
    import sys

    done = subprocess.run([sys.executable, "-m", "flightops", "sim", "crazyflie", "--count", str(fleet_size()),
                           "--port", "0", "--firmware", cf_firmware_path, "--fleet", str(planned), "--duration", "2",
                           "--json"],
                          capture_output=True, text=True, cwd=tmp_path, timeout=120)
    assert done.returncode == 0, done.stderr
    out = json.loads(done.stdout.strip().splitlines()[-1])
    assert out["homes"] == [list(h) for h in manifest_homes(planned)] and len(set(out["uris"])) == fleet_size()
    assert out["collisions"] == [] and out["errors"] == []
    assert "the Crazyflie firmware" in done.stdout + done.stderr
    bad = subprocess.run([sys.executable, "-m", "flightops", "sim", "crazyflie", "--count", "2", "--firmware",
                          cf_firmware_path, "--trajectory-memory", "1000", "--duration", "0"],
                         capture_output=True, text=True, cwd=tmp_path, timeout=60)
    assert bad.returncode == 2 and "--trajectory-memory" in bad.stderr and "Traceback" not in bad.stderr
