"""The executor over the in-process simulator link: the real physics and outer loops, lock-step."""

import numpy as np
import pytest

from flightops.control.nlhinf import nlhinf_outer_loop
from flightops.fly.executor import ExecutorConfig, FlightExecutor
from flightops.fly.links.sim_link import InProcessSimLink
from flightops.fly.phases import Failsafe, Outcome
from flightops.fly.preflight import FlightLimits
from flightops.setpoints import SetpointMeta, SetpointTable
from flightops.sim.faults import BatterySag, FaultPlan
from flightops.vehicle.profiles import get_profile


def _hover_table(duration=3.0, rate=100.0):
    t = np.arange(0, duration + 1e-9, 1 / rate)
    s = np.clip(t / duration, 0, 1)
    smooth = s**3 * (10 - 15 * s + 6 * s**2)
    pos = np.column_stack([0.4 * smooth, 0 * t, 1.0 + 0 * t])
    vel = np.column_stack([0.4 * 30 * s**2 * (1 - s) ** 2 / duration, 0 * t, 0 * t])
    meta = SetpointMeta("hover", "paper", rate, workspace_center=(0, 0, 1.5), workspace_half_extents=(2, 2, 1.5),
                        max_speed=2, max_acceleration=2)
    return SetpointTable(t, pos, vel, np.zeros_like(pos), 0 * t, np.full(len(t), -1), meta)


def _fly(control="nlhinf", faults=None, limits=None):
    profile = get_profile("paper")
    link = InProcessSimLink(profile, seed=4, faults=faults)
    controller = nlhinf_outer_loop(profile, 100.0) if control == "nlhinf" else None
    config = ExecutorConfig(rate_hz=100, control=control, limits=limits or FlightLimits(tracking_error_bound=0.6))
    report = FlightExecutor(link, _hover_table(), config, controller=controller).run()
    return report, link


@pytest.mark.parametrize("control", ["nlhinf", "onboard"])
def test_flies_and_lands_in_the_simulator(control):
    report, link = _fly(control)
    assert report.outcome == Outcome.COMPLETED, report.as_dict()["failsafes"]
    assert report.tracking_rms < 0.15
    state = link.vehicle.state
    assert state.position[2] < 0.05 and not state.crashed
    assert link.vehicle.mode == "off"


def test_battery_sag_lands_early():
    report, link = _fly(faults=FaultPlan(sags=(BatterySag(5.0, start=5.0),)),
                        limits=FlightLimits(battery_land_v=9.0, tracking_error_bound=0.6))
    assert Failsafe.BATTERY_LOW in [e.failsafe for e in report.failsafes]
    assert report.outcome == Outcome.LANDED_EARLY
    assert link.vehicle.state.position[2] < 0.05


def test_advancing_by_less_than_a_physics_step_never_spins():
    link = InProcessSimLink(get_profile("paper"), seed=0)
    link.connect(1.0)
    start = link.vehicle.t
    for k in range(1, 2000):
        link.clock.sleep_until(start + k * 0.01 + 1e-10 * (k % 3))  # float-drifted deadlines, as a loop makes them
    assert abs(link.vehicle.t - (start + 1999 * 0.01)) <= link.physics_dt
    assert link.stats().state_rate_hz == pytest.approx(100.0, rel=0.02)
