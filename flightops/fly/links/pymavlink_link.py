"""``mavlink:URL`` — a PX4 vehicle through pymavlink directly, for those who will not run MAVSDK.

Everything MAVSDK would do is done here, in the open: our own 1 Hz GCS heartbeat, COMMAND_LONG
with retries (0.5 s per try, the ``confirmation`` field counting up) until COMMAND_ACK, the
parameter and mission protocols, TIMESYNC for the round-trip time, and the offboard setpoint
stream (SET_ATTITUDE_TARGET, SET_POSITION_TARGET_LOCAL_NED) sent as the executor gives it.

One difference from MAVSDK matters for safety: this adapter does **not** repeat the last
setpoint on its own (except while priming OFFBOARD inside :meth:`PymavlinkLink.arm`). If the
outer loop stalls, the stream stops and PX4's own offboard-loss failsafe (COM_OF_LOSS_T,
COM_OBL_RC_ACT) takes over, on top of the executor's watchdog.

URLs are pymavlink's: ``udpin:0.0.0.0:14540`` (listen, as for PX4 SITL), ``udpout:HOST:PORT``,
``tcp:HOST:PORT``, ``/dev/ttyUSB0,57600`` (serial, with the baud rate after a comma).
"""

from __future__ import annotations

import collections
import logging
import math
import os
import queue
import threading
import time
from typing import Callable, Sequence

os.environ.setdefault("MAVLINK20", "1")  # pymavlink picks the wire protocol when first imported

from pymavlink import mavutil  # noqa: E402

from flightops.fly.link import (  # noqa: E402
    CAP_ATTITUDE,
    CAP_FULL_STATE,
    CAP_MISSION,
    AttitudeSetpoint,
    FullStateSetpoint,
    LinkError,
    LinkState,
    LinkStats,
    TrajectoryPiece,
)
from flightops.fly.links.px4_frames import (  # noqa: E402
    enu_to_ned,
    euler_to_quaternion,
    frd_to_flu,
    ned_to_enu,
    quaternion_enu_flu_to_ned_frd,
    quaternion_ned_frd_to_enu_flu,
    quaternion_to_euler,
    yaw_enu_to_ned,
)
from flightops.fly.links.px4_link_state import (LANDED_STATE_RATE_HZ, STATE_RATE_HZ, HealthLog,  # noqa: E402
                                                Px4StateBuilder, SetpointClock)
from flightops.fly.links.px4_failsafes import FAILSAFE_PARAMS, judge, known_integer  # noqa: E402
from flightops.fly.links.px4_mission import MissionItem  # noqa: E402
from flightops.fly.links.px4_sequences import (arm_and_start_mission, arm_then_enter_offboard,  # noqa: E402
                                               disarm_when_landed, must_hold_before_arming, no_trajectory_memory,
                                               seconds_left)
from flightops.fly.links.px4_thrust import ThrustMap, thrust_map_for  # noqa: E402

log = logging.getLogger(__name__)

M = mavutil.mavlink
PRIME_RATE = 20.0  # Hz of the priming stream
COMMAND_TRY = 0.5  # s per COMMAND_LONG try, as MAVSDK
FORCE_DISARM = 21196
PX4_MAIN = {"OFFBOARD": 6, "AUTO": 4}
PX4_AUTO_SUB = {"LOITER": 3, "MISSION": 4, "RTL": 5, "LAND": 6, "TAKEOFF": 2}
#: pymavlink's PX4 mode names -> the words MAVSDK uses (so both PX4 links report the same modes)
MODE_WORDS = {"LOITER": "HOLD", "RTL": "RETURN_TO_LAUNCH", "FOLLOWME": "FOLLOW_ME"}
RESULT_WORDS = {M.MAV_RESULT_TEMPORARILY_REJECTED: "temporarily rejected", M.MAV_RESULT_DENIED: "denied",
                M.MAV_RESULT_UNSUPPORTED: "unsupported", M.MAV_RESULT_FAILED: "failed"}


class PymavlinkLink:
    """A PX4 vehicle through pymavlink. See the module docstring.

    Parameters
    ----------
    url
        A pymavlink connection string (``udpin:0.0.0.0:14540``, ``udpout:HOST:PORT``, ...).
    profile
        The vehicle profile (its mass, for the thrust map) or a mass in kg.
    source_system, source_component
        Our MAVLink ids (a ground station: 255, MAV_COMP_ID_MISSIONPLANNER 190).
    """

    capabilities = frozenset({CAP_ATTITUDE, CAP_FULL_STATE, CAP_MISSION})
    #: LOCAL_POSITION_NED's time_boot_ms is the clock the vehicle moves in (the executor flies the mission on
    #: it): the autopilot's on a real vehicle, the lockstep simulation's in PX4 SITL
    moves_on_vehicle_clock = True
    #: the mode the vehicle reports while it lands itself (HEARTBEAT's custom mode, decoded): a land command
    #: it does not follow is told by it (:mod:`flightops.fly.own_landing`)
    own_landing_modes = frozenset({"AUTO.LAND"})

    def __init__(self, url: str, profile, source_system: int = 255, source_component: int = 190):
        self.url = url
        self.name = f"mavlink:{url}"
        self.profile = profile
        self.thrust_map: ThrustMap = thrust_map_for(profile)
        self.source = (source_system, source_component)
        self.target: tuple[int, int] | None = None
        self._conn = None
        self._loss_counts: collections.deque = collections.deque()  # (time, received, lost) for _recent_loss
        self._state = Px4StateBuilder()
        self._health = HealthLog()
        self._setpoints = SetpointClock()
        self._send_lock = threading.Lock()
        self._cv = threading.Condition()
        self._acks: dict[int, int] = {}
        self._estimator_origin: tuple[float, float, float] | None = None  # GPS_GLOBAL_ORIGIN, once heard
        self._params: dict[str, float] = {}
        self._param_types: dict[str, int] = {}  # name -> MAV_PARAM_TYPE, as the vehicle reported it
        self._mission_requests: queue.Queue = queue.Queue()
        self._status_texts: list[str] = []
        self._heartbeat_time: float | None = None
        self._base_mode = 0
        self._custom_mode = 0
        self._threads: list[threading.Thread] = []
        self._running = False
        self._boot = time.monotonic()
        self._rtt: float = math.nan
        self._mission_pending = False
        self.mission_reached: list[int] = []
        self.mission_current: int | None = None
        self.hover_from_vehicle: float | None = None
        self.rates_requested: dict[str, float] = {}  # message name -> Hz the vehicle accepted
        self.parameter_overrides: dict[str, float] = {}  # --px4-param, written in prepare()
        self.failsafe_report: str | None = None
        self.accept_failsafes = False  # --accept-px4-failsafes: report the refusal instead
        self._priming: threading.Event | None = None
        self._worker: queue.Queue = queue.Queue()

    # ------------------------------------------------------------------ connect

    def connect(self, timeout: float) -> None:
        deadline = time.monotonic() + timeout
        if self._conn is None:
            self._open()
        if not self._wait(lambda: self._heartbeat_fresh(), timeout):
            raise LinkError(f"{self.name}: no PX4 autopilot heartbeat within {timeout:.1f} s "
                            f"(is the vehicle or simulator sending to {self.url}?)")
        self._request_rates(deadline)
        if self.hover_from_vehicle is None:
            hover = self.read_param("MPC_THR_HOVER", min(2.0, seconds_left(deadline)))
            if hover is not None and 0.0 < hover < 1.0:
                self.hover_from_vehicle = hover
                self.thrust_map = self.thrust_map.with_hover(hover)
            factor = self.read_param("THR_MDL_FAC", min(1.0, seconds_left(deadline)))
            if factor is not None and 0.0 <= factor <= 1.0:
                self.thrust_map = self.thrust_map.with_model_factor(factor)
        fresh = self._wait(lambda: (self._state.latest() is not None
                                    and self._state.latest().age(time.monotonic()) < 0.5), seconds_left(deadline))
        if not fresh:
            raise LinkError(f"{self.name}: the autopilot answered but sent no fresh local position and "
                            f"attitude within {timeout:.1f} s")

    def _request_rates(self, deadline: float) -> None:
        """Ask for the state streams at the rates the loop needs (MAV_CMD_SET_MESSAGE_INTERVAL); a refusal
        is reported, not fatal: the preflight checks the rate that arrives."""
        for message_id, hz in ((M.MAVLINK_MSG_ID_LOCAL_POSITION_NED, STATE_RATE_HZ),
                               (M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION, STATE_RATE_HZ),
                               (M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, LANDED_STATE_RATE_HZ)):
            name = M.mavlink_map[message_id].msgname
            try:
                self.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, [message_id, 1e6 / hz], min(1.5, seconds_left(deadline)),
                             f"asking for {name} at {hz:g} Hz")
                self.rates_requested[name] = hz
            except LinkError as exc:
                self._health.report(str(exc))

    def _open(self) -> None:
        try:
            self._conn = mavutil.mavlink_connection(self.url, source_system=self.source[0],
                                                    source_component=self.source[1], autoreconnect=True)
        except Exception as exc:
            raise LinkError(f"{self.name}: pymavlink cannot open {self.url!r}: {exc}") from None
        self._running = True
        for target, name in ((self._receive_loop, "rx"), (self._housekeeping_loop, "heartbeat"),
                             (self._worker_loop, "commands")):
            thread = threading.Thread(target=target, name=f"pymavlink-link-{name}", daemon=True)
            thread.start()
            self._threads.append(thread)

    def _heartbeat_fresh(self) -> bool:
        return self._heartbeat_time is not None and time.monotonic() - self._heartbeat_time < 3.0

    def _wait(self, condition: Callable[[], bool], timeout: float) -> bool:
        end = time.monotonic() + timeout
        with self._cv:
            while not condition():
                left = end - time.monotonic()
                if left <= 0:
                    return False
                self._cv.wait(min(left, 0.05))
        return True

    # ------------------------------------------------------------------ threads

    def _receive_loop(self) -> None:
        while self._running:
            try:
                msg = self._conn.recv_match(blocking=True, timeout=0.1)
            except Exception as exc:  # a broken socket or a parser error: report, keep listening
                if self._running:
                    self._health.report(f"receive failed: {exc}")
                    time.sleep(0.05)
                continue
            if msg is None:
                continue
            try:
                self._handle(msg)
            except Exception as exc:
                self._health.report(f"could not handle {msg.get_type()}: {exc}")
                log.exception("%s: handling %s", self.name, msg.get_type())

    def _housekeeping_loop(self) -> None:
        next_heartbeat = next_sync = 0.0
        while self._running:
            now = time.monotonic()
            if now >= next_heartbeat:
                next_heartbeat = now + 1.0
                self._send_heartbeat()
            if now >= next_sync and self.target is not None:
                # every 0.25 s until the first answer (a lossy link can drop several round trips), then 1 s
                next_sync = now + (1.0 if math.isfinite(self._rtt) else 0.25)
                self._send(lambda mav: mav.timesync_send(0, time.monotonic_ns()))
            time.sleep(0.05)

    def _worker_loop(self) -> None:
        """Run slow, fire-and-forget commands (land, emergency stop) off the executor's thread."""
        while self._running:
            try:
                job, what = self._worker.get(timeout=0.1)
            except queue.Empty:
                continue
            try:
                job()
            except LinkError as exc:
                self._health.report(f"{what}: {exc}")

    def _send_heartbeat(self) -> None:
        self._send(lambda mav: mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, M.MAV_STATE_ACTIVE))

    def _send(self, write: Callable) -> None:
        if self._conn is None:
            return
        with self._send_lock:
            try:
                write(self._conn.mav)
            except OSError as exc:
                self._health.report(f"send failed: {exc}")

    def _handle(self, msg) -> None:
        kind = msg.get_type()
        if kind == "BAD_DATA":
            return
        source = (msg.get_srcSystem(), msg.get_srcComponent())
        if self.target is not None and source[0] != self.target[0]:
            return
        self._state.heard()
        if kind == "HEARTBEAT":
            if msg.type == M.MAV_TYPE_GCS or msg.autopilot == M.MAV_AUTOPILOT_INVALID:
                return
            if self.target is None:
                self.target = source
                self._send_heartbeat()  # at once: PX4 counts the data link from our first heartbeat
            self._base_mode, self._custom_mode = msg.base_mode, msg.custom_mode
            name = mavutil.interpret_px4_mode(msg.base_mode, msg.custom_mode)
            self._state.set_status(armed=bool(msg.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED),
                                   mode=MODE_WORDS.get(name, name))
            with self._cv:
                self._heartbeat_time = time.monotonic()
                self._cv.notify_all()
        elif kind == "LOCAL_POSITION_NED":
            self._state.set_position(ned_to_enu([msg.x, msg.y, msg.z]), ned_to_enu([msg.vx, msg.vy, msg.vz]),
                                     msg.time_boot_ms * 1e-3)
            with self._cv:
                self._cv.notify_all()
        elif kind == "ATTITUDE_QUATERNION":
            self._state.set_attitude(quaternion_ned_frd_to_enu_flu([msg.q1, msg.q2, msg.q3, msg.q4]),
                                     frd_to_flu([msg.rollspeed, msg.pitchspeed, msg.yawspeed]))
        elif kind == "BATTERY_STATUS":
            if msg.voltages[0] != 65535:
                cells = [v for v in msg.voltages if v != 65535]
                self._state.set_status(battery_voltage=sum(cells) / 1000.0)
        elif kind == "SYS_STATUS":  # the same battery as BATTERY_STATUS, at 5 Hz against 0.5 Hz on PX4
            if msg.voltage_battery not in (0, 65535):
                self._state.set_status(battery_voltage=msg.voltage_battery / 1000.0)
        elif kind == "EXTENDED_SYS_STATE":
            landed = {M.MAV_LANDED_STATE_ON_GROUND: True, M.MAV_LANDED_STATE_UNDEFINED: None}
            self._state.set_status(landed=landed.get(msg.landed_state, False))
        elif kind == "COMMAND_ACK":
            if msg.target_system in (0, self.source[0]):
                with self._cv:
                    self._acks[msg.command] = msg.result
                    self._cv.notify_all()
        elif kind == "PARAM_VALUE":
            name = msg.param_id if isinstance(msg.param_id, str) else msg.param_id.decode("ascii", "replace")
            value = msg.param_value
            if msg.param_type == M.MAV_PARAM_TYPE_INT32:  # PX4 sends integers bytewise
                import struct

                value = float(struct.unpack("<i", struct.pack("<f", value))[0])
            with self._cv:
                self._params[name.split("\x00")[0]] = float(value)
                self._param_types[name.split("\x00")[0]] = int(msg.param_type)
                self._cv.notify_all()
        elif kind in ("MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"):
            if getattr(msg, "target_system", self.source[0]) == self.source[0]:
                self._mission_requests.put(msg)
        elif kind == "MISSION_CURRENT":
            self.mission_current = msg.seq
        elif kind == "MISSION_ITEM_REACHED":
            self.mission_reached.append(msg.seq)
        elif kind == "GPS_GLOBAL_ORIGIN":
            with self._cv:
                self._estimator_origin = (msg.latitude * 1e-7, msg.longitude * 1e-7, msg.altitude * 1e-3)
                self._cv.notify_all()
        elif kind == "TIMESYNC":
            if msg.tc1 != 0:
                self._rtt = (time.monotonic_ns() - msg.ts1) * 1e-9
        elif kind == "STATUSTEXT":
            text = msg.text if isinstance(msg.text, str) else msg.text.decode("ascii", "replace")
            self._status_texts.append(text)
            del self._status_texts[:-10]
            log.info("%s: vehicle says: %s", self.name, text)

    # ------------------------------------------------------------------ commands and parameters

    def estimator_origin(self, timeout: float) -> tuple[float, float, float] | None:
        """Where the vehicle's local frame starts on Earth (GPS_GLOBAL_ORIGIN: latitude, longitude deg,
        altitude m AMSL), asked for with MAV_CMD_REQUEST_MESSAGE; None if the vehicle has none (no GNSS)."""
        if self._estimator_origin is None and self.target is not None:
            try:
                self.command(M.MAV_CMD_REQUEST_MESSAGE, [M.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN], min(timeout, 3.0),
                             "request GPS_GLOBAL_ORIGIN")
            except LinkError as exc:
                log.info("%s: %s", self.name, exc)
                return None
        self._wait(lambda: self._estimator_origin is not None, min(timeout, 3.0))
        return self._estimator_origin

    def command(self, number: int, params: Sequence[float], timeout: float, what: str) -> int:
        """COMMAND_LONG with retries until ACCEPTED; LinkError on refusal or silence."""
        if self.target is None:
            raise LinkError(f"{self.name}: {what}: not connected")
        values = list(params) + [math.nan] * (7 - len(params))
        deadline = time.monotonic() + timeout
        confirmation = 0
        texts_before = len(self._status_texts)
        while time.monotonic() < deadline:
            with self._cv:
                self._acks.pop(number, None)
            self._send(lambda mav: mav.command_long_send(self.target[0], self.target[1], number, confirmation,
                                                         *values))
            try_end = min(deadline, time.monotonic() + COMMAND_TRY)
            with self._cv:
                while number not in self._acks or self._acks[number] == M.MAV_RESULT_IN_PROGRESS:
                    left = try_end - time.monotonic()
                    if left <= 0:
                        break
                    self._cv.wait(left)
                result = self._acks.get(number)
            if result is not None and result != M.MAV_RESULT_IN_PROGRESS:
                if result != M.MAV_RESULT_ACCEPTED:
                    said = "; ".join(self._status_texts[texts_before:][-2:])
                    raise LinkError(f"{self.name}: {what}: the vehicle answered "
                                    f"{RESULT_WORDS.get(result, result)}" + (f" ({said})" if said else ""))
                return result
            confirmation = min(255, confirmation + 1)
        raise LinkError(f"{self.name}: {what}: no COMMAND_ACK within {timeout:.1f} s")

    def set_mode(self, main: int, sub: int, timeout: float) -> None:
        base = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (M.MAV_MODE_FLAG_SAFETY_ARMED if self._state.armed else 0)
        names = {6: "OFFBOARD", 4: {3: "AUTO.LOITER", 4: "AUTO.MISSION", 5: "AUTO.RTL", 6: "AUTO.LAND"}.get(sub, "AUTO")}
        self.command(M.MAV_CMD_DO_SET_MODE, [base, main, sub], timeout, f"switching to {names.get(main, main)}")

    def read_param(self, name: str, timeout: float) -> float | None:
        """A parameter's value (None if the vehicle does not answer in ``timeout`` s)."""
        if self.target is None:
            return None
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            self._send(lambda mav: mav.param_request_read_send(self.target[0], self.target[1], name.encode(), -1))
            if self._wait(lambda: name in self._params, min(0.5, seconds_left(deadline))):
                return self._params[name]
        return None

    def write_param(self, name: str, value: float, timeout: float, integer: bool = False) -> None:
        import struct

        kind = M.MAV_PARAM_TYPE_INT32 if integer else M.MAV_PARAM_TYPE_REAL32
        wire = struct.unpack("<f", struct.pack("<i", int(value)))[0] if integer else float(value)
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            with self._cv:
                self._params.pop(name, None)
            self._send(lambda mav: mav.param_set_send(self.target[0], self.target[1], name.encode(), wire, kind))
            if self._wait(lambda: name in self._params, min(0.5, seconds_left(deadline))):
                if abs(self._params[name] - value) > 1e-4 * max(1.0, abs(value)):
                    raise LinkError(f"{self.name}: the vehicle kept {name} = {self._params[name]:g}")
                return
        raise LinkError(f"{self.name}: setting {name}: no answer within {timeout:.1f} s")

    # ------------------------------------------------------------------ state

    def latest_state(self) -> LinkState | None:
        return self._state.latest()

    def last_heard(self) -> float | None:
        return self._state.last_heard

    # ------------------------------------------------------------------ setpoints

    def _boot_ms(self) -> int:
        return int((time.monotonic() - self._boot) * 1000) & 0xFFFFFFFF

    def send_attitude(self, setpoint: AttitudeSetpoint) -> None:
        self._setpoints.given()
        self._send_attitude(setpoint)

    def _send_attitude(self, setpoint: AttitudeSetpoint) -> None:
        if self.target is None:
            return
        q = quaternion_enu_flu_to_ned_frd(euler_to_quaternion(setpoint.roll, setpoint.pitch, setpoint.yaw))
        thrust = self.thrust_map.to_normalised(setpoint.thrust)
        mask = (M.ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE | M.ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE
                | M.ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE)
        self._send(lambda mav: mav.set_attitude_target_send(self._boot_ms(), self.target[0], self.target[1], mask,
                                                            [float(v) for v in q], 0.0, 0.0, 0.0, thrust))

    def send_full_state(self, setpoint: FullStateSetpoint) -> None:
        self._setpoints.given()
        if self.target is None:
            return
        x, y, z = (float(v) for v in enu_to_ned(setpoint.position))
        vx, vy, vz = (float(v) for v in enu_to_ned(setpoint.velocity))
        ax, ay, az = (float(v) for v in enu_to_ned(setpoint.acceleration))
        yaw = yaw_enu_to_ned(setpoint.yaw)
        mask = M.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE
        self._send(lambda mav: mav.set_position_target_local_ned_send(
            self._boot_ms(), self.target[0], self.target[1], M.MAV_FRAME_LOCAL_NED, mask,
            x, y, z, vx, vy, vz, ax, ay, az, yaw, 0.0))

    # ------------------------------------------------------------------ arming and modes

    def _prime(self, yaw: float) -> threading.Event:
        """Stream a neutral attitude setpoint at PRIME_RATE until the returned event is set."""
        stop = threading.Event()
        neutral = AttitudeSetpoint(0.0, 0.0, yaw, 0.0, 0.0)

        def run():
            while not stop.is_set() and self._running:
                if self._setpoints.age() > 1.0 / PRIME_RATE:  # the executor is not streaming yet
                    self._send_attitude(neutral)
                stop.wait(1.0 / PRIME_RATE)

        threading.Thread(target=run, name="pymavlink-link-prime", daemon=True).start()
        return stop

    def prepare(self, timeout: float, own_tracking: bool = False) -> None:
        """Write the ``--px4-param`` overrides and read PX4's failsafe parameters (:mod:`.px4_failsafes`):
        PreflightRefused where a lost ground station would not end in a landing. PX4 gates arming on its
        own estimator checks."""
        deadline = time.monotonic() + timeout
        for name, value in self.parameter_overrides.items():
            integer = known_integer(name)
            if integer is None:
                if self.read_param(name, min(3.0, seconds_left(deadline))) is None:
                    raise LinkError(f"{self.name}: --px4-param {name}: the vehicle has no such parameter (or did not "
                                    "answer)")
                integer = self._param_types.get(name) != M.MAV_PARAM_TYPE_REAL32
            self.write_param(name, value, min(3.0, seconds_left(deadline)), integer=integer)
        values = {name: self.read_param(name, min(2.0, seconds_left(deadline))) for name in FAILSAFE_PARAMS}
        self.failsafe_report = judge(values, self.accept_failsafes)

    def arm(self, timeout: float) -> None:
        """Arm and enter OFFBOARD (streaming first, as PX4 requires); after upload_mission, arm only."""
        deadline = time.monotonic() + timeout
        if self.target is None:
            raise LinkError(f"{self.name}: arm: not connected")
        if self._mission_pending:
            self._arm_command(timeout, "arming")
            return
        state = self._state.latest()
        if must_hold_before_arming(state):
            self.set_mode(PX4_MAIN["AUTO"], PX4_AUTO_SUB["LOITER"], seconds_left(deadline))
        yaw = quaternion_to_euler(state.quaternion)[2] if state is not None else 0.0
        primed_at = time.monotonic()
        stop = self._prime(yaw)
        try:
            arm_then_enter_offboard(self.name, deadline, primed_at, self._arm_command,
                                    lambda seconds, what: self.set_mode(PX4_MAIN["OFFBOARD"], 0, seconds),
                                    self._disarm_after_refused_offboard)
        finally:
            stop.set()

    def _arm_command(self, timeout: float, what: str) -> None:
        self.command(M.MAV_CMD_COMPONENT_ARM_DISARM, [1, 0], timeout, what)

    def _disarm_command(self, timeout: float, what: str) -> None:
        self.command(M.MAV_CMD_COMPONENT_ARM_DISARM, [0, 0], timeout, what)

    def _disarm_after_refused_offboard(self) -> None:
        try:
            self._disarm_command(1.0, "disarming after a refused OFFBOARD")
        except LinkError:
            pass

    def disarm(self, timeout: float) -> None:
        """Disarm on the ground. Waits (up to ``timeout`` s) for PX4's land detector, which
        refuses a disarm until it has seen the landing; a vehicle that disarms itself meanwhile
        (COM_DISARM_LAND) is fine. LinkError if it is still armed and refusing at the end."""
        disarm_when_landed(self._state, self._disarm_command, timeout)

    def takeoff(self, height: float, duration: float) -> None:
        self.write_param("MIS_TAKEOFF_ALT", float(height), 2.0)
        self.command(M.MAV_CMD_NAV_TAKEOFF, [math.nan] * 7, 3.0, f"take-off to {height:.2f} m")

    def land(self, duration: float) -> None:
        self._worker.put((lambda: self.command(M.MAV_CMD_NAV_LAND, [math.nan] * 7, 3.0, "landing (AUTO.LAND)"),
                          "landing"))

    def emergency_stop(self) -> None:
        if self.target is None:
            return
        for confirmation in range(3):  # no time to wait for an answer: say it three times
            self._send(lambda mav: mav.command_long_send(self.target[0], self.target[1],
                                                         M.MAV_CMD_COMPONENT_ARM_DISARM, confirmation,
                                                         0, FORCE_DISARM, 0, 0, 0, 0, 0))

    def upload_trajectory(self, pieces: Sequence[TrajectoryPiece], timeout: float) -> None:
        raise no_trajectory_memory(self.name)

    def start_trajectory(self) -> None:
        raise no_trajectory_memory(self.name)

    # ------------------------------------------------------------------ missions

    def upload_mission(self, items: Sequence[MissionItem], timeout: float) -> None:
        """Upload ``items`` with the MAVLink mission protocol; LinkError if PX4 refuses them."""
        if self.target is None:
            raise LinkError(f"{self.name}: mission upload: not connected")
        items = list(items)
        deadline = time.monotonic() + timeout
        while not self._mission_requests.empty():
            self._mission_requests.get_nowait()
        count_sent = time.monotonic()
        self._send(lambda mav: mav.mission_count_send(self.target[0], self.target[1], len(items), 0))
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                raise LinkError(f"{self.name}: mission upload: the vehicle stopped asking for items "
                                f"({timeout:.1f} s)")
            try:
                msg = self._mission_requests.get(timeout=min(left, 1.0))
            except queue.Empty:
                if time.monotonic() - count_sent > 1.0:  # MISSION_COUNT lost: say it again
                    count_sent = time.monotonic()
                    self._send(lambda mav: mav.mission_count_send(self.target[0], self.target[1], len(items), 0))
                continue
            if getattr(msg, "mission_type", 0) != 0:
                continue
            if msg.get_type() == "MISSION_ACK":
                if msg.type != M.MAV_MISSION_ACCEPTED:
                    raise LinkError(f"{self.name}: the vehicle refused the mission "
                                    f"({M.enums['MAV_MISSION_RESULT'][msg.type].name})")
                self._mission_pending = True
                return
            seq = msg.seq
            if not 0 <= seq < len(items):
                continue
            item = items[seq]
            self._send(lambda mav, s=seq, it=item: mav.mission_item_int_send(
                self.target[0], self.target[1], s, it.frame, it.command, 1 if s == 0 else 0, int(it.autocontinue),
                *(float(p) for p in it.params), it.x, it.y, float(it.altitude), 0))

    def start_mission(self, timeout: float) -> None:
        """Arm if needed and fly the uploaded mission in AUTO.MISSION."""
        deadline = time.monotonic() + timeout
        if not self._mission_pending:
            raise LinkError(f"{self.name}: no mission uploaded")
        self.mission_reached = []
        arm_and_start_mission(self._state.armed, deadline, self._arm_command,
                              lambda seconds, what: self.set_mode(PX4_MAIN["AUTO"], PX4_AUTO_SUB["MISSION"], seconds),
                              self._disarm_command, self._health)
        self._mission_pending = False

    # ------------------------------------------------------------------ stats, health, close

    def _recent_loss(self) -> float:
        """The share of MAVLink messages lost (their sequence numbers tell) over about the last second
        (since the connection opened, at the first look)."""
        if self._conn is None:
            return math.nan
        now = time.monotonic()
        counts = self._loss_counts
        if not counts:  # the first look: since the connection opened
            counts.append((-math.inf, 0, 0))
        counts.append((now, self._conn.mav_count, self._conn.mav_loss))
        while len(counts) > 2 and counts[1][0] <= now - 1.0:
            counts.popleft()
        _, received0, lost0 = counts[0]
        received, lost = self._conn.mav_count - received0, self._conn.mav_loss - lost0
        return lost / (received + lost) if received + lost > 0 else math.nan

    def stats(self) -> LinkStats:
        loss = self._recent_loss()
        return LinkStats(state_rate_hz=self._state.state_rate.rate(), command_rate_hz=self._setpoints.rate.rate(),
                         latency_s=self._rtt / 2, loss=loss,
                         extra={"setpoint_age_s": self._setpoints.age(), "round_trip_s": self._rtt,
                                "hover_thrust": self.thrust_map.hover_normalised,
                                "thr_mdl_fac": self.thrust_map.model_factor,
                                "hover_thrust_from_vehicle": self.hover_from_vehicle is not None,
                                "rates_requested": dict(self.rates_requested),
                                "mission_current": self.mission_current, "mission_reached": list(self.mission_reached)})

    def health(self) -> str | None:
        return self._health.pop()

    def close(self) -> None:
        if not self._running and self._conn is None:
            return
        self._running = False
        for thread in self._threads:
            thread.join(timeout=2.0)
        self._threads = []
        if self._conn is not None:
            try:
                self._conn.close()
            except OSError:
                pass
            self._conn = None


def open_mavlink_link(url: str, profile) -> PymavlinkLink:
    """The ``mavlink:URL`` link (``open_link``'s factory calls this with the part after ``mavlink:``)."""
    if not url:
        from flightops.errors import InputError

        raise InputError("--link", "", "mavlink:URL, e.g. mavlink:udpin:0.0.0.0:14540", url)
    return PymavlinkLink(url, profile)
