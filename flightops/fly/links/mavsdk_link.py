"""``px4:URL`` — a PX4 vehicle through MAVSDK 4.x (the in-process ctypes binding).

MAVSDK-Python 4 loads MAVSDK C++ into the process (no mavsdk_server, no gRPC) and offers an
asyncio API (``mavsdk.asyncio``). This adapter runs that API on a private event loop in its own
thread, so the executor's fixed-rate loop never waits for it: ``send_*`` hand the newest
setpoint to the loop and return; a setpoint still waiting when a newer one comes is replaced,
never queued.

What it does on PX4's behalf
----------------------------
- connect: ``add_any_connection(URL)`` then ``first_autopilot(timeout)``; subscriptions to
  local position/velocity (LOCAL_POSITION_NED), attitude quaternion, body rates, battery, armed,
  flight mode and landed state feed the latest :class:`~flightops.fly.link.LinkState`;
  MPC_THR_HOVER is read for the thrust map.
- arm: the way PX4 requires for OFFBOARD: a neutral setpoint (level, zero thrust) streams
  first, the vehicle arms, and after ``OFFBOARD_PRIME`` s of stream (:mod:`.px4_sequences`) ``offboard.start()``
  switches to OFFBOARD. A refusal of either is a :class:`~flightops.fly.link.LinkError`
  (and a vehicle armed for a refused OFFBOARD is disarmed again).
- MAVSDK re-sends the last offboard setpoint at 20 Hz by itself, so a stalled outer loop is
  invisible to PX4's offboard-loss failsafe. The executor's own watchdog handles that;
  ``stats().extra["setpoint_age_s"]`` is the age of the last setpoint this adapter was given.
- Frames: everything crossing :class:`~flightops.fly.link.VehicleLink` is ENU/FLU; the
  conversions are :mod:`flightops.fly.links.px4_frames`. Thrust: :mod:`.px4_thrust`.
- Missions: :meth:`MavsdkLink.upload_mission` / :meth:`MavsdkLink.start_mission` (MAVSDK's
  MissionRaw plugin: the MAVLink mission protocol, then AUTO.MISSION).
"""

from __future__ import annotations

import asyncio
import logging
import math
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from typing import Sequence

from flightops.fly.link import (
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
from flightops.fly.links.px4_frames import (
    enu_to_ned,
    euler_enu_flu_to_ned_frd,
    frd_to_flu,
    ned_to_enu,
    quaternion_ned_frd_to_enu_flu,
    quaternion_to_euler,
    yaw_enu_to_ned,
)
from flightops.fly.links.px4_failsafes import FAILSAFE_PARAMS, judge, known_integer
from flightops.fly.links.px4_link_state import (LANDED_STATE_RATE_HZ, STATE_RATE_HZ, HealthLog, Px4StateBuilder,
                                                SetpointClock)
from flightops.fly.links.px4_mission import MissionItem
from flightops.fly.links.px4_sequences import (arm_and_start_mission, arm_then_enter_offboard, disarm_when_landed,
                                               must_hold_before_arming, no_trajectory_memory, seconds_left)
from flightops.fly.links.px4_thrust import ThrustMap, thrust_map_for

log = logging.getLogger(__name__)

MAVSDK_RESEND_HZ = 20.0  # MAVSDK repeats the last offboard setpoint at this rate on its own
#: s without a new setpoint in OFFBOARD after which the adapter takes the executor for dead and lands
#: the vehicle. MAVSDK's own re-sending hides a dead ground loop from PX4's COM_OF_LOSS_T; a loop that
#: stalls and resumes is the executor's business (it holds, then lands), so this bound is longer.
DEAD_LOOP_S = 2.0
_LOG_ROUTED = False
#: MAVSDK's life cycle is not thread-safe: two links in one process (a fleet) creating their MAVSDK at once
#: crashed the process in ``mavsdk_create`` (segmentation fault, 3 of 4 tries with MAVSDK 4.1.0), so its
#: creation, its connection and its destruction take this lock, one link at a time
_LIFECYCLE = threading.Lock()


def route_mavsdk_logs() -> None:
    """Send MAVSDK's C++ log lines to Python's ``logging`` ("mavsdk") instead of stderr.

    MAVSDK's log callback is process-wide, so this is done once per process.
    """
    global _LOG_ROUTED
    with _LIFECYCLE:
        if _LOG_ROUTED:
            return
        _route_logs()
        _LOG_ROUTED = True


def _route_logs() -> None:
    from mavsdk import LogLevel, log_subscribe

    target = logging.getLogger("mavsdk")
    levels = {LogLevel.DEBUG: logging.DEBUG, LogLevel.INFO: logging.INFO, LogLevel.WARN: logging.WARNING,
              LogLevel.ERROR: logging.ERROR}

    def forward(level, message, file, line):
        target.log(levels.get(level, logging.INFO), "%s", message)
        return True

    log_subscribe(forward)


class _CallPool(ThreadPoolExecutor):
    """The private loop's executor: MAVSDK-Python runs each blocking C++ call in it; this one counts
    the calls still running, so that :meth:`MavsdkLink.close` can let them end before it destroys
    MAVSDK (a call whose MAVSDK is destroyed under it never returns, and the interpreter waits for
    its thread at exit: ``flightops fly`` hung after a refused OFFBOARD)."""

    def __init__(self):
        super().__init__(max_workers=4, thread_name_prefix="mavsdk-call")
        self._running = 0
        self._idle = threading.Condition()

    def submit(self, fn, /, *args, **kwargs):
        with self._idle:
            self._running += 1

        def call():
            try:
                return fn(*args, **kwargs)
            finally:
                with self._idle:
                    self._running -= 1
                    self._idle.notify_all()

        return super().submit(call)

    def wait_idle(self, timeout: float) -> bool:
        with self._idle:
            return self._idle.wait_for(lambda: self._running == 0, timeout)


class MavsdkLink:
    """A PX4 vehicle through MAVSDK 4.x. See the module docstring.

    Parameters
    ----------
    url
        A MAVSDK connection URL: ``udpin://0.0.0.0:14540`` (listen, as for PX4 SITL),
        ``udpout://HOST:PORT``, ``tcpout://...``, ``serial:///dev/ttyUSB0:57600``.
    profile
        The vehicle profile (for its mass: the thrust map), or a mass in kg.
    """

    capabilities = frozenset({CAP_ATTITUDE, CAP_FULL_STATE, CAP_MISSION})
    #: the states are dated by ATTITUDE_QUATERNION's time_boot_ms (MAVSDK's position stream carries no
    #: time; :meth:`Px4StateBuilder.set_position`), and the executor flies the mission on that clock
    moves_on_vehicle_clock = True
    #: the mode the vehicle reports while it lands itself (MAVSDK's FlightMode name): a land command
    #: it does not follow is told by it (:mod:`flightops.fly.own_landing`)
    own_landing_modes = frozenset({"LAND"})

    def __init__(self, url: str, profile, route_logs: bool = True):
        self.url = url
        self.name = f"px4:{url}"
        self.profile = profile
        self.thrust_map: ThrustMap = thrust_map_for(profile)
        self._route_logs = route_logs
        self._state = Px4StateBuilder()
        self._health = HealthLog()
        self._setpoints = SetpointClock()
        self._loop: asyncio.AbstractEventLoop | None = None
        self._thread: threading.Thread | None = None
        self._mavsdk = None
        self._system = None
        self._telemetry = None
        self._tasks: list[asyncio.Task] = []
        self._pending: tuple | None = None
        self._sender_busy = False
        self._mission_pending = False
        self._closed = False
        self._lock = threading.Lock()
        self.hover_from_vehicle: float | None = None
        self.rates_requested: dict[str, float] = {}  # stream -> Hz the vehicle accepted
        self.parameter_overrides: dict[str, float] = {}  # --px4-param, written in prepare()
        self.failsafe_report: str | None = None
        self.accept_failsafes = False  # --accept-px4-failsafes: report the refusal instead
        self.mission_progress: tuple[int, int] | None = None
        self.sent = 0

    # ------------------------------------------------------------------ the private loop

    def _ensure_loop(self) -> None:
        if self._loop is not None:
            return
        if self._route_logs:
            route_mavsdk_logs()
        self._loop = asyncio.new_event_loop()
        self._calls = _CallPool()
        self._loop.set_default_executor(self._calls)
        self._thread = threading.Thread(target=self._loop.run_forever, name="mavsdk-link", daemon=True)
        self._thread.start()

    def _run(self, coroutine, timeout: float, what: str):
        """Run ``coroutine`` on the private loop; LinkError if it fails or takes > ``timeout`` s."""
        if self._loop is None or self._closed:
            coroutine.close()
            raise LinkError(f"{self.name}: {what}: the link is not open")
        future = asyncio.run_coroutine_threadsafe(coroutine, self._loop)
        try:
            return future.result(timeout=max(0.01, timeout))
        except TimeoutError:
            future.cancel()
            raise LinkError(f"{self.name}: {what}: no answer within {timeout:.1f} s") from None
        except LinkError:
            raise
        except Exception as exc:  # MAVSDK's errors carry the PX4 result; say it in words
            raise LinkError(f"{self.name}: {what}: {_describe(exc)}") from exc

    def _submit(self, coroutine, what: str) -> None:
        """Run ``coroutine`` without waiting; a failure goes to :meth:`health`."""
        if self._loop is None or self._closed:
            coroutine.close()
            return

        async def guarded():
            try:
                await coroutine
            except Exception as exc:
                self._health.report(f"{what} failed: {_describe(exc)}")
                log.warning("%s: %s failed: %s", self.name, what, _describe(exc))

        asyncio.run_coroutine_threadsafe(guarded(), self._loop)

    # ------------------------------------------------------------------ connect

    def connect(self, timeout: float) -> None:
        deadline = time.monotonic() + timeout
        self._ensure_loop()
        if self._system is None:
            self._run(self._open(timeout), timeout + 1.0, "connect")
        while time.monotonic() < deadline:
            state = self._state.latest()
            if state is not None and state.age(time.monotonic()) < 0.5:
                return
            time.sleep(0.02)
        if self._state.latest() is None:
            raise LinkError(f"{self.name}: the autopilot answered but sent no local position and attitude "
                            f"within {timeout:.1f} s (is its estimator running?)")
        raise LinkError(f"{self.name}: no fresh state from the autopilot within {timeout:.1f} s")

    async def _open(self, timeout: float) -> None:
        from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
        from mavsdk.asyncio.plugins.action import ActionAsync
        from mavsdk.asyncio.plugins.mission_raw import MissionRawAsync
        from mavsdk.asyncio.plugins.offboard import OffboardAsync
        from mavsdk.asyncio.plugins.param import ParamAsync
        from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

        start = time.monotonic()
        if self._mavsdk is None:
            with _LIFECYCLE:  # held across the await: no other coroutine of this link's loop needs it meanwhile
                self._mavsdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
                try:
                    await self._mavsdk.add_any_connection(self.url)
                except Exception as exc:
                    raise LinkError(f"{self.name}: MAVSDK cannot open {self.url!r}: {exc}") from None
        system = await self._mavsdk.first_autopilot(timeout_s=max(0.1, timeout))
        if system is None:
            raise LinkError(f"{self.name}: no PX4 autopilot answered within {timeout:.1f} s "
                            f"(is the vehicle or simulator sending to {self.url}?)")
        self._system = system
        self._telemetry = TelemetryAsync(system)
        self._action = ActionAsync(system)
        self._offboard = OffboardAsync(system)
        self._param = ParamAsync(system)
        self._mission = MissionRawAsync(system)
        loop = asyncio.get_running_loop()
        for stream in (self._watch_position, self._watch_attitude, self._watch_rates, self._watch_battery,
                       self._watch_armed, self._watch_mode, self._watch_landed, self._watch_mission,
                       self._watch_dead_loop):
            self._tasks.append(loop.create_task(self._guard(stream)))
        left = max(0.2, timeout - (time.monotonic() - start))
        try:
            hover = await asyncio.wait_for(self._param.get_param_float("MPC_THR_HOVER"), timeout=min(2.0, left))
            if 0.0 < hover < 1.0:
                self.hover_from_vehicle = float(hover)
                self.thrust_map = self.thrust_map.with_hover(float(hover))
        except Exception as exc:  # not fatal: PX4's default hover thrust stands
            log.info("%s: MPC_THR_HOVER not read (%s); using %.2f", self.name, _describe(exc),
                     self.thrust_map.hover_normalised)
        try:
            left = max(0.2, timeout - (time.monotonic() - start))
            factor = await asyncio.wait_for(self._param.get_param_float("THR_MDL_FAC"), timeout=min(1.0, left))
            if 0.0 <= factor <= 1.0:
                self.thrust_map = self.thrust_map.with_model_factor(float(factor))
        except Exception as exc:  # not fatal: PX4's default 0 stands
            log.info("%s: THR_MDL_FAC not read (%s); taking 0", self.name, _describe(exc))
        await self._request_rates(max(0.2, timeout - (time.monotonic() - start)))

    async def _request_rates(self, left: float) -> None:
        """Ask for the state streams at the rates the loop needs (MAVSDK sends SET_MESSAGE_INTERVAL); a
        refusal is reported, not fatal: the preflight checks the rate that arrives."""
        telemetry = self._telemetry
        for name, setter, hz in (("position_velocity_ned", telemetry.set_rate_position_velocity_ned, STATE_RATE_HZ),
                                 ("attitude_quaternion", telemetry.set_rate_attitude_quaternion, STATE_RATE_HZ),
                                 ("landed_state", telemetry.set_rate_landed_state, LANDED_STATE_RATE_HZ)):
            try:
                await asyncio.wait_for(setter(hz), timeout=min(1.5, left))
                self.rates_requested[name] = hz
            except Exception as exc:
                self._health.report(f"asking for {name} at {hz:g} Hz: {_describe(exc)}")

    async def _guard(self, stream) -> None:
        try:
            await stream()
        except asyncio.CancelledError:
            raise
        except Exception as exc:
            self._health.report(f"telemetry stream {stream.__name__[7:]} stopped: {_describe(exc)}")
            log.exception("%s: telemetry stream failed", self.name)

    async def _watch_position(self):
        async for pv in self._telemetry.subscribe_position_velocity_ned():
            p, v = pv.position, pv.velocity
            self._state.set_position(ned_to_enu([p.north_m, p.east_m, p.down_m]),
                                     ned_to_enu([v.north_m_s, v.east_m_s, v.down_m_s]))

    async def _watch_attitude(self):
        async for q in self._telemetry.subscribe_attitude_quaternion():
            stamp = q.timestamp_us * 1e-6 if q.timestamp_us else math.nan  # ATTITUDE_QUATERNION's time_boot_ms
            self._state.set_attitude(quaternion_ned_frd_to_enu_flu([q.w, q.x, q.y, q.z]), vehicle_time=stamp)

    async def _watch_rates(self):
        async for w in self._telemetry.subscribe_attitude_angular_velocity_body():
            self._state.set_body_rates(frd_to_flu([w.roll_rad_s, w.pitch_rad_s, w.yaw_rad_s]))

    async def _watch_battery(self):
        async for battery in self._telemetry.subscribe_battery():
            self._state.set_status(battery_voltage=float(battery.voltage_v))

    async def _watch_armed(self):
        async for armed in self._telemetry.subscribe_armed():
            self._state.set_status(armed=bool(armed))

    async def _watch_mode(self):
        async for mode in self._telemetry.subscribe_flight_mode():
            self._state.set_status(mode=mode.name)

    async def _watch_landed(self):
        from mavsdk.asyncio.plugins.telemetry import LandedState

        async for landed in self._telemetry.subscribe_landed_state():
            value = {LandedState.ON_GROUND: True, LandedState.UNKNOWN: None}.get(landed, False)
            self._state.set_status(landed=value)

    async def _watch_dead_loop(self):
        """Land when the executor stopped feeding setpoints while PX4 flies them in OFFBOARD.

        This runs on the adapter's own event-loop thread, so it works when the executor's thread
        is hung: MAVSDK would otherwise re-send the last setpoint at 20 Hz for ever.
        """
        landed_for_it = False
        while True:
            await asyncio.sleep(0.1)
            state = self._state.latest()
            offboard = state is not None and state.mode == "OFFBOARD" and self._state.armed
            if not offboard:
                landed_for_it = False
                continue
            if self._setpoints.age() > DEAD_LOOP_S and not landed_for_it:
                landed_for_it = True
                self._health.report(f"no setpoint from the executor for {self._setpoints.age():.1f} s in OFFBOARD "
                                    "(MAVSDK would re-send the last one for ever): landing the vehicle")
                try:
                    await self._action.land()
                except Exception as exc:
                    self._health.report(f"the dead-loop landing was refused: {_describe(exc)}")

    async def _watch_mission(self):
        async for progress in self._mission.subscribe_mission_progress():
            self.mission_progress = (int(progress.current), int(progress.total))

    # ------------------------------------------------------------------ state

    def latest_state(self) -> LinkState | None:
        return self._state.latest()

    def last_heard(self) -> float | None:
        return self._state.last_heard

    # ------------------------------------------------------------------ setpoints

    def send_attitude(self, setpoint: AttitudeSetpoint) -> None:
        from mavsdk.asyncio.plugins.offboard import Attitude

        roll, pitch, yaw = euler_enu_flu_to_ned_frd(setpoint.roll, setpoint.pitch, setpoint.yaw)
        attitude = Attitude(math.degrees(roll), math.degrees(pitch), math.degrees(yaw),
                            self.thrust_map.to_normalised(setpoint.thrust))
        self._offer(("attitude", attitude))

    def send_full_state(self, setpoint: FullStateSetpoint) -> None:
        from mavsdk.asyncio.plugins.offboard import AccelerationNed, PositionNedYaw, VelocityNedYaw

        yaw_deg = math.degrees(yaw_enu_to_ned(setpoint.yaw))
        n, e, d = enu_to_ned(setpoint.position)
        vn, ve, vd = enu_to_ned(setpoint.velocity)
        an, ae, ad = enu_to_ned(setpoint.acceleration)
        self._offer(("full_state", PositionNedYaw(n, e, d, yaw_deg), VelocityNedYaw(vn, ve, vd, yaw_deg),
                     AccelerationNed(an, ae, ad)))

    def _offer(self, setpoint: tuple) -> None:
        """Hand the newest setpoint to the loop (never blocks; an unsent older one is dropped)."""
        self._setpoints.given()
        if self._loop is None or self._closed or self._system is None:
            return
        with self._lock:
            self._pending = setpoint
            if self._sender_busy:
                return
            self._sender_busy = True
        self._loop.call_soon_threadsafe(lambda: self._loop.create_task(self._send_pending()))

    async def _send_pending(self) -> None:
        try:
            while True:
                with self._lock:
                    setpoint, self._pending = self._pending, None
                    if setpoint is None:
                        self._sender_busy = False
                        return
                if setpoint[0] == "attitude":
                    await self._offboard.set_attitude(setpoint[1])
                else:
                    await self._offboard.set_position_velocity_acceleration_ned(*setpoint[1:])
                self.sent += 1
        except Exception as exc:
            with self._lock:
                self._sender_busy = False
            self._health.report(f"setpoint not sent: {_describe(exc)}")

    # ------------------------------------------------------------------ arming and modes

    def prepare(self, timeout: float, own_tracking: bool = False) -> None:
        """Write the ``--px4-param`` overrides and read PX4's failsafe parameters (:mod:`.px4_failsafes`):
        PreflightRefused where a lost ground station would not end in a landing. PX4 gates arming on its
        own estimator checks."""
        values = self._run(self._failsafe_params(timeout), timeout + 1.0, "reading PX4's failsafe parameters")
        self.failsafe_report = judge(values, self.accept_failsafes)

    async def _failsafe_params(self, timeout: float) -> dict:
        for name, value in self.parameter_overrides.items():
            integer = known_integer(name)
            if integer is None:
                integer = await self._param_is_integer(name, min(3.0, timeout))
            if integer:
                await asyncio.wait_for(self._param.set_param_int(name, int(value)), timeout=min(3.0, timeout))
            else:
                await asyncio.wait_for(self._param.set_param_float(name, float(value)), timeout=min(3.0, timeout))
        values: dict = {}
        for name, (integer, _) in FAILSAFE_PARAMS.items():
            getter = self._param.get_param_int if integer else self._param.get_param_float
            try:
                values[name] = float(await asyncio.wait_for(getter(name), timeout=min(2.0, timeout)))
            except Exception as exc:  # reported as unknown; COM_OBL_RC_ACT unknown refuses the flight
                log.info("%s: %s not read (%s)", self.name, name, _describe(exc))
                values[name] = None
        return values

    async def _param_is_integer(self, name: str, timeout: float) -> bool:
        """The vehicle's type of parameter ``name`` (MAVSDK's getters fail on the wrong type); LinkError if it
        has none."""
        try:
            await asyncio.wait_for(self._param.get_param_float(name), timeout=timeout)
            return False
        except Exception as exc:
            float_error = _describe(exc)
        try:
            await asyncio.wait_for(self._param.get_param_int(name), timeout=timeout)
            return True
        except Exception as exc:
            raise LinkError(f"{self.name}: --px4-param {name}: the vehicle has no such parameter ({float_error}; "
                            f"{_describe(exc)})") from None

    def arm(self, timeout: float) -> None:
        """Arm and enter OFFBOARD (streaming first, as PX4 requires); after upload_mission, arm only."""
        deadline = time.monotonic() + timeout
        self._require_open("arm")
        if self._mission_pending:
            self._arm_command(timeout, "arming")
            return
        state = self._state.latest()
        if must_hold_before_arming(state):
            self._run(self._action.hold(), seconds_left(deadline), "switching to Hold before arming")
        primed_at = time.monotonic()
        if self._setpoints.last_given is None or self._setpoints.age() > 0.5:
            yaw = quaternion_to_euler(state.quaternion)[2] if state is not None else 0.0
            self.send_attitude(AttitudeSetpoint(0.0, 0.0, yaw, 0.0, 0.0))
        else:
            primed_at = min(primed_at, self._setpoints.last_given)
        arm_then_enter_offboard(self.name, deadline, primed_at, self._arm_command,
                                lambda seconds, what: self._run(self._offboard.start(), seconds, what),
                                lambda: self._submit(self._action.disarm(), "disarming after a refused OFFBOARD"))

    def _arm_command(self, timeout: float, what: str) -> None:
        self._run(self._action.arm(), timeout, what)

    def _disarm_command(self, timeout: float, what: str) -> None:
        self._run(self._action.disarm(), timeout, what)

    def disarm(self, timeout: float) -> None:
        """Disarm on the ground. Waits (up to ``timeout`` s) for PX4's land detector, which
        refuses a disarm until it has seen the landing; a vehicle that disarms itself meanwhile
        (COM_DISARM_LAND) is fine. LinkError if it is still armed and refusing at the end."""
        self._require_open("disarm")
        disarm_when_landed(self._state, self._disarm_command, timeout)

    def takeoff(self, height: float, duration: float) -> None:
        self._require_open("take-off")

        async def go():
            await self._action.set_takeoff_altitude(float(height))
            await self._action.takeoff()

        self._run(go(), 5.0, f"take-off to {height:.2f} m")

    def land(self, duration: float) -> None:
        self._require_open("land")
        self._submit(self._action.land(), "landing (AUTO.LAND)")

    def emergency_stop(self) -> None:
        if self._system is None or self._closed:
            return
        try:
            self._run(self._action.kill(), 1.0, "emergency stop")
        except LinkError as exc:
            self._health.report(str(exc))

    def upload_trajectory(self, pieces: Sequence[TrajectoryPiece], timeout: float) -> None:
        raise no_trajectory_memory(self.name)

    def start_trajectory(self) -> None:
        raise no_trajectory_memory(self.name)

    # ------------------------------------------------------------------ missions

    def upload_mission(self, items: Sequence[MissionItem], timeout: float) -> None:
        """Upload ``items`` with the MAVLink mission protocol; LinkError if PX4 refuses them."""
        from mavsdk.asyncio.plugins.mission_raw import MissionItem as RawItem

        self._require_open("mission upload")
        raw = [RawItem(seq, item.frame, item.command, 1 if seq == 0 else 0, int(item.autocontinue),
                       *(float(p) for p in item.params), item.x, item.y, float(item.altitude), 0)
               for seq, item in enumerate(items)]
        self._run(self._mission.upload_mission(raw), timeout, f"uploading {len(raw)} mission items")
        self._mission_pending = True

    def start_mission(self, timeout: float) -> None:
        """Arm if needed and fly the uploaded mission in AUTO.MISSION."""
        deadline = time.monotonic() + timeout
        self._require_open("mission start")
        if not self._mission_pending:
            raise LinkError(f"{self.name}: no mission uploaded")
        arm_and_start_mission(self._state.armed, deadline, self._arm_command,
                              lambda seconds, what: self._run(self._mission.start_mission(), seconds, what),
                              self._disarm_command, self._health)
        self._mission_pending = False

    # ------------------------------------------------------------------ stats, health, close

    def estimator_origin(self, timeout: float) -> tuple[float, float, float] | None:
        """Where the vehicle's local frame starts on Earth (MAVSDK's GPS global origin, from PX4's
        GPS_GLOBAL_ORIGIN: latitude, longitude deg, altitude m AMSL); None if it has none (no GNSS)."""
        if self._telemetry is None:
            return None
        try:
            origin = self._run(self._telemetry.get_gps_global_origin(), min(timeout, 5.0), "read the GPS global origin")
        except LinkError as exc:
            log.info("%s: %s", self.name, exc)
            return None
        values = (float(origin.latitude_deg), float(origin.longitude_deg), float(origin.altitude_m))
        return values if all(math.isfinite(v) for v in values) else None

    def stats(self) -> LinkStats:
        return LinkStats(
            state_rate_hz=self._state.state_rate.rate(), command_rate_hz=self._setpoints.rate.rate(),
            extra={"setpoint_age_s": self._setpoints.age(), "mavsdk_resend_hz": MAVSDK_RESEND_HZ,
                   "hover_thrust": self.thrust_map.hover_normalised, "thr_mdl_fac": self.thrust_map.model_factor,
                   "hover_thrust_from_vehicle": self.hover_from_vehicle is not None,
                   "setpoints_sent": self.sent, "mission_progress": self.mission_progress,
                   "rates_requested": dict(self.rates_requested)})

    def health(self) -> str | None:
        return self._health.pop()

    def close(self) -> None:
        if self._closed or self._loop is None:
            self._closed = True
            return

        async def stop_streams():
            for task in self._tasks:
                task.cancel()
            await asyncio.gather(*self._tasks, return_exceptions=True)

        async def destroy():
            if self._mavsdk is not None:
                with _LIFECYCLE:
                    self._mavsdk.destroy()

        try:
            asyncio.run_coroutine_threadsafe(stop_streams(), self._loop).result(timeout=3.0)
            if not self._calls.wait_idle(5.0):  # commands still in MAVSDK (a disarm, a land) end first
                log.warning("%s: a MAVSDK call is still running after 5 s; destroying MAVSDK anyway", self.name)
            asyncio.run_coroutine_threadsafe(destroy(), self._loop).result(timeout=3.0)
        except Exception as exc:
            log.warning("%s: closing MAVSDK: %s", self.name, exc)
        self._closed = True
        self._loop.call_soon_threadsafe(self._loop.stop)
        if self._thread is not None:
            self._thread.join(timeout=3.0)
        self._loop.close()

    def _require_open(self, what: str) -> None:
        if self._system is None or self._closed:
            raise LinkError(f"{self.name}: {what}: not connected")


def _describe(exc: BaseException) -> str:
    """MAVSDK's errors in words: the result name and what was being done."""
    result = getattr(exc, "result", None)
    if result is not None and hasattr(result, "name"):
        words = {"COMMAND_DENIED": "the vehicle refused", "DENIED": "the vehicle refused",
                 "TIMEOUT": "the vehicle did not answer",
                 "NO_SYSTEM": "no vehicle", "CONNECTION_ERROR": "connection error"}.get(result.name, result.name)
        return f"{words} ({result.name})"
    return str(exc) or type(exc).__name__


def open_px4_link(url: str, profile) -> MavsdkLink:
    """The ``px4:URL`` link (``open_link``'s factory calls this with the part after ``px4:``)."""
    if not url:
        from flightops.errors import InputError

        raise InputError("--link", "", "px4:URL, e.g. px4:udpin://0.0.0.0:14540", url)
    return MavsdkLink(url, profile)


__all__ = ["MavsdkLink", "open_px4_link", "route_mavsdk_logs"]

#: The name ``flightops.fly.links.open_link`` may look for.
open_mavsdk_link = open_px4_link
