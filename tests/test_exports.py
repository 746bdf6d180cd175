"""The files of a plan: setpoint round trip, the Crazyflie poly7 export, the QGroundControl plan."""

import json
import math

import numpy as np
import pytest

from flightops.errors import InputError
from flightops.export import crazyflie, qgc
from flightops.planning.planner import plan
from flightops.planning.trajectory import Segment
from flightops.setpoints import read_setpoints, write_setpoints
from flightops.world import load_mission


@pytest.fixture(scope="module")
def demo_plan():
    return plan(load_mission("default"))


def test_setpoint_file_round_trip(demo_plan, tmp_path):
    table = demo_plan.setpoints
    path = write_setpoints(tmp_path / "demo.setpoints.csv", table)
    back = read_setpoints(path)
    assert len(back) == len(table) and back.meta.rate_hz == table.meta.rate_hz
    for name in ("t", "position", "velocity", "acceleration", "yaw"):
        assert np.allclose(getattr(back, name), getattr(table, name), rtol=0, atol=5e-7), name
    assert np.array_equal(back.target, table.target)
    assert back.meta.extra == {"plan_hash": demo_plan.plan_hash, "seed": str(demo_plan.seed)}
    assert back.meta.mission == "demo" and back.meta.vehicle == demo_plan.spec.vehicle.profile


def test_poly7_export_reproduces_the_setpoints(demo_plan):
    text, warnings = crazyflie.poly7_csv(demo_plan.trajectory.segments)
    header = text.splitlines()[0].split(",")
    assert header[0] == "Duration" and header[1] == "x^0" and header[8] == "x^7" and header[-1] == "yaw^7"
    assert len(header) == 33
    durations, coeffs = crazyflie.read_poly7_csv(text)
    assert durations.sum() == pytest.approx(demo_plan.trajectory.duration, rel=1e-12)
    table = demo_plan.setpoints
    positions = crazyflie.evaluate_poly7(durations, coeffs, table.t)
    assert np.max(np.abs(positions - table.position)) < 1e-9
    assert np.all(coeffs[:, :, 4:] == 0.0) and np.all(coeffs[:, 3, :] == 0.0)
    assert (warnings != []) == (len(durations) > crazyflie.MAX_PIECES)


def test_poly7_warns_beyond_the_crazyflie_memory():
    piece = Segment(0.0, 1.0, np.zeros((3, 4)), "move")
    _, none = crazyflie.poly7_csv([piece] * crazyflie.MAX_PIECES)
    _, some = crazyflie.poly7_csv([piece] * (crazyflie.MAX_PIECES + 1))
    assert crazyflie.MAX_PIECES == 31 and none == [] and "4096-byte" in some[0] and "32 pieces" in some[0]


def _geodetic_to_enu(lat, lon, lat0, lon0):
    """Exact WGS84 geodetic -> ECEF -> local ENU at (lat0, lon0), heights 0 (an independent check)."""
    a, f = 6378137.0, 1 / 298.257223563
    e2 = f * (2 - f)

    def ecef(phi, lam):
        n = a / np.sqrt(1 - e2 * np.sin(phi) ** 2)
        return np.stack([n * np.cos(phi) * np.cos(lam), n * np.cos(phi) * np.sin(lam), n * (1 - e2) * np.sin(phi)])

    phi0, lam0 = math.radians(lat0), math.radians(lon0)
    d = ecef(np.radians(lat), np.radians(lon)) - ecef(np.array(phi0), np.array(lam0))[:, None]
    east = -math.sin(lam0) * d[0] + math.cos(lam0) * d[1]
    north = -math.sin(phi0) * math.cos(lam0) * d[0] - math.sin(phi0) * math.sin(lam0) * d[1] + math.cos(phi0) * d[2]
    return east, north


def test_enu_to_latitude_longitude_against_the_exact_transformation():
    rng = np.random.default_rng(0)
    east, north = rng.uniform(-200, 200, (2, 100))
    for lat0, lon0 in ((47.397742, 8.545594), (-33.9, 151.2), (64.1, -21.9)):
        lat, lon = qgc.enu_to_geodetic(east, north, lat0, lon0)
        e, n = _geodetic_to_enu(lat, lon, lat0, lon0)
        assert np.max(np.abs(e - east)) < 1e-6 and np.max(np.abs(n - north)) < 1e-6


def test_qgc_plan_structure(demo_plan):
    spec = demo_plan.spec
    home = (47.397742, 8.545594, 488.0)
    text = qgc.qgc_plan(demo_plan.tour.waypoints, demo_plan.tour.waypoint_targets, home, spec.start,
                        spec.workspace.lower, spec.workspace.upper, spec.dwell_time, spec.arrival_distance,
                        spec.vehicle.max_speed, True)
    doc = json.loads(text)
    assert doc["fileType"] == "Plan" and doc["mission"]["version"] == 2
    items = doc["mission"]["items"]
    assert items[0]["command"] == qgc.MAV_CMD_NAV_TAKEOFF and items[-1]["command"] == qgc.MAV_CMD_NAV_LAND
    waypoints = [i for i in items if i["command"] == qgc.MAV_CMD_NAV_WAYPOINT]
    assert len(waypoints) == len(demo_plan.tour.waypoints) - 1
    holds = [i["params"][0] for i in waypoints]
    assert sum(h == spec.dwell_time for h in holds) == len(demo_plan.targets)
    assert all(h in (spec.dwell_time, qgc.VIA_HOLD) for h in holds)  # a corner of the route: a short stop, never 0
    assert [i["doJumpId"] for i in items] == list(range(1, len(items) + 1))
    altitudes = [i["Altitude"] for i in waypoints]
    assert np.allclose(altitudes, demo_plan.tour.waypoints[1:, 2])
    # Positions come back to ENU within a millimetre.
    lat = np.array([i["params"][4] for i in waypoints])
    lon = np.array([i["params"][5] for i in waypoints])
    e, n = _geodetic_to_enu(lat, lon, home[0], home[1])
    assert np.allclose(np.column_stack([e, n]), demo_plan.tour.waypoints[1:, :2], atol=1e-3)
    fence = np.array(doc["geoFence"]["polygons"][0]["polygon"])
    e, n = _geodetic_to_enu(fence[:, 0], fence[:, 1], home[0], home[1])
    assert np.allclose(sorted(set(np.round(e, 3))), [spec.workspace.lower[0], spec.workspace.upper[0]], atol=1e-3)
    assert doc["mission"]["plannedHomePosition"][2] == 488.0
    no_return = json.loads(qgc.qgc_plan(demo_plan.tour.waypoints, demo_plan.tour.waypoint_targets, home, spec.start,
                                        spec.workspace.lower, spec.workspace.upper, 1.0, 0.2, 1.0, False))
    last = no_return["mission"]["items"][-1]  # lands where the tour ends: no RTL through the ceiling
    assert last["command"] == qgc.MAV_CMD_NAV_LAND and last["Altitude"] == 0.0
    e, n = _geodetic_to_enu(np.array([last["params"][4]]), np.array([last["params"][5]]), home[0], home[1])
    assert np.allclose([e[0], n[0]], demo_plan.tour.waypoints[-1, :2], atol=1e-3)
    assert not any(i["command"] == qgc.MAV_CMD_NAV_RETURN_TO_LAUNCH for i in no_return["mission"]["items"])
    assert all(i["params"][1] == spec.arrival_distance for i in waypoints)  # no 0: PX4's NAV_ACC_RAD cuts corners


@pytest.mark.parametrize("text", ["47.3", "north,8", "95,8,0", "47,8,0,1", "nan,8"])
def test_a_bad_home_names_the_option(text):
    with pytest.raises(InputError) as info:
        qgc.parse_home(text)
    assert info.value.field == "--home"


def test_plot_is_a_png(demo_plan):
    from flightops.planning.plot import plan_png

    data = plan_png(demo_plan)
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10000
    assert plan_png(demo_plan) == data
