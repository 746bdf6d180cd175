"""Reading PX4 ULog files (``.ulg``, what a PX4 vehicle logs on itself) into a :class:`FlightLog`.

The ULog is parsed with pyulog (PX4's own parser) and its topics are turned into the same series
as our MCAP logs, in our frames (world ENU, body FLU), so that the review, its metrics and its
plots apply unchanged:

=============================  =====================================================================
series                         from (PX4 uORB topic, instance 0)
=============================  =====================================================================
state                          ``vehicle_local_position`` (x, y, z, vx, vy, vz; its sample times),
                               ``vehicle_attitude`` (q), ``vehicle_angular_velocity`` (xyz) and
                               ``battery_status`` (voltage_v), the last three interpolated onto the
                               position's times
setpoint                       what PX4's position controller tracked: ``vehicle_local_position_setpoint``,
                               else ``trajectory_setpoint``; rows whose position is not finite
                               (attitude or rate offboard, manual modes) are left out
command                        ``vehicle_attitude_setpoint`` (q_d, thrust_body): thrust is PX4's
                               *normalised* collective (0..1), not N (``vehicle["thrust_unit"]``)
mode                           ``vehicle_status.nav_state`` changes, by PX4's mode names
events                         PX4's logged messages (``kind`` "px4"), mode changes, arming, failsafe
                               entry and exit (``vehicle_status.failsafe``), and landed / in air
                               (``vehicle_land_detected.landed``)
=============================  =====================================================================

Times: ``t`` is seconds since the log started (the ULog header's timestamp, PX4's boot clock), and
each state's ``vehicle_stamp`` is its boot time (s), the clock of MAVLink's time_boot_ms;
``log_time_ns`` is the boot clock in ns, moved to Unix time when the log has a GNSS time
(``vehicle_gps_position`` or ``sensor_gps`` ``time_utc_usec``): the median of time_utc_usec minus
timestamp is the offset. :mod:`flightops.flightlog.alignment` puts a ULog on the mission time and in
the plan frame of our ground log of the same flight.
"""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np

from flightops.errors import InputError
from flightops.flightlog.reader import FlightLog, Recovery
from flightops.flightlog.series import (
    CommandSeries,
    EventSeries,
    LinkSeries,
    ModeSeries,
    SetpointSeries,
    StateSeries,
    empty,
    interpolate_columns,
)
from flightops.fly.links.px4_frames import quaternions_ned_frd_to_enu_flu, yaw_ned_to_enu

#: PX4's vehicle_status.nav_state values (msg/versioned/VehicleStatus.msg) by name.
NAV_STATES = {0: "MANUAL", 1: "ALTCTL", 2: "POSCTL", 3: "AUTO_MISSION", 4: "AUTO_LOITER", 5: "AUTO_RTL",
              6: "POSITION_SLOW", 7: "GUIDED_COURSE", 8: "ALTITUDE_CRUISE", 10: "ACRO", 12: "DESCEND",
              13: "TERMINATION", 14: "OFFBOARD", 15: "STAB", 17: "AUTO_TAKEOFF", 18: "AUTO_LAND",
              19: "AUTO_FOLLOW_TARGET", 20: "AUTO_PRECLAND", 21: "ORBIT", 22: "AUTO_VTOL_TAKEOFF"}
ARMING_STATES = {1: "disarmed", 2: "armed"}
#: The topics read (pyulog loads only these, which keeps reading a long log fast).
TOPICS = ("vehicle_local_position", "vehicle_attitude", "vehicle_angular_velocity", "battery_status",
          "vehicle_local_position_setpoint", "trajectory_setpoint", "vehicle_attitude_setpoint", "vehicle_status",
          "vehicle_land_detected", "vehicle_gps_position", "sensor_gps")
#: foxglove.Log levels (schema.Log) of the Linux kernel levels ULog logging messages carry.
_LEVELS = {0: 5, 1: 5, 2: 5, 3: 4, 4: 3, 5: 2, 6: 2, 7: 1}
INFO, WARNING = 2, 3
_ANSI = re.compile(r"\x1b\[[0-9;]*[A-Za-z]")


def _load(path: Path):
    from pyulog import ULog

    source = str(path)
    if not path.exists():
        raise InputError(source, "", "an existing PX4 ULog file (.ulg)", "no such file")
    if path.is_dir():
        raise InputError(source, "", "a PX4 ULog file (.ulg)", "a directory")
    with open(path, "rb") as stream:
        head = stream.read(7)
    if head != b"ULog\x01\x12\x35":
        raise InputError(source, "", "a PX4 ULog file (starting with the ULog magic bytes)",
                         f"{path.stat().st_size} bytes starting {head!r}")
    try:
        return ULog(source, message_name_filter_list=list(TOPICS), disable_str_exceptions=True)
    except Exception as exc:  # pyulog raises plain exceptions (struct.error, ULogException...)
        raise InputError(source, "", "a readable PX4 ULog file", f"{type(exc).__name__}: {exc}") from None


def _topic(ulog, name: str):
    """Instance 0 of a topic as a dict of arrays, or None when the log lacks it."""
    for data in ulog.data_list:
        if data.name == name and data.multi_id == 0 and len(data.data["timestamp"]):
            return data.data
    return None


def _columns(data: dict, names: tuple[str, ...]) -> np.ndarray:
    return np.column_stack([np.asarray(data[n], dtype=float) for n in names])


def _attitude_at(t_us: np.ndarray, attitude: dict | None) -> np.ndarray:
    """Body FLU -> world ENU quaternions at ``t_us``: PX4's q, sign-continuous, interpolated and normalised."""
    if attitude is None:
        return np.tile([1.0, 0.0, 0.0, 0.0], (len(t_us), 1))
    q = quaternions_ned_frd_to_enu_flu(_columns(attitude, ("q[0]", "q[1]", "q[2]", "q[3]")))
    good = np.isfinite(q).all(axis=1)  # a zero or NaN sample would carry NaN through the sign continuity
    if not good.any():
        return np.tile([1.0, 0.0, 0.0, 0.0], (len(t_us), 1))
    q, t_att = q[good], np.asarray(attitude["timestamp"], dtype=float)[good]
    flips = np.concatenate([[1.0], np.sign(np.sum(q[1:] * q[:-1], axis=1))])
    q = q * np.cumprod(np.where(flips == 0, 1.0, flips))[:, None]
    q = interpolate_columns(t_us, t_att, q)
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def _utc_offset_us(ulog) -> float:
    for name in ("vehicle_gps_position", "sensor_gps"):
        data = _topic(ulog, name)
        if data is not None and "time_utc_usec" in data:
            utc = np.asarray(data["time_utc_usec"], dtype=float)
            good = utc > 1e15  # a real date (after 2001), not 0
            if good.any():
                return float(np.median(utc[good] - np.asarray(data["timestamp"], dtype=float)[good]))
    return 0.0


def _euler_enu(q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    w, x, y, z = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    roll = np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2 * (w * y - z * x), -1.0, 1.0))
    yaw = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return roll, pitch, yaw


def _setpoints(ulog, clock) -> SetpointSeries:
    for name, fields in (("vehicle_local_position_setpoint", ("x", "y", "z", "vx", "vy", "vz")),
                         ("trajectory_setpoint", ("position[0]", "position[1]", "position[2]",
                                                  "velocity[0]", "velocity[1]", "velocity[2]"))):
        data = _topic(ulog, name)
        if data is None:
            continue
        ned = _columns(data, fields)
        keep = np.isfinite(ned[:, :3]).all(axis=1)
        if keep.sum() < 2:
            continue
        t_us = np.asarray(data["timestamp"], dtype=float)[keep]
        position = ned[keep, :3][:, [1, 0, 2]] * [1, 1, -1]
        velocity = np.nan_to_num(ned[keep, 3:][:, [1, 0, 2]] * [1, 1, -1])
        acc = _columns(data, ("acceleration[0]", "acceleration[1]", "acceleration[2]"))[keep]
        acceleration = np.nan_to_num(acc[:, [1, 0, 2]] * [1, 1, -1])
        yaw = np.array([yaw_ned_to_enu(y) if math.isfinite(y) else 0.0
                        for y in np.asarray(data["yaw"], dtype=float)[keep]])
        return SetpointSeries(t=clock.t(t_us), position=position, velocity=velocity, acceleration=acceleration,
                              yaw=yaw, target=np.full(len(t_us), -1), log_time_ns=clock.ns(t_us))
    return empty(SetpointSeries)


def _commands(ulog, clock) -> CommandSeries:
    data = _topic(ulog, "vehicle_attitude_setpoint")
    if data is None:
        return empty(CommandSeries)
    q = _columns(data, ("q_d[0]", "q_d[1]", "q_d[2]", "q_d[3]"))
    keep = np.isfinite(q).all(axis=1) & (np.linalg.norm(q, axis=1) > 0.5)
    if not keep.any():
        return empty(CommandSeries)
    t_us = np.asarray(data["timestamp"], dtype=float)[keep]
    roll, pitch, yaw = _euler_enu(quaternions_ned_frd_to_enu_flu(q[keep]))
    thrust = np.linalg.norm(_columns(data, ("thrust_body[0]", "thrust_body[1]", "thrust_body[2]"))[keep], axis=1)
    yaw_rate = -np.nan_to_num(np.asarray(data.get("yaw_sp_move_rate", np.zeros(len(keep))), dtype=float)[keep])
    nan9 = np.full((len(t_us), 9), np.nan)
    return CommandSeries(t=clock.t(t_us), thrust=thrust, roll=roll, pitch=pitch, yaw=yaw, yaw_rate=yaw_rate,
                         error=nan9, estimate=nan9.copy(), log_time_ns=clock.ns(t_us))


def _changes(values: np.ndarray) -> np.ndarray:
    """Indices where ``values`` differs from the sample before (the first sample included)."""
    values = np.asarray(values)
    return np.concatenate([[0], np.flatnonzero(values[1:] != values[:-1]) + 1]) if len(values) else values


def _modes_and_events(ulog, clock) -> tuple[ModeSeries, EventSeries]:
    events: list[tuple[float, int, str, str]] = []  # (t_us, level, kind, text)
    mode_t: list[float] = []
    modes: list[str] = []
    status = _topic(ulog, "vehicle_status")
    if status is not None:
        t_us = np.asarray(status["timestamp"], dtype=float)
        nav = np.asarray(status["nav_state"], dtype=int)
        for k in _changes(nav):
            name = NAV_STATES.get(int(nav[k]), f"NAV_STATE_{int(nav[k])}")
            mode_t.append(t_us[k])
            modes.append(name)
            events.append((t_us[k], INFO, "mode", f"mode: {name}"))
        arming = np.asarray(status["arming_state"], dtype=int)
        for k in _changes(arming):
            events.append((t_us[k], INFO, "arming", ARMING_STATES.get(int(arming[k]), f"arming state {arming[k]}")))
        if "failsafe" in status:
            failsafe = np.asarray(status["failsafe"], dtype=int)
            for k in _changes(failsafe)[1 if not failsafe[0] else 0:]:
                mode = NAV_STATES.get(int(nav[k]), str(nav[k]))
                events.append((t_us[k], WARNING, "failsafe" if failsafe[k] else "failsafe_cleared",
                               f"PX4 failsafe {'entered' if failsafe[k] else 'cleared'} (mode {mode})"))
    land = _topic(ulog, "vehicle_land_detected")
    if land is not None:
        landed = np.asarray(land["landed"], dtype=int)
        t_us = np.asarray(land["timestamp"], dtype=float)
        for k in _changes(landed):
            events.append((t_us[k], INFO, "landed" if landed[k] else "in_air", "landed" if landed[k] else "in the air"))
    for message in ulog.logged_messages:
        level = int(message.log_level)
        level = level - 48 if level >= 48 else level  # stored as the character '0'..'7'
        text = _ANSI.sub("", str(message.message)).strip()  # PX4 colours some console lines
        events.append((float(message.timestamp), _LEVELS.get(level, 2), "px4", text))
    events.sort(key=lambda e: e[0])
    mode_us = np.array(mode_t, dtype=float)
    mode_series = (ModeSeries(t=clock.t(mode_us), mode=np.array(modes, dtype=object), log_time_ns=clock.ns(mode_us))
                   if modes else empty(ModeSeries))
    if not events:
        return mode_series, empty(EventSeries)
    event_us = np.array([e[0] for e in events], dtype=float)
    return mode_series, EventSeries(t=clock.t(event_us), level=np.array([e[1] for e in events], dtype=np.int64),
                                    kind=np.array([e[2] for e in events], dtype=object),
                                    text=np.array([e[3] for e in events], dtype=object),
                                    log_time_ns=clock.ns(event_us))


class _Clock:
    """PX4 boot time (us) -> log time t (s since the log's start) and log_time_ns (Unix ns where known)."""

    def __init__(self, start_us: float, utc_offset_us: float):
        self.start_us, self.utc_offset_us = float(start_us), float(utc_offset_us)

    def t(self, t_us: np.ndarray) -> np.ndarray:
        return (np.asarray(t_us, dtype=float) - self.start_us) / 1e6

    def ns(self, t_us: np.ndarray) -> np.ndarray:
        return np.round((np.asarray(t_us, dtype=float) + self.utc_offset_us) * 1000.0).astype(np.int64)


def read_ulog(path) -> FlightLog:
    """A PX4 ULog as a :class:`FlightLog` (see the module docstring for what comes from where).

    Raises
    ------
    InputError
        The file is missing, not a ULog, unreadable, or has no ``vehicle_local_position``.
    """
    path = Path(path)
    ulog = _load(path)
    position = _topic(ulog, "vehicle_local_position")
    if position is None:
        raise InputError(str(path), "vehicle_local_position", "a ULog with the vehicle's local position (PX4 logs "
                         "it by default)", "no such topic")
    clock = _Clock(ulog.start_timestamp, _utc_offset_us(ulog))
    t_us = np.asarray(position["timestamp"], dtype=float)
    ned = _columns(position, ("x", "y", "z", "vx", "vy", "vz"))
    rates = _topic(ulog, "vehicle_angular_velocity")
    body_rates = (np.zeros((len(t_us), 3)) if rates is None else
                  interpolate_columns(t_us, np.asarray(rates["timestamp"], dtype=float),
                          _columns(rates, ("xyz[0]", "xyz[1]", "xyz[2]")) * [1, -1, -1]))
    battery = _topic(ulog, "battery_status")
    volts_field = None if battery is None else next((f for f in ("voltage_v", "voltage_filtered_v") if f in battery), None)
    battery_v = (np.full(len(t_us), np.nan) if volts_field is None else
                 np.interp(t_us, np.asarray(battery["timestamp"], dtype=float), np.asarray(battery[volts_field], float)))
    state = StateSeries(t=clock.t(t_us), position=ned[:, [1, 0, 2]] * [1, 1, -1],
                        velocity=ned[:, [4, 3, 5]] * [1, 1, -1], quaternion_wxyz=_attitude_at(t_us, _topic(ulog, "vehicle_attitude")),
                        body_rates=body_rates, battery_v=battery_v, log_time_ns=clock.ns(t_us),
                        vehicle_stamp=t_us / 1e6)
    mode, events = _modes_and_events(ulog, clock)
    info = {str(k): str(v) for k, v in ulog.msg_info_dict.items()}
    params = ulog.initial_parameters
    vehicle = {"profile": info.get("ver_hw", "PX4"), "autopilot": "PX4", "software": info.get("ver_sw", ""),
               "airframe": params.get("SYS_AUTOSTART", ""), "thrust_unit": "normalised"}
    topics = {d.name if d.multi_id == 0 else f"{d.name}/{d.multi_id}": len(d.data["timestamp"]) for d in ulog.data_list}
    size = path.stat().st_size
    corrupt = bool(ulog.file_corruption)
    recovery = Recovery(complete=not corrupt, file_bytes=size, readable_bytes=size, messages=sum(topics.values()),
                        last_log_time_ns=int(clock.ns(np.array([ulog.last_timestamp]))[0]),
                        reason="pyulog found corrupt data and skipped it" if corrupt else "")
    return FlightLog(path=str(path), state=state, setpoint=_setpoints(ulog, clock), command=_commands(ulog, clock),
                     link=empty(LinkSeries), mode=mode, events=events,
                     mission={"name": path.stem, "source": "PX4 ULog"}, vehicle=vehicle,
                     controller={"name": "PX4"}, software={"px4": info.get("ver_sw", ""), "ulog": info},
                     metadata={"ulog_info": info}, attachments={}, plan=None, setpoints_csv=None, topics=topics,
                     recovery=recovery, start_time_ns=int(clock.ns(np.array([clock.start_us]))[0]), name=path.stem)

