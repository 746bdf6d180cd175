"""Obstacles known exactly (boxes, polygons, GeoJSON footprints, no-fly zones with a floor)."""

import json
import math

import numpy as np
import pytest
from matplotlib.path import Path as PolygonPath

from flightops.errors import InputError
from flightops.planning import risk, shapes
from flightops.planning.planner import plan
from flightops.sim.obstacles import collisions, distance_to_polygon, nominal_obstacles
from flightops.world import parse_mission


def _inside_polygon(rng, polygon, count):
    """``count`` uniform points inside a polygon (rejection sampling in its bounding box)."""
    lo, hi = polygon.min(axis=0), polygon.max(axis=0)
    points = rng.uniform(lo, hi, (count * 4, 2))
    return points[PolygonPath(polygon).contains_points(points)][:count]


@pytest.mark.parametrize("length, width, angle", [(6.0, 3.0, 0.5), (20.0, 0.3, -1.0), (1.0, 1.0, 0.0)])
def test_a_rectangle_is_covered_with_a_bounded_overhang(length, width, angle):
    corners = shapes.box_corners((1.0, -2.0), (length, width), angle)
    cover = shapes.rectangle_cover((1.0, -2.0), length, width, angle, "r", top=3.0)
    rng = np.random.default_rng(0)
    local = rng.uniform(-0.5, 0.5, (3000, 2)) * [length, width]
    c, s = math.cos(angle), math.sin(angle)
    inside = np.vstack([local @ np.array([[c, s], [-s, c]]) + [1.0, -2.0], corners])  # and the corners themselves
    assert PolygonPath(corners).contains_points(inside[:-4]).all()
    deepest = np.max([risk.conic_value(m, inside) for m in cover], axis=0)
    assert np.all(deepest >= -1e-9)  # every point in (or, at a corner, on) some ellipse
    cell = max(length / len(cover), width)
    for model in cover:  # no ellipse reaches farther than 0.21 of its cell's longer side outside
        outline = risk.ellipse_outline(model)
        outside = ~PolygonPath(corners).contains_points(outline)
        if outside.any():
            assert distance_to_polygon(corners, outline[outside]).max() <= (math.sqrt(2) - 1) / 2 * cell + 1e-9


def test_a_concave_polygon_is_triangulated_and_covered():
    polygon = np.array([[-6, 2], [-2, 2], [-2, 6], [-4, 4], [-6, 6]], dtype=float)
    triangles = shapes.triangulate(polygon)
    area = 0.5 * abs(np.sum(polygon[:, 0] * np.roll(polygon[:, 1], -1) - np.roll(polygon[:, 0], -1) * polygon[:, 1]))
    assert sum(abs(shapes._signed_area(t)) for t in triangles) == pytest.approx(area)
    assert not shapes.is_convex(polygon)
    cover = shapes.polygon_cover(polygon, "yard", top=3.0)
    assert {risk.source_name(m) for m in cover} == {"yard"} and all(m.sigma == 0 for m in cover)
    points = _inside_polygon(np.random.default_rng(1), polygon, 4000)
    covered = np.max([risk.conic_value(m, points) for m in cover], axis=0) >= -1e-9
    assert covered.all()
    with pytest.raises(ValueError):
        shapes.triangulate(np.array([[0, 0], [2, 2], [2, 0], [0, 2]], dtype=float))  # a bow tie


def test_a_floor_leaves_the_space_below_free():
    (bridge,) = shapes.rectangle_cover((0.0, 0.0), 1.0, 1.0, 0.0, "bridge", top=4.0, floor=2.5)
    under = np.array([[0.0, 0.0, 1.0]])
    within = np.array([[0.0, 0.0, 3.0]])
    above = np.array([[0.0, 0.0, 4.5]])
    assert not risk.inside_any((bridge,), under)[0] and risk.inside_any((bridge,), within)[0]
    assert not risk.inside_any((bridge,), above)[0]
    assert risk.risk_of((bridge,), under, 0.1)[0] == 0.0
    # a segment under it is clear; one that climbs through it is not; one from below to above is not
    a, b = np.array([[-3.0, 0.0, 1.0], [-3.0, 0.0, 1.0], [0.0, 0.0, 1.0]]), np.array([[3.0, 0.0, 1.0],
                                                                                      [3.0, 0.0, 3.5],
                                                                                      [0.0, 0.0, 5.0]])
    assert risk.segment_hits((bridge,), a, b).tolist() == [False, True, True]
    lam, bound = 0.1, 0.2
    assert risk.segment_risk_within((bridge,), a, b, lam, bound).tolist() == [True, False, False]


def _site(**extra):
    document = {
        "format": "flightops-mission/1", "name": "site",
        "workspace": {"center": [0, 0, 3], "half_extents": [10, 10, 2.5]}, "start": [-8, -8, 1],
        "home_geo": {"latitude": 47.397742, "longitude": 8.545594, "altitude": 488.0},
        "obstacles": [
            {"name": "building", "box": {"center": [2, 2], "size": [6, 3], "yaw_deg": 30}, "top": 8},
            {"name": "yard", "polygon": [[-6, 2], [-2, 2], [-2, 6], [-4, 4], [-6, 6]], "top": 3},
            {"name": "bridge", "box": {"center": [5, -5], "size": [8, 1.5]}, "floor": 2.5, "top": 4}],
        "sensor": {"radius": 2.5}, "arrival": {"distance": 0.3, "dwell": 1.0},
        "vehicle": {"profile": "paper", "max_speed": 2.0, "max_acceleration": 2.0},
        "planner": {"seed": 3, "nodes": 400, "neighbour_distance": 2.5},
    }
    document.update(extra)
    return document


def test_a_plan_around_exact_footprints_keeps_the_body_clear_of_them():
    spec = parse_mission(_site(), "site.yaml")
    planned = plan(spec)
    truth = nominal_obstacles(spec.obstacles)
    assert [t.name for t in truth] == ["building", "yard", "bridge"] and truth[2].floor == 2.5
    t = np.linspace(0.0, planned.trajectory.duration, int(planned.trajectory.duration * 200))
    flown = planned.trajectory.evaluate(t)[0]
    assert not collisions(truth, flown, spec.vehicle.radius + spec.planner.safety_margin - 1e-6).any()
    for obstacle in truth:  # the independent distance: to the exact footprint, where the body is at its height
        level = (flown[:, 2] <= obstacle.top + spec.planner.safety_margin) & (flown[:, 2] >= obstacle.floor - 0.05)
        if level.any():
            xy = flown[level, :2]
            outside = ~PolygonPath(obstacle.polygon).contains_points(xy)
            assert outside.all()
            assert distance_to_polygon(obstacle.polygon, xy).min() >= spec.vehicle.radius + spec.planner.safety_margin - 1e-6
    # the cover is what the planner saw: one or more ellipses per footprint, named after it
    assert {risk.source_name(m) for m in planned.models} == {"building", "yard", "bridge"}
    assert len(planned.models) > 3


def test_geojson_footprints_land_in_the_local_frame(tmp_path):
    # a 20 m square whose south-west corner lies 100 m east and 50 m north of home
    lat0, lon0 = 47.397742, 8.545594
    north = 111_200.0  # m per degree of latitude near 47 deg (about)
    east = north * math.cos(math.radians(lat0))
    corners = [(100, 50), (120, 50), (120, 70), (100, 70), (100, 50)]
    ring = [[lon0 + x / east, lat0 + y / north] for x, y in corners]
    (tmp_path / "site.geojson").write_text(json.dumps({"type": "FeatureCollection", "features": [
        {"type": "Feature", "properties": {"name": "hangar", "top": 6}, "geometry": {"type": "Polygon",
                                                                                    "coordinates": [ring]}},
        {"type": "Feature", "properties": {}, "geometry": {"type": "Point", "coordinates": ring[0]}}]}))
    document = _site(obstacles=[{"geojson": "site.geojson", "top": 5}])
    document["workspace"] = {"center": [100, 50, 3], "half_extents": [60, 60, 2.5]}
    document["start"] = [60, 10, 1]
    (tmp_path / "site.yaml").write_text(json.dumps(document))
    from flightops.world import load_mission

    spec = load_mission(tmp_path / "site.yaml")
    (hangar,) = spec.obstacles
    assert hangar.name == "hangar" and hangar.top == 6 and hangar.kind == "polygon"
    # within 0.5 % of the intended square (the test's own degrees-to-metres is approximate)
    assert np.allclose(hangar.points.min(axis=0), [100, 50], rtol=5e-3)
    assert np.allclose(np.ptp(hangar.points, axis=0), [20, 20], rtol=5e-3)


@pytest.mark.parametrize("obstacle, field", [
    ({"polygon": [[0, 0], [2, 2], [2, 0], [0, 2]], "top": 3}, "obstacles[0].polygon"),
    ({"polygon": [[0, 0], [1, 0]], "top": 3}, "obstacles[0].polygon"),
    ({"box": {"center": [9.5, 0], "size": [4, 1]}, "top": 3}, "obstacles[0].box"),
    ({"box": {"center": [0, 0], "size": [4, -1]}, "top": 3}, "obstacles[0].box.size"),
    ({"box": {"center": [0, 0], "size": [4, 1]}, "top": 2, "floor": 3}, "obstacles[0].top"),
    ({"box": {"center": [0, 0], "size": [4, 1]}, "polygon": [[0, 0], [1, 0], [1, 1]], "top": 3}, "obstacles[0]"),
    ({"geojson": "missing.geojson", "top": 3}, "obstacles[0].geojson"),
])
def test_bad_exact_obstacles_name_the_field(obstacle, field):
    with pytest.raises(InputError) as caught:
        parse_mission(_site(obstacles=[obstacle]), "site.yaml")
    assert field in str(caught.value) and "site.yaml" in str(caught.value)


def test_geojson_needs_a_home():
    document = _site(obstacles=[{"geojson": "x.geojson", "top": 3}])
    del document["home_geo"]
    with pytest.raises(InputError, match="home_geo"):
        parse_mission(document, "site.yaml")
