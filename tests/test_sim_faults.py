"""The one fault plan of the simulated vehicles, and the command-line options both peers share."""

from __future__ import annotations

import argparse
import math

import numpy as np
import pytest

from flightops.errors import InputError
from flightops.sim.faults import BatterySag, FaultPlan, Push, Window
from flightops.sim.peer_options import add_fault_arguments, add_vehicle_arguments, fault_plan_from_args


def _plan(*argv: str) -> FaultPlan:
    parser = argparse.ArgumentParser()
    add_vehicle_arguments(parser)
    add_fault_arguments(parser, "start")
    return fault_plan_from_args(parser.parse_args(list(argv)))


def test_the_two_older_syntaxes_and_the_shared_one_give_the_same_plan():
    shared = _plan("--battery-sag", "3@1:2", "--disturbance", "3,0,-1@2:1", "--stall", "1.5:2", "--loss", "0.2@4")
    crazyflie = _plan("--battery-sag", "3@1:2", "--disturbance", "3,0,-1@2:1", "--log-stall", "1.5:2",
                      "--loss", "0.2", "--loss-start", "4")
    px4 = _plan("--battery-sag", "1:3:2", "--disturbance", "2:1:3,0,-1", "--stall", "1.5,2", "--loss", "0.2@4")
    assert shared == crazyflie == px4
    assert shared.sags == (BatterySag(3.0, start=1.0, ramp=2.0),)
    assert shared.pushes == (Push((3.0, 0.0, -1.0), start=2.0, duration=1.0),)
    assert shared.stalls == (Window(1.5, 2.0),) and shared.loss_during == Window(4.0)
    steady = _plan("--disturbance", "0.1,0,0", "--battery-sag", "0.5", "--cut", "1:2", "--cut", "5:1", "--seed", "7")
    assert steady.pushes == (Push((0.1, 0.0, 0.0)),) and steady.sags == (BatterySag(0.5),)
    assert steady.cuts == (Window(1.0, 2.0), Window(5.0, 1.0)) and steady.seed == 7  # --fault-seed defaults to --seed


def test_an_error_names_the_option_as_it_was_typed():
    for argv, option in ((["--log-stall", "2"], "--log-stall"), (["--stall", "2"], "--stall"),
                         (["--loss", "2"], "--loss"), (["--jitter", "-1"], "--jitter"),
                         (["--battery-sag", "1@x"], "--battery-sag"), (["--disturbance", "1,2"], "--disturbance"),
                         (["--cut=-1:2"], "--cut"), (["--loss", "0.1@2", "--loss-start", "3"], "--loss-start")):
        with pytest.raises(InputError, match=option):
            _plan(*argv)


def test_fault_timing_follows_one_convention():
    plan = FaultPlan(cuts=(Window(5.0, 2.0),), stalls=(Window(1.0, 0.5),),
                     sags=(BatterySag(3.0, start=1.0, ramp=2.0), BatterySag(1.0, start=4.0)),
                     pushes=(Push((1.0, 0.0, 0.0), start=2.0, duration=1.0), Push((0.0, 2.0, 0.0), start=2.5)))
    assert [plan.is_cut(t) for t in (None, 4.9, 5.0, 6.9, 7.0)] == [False, False, True, True, False]
    assert [plan.is_stalled(t) for t in (0.9, 1.0, 1.49, 1.5)] == [False, True, True, False]
    assert [plan.voltage_drop_at(t) for t in (None, 0.5, 2.0, 3.5, 4.0)] == pytest.approx([0, 0, 1.5, 3.0, 4.0])
    assert plan.push_at(2.7).tolist() == [1.0, 2.0, 0.0] and plan.push_at(3.5).tolist() == [0.0, 2.0, 0.0]
    jittery = FaultPlan(latency=0.02, jitter=0.01, delay_during=Window(1.0, 1.0))
    rng = np.random.default_rng(3)
    delays = np.array([jittery.delay(1.5, rng) for _ in range(2000)])
    assert delays.min() >= 0.02 and delays.max() <= 0.03 and np.mean(delays) == pytest.approx(0.025, abs=5e-4)
    assert jittery.delay(2.0, rng) == 0.0 and jittery.delay(0.5, rng) == 0.0
    for bad in (dict(loss=-0.1), dict(latency=math.nan), dict(silent_after=-1)):
        with pytest.raises(InputError):
            FaultPlan(**bad)
    with pytest.raises(InputError):
        Window(-1.0, 2.0)


def test_a_vehicle_refuses_a_fault_it_does_not_model():
    from flightops.fly.links.sim_link import InProcessSimLink
    from flightops.sim.crazyflie.faults import FaultInjector
    from flightops.vehicle.profiles import get_profile

    with pytest.raises(InputError, match="refuse_arming"):
        FaultInjector(FaultPlan(refuse_arming=True), now=0.0)
    with pytest.raises(InputError, match="loss"):
        InProcessSimLink(get_profile("paper"), faults=FaultPlan(loss=0.1))
    assert FaultPlan(silent_after=3, loss=0.1, loss_during=Window(2.0)).faults_in_use() == ("loss", "silent_after")


def test_the_simulated_px4_stalls_its_estimate_streams_and_keeps_its_heartbeat():
    """Offline, on a synthetic clock: after the first arming, a 1 s stall of the state stream stops
    LOCAL_POSITION_NED and ATTITUDE while HEARTBEAT and SYS_STATUS carry on; then they resume."""
    from flightops.sim.px4.server import Px4PeerConfig, SimulatedPx4
    from flightops.sim.quadrotor import build_quadrotor

    model = build_quadrotor("px4_x500", seed=4)
    peer = SimulatedPx4(model, model.profile, Px4PeerConfig(), FaultPlan(stalls=(Window(0.5, 1.0),)))
    sent: list[tuple[float, str]] = []
    now = 100.0
    peer.send = lambda message: sent.append((now, message.get_type()))
    peer.on_armed(now)  # the fault clock starts
    while now < 103.0:
        now += 0.004
        peer._tick(now, 0.004)

    def kinds(t0: float, t1: float) -> set[str]:
        return {kind for t, kind in sent if 100.0 + t0 <= t < 100.0 + t1}

    during = kinds(0.55, 1.45)
    assert "HEARTBEAT" in during and "SYS_STATUS" in during
    assert not during & {"LOCAL_POSITION_NED", "ATTITUDE", "ATTITUDE_QUATERNION", "ODOMETRY", "GLOBAL_POSITION_INT"}
    assert {"LOCAL_POSITION_NED", "ATTITUDE"} <= kinds(0.0, 0.5) and {"LOCAL_POSITION_NED", "ATTITUDE"} <= kinds(1.5, 3.0)
