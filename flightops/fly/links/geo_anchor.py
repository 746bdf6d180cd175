"""Where a plan made at ``home_geo`` lies in a PX4 vehicle's local frame, from where that frame starts.

A plan's ENU frame has its origin at the mission's ``home_geo`` (the setpoint file's ``home_geo``
line). A PX4 vehicle's local frame (LOCAL_POSITION_NED) has its origin where its estimator
initialised, which it reports as GPS_GLOBAL_ORIGIN. ``--anchor geo`` maps one into the other through
the Earth, the way each side defines it:

- plan -> geodetic: the tangent plane at ``home_geo`` on the WGS84 ellipsoid, the convention of the
  planner's QGroundControl export (:func:`flightops.export.qgc.enu_to_geodetic`), so a plan flown
  here and its exported ``.plan`` flown by PX4 itself cover the same ground;
- geodetic -> the vehicle's local frame: PX4's own ``MapProjection`` (an azimuthal equidistant
  projection on a sphere of radius 6371 km about the estimator's origin, ``lib/geo/geo.cpp``), and
  the altitude above the origin's.

The link applies the result as one translation (:class:`~flightops.fly.links.anchor.AnchoredLink`),
the offset at the plan's start on the ground. The two projections differ in scale by up to 0.5 %
(the sphere against the ellipsoid), so across a workspace of radius r the translation is exact at
the start and off by at most 0.005 r elsewhere (5 cm at 10 m); the offset itself is exact for any
distance between ``home_geo`` and the vehicle's origin.

PX4's projection is written here and again in the simulated PX4 (``flightops.sim.px4.geo``) on
purpose: the imitation may not share the links' frame code. ``tests/test_geo_anchor.py`` holds the
two against each other.
"""

from __future__ import annotations

import math

import numpy as np

from flightops.export.qgc import enu_to_geodetic

#: PX4's CONSTANTS_RADIUS_OF_EARTH (m), the sphere of its MapProjection
PX4_EARTH_RADIUS = 6371000.0


def px4_local_enu(origin: tuple[float, float, float], latitude: float, longitude: float,
                  altitude: float) -> np.ndarray:
    """The ENU position (m) of a place in the local frame of a PX4 estimator whose origin is
    ``origin`` (latitude, longitude deg, altitude m AMSL): PX4's ``MapProjection::project``."""
    lat0, lon0 = math.radians(origin[0]), math.radians(origin[1])
    lat, lon = math.radians(latitude), math.radians(longitude)
    cos_c = math.sin(lat0) * math.sin(lat) + math.cos(lat0) * math.cos(lat) * math.cos(lon - lon0)
    cos_c = max(-1.0, min(1.0, cos_c))
    c = math.acos(cos_c)
    k = c / math.sin(c) if abs(c) > 1e-12 else 1.0
    north = k * (math.cos(lat0) * math.sin(lat) - math.sin(lat0) * math.cos(lat) * math.cos(lon - lon0))
    east = k * math.cos(lat) * math.sin(lon - lon0)
    return np.array([east * PX4_EARTH_RADIUS, north * PX4_EARTH_RADIUS, altitude - origin[2]])


def geo_anchor_offset(home_geo: tuple[float, float, float], vehicle_origin: tuple[float, float, float],
                      ground_start) -> np.ndarray:
    """The vehicle's local frame minus the plan's (m, ENU) at ``ground_start`` (the plan's start on the
    ground, plan frame): add it to a plan position to get the vehicle's."""
    start = np.asarray(ground_start, dtype=float)
    latitude, longitude = enu_to_geodetic(np.array([start[0]]), np.array([start[1]]), home_geo[0], home_geo[1])
    local = px4_local_enu(vehicle_origin, float(latitude[0]), float(longitude[0]), home_geo[2] + float(start[2]))
    return local - start
