"""The deconfliction's pruning (flightops/planning/ground_conflicts.py): offsets ruled out by a vehicle standing on
the ground are skipped, exactly, and a fleet no offset can help is refused at once, saying why."""

from pathlib import Path
from unittest import mock

import numpy as np
import pytest

from flightops.errors import PlanningError
from flightops.planning import deconfliction as dc
from flightops.planning import ground_conflicts as gc
from flightops.planning.fleet import plan_fleet
from flightops.world import load_mission, parse_mission

MISSIONS = Path(__file__).resolve().parent.parent / "missions"

RATE = 50.0


def _flight(home, waypoints, speed=1.0, sorties=1, gap=8.0):
    """A vehicle flying the polyline ``waypoints`` (m, (M, 3)) from above its home and back, at ``speed``."""
    home = np.asarray(home, dtype=float)
    start = np.array([home[0], home[1], 1.0])
    points = np.vstack([start, np.asarray(waypoints, dtype=float), start])
    lengths = np.linalg.norm(np.diff(points, axis=0), axis=1)
    arrival = np.concatenate([[0.0], np.cumsum(lengths / speed)])
    t = np.arange(int(arrival[-1] * RATE) + 1) / RATE
    t = np.append(t, arrival[-1]) if t[-1] < arrival[-1] else t
    position = np.column_stack([np.interp(t, arrival, points[:, axis]) for axis in range(3)])
    return dc.Flight(home=home[:2], sorties=((t, position),) * sorties, gap=gap)


def _random_fleet(rng, count, sorties=1):
    homes = [[1.2 * k, 0.0] for k in range(count)]
    flights = []
    for home in homes:
        legs = rng.uniform([-0.5, -1.0, 0.3], [1.2 * count, 2.0, 1.6], (int(rng.integers(1, 4)), 3))
        other = homes[int(rng.integers(count))]  # now and then low over a home (maybe its own)
        low = [other[0] + rng.normal(0, 0.3), other[1] + rng.normal(0, 0.3), rng.uniform(0.3, 0.9)]
        legs = np.insert(legs, int(rng.integers(len(legs) + 1)), low, axis=0)
        flights.append(_flight(home, legs, speed=float(rng.uniform(0.8, 1.6)), sorties=sorties))
    return flights


@pytest.mark.parametrize("seed", range(6))
def test_the_pruned_search_gives_the_plain_searchs_offsets(seed):
    rng = np.random.default_rng(seed)
    count = 2 + seed % 3
    flights = _random_fleet(rng, count, sorties=1 + seed % 2)
    separation = 0.8 if seed % 2 else np.array([[0.0 if a == b else 0.6 + 0.1 * (a + b) for b in range(count)]
                                                for a in range(count)])
    outcomes = []
    for prune in (False, True):
        try:
            outcomes.append(dc.deconflict(flights, separation, 0.7, RATE, 1.6, prune=prune)[0])
        except PlanningError:
            outcomes.append("refused")
    assert outcomes[0] == outcomes[1]


@pytest.mark.parametrize("seed", range(6))
def test_every_offset_the_pruning_rules_out_fails_the_check(seed):
    rng = np.random.default_rng(100 + seed)
    flights = _random_fleet(rng, 2, sorties=1 + seed % 2)
    need = np.full((2, 2), 0.8 + 1.6 / RATE)
    horizon = 60.0
    times = dc.fleet_clock(flights, [0.0, horizon], RATE)
    tracks = [dc.vehicle_track(flights[0], 0.0, times)]
    candidates = np.arange(0.0, horizon + 0.5, 0.5)
    hopeless, causes = dc._hopeless(flights, [0.0], tracks, 1, times, candidates, need, need)
    assert hopeless.any()  # the random fleets are crowded: else the test tests nothing
    for offset, marked in zip(candidates, hopeless):
        track = dc.vehicle_track(flights[1], float(offset), times)
        fails = not dc.closest_approach(times, np.stack([tracks[0], track]), need[0, 1], need[0, 1]).ok()
        assert fails or not marked, f"offset {offset} ruled out but it keeps the rule"
    assert all(cause.horizontal < need[0, 1] for _, cause, _ in causes)


def _low_pass_fleet():
    """Vehicle 1 passes 0.5 m high over vehicle 2's home (2, 0) near its start and again near its end, 20 s later."""
    over = [[2.0, 0.3, 0.5], [-8.0, 1.5, 1.0], [2.0, 0.3, 0.5]]
    return [_flight([0.0, 0.0], over), _flight([2.0, 0.0], [[2.0, 1.5, 1.2]])]


def test_a_route_low_over_a_neighbours_home_is_refused_at_once_saying_why():
    flights = _low_pass_fleet()
    with pytest.raises(PlanningError) as plain:
        dc.deconflict(flights, 0.8, 0.8, RATE, 1.0, prune=False, source="low.yaml")
    with mock.patch.object(dc, "closest_approach", wraps=dc.closest_approach) as checks:
        with pytest.raises(PlanningError) as caught:
            dc.deconflict(flights, 0.8, 0.8, RATE, 1.0, source="low.yaml")
    assert checks.call_count == 0  # no offset was evaluated: every one is ruled out
    text = str(caught.value)
    assert text.startswith("low.yaml: the fleet cannot be deconflicted by delaying vehicle 2's start")
    assert "vehicle 1's route passes" in text and "vehicle 2's home (2.00, 0.00)" in text
    assert "before its take-off" in text and "after its landing" in text and "on the ground there" in text
    assert "vehicles 1 and 2" in text and "fleet.homes" in text
    assert "no start offset" not in str(plain.value)  # the plain search's message is the other shape


def test_the_later_vehicle_over_an_earlier_ones_home_rules_out_the_offsets_while_it_stands_there():
    # vehicle 1 flies a short hop far away; vehicle 2 passes low over vehicle 1's home late in its flight
    flights = [_flight([0.0, 0.0], [[0.0, -8.0, 1.0]]), _flight([3.0, 0.0], [[3.0, 2.0, 1.0], [0.2, 0.0, 0.4]])]
    need = np.full((2, 2), 0.8 + 1.0 / RATE)
    times = dc.fleet_clock(flights, [0.0, 40.0], RATE)
    tracks = [dc.vehicle_track(flights[0], 0.0, times)]
    candidates = np.arange(0.0, 40.5, 0.5)
    hopeless, causes = dc._hopeless(flights, [0.0], tracks, 1, times, candidates, need, need)
    assert causes and all(cause.moving for _, cause, _ in causes)
    assert not hopeless[0] and hopeless[-1]  # early on vehicle 1 is away; once it has landed, every offset fails
    offsets, approach = dc.deconflict(flights, 0.8, 0.8, RATE, 1.0)
    assert offsets == dc.deconflict(flights, 0.8, 0.8, RATE, 1.0, prune=False)[0] and approach.ok()


def test_ground_spells_and_path_intervals():
    flight = _flight([0.0, 0.0], [[1.0, 0.0, 1.0]], sorties=2, gap=10.0)
    spells = gc.spells(dc.track_knots(flight, 0.0), flight.home)
    assert [s.kind for s in spells] == ["before its take-off", "between its sorties", "after its landing"]
    assert spells[0].end == pytest.approx(-dc.takeoff_time(1.0))
    # the path from (0, 0, 0) up to 1 m and across: within 0.5 m of (1, 0, 1.2) only on the way out and back
    intervals = gc.path_intervals(dc.track_knots(flight, 0.0), flight.home, np.array([1.0, 0.0, 1.2]), 0.5, 0.5)
    assert len(intervals) == 2  # once per sortie
    start, end = intervals[0]
    assert start == pytest.approx(0.5, abs=1e-5) and end == pytest.approx(1.5, abs=1e-5)
    assert gc.runs(np.array([0, 1, 1, 0, 1], bool)) == [(1, 2), (4, 4)]


def _planned(mission, vehicles, **vehicle):
    path = MISSIONS / f"{mission}.yaml"
    document = load_mission(path).document
    document["vehicles"] = vehicles
    document["vehicle"].update(vehicle)
    return plan_fleet(parse_mission(document, str(path)))


@pytest.mark.parametrize("mission, vehicles, vehicle", [
    ("crazyflie_lab", 3, {}),
    ("crazyflie_lab", 2, {"endurance": 25.0, "swap_time": 20.0}),  # sorties: the spells between them count
    ("paper_sil", [{"home": [-4, -4], "profile": "paper", "endurance": 50, "swap_time": 30},
                   {"home": [-2.5, -4], "profile": "px4_x500", "max_speed": 3.0, "max_acceleration": 2.5,
                    "endurance": 90, "swap_time": 60}, {"home": [-4, -2.5], "profile": "paper"}], {}),
])
def test_planned_fleets_get_the_same_offsets_from_both_searches(mission, vehicles, vehicle):
    fp = _planned(mission, vehicles, **vehicle)
    spec = fp.base.spec
    fleet = spec.fleet
    flights = [dc.Flight(home=np.asarray(fleet.homes[k]), sorties=tuple((t.t, t.position) for t in vp.setpoints),
                         gap=vp.gap) for k, vp in enumerate(fp.vehicles)]
    separations = fleet.separations if fleet.separations is not None else fleet.separation
    speed = max(vp.vehicle.max_speed for vp in fp.vehicles)
    plain = dc.deconflict(flights, separations, fleet.verticals(), spec.setpoint_rate, speed, prune=False)[0]
    pruned = dc.deconflict(flights, separations, fleet.verticals(), spec.setpoint_rate, speed)[0]
    assert pruned == plain == [vp.offset for vp in fp.vehicles]
