"""Landing a fleet from where it holds, deconflicted (flightops/fly/fleet_landing.py), and the fleet hold's braking."""

import json

import numpy as np
import pytest

from fleet_plans import plan_x500_lab_fleet
from flightops.fly.fleet import FleetFlight, FleetOptions, read_fleet_manifest
from flightops.fly.fleet_landing import AIR, GROUND, plan_landing
from flightops.fly.references import PathStopReference, braking_advance

X500_RADIUS = 0.411  # m, px4_x500's body_radius (flightops/vehicle/profiles.py)


def test_a_vehicle_held_above_another_comes_down_beside_it_not_on_it():
    # vehicle 1 on the ground; vehicle 2 held 0.6 m above, 0.8 m to the side: straight down it would land 0.8 m
    # from it, where the pair's separation is 1.122 m
    positions = np.array([[0.0, 0.0, 0.0], [0.8, 0.0, 0.6]])
    plan = plan_landing(positions, [GROUND, AIR], 1.122, 0.5, move_speed=0.5, landing_speed=0.3)
    assert plan.ok and plan.spots[0] is None
    spot = np.array(plan.spots[1])
    assert np.hypot(*spot) >= 1.122  # its column keeps the separation from the one on the ground
    assert np.hypot(*(spot - positions[1, :2])) < 0.5  # the nearest such spot, not somewhere far


def test_the_lower_vehicle_lands_first_and_the_upper_one_waits_for_it():
    # two held vehicles, one 0.7 m above and 0.3 m beside the other: the lower one goes first, straight down;
    # the upper one waits for it to be down and lands clear of it
    positions = np.array([[0.3, 0.0, 1.7], [0.0, 0.0, 1.0], [5.0, 5.0, 1.0]])
    plan = plan_landing(positions, [AIR, AIR, AIR], 1.122, 0.5, move_speed=0.5, landing_speed=0.3)
    assert plan.ok
    assert plan.order.index(1) < plan.order.index(0)
    assert np.allclose(plan.spots[1], positions[1, :2])  # nothing below it: straight down where it is
    assert 1 in plan.waits[0] and plan.waits[2] == ()  # the far one does not wait
    assert np.hypot(*(np.array(plan.spots[0]) - positions[1, :2])) >= 1.122


def test_braking_along_the_path_stops_on_the_path_within_the_planned_distance():
    class Line:  # a path along x at 1 m/s
        def at(self, t):
            from flightops.setpoints import Setpoint
            return Setpoint(t, np.array([t, 0.0, 1.0]), np.array([1.0, 0.0, 0.0]), np.zeros(3), 0.0, -1)

    ramp = 0.4  # v / a for 1 m/s at 2.5 m/s^2
    ref = PathStopReference(Line(), t0=10.0, mission_t0=3.0, ramp=ramp)
    start, end = ref.at(10.0), ref.at(10.0 + 5 * ramp)
    assert np.allclose(start.velocity, [1.0, 0.0, 0.0]) and np.allclose(end.velocity, 0.0)
    assert end.position[0] - start.position[0] == pytest.approx(0.5 * ramp)  # v^2 / (2 a) = 0.2 m
    assert braking_advance(10.0, ramp) == pytest.approx(ramp / 2)
    # the braking's deceleration is v / ramp, a_max here
    assert ref.at(10.1).acceleration[0] == pytest.approx(-1.0 / ramp)


@pytest.fixture(scope="module")
def x500_lab(tmp_path_factory):
    # the old default vertical separation (0.5 m): the two routes cross 0.6-0.9 m apart vertically
    return plan_x500_lab_fleet(tmp_path_factory.mktemp("x500"), fleet={"vertical_separation": 0.5})


def test_ctrl_c_with_one_x500_under_the_others_path_lands_both_apart(x500_lab):
    """Ctrl-C the moment one x500 passes under the other's path (horizontally within their separation, vertically
    0.5-1.2 m apart): straight down, the upper one came down beside the lower one (0.81 m apart, a collision at
    0.822 m); by the landing plan the true separation stays above the bound."""
    manifest = read_fleet_manifest(x500_lab)
    bound = manifest.pair_separation(0, 1)
    seen, held = {}, []

    def interrupt(t, flight):
        if flight._interrupted():
            if flight._landing_plan is None:  # holding: braking along the path, then still
                stops = [v.executor._reference.at(1e9).position.copy() for v in flight.vehicles]
                held.append((t, [flight.links.position(v).copy() for v in flight.vehicles], stops))
            return
        a, b = (flight.links.position(v) for v in flight.vehicles)
        horizontal, vertical = float(np.hypot(*(a - b)[:2])), float(abs(a[2] - b[2]))
        if horizontal < 0.95 and 0.5 <= vertical < 1.2 and min(a[2], b[2]) > 0.3:
            seen.update(t=t, horizontal=horizontal, vertical=vertical)
            flight.request_stop()  # the Ctrl-C handler's call

    report = FleetFlight(manifest, FleetOptions(log_dir=None, on_sample=interrupt)).run()
    d = report.as_dict()
    assert seen, "the two never passed one above the other: the test's premise is gone"
    assert d["exit_code"] == 5
    plan = next(e for e in d["events"] if e["kind"] == "landing_plan")
    assert plan["ok"]
    pair = d["separation"]["pairs"][0]
    assert pair["horizontal_m"] is None or pair["horizontal_m"] >= bound - 0.05, (seen, pair, plan)
    assert pair["distance_m"] > 2 * X500_RADIUS + 0.1
    for v in d["vehicles"]:
        assert v["outcome"] == "landed_early" and v["final_position"][2] < 0.05 and v["final_armed"] is False
        assert any(f["failsafe"] == "interrupt" for f in v["flights"][0]["failsafes"])
    # the hold braked along the path and stopped where its reference did (from ~1 m/s an x500 held on the spot
    # overshot it by 0.5 m): once the braking ramp is over, each is within 0.1 m of its stop point
    ramp = report.flight._braking()
    assert ramp > 0 and plan["t"] >= seen["t"] + ramp
    settled = [(positions, stops) for t, positions, stops in held if t >= seen["t"] + ramp]
    assert settled
    off = max(float(np.linalg.norm(p - q)) for positions, stops in settled for p, q in zip(positions, stops))
    assert off < 0.1, off
    finals = [np.array(v["final_position"]) for v in d["vehicles"]]
    assert np.hypot(*(finals[0] - finals[1])[:2]) >= bound - 0.05
    print(json.dumps({"interrupted": seen, "ramp_s": ramp, "off_stop_m": off, "pair": pair, "plan": plan["spots"], "order": plan["order"]}))


def test_the_default_vertical_separation_clears_the_pairs_bodies_and_a_crazyflies_downwash():
    from flightops.world import default_vertical_separation

    pairs = default_vertical_separation([0.069, 0.069, X500_RADIUS, X500_RADIUS])
    assert pairs[0, 1] == pytest.approx(0.5)  # two Crazyflies: the downwash figure (their bodies ask 0.44 m)
    assert pairs[2, 3] == pytest.approx(2 * X500_RADIUS + 0.3) and pairs[2, 3] > 2 * X500_RADIUS  # two x500s
    assert pairs[0, 2] == pytest.approx(0.069 + X500_RADIUS + 0.3)
    assert np.allclose(pairs, pairs.T) and np.all(np.diag(pairs) == 0)
