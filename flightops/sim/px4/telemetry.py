"""Telemetry streams at PX4's rates, SET_MESSAGE_INTERVAL, GET_MESSAGE_INTERVAL, REQUEST_MESSAGE.

Default rates are those of a PX4 SITL onboard link (MAVLink mode "onboard" on 14540; PX4's
``mavlink_main.cpp``, ``MAVLINK_MODE_ONBOARD``) as far as a ground station needs them: ATTITUDE
100 Hz, ATTITUDE_QUATERNION 50 Hz, LOCAL_POSITION_NED and ODOMETRY 30 Hz, global position 50 Hz,
extended state and SYS_STATUS 5 Hz, MISSION_CURRENT and SYSTEM_TIME 1 Hz, BATTERY_STATUS and
HOME_POSITION 0.5 Hz. A ground station that needs more asks (SET_MESSAGE_INTERVAL), as on PX4. Every message is built from the vehicle's estimate (the physics core's noisy measurement)
and converted to NED/FRD here.
"""

from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass
from typing import Callable

from flightops.sim.px4.frames import attitude_to_ned_frd, body_to_frd, euler_zyx, world_in_body, world_to_ned

# MAVLink message ids
ID_HEARTBEAT, ID_SYS_STATUS, ID_SYSTEM_TIME, ID_ATTITUDE, ID_ATTITUDE_QUATERNION = 0, 1, 2, 30, 31
ID_LOCAL_POSITION_NED, ID_GLOBAL_POSITION_INT, ID_MISSION_CURRENT = 32, 33, 42
ID_BATTERY_STATUS, ID_AUTOPILOT_VERSION, ID_ODOMETRY = 147, 148, 331
ID_HOME_POSITION, ID_EXTENDED_SYS_STATE = 242, 245
ID_GPS_GLOBAL_ORIGIN = 49
#: The streams that carry the estimate: a stall of the state stream (the fault plan's ``stalls``) stops these
ESTIMATE_STREAMS = frozenset({ID_ATTITUDE, ID_ATTITUDE_QUATERNION, ID_LOCAL_POSITION_NED, ID_ODOMETRY,
                              ID_GLOBAL_POSITION_INT})

# SYS_STATUS sensor bits PX4 reports for a healthy multicopter
SENSORS = (1 | 2 | 4 | 8 | 32 | 1024 | 2048 | 4096 | 8192 | 16384 | 32768 | 2097152 | 33554432)
PREARM_CHECK = 0x10000000
# AUTOPILOT_VERSION capabilities PX4 announces (MAV_PROTOCOL_CAPABILITY_*)
CAPABILITIES = (1 | 2 | 4 | 8 | 32 | 64 | 128 | 256 | 1024 | 2048 | 4096 | 8192 | 65536 | 131072)
PX4_VERSION = (1 << 24) | (15 << 16) | (0 << 8) | 255  # 1.15.0, official release


@dataclass
class Stream:
    message_id: int
    name: str
    default_hz: float
    build: Callable
    interval: float | None = None  # s; None = disabled
    next_due: float = 0.0


class Telemetry:
    """The vehicle's streams; the peer calls :meth:`tick` every physics tick."""

    def __init__(self, peer):
        self.peer = peer
        self._lock = threading.Lock()
        self.streams: dict[int, Stream] = {}
        for message_id, name, hz, build in (
            (ID_ATTITUDE, "ATTITUDE", 100.0, self.attitude),
            (ID_ATTITUDE_QUATERNION, "ATTITUDE_QUATERNION", 50.0, self.attitude_quaternion),
            (ID_LOCAL_POSITION_NED, "LOCAL_POSITION_NED", 30.0, self.local_position_ned),
            (ID_ODOMETRY, "ODOMETRY", 30.0, self.odometry),
            (ID_GLOBAL_POSITION_INT, "GLOBAL_POSITION_INT", 50.0, self.global_position_int),
            (ID_EXTENDED_SYS_STATE, "EXTENDED_SYS_STATE", 5.0, self.extended_sys_state),
            (ID_SYS_STATUS, "SYS_STATUS", 5.0, self.sys_status),
            (ID_BATTERY_STATUS, "BATTERY_STATUS", 0.5, self.battery_status),
            (ID_HOME_POSITION, "HOME_POSITION", 0.5, self.home_position),
            (ID_MISSION_CURRENT, "MISSION_CURRENT", 1.0, lambda: self.peer.mission.current_message()),
            (ID_SYSTEM_TIME, "SYSTEM_TIME", 1.0, self.system_time),
        ):
            self.streams[message_id] = Stream(message_id, name, hz, build, 1.0 / hz)
        self.on_request = {ID_AUTOPILOT_VERSION: self.autopilot_version, ID_GPS_GLOBAL_ORIGIN: self.gps_global_origin}

    # ------------------------------------------------------------------ scheduling

    def tick(self, now: float) -> None:
        due = []
        stalled = self.peer.state_stream_stalled(now)
        with self._lock:
            for stream in self.streams.values():
                if stream.interval is not None and now >= stream.next_due:
                    due.append(stream)
                    # keep the phase; after a stall, do not burst
                    stream.next_due = max(stream.next_due + stream.interval, now)
        for stream in due:
            if stalled and stream.message_id in ESTIMATE_STREAMS:
                continue  # a stalled estimator: its streams keep their phase and send nothing
            message = stream.build()
            if message is not None:
                self.peer.send(message)

    def set_interval(self, message_id: int, interval_us: float) -> int:
        """SET_MESSAGE_INTERVAL: -1 off, 0 default, > 0 that interval (µs). Returns MAV_RESULT."""
        with self._lock:
            stream = self.streams.get(message_id)
            if stream is None:
                return 2  # DENIED: PX4 has no such stream here
            if interval_us < 0:
                stream.interval = None
            elif interval_us == 0:
                stream.interval = 1.0 / stream.default_hz
            else:
                stream.interval = max(interval_us * 1e-6, 0.001)
            stream.next_due = 0.0
        return 0

    def interval_us(self, message_id: int) -> int:
        with self._lock:
            stream = self.streams.get(message_id)
            if stream is None:
                return 0
            return -1 if stream.interval is None else int(round(stream.interval * 1e6))

    def request(self, message_id: int) -> bool:
        """REQUEST_MESSAGE: send it once now; False if this vehicle does not know it."""
        build = self.on_request.get(message_id)
        if build is None and message_id in self.streams:
            build = self.streams[message_id].build
        if build is None:
            return False
        message = build()
        if message is not None:
            self.peer.send(message)
        return True

    # ------------------------------------------------------------------ messages

    def _ned(self):
        est = self.peer.estimate()
        q = attitude_to_ned_frd(est.quaternion)
        return est, q

    def attitude(self):
        est, q = self._ned()
        roll, pitch, yaw = euler_zyx(q)
        p, q_rate, r = body_to_frd(est.body_rates)
        return self.peer.mav.attitude_encode(self.peer.boot_ms(), roll, pitch, yaw, p, q_rate, r)

    def attitude_quaternion(self):
        est, q = self._ned()
        p, q_rate, r = body_to_frd(est.body_rates)
        return self.peer.mav.attitude_quaternion_encode(self.peer.boot_ms(), *q, p, q_rate, r, [0.0] * 4)

    def local_position_ned(self):
        est = self.peer.estimate()
        x, y, z = world_to_ned(est.position - self.peer.local_origin)
        vx, vy, vz = world_to_ned(est.velocity)
        return self.peer.mav.local_position_ned_encode(self.peer.boot_ms(), x, y, z, vx, vy, vz)

    def odometry(self):
        est, q = self._ned()
        x, y, z = world_to_ned(est.position - self.peer.local_origin)
        body_velocity = body_to_frd(world_in_body(est.quaternion, est.velocity))
        p, q_rate, r = body_to_frd(est.body_rates)
        covariance = [math.nan] + [0.0] * 20
        return self.peer.mav.odometry_encode(self.peer.boot_us(), 1, 12, x, y, z, list(q), *body_velocity,
                                             p, q_rate, r, covariance, covariance, 0, 0, 100)

    def global_position_int(self):
        est = self.peer.estimate()
        lat, lon, alt = self.peer.geo.to_global(est.position)
        home = self.peer.commander.home
        relative = est.position[2] - (home[2] if home is not None else 0.0)
        vx, vy, vz = world_to_ned(est.velocity)
        yaw = euler_zyx(attitude_to_ned_frd(est.quaternion))[2]
        heading = int(round(math.degrees(yaw) * 100)) % 36000
        return self.peer.mav.global_position_int_encode(
            self.peer.boot_ms(), int(round(lat * 1e7)), int(round(lon * 1e7)), int(round(alt * 1000)),
            int(round(relative * 1000)), _cm(vx), _cm(vy), _cm(vz), heading)

    def extended_sys_state(self):
        return self.peer.mav.extended_sys_state_encode(0, self.peer.commander.landed_state)

    def sys_status(self):
        volts = self.peer.battery_voltage()
        health = SENSORS | (PREARM_CHECK if self.peer.commander.preflight_ok else 0)
        remaining = int(round(100 * self.peer.battery_remaining()))
        return self.peer.mav.sys_status_encode(SENSORS | PREARM_CHECK, SENSORS | PREARM_CHECK, health, 100,
                                               int(round(volts * 1000)), -1, remaining, 0, 0, 0, 0, 0, 0)

    def battery_status(self):
        volts = self.peer.battery_voltage()
        millivolts = min(65534, int(round(volts * 1000)))
        cells = [millivolts] + [65535] * 9
        remaining = int(round(100 * self.peer.battery_remaining()))
        return self.peer.mav.battery_status_encode(0, 1, 3, 32767, cells, -1, -1, -1, remaining)

    def home_position(self):
        home = self.peer.commander.home
        if home is None:
            return None
        lat, lon, alt = self.peer.geo.to_global(home)
        x, y, z = world_to_ned(home - self.peer.local_origin)
        return self.peer.mav.home_position_encode(int(round(lat * 1e7)), int(round(lon * 1e7)),
                                                  int(round(alt * 1000)), x, y, z, [1.0, 0.0, 0.0, 0.0],
                                                  0.0, 0.0, 0.0, self.peer.boot_us())

    def gps_global_origin(self):
        """Where the estimator's local frame starts on Earth (PX4 sends it on request)."""
        lat, lon, alt = self.peer.geo.to_global(self.peer.local_origin)
        return self.peer.mav.gps_global_origin_encode(int(round(lat * 1e7)), int(round(lon * 1e7)),
                                                      int(round(alt * 1000)), self.peer.boot_us())

    def system_time(self):
        return self.peer.mav.system_time_encode(int(time.time() * 1e6), self.peer.boot_ms())

    def autopilot_version(self):
        uid = 0x5157_4F50_5834  # "PX4 SIM"
        return self.peer.mav.autopilot_version_encode(CAPABILITIES, PX4_VERSION, PX4_VERSION, 0, 0,
                                                      [0] * 8, [0] * 8, [0] * 8, 0, 0, uid)


def _cm(v: float) -> int:
    return int(max(-32768, min(32767, round(v * 100))))
