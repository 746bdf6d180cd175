"""``--anchor geo``'s arithmetic (flightops/fly/links/geo_anchor.py) against independent implementations."""

from __future__ import annotations

import numpy as np
import pytest

from flightops.export.qgc import enu_to_geodetic
from flightops.fly.links.geo_anchor import geo_anchor_offset, px4_local_enu
from flightops.sim.px4.geo import GeoOrigin

HOME = (47.397742, 8.545594, 488.0)


def test_px4s_projection_agrees_with_the_simulated_px4s_own_copy():
    """Two copies on purpose: the simulated PX4 may not share the links' frame code. Both are PX4's
    MapProjection; they must agree to the micrometre, out to kilometres."""
    rng = np.random.default_rng(11)
    origin = GeoOrigin(*HOME)
    for east, north, up in rng.uniform(-3000.0, 3000.0, (50, 3)):
        latitude, longitude, altitude = origin.to_global((east, north, up))
        assert px4_local_enu(HOME, latitude, longitude, altitude) == pytest.approx([east, north, up], abs=1e-6)


def test_a_vehicle_whose_frame_starts_at_the_planned_start_gets_that_start_as_offset():
    """The vehicle's estimator started exactly at the plan's start (its geodetic place by the plan's own
    WGS84 tangent plane): the start is the vehicle's local origin, so the offset is minus the start."""
    start = np.array([-4.0, -4.0, 0.0])
    latitude, longitude = enu_to_geodetic(np.array([start[0]]), np.array([start[1]]), HOME[0], HOME[1])
    origin = (float(latitude[0]), float(longitude[0]), HOME[2])
    assert geo_anchor_offset(HOME, origin, start) == pytest.approx(-start, abs=1e-6)


def test_the_offset_follows_the_vehicle_origin_and_the_altitudes():
    """An estimator that started 100 m north-east of home_geo and 3 m higher: the plan's start sits at
    (start - 100 m, 100 m) east/north in its frame, 3 m below; the sphere and the ellipsoid agree there
    to a few millimetres (their scales differ by < 0.5 %, over the 5.7 m from the origin to the start)."""
    start = np.array([-4.0, -4.0, 0.0])
    origin = GeoOrigin(*HOME).to_global((100.0, 100.0, 3.0))
    offset = geo_anchor_offset(HOME, origin, start)
    assert offset == pytest.approx([-100.0, -100.0, -3.0], abs=0.6)  # the sphere's scale over 141 m: < 0.5 %
    # and exactly what the simulated PX4's own projection (an independent copy) puts the start at
    latitude, longitude = enu_to_geodetic(np.array([start[0]]), np.array([start[1]]), HOME[0], HOME[1])
    local = GeoOrigin(*origin).to_local(float(latitude[0]), float(longitude[0]), HOME[2])
    assert offset == pytest.approx(local - start, abs=1e-6)
