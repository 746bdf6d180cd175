"""Preflight checks: each one refuses the flight with a sentence that says what is wrong.

Two groups. The plan checks run before the link is opened (the setpoint file validates, lies
inside the geofence and within the vehicle's limits): a failure there is bad input (exit 2) and
nothing is connected or armed. The vehicle checks run on the live state stream before arming
(fresh and steady estimate, battery, position near the first setpoint's ground projection).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from flightops.errors import FlightopsError, InputError
from flightops.fly.link import LinkState
from flightops.setpoints import SetpointTable


class PreflightRefused(FlightopsError):
    """The vehicle is not fit to fly this mission now (exit code 4). Nothing was armed."""

    exit_code = 4


@dataclass(frozen=True)
class FlightLimits:
    """What the executor enforces, independent of the planner's own limits.

    geofence_margin: m added around the workspace box. max_speed (m/s) and max_acceleration
    (m/s^2): the vehicle profile's limits the setpoints must respect. tracking_error_bound: m.
    stale_state_bound: s; stale_state_land_after: s of stale state before the vehicle lands;
    stale_state_recovery: s of fresh state before our loop takes a vehicle back from its own controller.
    link_lost_after: s of silence that is a lost link; link_reconnect_timeout: s of silence after which
    the flight is given up. battery_min_v: V at rest before take-off; battery_land_v: V in flight.
    start_tolerance: m, horizontal distance allowed between the vehicle and the first setpoint.
    """

    geofence_margin: float = 0.3
    max_speed: float = math.inf
    max_acceleration: float = math.inf
    tracking_error_bound: float = 0.5
    stale_state_bound: float = 0.1
    stale_state_land_after: float = 1.0
    stale_state_recovery: float = 0.3  # s of fresh state before our loop takes the vehicle back
    link_lost_after: float = 0.5
    link_reconnect_timeout: float = 10.0
    hold_before_land: float = 2.0
    loop_stall_bound: float = 0.1
    battery_min_v: float = math.nan
    battery_land_v: float = math.nan
    start_tolerance: float = 0.3
    steady_position_std: float | None = None  # m; None: the link's (steady_bound_for)
    ground_tilt_deg: float = 10.0  # the attitude estimate's tilt allowed on the ground before take-off
    takeoff_speed: float = 0.5
    landing_speed: float = 0.3


#: How steady a resting vehicle's position estimate must be (std, m), by where the estimate comes from: a
#: positioning system in the mission's frame (motion capture, Lighthouse, our simulators: millimetres), or a
#: PX4 vehicle's own GNSS and barometer estimate (PX4 SIH's wanders 5-10 cm at rest, a GNSS receiver's more).
STEADY_STD_DEFAULT = 0.05
STEADY_STD_BY_LINK = {"px4": 0.3, "mavlink": 0.3}


def steady_bound_for(limits: FlightLimits, scheme: str) -> FlightLimits:
    """``limits`` with the link's steadiness bound where none was asked for."""
    if limits.steady_position_std is not None:
        return limits
    return replace(limits, steady_position_std=STEADY_STD_BY_LINK.get(scheme, STEADY_STD_DEFAULT))


def check_plan(table: SetpointTable, source: str, limits: FlightLimits) -> None:
    """The plan checks; raise InputError naming the file and the first problem."""
    meta = table.meta
    if meta.workspace_center is None or meta.workspace_half_extents is None:
        raise InputError(source, "metadata", "workspace_center and workspace_half_extents lines (the geofence)",
                         "none")
    center = np.array(meta.workspace_center)
    half = np.array(meta.workspace_half_extents) + limits.geofence_margin
    outside = np.flatnonzero(np.any(np.abs(table.position - center) > half + 1e-9, axis=1))
    if outside.size:
        k = int(outside[0])
        raise InputError(source, f"setpoint at t = {table.t[k]:.2f} s",
                         f"a position inside the geofence (workspace + {limits.geofence_margin:g} m)",
                         [round(float(v), 3) for v in table.position[k]])
    speed = np.linalg.norm(table.velocity, axis=1)
    if speed.max() > limits.max_speed * 1.001:
        k = int(speed.argmax())
        raise InputError(source, f"setpoint at t = {table.t[k]:.2f} s",
                         f"a speed within the vehicle's {limits.max_speed:g} m/s", f"{speed[k]:.2f} m/s")
    accel = np.linalg.norm(table.acceleration, axis=1)
    if accel.max() > limits.max_acceleration * 1.001:
        k = int(accel.argmax())
        raise InputError(source, f"setpoint at t = {table.t[k]:.2f} s",
                         f"an acceleration within the vehicle's {limits.max_acceleration:g} m/s^2",
                         f"{accel[k]:.2f} m/s^2")
    if table.position[:, 2].min() <= 0.05:
        k = int(table.position[:, 2].argmin())
        raise InputError(source, f"setpoint at t = {table.t[k]:.2f} s", "a height above 0.05 m",
                         f"{table.position[k, 2]:.3f} m")


#: states per stale-state bound the link must carry: fewer, and one late or lost state is a failsafe
STATES_PER_STALE_BOUND = 3.0


def check_vehicle(states: list[LinkState], table: SetpointTable, limits: FlightLimits, now: float,
                  state_rate_hz: float | None = None) -> None:
    """The vehicle checks over a window of received states; raise PreflightRefused.

    ``state_rate_hz`` is the rate the link measures the state at (None or 0: it does not say); it must
    carry :data:`STATES_PER_STALE_BOUND` states per stale-state bound.
    """
    if not states:
        raise PreflightRefused("preflight: no state estimate received from the vehicle")
    needed = STATES_PER_STALE_BOUND / limits.stale_state_bound
    if state_rate_hz is not None and 0.0 < state_rate_hz < needed:
        raise PreflightRefused(
            f"preflight: the state arrives at {state_rate_hz:.0f} Hz; the {limits.stale_state_bound * 1000:.0f} ms "
            f"stale-state bound needs at least {needed:.0f} Hz (the link cannot carry the rate asked for, or the "
            "vehicle refused it); use a faster link, or a longer --stale-bound")
    newest = states[-1]
    age = newest.age(now)
    if age > limits.stale_state_bound:
        raise PreflightRefused(f"preflight: the state estimate is {age * 1000:.0f} ms old "
                               f"(bound {limits.stale_state_bound * 1000:.0f} ms)")
    positions = np.array([s.position for s in states])
    if not np.isfinite(positions).all():
        raise PreflightRefused("preflight: the state estimate contains non-finite positions")
    spread = positions.std(axis=0).max() if len(states) > 1 else 0.0
    steady = STEADY_STD_DEFAULT if limits.steady_position_std is None else limits.steady_position_std
    if spread > steady:
        raise PreflightRefused(f"preflight: the position estimate is not steady (std {spread * 100:.1f} cm, "
                               f"bound {steady * 100:.1f} cm); is the positioning system on?")
    if math.isfinite(limits.battery_min_v):
        volts = newest.battery_voltage
        if not math.isfinite(volts) or volts < limits.battery_min_v:
            raise PreflightRefused(f"preflight: battery at {volts:.2f} V, below the {limits.battery_min_v:.2f} V "
                                   "needed to take off")
    first = table.position[0]
    offset = float(np.linalg.norm(newest.position[:2] - first[:2]))
    if offset > limits.start_tolerance:
        raise PreflightRefused(
            f"preflight: the vehicle sits {offset:.2f} m from below the first setpoint "
            f"({first[0]:.2f}, {first[1]:.2f}); place it within {limits.start_tolerance:.2f} m")
    if newest.position[2] > 0.3:
        raise PreflightRefused(f"preflight: the vehicle is {newest.position[2]:.2f} m up; it must start on the ground")
    tilts = [_tilt_deg(s.quaternion) for s in states]
    if max(tilts) > limits.ground_tilt_deg:
        raise PreflightRefused(f"preflight: the attitude estimate says the vehicle on the ground is tilted "
                               f"{max(tilts):.0f} deg (bound {limits.ground_tilt_deg:g} deg): its estimator has "
                               "diverged or it does not sit level; restart its estimator, or set it down level")


def _tilt_deg(quaternion) -> float:
    w, x, y, z = (float(v) for v in quaternion)
    return math.degrees(math.acos(max(-1.0, min(1.0, 1.0 - 2.0 * (x * x + y * y)))))
