"""Home keep-outs (flightops/planning/home_columns.py): each fleet vehicle's route keeps out of the column above
every other vehicle's home, so that no vehicle flies within the rule of a neighbour standing on the ground."""

from pathlib import Path
from unittest import mock

import numpy as np
import pytest

from flightops.errors import PlanningError
from flightops.planning import deconfliction as dc
from flightops.planning import home_columns as hc
from flightops.planning import planner as pl
from flightops.planning.fleet import plan_fleet
from flightops.planning.roadmap import RoadmapConfig
from flightops.world import load_mission, parse_mission

MISSIONS = Path(__file__).resolve().parent.parent / "missions"


def _columns():
    return hc.Columns(centres=np.array([[0.0, 0.0], [3.0, 0.0]]), radii=np.array([0.9, 0.5]),
                      tops=np.array([0.9, 0.6]), owners=(1, 2))


@pytest.mark.parametrize("seed", range(4))
def test_a_segment_crosses_a_column_exactly_when_a_dense_sampling_of_it_does(seed):
    rng = np.random.default_rng(seed)
    columns = _columns()
    a = rng.uniform([-2, -2, 0.2], [5, 2, 2.0], (400, 3))
    b = a + rng.normal(0.0, 1.0, (400, 3))
    b[::7, 2] = a[::7, 2]  # level segments
    b[::11, :2] = a[::11, :2]  # vertical ones
    s = np.linspace(0.0, 1.0, 4001)
    dense = np.array([columns.inside(a[k] + s[:, None] * (b[k] - a[k])).any() for k in range(len(a))])
    exact = columns.crossing(a, b)
    # a sampled segment that enters is found; the exact test may find a grazing one the samples miss
    assert np.all(exact[dense]) and np.count_nonzero(exact & ~dense) <= 2
    assert dense.sum() > 20 and (~dense).sum() > 200  # both kinds drawn


def test_keep_outs_are_the_other_homes_with_the_margins_and_none_for_a_home_inside_another():
    homes = [[0.0, 0.0], [2.0, 0.0], [2.3, 0.0]]
    need = np.full((3, 3), 0.914)
    columns = hc.keep_outs(homes, need, need)
    assert columns[0].owners == (1, 2)
    assert columns[1].owners == (0,) and columns[2].owners == (0,)  # 0.3 m apart: the deconfliction refuses them
    assert columns[0].radii == pytest.approx([0.914 + hc.KEEP_OUT_ALLOWANCE] * 2)
    assert columns[0].inside([[2.0, 0.5, 0.5]])[0] and not columns[0].inside([[2.0, 0.5, 1.0]])[0]
    assert not columns[0].inside([[0.0, 0.0, 0.1]])[0]  # its own home is not kept out of


def test_the_confined_link_rule_and_clearance_also_refuse_the_columns():
    columns = _columns()
    config = RoadmapConfig(name="open", sampler=None, node_valid=lambda p: np.ones(len(p), bool),
                           link_valid=lambda a, b: np.ones(len(a), bool), node_rule="any")
    confined = hc.confined(config, columns)
    a, b = np.array([[-2.0, 0.0, 0.5], [-2.0, 0.0, 1.5]]), np.array([[2.0, 0.0, 0.5], [2.0, 0.0, 1.5]])
    assert confined.link_valid(a, b).tolist() == [False, True]  # low through the column; above it
    assert hc.confined(config, None) is config
    clear = hc.clear_of(lambda p: np.ones(len(p), bool), columns)
    assert clear(np.array([[0.2, 0.2, 0.5], [0.2, 0.2, 1.0]])).tolist() == [False, True]


#: three Crazyflies in the lab whose routes, planned without the keep-outs, pass low over a neighbour's home
#: so that no start offset helps (found by a seeded scan of random homes)
CROWDED_HOMES = [[0.04, -0.79], [-0.56, -0.46], [-0.1, -0.32]]


def _lab(homes, **fleet):
    document = load_mission(MISSIONS / "crazyflie_lab.yaml").document
    document["vehicles"] = len(homes)
    document["fleet"] = {"homes": homes, **fleet}
    return parse_mission(document, "lab.yaml")


def _no_keep_outs(homes, need_h, need_v):
    return [hc.Columns(np.zeros((0, 2)), np.zeros(0), np.zeros(0), ()) for _ in np.asarray(homes)]


def test_a_fleet_whose_routes_pass_low_over_a_neighbours_home_plans_with_the_keep_outs():
    spec = _lab(CROWDED_HOMES)
    with mock.patch.object(hc, "keep_outs", _no_keep_outs):
        with pytest.raises(PlanningError, match="no start offset from 0 to .* can help") as caught:
            plan_fleet(spec)
    assert "on the ground there" in str(caught.value)
    fp = plan_fleet(spec)
    fleet = fp.base.spec.fleet
    flights = [dc.Flight(home=np.asarray(fleet.homes[k]), sorties=tuple((t.t, t.position) for t in vp.setpoints),
                         gap=vp.gap) for k, vp in enumerate(fp.vehicles)]
    offsets = [vp.offset for vp in fp.vehicles]
    checked = dc.check_fleet(flights, offsets, fleet.separation, fleet.vertical_separation, 200.0)  # 2x the rate
    assert checked.ok(), checked.describe()
    for a, vp in enumerate(fp.vehicles):  # no setpoint within the rule of another vehicle's home
        for table in vp.setpoints:
            for b, home in enumerate(fleet.homes):
                if b != a:
                    near = np.hypot(*(table.position[:, :2] - home).T) < fleet.separation
                    assert not np.any(near & (table.position[:, 2] < fleet.vertical_separation))


def test_the_one_vehicle_plan_takes_the_path_without_keep_outs_and_empty_columns_change_nothing():
    spec = load_mission(MISSIONS / "crazyflie_lab.yaml")
    with mock.patch.object(hc, "keep_outs", side_effect=AssertionError("a one-vehicle plan builds no keep-outs")):
        p = pl.plan(spec, seed=1)
    visit = [0] + [int(k) + 1 for k in p.tour.result.order] + [0]
    config = pl.roadmap_config(spec, p.inflated)
    nodes = np.asarray(p.targets.roadmap.nodes)
    plain = pl.route_plan(spec, p.tour, nodes, visit, config, p.inflated)
    empty = hc.keep_outs([[0.0, 0.0]], np.zeros((1, 1)), np.zeros((1, 1)))[0]
    kept = pl.route_plan(spec, p.tour, nodes, visit, config, p.inflated, empty)
    assert np.array_equal(plain[0].waypoints, kept[0].waypoints)
    assert np.array_equal(plain[1].sample(100.0)[1], kept[1].sample(100.0)[1])
    assert np.array_equal(plain[1].sample(100.0)[1], p.trajectory.sample(100.0)[1])  # the plan's own route


def _lab_fleet(homes, **fleet):
    return plan_fleet(_lab(homes, **fleet))


def test_a_target_inside_another_vehicles_home_column_is_that_vehicles_or_refused_naming_it():
    # with a 0.7 m vertical separation the lab's targets 0 (-0.41, -0.44, 0.66) and 2 (0.77, -0.84, 0.71) are
    # inside the columns of homes right below them: only those homes' vehicles may visit them
    fp = _lab_fleet([[-0.8, -0.8], [-0.41, -0.44], [0.77, -0.84]], vertical_separation=0.7)
    assert 0 in fp.vehicles[1].targets.tolist() and 2 in fp.vehicles[2].targets.tolist()
    # two homes 0.3 m either side of target 0: it is inside both columns, so neither vehicle may reach it
    with pytest.raises(PlanningError) as caught:
        _lab_fleet([[-0.71, -0.44], [-0.11, -0.44]], vertical_separation=0.7)
    text = str(caught.value)
    assert "lab.yaml: target 0 (-0.41, -0.44, 0.66)" in text and "the homes of vehicles 1 and 2" in text
    assert "fleet.homes" in text
