"""``flightops fly`` against the real Crazyflie firmware (its SITL build on our physics), with the shipped bounds.

Marked ``cf_firmware``: they run where ``FLIGHTOPS_CF_FIRMWARE`` points at a build and skip elsewhere
(CI has none). Each flight is the real chain: ``python -m flightops fly`` in a subprocess with stock
cflib, UDP over loopback, the firmware's own estimator, commander, controllers and supervisor; the
test reads the TRUE state from the physics.

What they pin: every control mode flies the lab mission to the end and lands with the default
bounds, the tracking error within 0.05 m RMS and every target of eq. 4 reached; a vehicle set down
120 deg from the plan's yaw turns to it; a link cut of 1 s, and a 5 s outage that degrades first,
each end on the ground without a fall; a stale state is taken over and given back without a sag; the
imitation's figures are within 30 % of the firmware's.
"""

from __future__ import annotations

import math

import pytest

from crazyflie_flights import SimulatedVehicle, fly_command, plan_lab_mission, run_fly
from firmware_flights import FirmwareVehicle
from log_figures import mission_rms_of_truth
from flightops.flightlog import read_log
from flightops.sim.faults import FaultPlan, Window

pytestmark = [pytest.mark.cf_firmware, pytest.mark.timeout(400)]

RMS_BOUND = 0.05
#: the fastest true descent a landing may have (m/s): a fall is faster (the lab's 1.5 m gives 5 m/s)
DESCENT_BOUND = 1.0
NOMINAL_PHASES = ["CONNECT", "PREFLIGHT", "ARM", "TAKEOFF", "MISSION", "LAND", "DISARM", "DONE"]


@pytest.fixture(scope="module")
def lab(tmp_path_factory):
    return plan_lab_mission(tmp_path_factory.mktemp("lab"))


def _fly(lab, vehicle, log_dir, control, *options):
    return run_fly(fly_command(lab.setpoints, f"crazyflie:{vehicle.uri}", log_dir, "--control", control, *options),
                   timeout=300.0)


def _review(log_path, tmp_path):
    from flightops.review import review_logs

    review = review_logs([log_path], rrd=tmp_path / "flight.rrd")
    return review.metrics[0]


@pytest.mark.parametrize("control", ["nlhinf", "onboard", "uploaded"])
def test_firmware_flies_the_lab_mission_to_the_end_in_each_mode(cf_firmware_path, lab, tmp_path, control):
    with FirmwareVehicle(cf_firmware_path, lab.first, seed=2) as vehicle:
        result = _fly(lab, vehicle, tmp_path / "logs", control)
        pace = vehicle.vehicle.firmware_pace()  # a host too busy for the SITL shows here first
        assert result.returncode == 0, f"firmware clock at {pace:.2f}x real time\n{result.stderr[-3000:]}"
        rest = vehicle.wait_at_rest_on_ground()
    report = result.report
    assert report["outcome"] == "completed" and result.phases == NOMINAL_PHASES
    # late states may come (the SITL's log task stalls now and then); they must not have ended anything
    assert set(result.failsafes) <= {"stale_state", "stale_state_cleared"}, result.failsafes
    assert report["mission_time_flown_s"] >= report["mission_duration_s"] - 0.05
    assert report["tracking_rms_m"] < RMS_BOUND, report["tracking_rms_m"]
    assert vehicle.max_height() > 1.2 and not rest.crashed
    assert vehicle.peak_descent_rate() < DESCENT_BOUND
    metrics = _review(report["log"], tmp_path)
    assert metrics["complete_log"]
    targets = metrics["targets"]
    assert targets["reached"] == targets["total"] > 0, targets


def test_firmware_set_down_120_degrees_off_turns_to_the_plans_yaw(cf_firmware_path, lab, tmp_path):
    """The legacy commander's yaw rate is inverted in the firmware: sent unnegated, the heading loop would
    turn away and settle 180 deg off; sent right, the vehicle turns to the plan (yaw 0) and stays."""
    with FirmwareVehicle(cf_firmware_path, lab.first, heading=math.radians(120.0), seed=4) as vehicle:
        result = _fly(lab, vehicle, tmp_path / "logs", "nlhinf", "--duration", "15")
        assert result.returncode == 0, result.stderr[-3000:]
        samples = [s for s in vehicle.samples if s.position[2] > 0.3]
    assert math.degrees(abs(vehicle.samples[0].yaw)) == pytest.approx(120.0, abs=1.0)
    late = samples[len(samples) // 3:]  # after the turn: a third of the way into the airborne part
    worst = max(abs(math.degrees(math.atan2(math.sin(s.yaw), math.cos(s.yaw)))) for s in late)
    assert worst < 10.0, worst
    assert result.report["tracking_rms_m"] < RMS_BOUND


def _outage(cf_firmware_path, lab, tmp_path, control, faults):
    with FirmwareVehicle(cf_firmware_path, lab.first, faults=faults, seed=5) as vehicle:
        result = _fly(lab, vehicle, tmp_path / "logs", control, "--duration", "15")
        assert vehicle.faults_armed_at is not None, "the vehicle never got up to where the fault is armed"
        rest = vehicle.wait_at_rest_on_ground()
        descent = vehicle.peak_descent_rate(vehicle.faults_armed_at)
    assert result.report is not None, result.stderr[-3000:]
    log = read_log(result.report["log"])  # readable, to the end
    assert str(log.mode.mode[-1]) == "DONE"
    return result, rest, descent


@pytest.mark.parametrize("control", ["nlhinf", "onboard"])
def test_firmware_link_cut_of_1s_ends_on_the_ground_without_a_fall(cf_firmware_path, lab, tmp_path, control):
    # 3 s after the vehicle passes 0.5 m (mid-mission), nothing crosses the link for 1 s: the firmware's
    # watchdog levels the vehicle at 0.5 s; the link is back before its motors-off at 2 s
    result, rest, descent = _outage(cf_firmware_path, lab, tmp_path, control, FaultPlan(cuts=(Window(3.0, 1.0),)))
    assert result.failsafes.index("link_lost") < result.failsafes.index("link_recovered")
    assert result.phases[-3:] == ["LAND", "DISARM", "DONE"] and result.returncode == 5
    assert not rest.crashed and descent < DESCENT_BOUND, descent


@pytest.mark.parametrize("control", ["nlhinf", "onboard", "uploaded"])
def test_firmware_outage_of_5s_that_degrades_first_ends_on_the_ground_without_a_fall(cf_firmware_path, lab,
                                                                                      tmp_path, control):
    # 1.5 s of 60 % loss, then nothing for 5 s: the degraded link carries a landing to the high-level
    # commander (no watchdog), which lands through the cut; an uploaded trajectory flies on
    faults = FaultPlan(loss=0.6, loss_during=Window(1.5, 1.5), cuts=(Window(3.0, 5.0),), seed=1)
    result, rest, descent = _outage(cf_firmware_path, lab, tmp_path, control, faults)
    assert "link_lost" in result.failsafes and "link_recovered" in result.failsafes
    if control == "uploaded":
        assert result.returncode == 0 and result.report["outcome"] == "completed"
    else:
        ending = [f for f in result.failsafes if f not in ("stale_state", "stale_state_cleared")]
        assert ending[0] == "link_degraded" and result.returncode == 5, result.failsafes
    assert not rest.crashed and descent < DESCENT_BOUND, descent


def test_firmware_sudden_5s_cut_while_streaming_ends_in_the_firmwares_own_motor_stop(cf_firmware_path, lab,
                                                                                    tmp_path):
    """What cannot be helped, pinned so that it is known: a cut with no warning, longer than the firmware's
    2 s commander watchdog, while setpoints are streamed. Nothing reaches the vehicle, its supervisor
    stops the motors (as on a real Crazyflie), the executor logs it all and ends."""
    result, rest, descent = _outage(cf_firmware_path, lab, tmp_path, "onboard", FaultPlan(cuts=(Window(3.0, 5.0),)))
    assert result.failsafes.index("link_lost") < result.failsafes.index("link_recovered")
    assert descent > 2.0  # a fall from the mission's height
    assert result.returncode != 0


def _true_rms(result, vehicle, min_samples: int = 1000) -> float:
    samples = vehicle.samples
    rms, count = mission_rms_of_truth(read_log(result.report["log"]), [s.wall for s in samples],
                                      [s.position for s in samples])
    assert count > min_samples
    return rms


def test_the_imitation_tracks_within_30_percent_of_the_firmware(cf_firmware_path, lab, tmp_path):
    """The same plan, the same ground loop, the same physics, on our imitation and on the real firmware:
    the TRUE tracking errors (the physics against the reference: what each vehicle did, whatever its
    estimate said) agree within 30 %, so a result against the imitation means something.

    They did not while the imitation logged the truth plus white noise (0.0136 m against 0.0086-0.0089 m):
    the firmware's Kalman filter models no drag in flight, so its velocity reads 3 % high and the ground
    loop, tracking it, trails the plan less. With the firmware's filter modelled
    (``sim/crazyflie/estimator.py``) the imitation flew 0.0088 m."""
    with FirmwareVehicle(cf_firmware_path, lab.first, seed=6) as vehicle:
        firmware = _fly(lab, vehicle, tmp_path / "firmware", "nlhinf")
        assert firmware.returncode == 0, firmware.stderr[-3000:]  # before its figures: a flight that never flew
        theirs = _true_rms(firmware, vehicle)
    with SimulatedVehicle(lab.first) as vehicle:
        imitation = run_fly(fly_command(lab.setpoints, f"crazyflie:{vehicle.uri}", tmp_path / "imitation",
                                        "--control", "nlhinf"), timeout=300.0)
        assert imitation.returncode == 0, imitation.stderr[-3000:]
        ours = _true_rms(imitation, vehicle)
    assert theirs < RMS_BOUND
    assert abs(ours - theirs) <= 0.3 * theirs, (ours, theirs)


def test_firmware_takes_over_a_stale_state_without_a_sag_and_gives_it_back(cf_firmware_path, lab, tmp_path):
    """A 0.15 s stall of the state stream mid-mission (nlhinf): the firmware's PID position controller
    flies the reference until our loop takes the vehicle back. Its velocity integrators had summed the
    climb since take-off while our attitude setpoints flew (it runs on every tick): the motors dropped from
    38.7k to 27.6k at the hand-over and the vehicle fell 0.13 m (true RMS 0.033 m over the 10 s);
    with them off and its base thrust at the hover thrust (``CflibLink._prepare_position_fallback``) it
    tracked 0.009 m RMS."""
    faults = FaultPlan(stalls=(Window(3.0, 0.15),))
    with FirmwareVehicle(cf_firmware_path, lab.first, faults=faults, seed=6) as vehicle:
        result = _fly(lab, vehicle, tmp_path / "logs", "nlhinf", "--duration", "10")
        assert result.returncode == 0, result.stderr[-3000:]
        ours = _true_rms(result, vehicle, min_samples=500)  # 10 s of the mission
        handed = [s for s in vehicle.samples if 3.0 <= s.time - vehicle.faults_armed_at <= 4.0]
    assert "stale_state" in result.failsafes and "stale_state_cleared" in result.failsafes, result.failsafes
    assert ours < 0.02, ours
    assert max(abs(s.velocity[2]) for s in handed) < 0.2
