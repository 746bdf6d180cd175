"""A QGroundControl ``.plan`` of the waypoint path, with a geofence from the workspace.

The mission: take off at home to the start's height, set the cruise speed to the vehicle's
speed limit, fly the waypoints (``MAV_CMD_NAV_WAYPOINT``; a target holds for the dwell time in
param 1, every other waypoint of the route for :data:`VIA_HOLD`; every waypoint's acceptance
radius is the arrival distance d_arv: with 0, PX4 takes its NAV_ACC_RAD, 2 m by default, and turns
that early, cutting corners the planner never checked),
then land at home (with return-to-home, the tour's last leg brings it there) or where the tour ends
(without): never PX4's return to launch, which climbs to RTL_RETURN_ALT (60 m by default) through
the workspace's ceiling and flies straight home over whatever the roadmap went round. Altitudes are relative to home
(``MAV_FRAME_GLOBAL_RELATIVE_ALT``): our z is the height above the ground plane z = 0. The
geofence is an inclusion polygon over the workspace's x-y rectangle (QGC's polygon fence has no
ceiling; PX4's ``GF_MAX_VER_DIST`` sets one).

ENU to latitude/longitude: the exact WGS84 transformation of points on the local tangent plane
at the origin (:func:`enu_to_geodetic`); altitudes are the ENU heights, relative to home.

The flight itself follows QGC's/PX4's own trajectory between the waypoints, not our Theorem 1
timing: this export is for inspection and for flying the path with a stock autopilot.
"""

from __future__ import annotations

import json
import math

import numpy as np

from flightops.errors import InputError

MAV_CMD_NAV_WAYPOINT = 16
#: s, the hold at a waypoint that is no target (a corner of the route round the obstacles). With
#: none, PX4 passes through it on its own smoothed curve, which is not the straight legs the
#: planner checked; and measured against real PX4 (main, bb59c637, on our physics) with the 0.3 m
#: acceptance radius, it overshot such a corner 4.7 m upwards, never accepted it and drifted on at
#: 0.33 m/s. With a short hold it stops at each corner and flies every leg straight: the whole of
#: paper_sil in AUTO.MISSION (23 items) to the landing at home.
VIA_HOLD = 0.5
MAV_CMD_NAV_RETURN_TO_LAUNCH = 20
MAV_CMD_NAV_LAND = 21
MAV_CMD_NAV_TAKEOFF = 22
MAV_CMD_DO_CHANGE_SPEED = 178
MAV_FRAME_MISSION = 2
MAV_FRAME_GLOBAL_RELATIVE_ALT = 3
FIRMWARE_PX4 = 12
VEHICLE_QUADROTOR = 2

_WGS84_A = 6378137.0
_WGS84_F = 1.0 / 298.257223563
_WGS84_E2 = _WGS84_F * (2.0 - _WGS84_F)


def enu_to_geodetic(east: np.ndarray, north: np.ndarray, latitude: float, longitude: float) -> tuple[np.ndarray, np.ndarray]:
    """Latitude and longitude (deg) of local ENU offsets (m) on the tangent plane at the origin.

    Exact on the WGS84 ellipsoid: the offset is rotated into ECEF at the origin
    (``latitude``, ``longitude`` deg, height 0) and converted back to geodetic coordinates by
    the fixed-point iteration on the latitude (Bowring's form; 5 rounds converge far below a
    micrometre at these distances). Hand-written: it is a few lines and no dependency of ours
    provides it.
    """
    east = np.asarray(east, dtype=float)
    north = np.asarray(north, dtype=float)
    phi0, lam0 = math.radians(latitude), math.radians(longitude)
    n0 = _WGS84_A / math.sqrt(1.0 - _WGS84_E2 * math.sin(phi0) ** 2)
    origin = np.array([n0 * math.cos(phi0) * math.cos(lam0), n0 * math.cos(phi0) * math.sin(lam0),
                       n0 * (1.0 - _WGS84_E2) * math.sin(phi0)])
    east_axis = np.array([-math.sin(lam0), math.cos(lam0), 0.0])
    north_axis = np.array([-math.sin(phi0) * math.cos(lam0), -math.sin(phi0) * math.sin(lam0), math.cos(phi0)])
    x, y, z = origin[:, None] + east_axis[:, None] * east.ravel() + north_axis[:, None] * north.ravel()
    lon = np.arctan2(y, x)
    p = np.hypot(x, y)
    lat = np.arctan2(z, p * (1.0 - _WGS84_E2))
    for _ in range(5):
        n = _WGS84_A / np.sqrt(1.0 - _WGS84_E2 * np.sin(lat) ** 2)
        height = p / np.cos(lat) - n
        lat = np.arctan2(z, p * (1.0 - _WGS84_E2 * n / (n + height)))
    return np.degrees(lat).reshape(east.shape), np.degrees(lon).reshape(east.shape)


def parse_home(text: str) -> tuple[float, float, float]:
    """``LAT,LON,ALT`` (deg, deg, m AMSL) from the command line, or an InputError naming ``--home``."""
    parts = [p.strip() for p in str(text).split(",")]
    try:
        values = [float(p) for p in parts]
    except ValueError:
        values = []
    if len(values) not in (2, 3) or not all(math.isfinite(v) for v in values):
        raise InputError("command line", "--home", "LAT,LON[,ALT] in degrees and metres AMSL", text)
    lat, lon = values[0], values[1]
    alt = values[2] if len(values) == 3 else 0.0
    if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0):
        raise InputError("command line", "--home", "a latitude in [-90, 90] and a longitude in [-180, 180]", text)
    return lat, lon, alt


def _item(jump: int, command: int, params: list, frame: int = MAV_FRAME_GLOBAL_RELATIVE_ALT,
          altitude: float | None = None) -> dict:
    item = {
        "autoContinue": True,
        "command": command,
        "doJumpId": jump,
        "frame": frame,
        "params": params,
        "type": "SimpleItem",
    }
    if altitude is not None:
        item.update({"AMSLAltAboveTerrain": None, "Altitude": altitude, "AltitudeMode": 1})
    return item


def qgc_plan(waypoints: np.ndarray, waypoint_targets: np.ndarray, home: tuple[float, float, float],
             start: np.ndarray, workspace_lower: np.ndarray, workspace_upper: np.ndarray, dwell: float,
             arrival_distance: float, max_speed: float, return_home: bool) -> str:
    """The ``.plan`` JSON text.

    Parameters
    ----------
    waypoints : m, shape (M, 3), ENU; the first is the start.
    waypoint_targets : int, shape (M,): the target held at each waypoint, -1 if none.
    home : (lat deg, lon deg, alt m AMSL) of the ENU origin.
    start : m, shape (3,): the take-off point (home is the ground below it).
    workspace_lower, workspace_upper : m, shape (3,): the geofence's rectangle (x-y).
    dwell : s, the hold at a target. arrival_distance : m, a target's acceptance radius.
    max_speed : m/s, the cruise speed. return_home : land at home at the end (else where the tour ends).
    """
    lat0, lon0, alt0 = home
    waypoints = np.asarray(waypoints, dtype=float)
    lat, lon = enu_to_geodetic(waypoints[:, 0], waypoints[:, 1], lat0, lon0)
    home_lat, home_lon = enu_to_geodetic(np.array([start[0]]), np.array([start[1]]), lat0, lon0)
    items = []
    jump = 1
    items.append(_item(jump, MAV_CMD_NAV_TAKEOFF, [0, 0, 0, None, float(home_lat[0]), float(home_lon[0]),
                                                   float(start[2])], altitude=float(start[2])))
    jump += 1
    items.append(_item(jump, MAV_CMD_DO_CHANGE_SPEED, [1, float(max_speed), -1, 0, 0, 0, 0], frame=MAV_FRAME_MISSION))
    for k in range(1, len(waypoints)):
        jump += 1
        is_target = int(waypoint_targets[k]) >= 0
        hold = float(dwell) if is_target else VIA_HOLD
        accept = float(arrival_distance)
        items.append(_item(jump, MAV_CMD_NAV_WAYPOINT, [hold, accept, 0, None, float(lat[k]), float(lon[k]),
                                                        float(waypoints[k, 2])], altitude=float(waypoints[k, 2])))
    jump += 1
    land_lat, land_lon = (home_lat[0], home_lon[0]) if return_home else (lat[-1], lon[-1])
    items.append(_item(jump, MAV_CMD_NAV_LAND, [0, 0, 0, None, float(land_lat), float(land_lon), 0], altitude=0.0))
    lo, hi = np.asarray(workspace_lower, dtype=float), np.asarray(workspace_upper, dtype=float)
    corners_e = np.array([lo[0], hi[0], hi[0], lo[0]])
    corners_n = np.array([lo[1], lo[1], hi[1], hi[1]])
    fence_lat, fence_lon = enu_to_geodetic(corners_e, corners_n, lat0, lon0)
    document = {
        "fileType": "Plan",
        "geoFence": {
            "circles": [],
            "polygons": [{"inclusion": True, "polygon": [[float(a), float(b)] for a, b in zip(fence_lat, fence_lon)],
                          "version": 1}],
            "version": 2,
        },
        "groundStation": "QGroundControl",
        "mission": {
            "cruiseSpeed": float(max_speed),
            "firmwareType": FIRMWARE_PX4,
            "globalPlanAltitudeMode": 1,
            "hoverSpeed": float(max_speed),
            "items": items,
            "plannedHomePosition": [float(home_lat[0]), float(home_lon[0]), float(alt0)],
            "vehicleType": VEHICLE_QUADROTOR,
            "version": 2,
        },
        "rallyPoints": {"points": [], "version": 2},
        "version": 1,
    }
    return json.dumps(document, indent=4, allow_nan=False) + "\n"
