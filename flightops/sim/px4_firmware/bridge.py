"""Real PX4 flying our physics: PX4 SITL's simulator link (MAVLink over TCP 4560) driven by the physics core.

:class:`FirmwarePx4` is ``flightops sim px4 --firmware BUILD``. It boots the user's PX4 SITL build
(:mod:`.process`) with PX4's external-simulator interface (``simulator_mavlink``, as jMAVSim and Gazebo
Classic use it), listens where PX4 connects (TCP ``4560 + i``) and runs the simulation in *lockstep*
with it, one step at a time in real time:

1. the physics core (:func:`~flightops.sim.quadrotor.build_quadrotor`: a vehicle profile, Table I,
   gusts, the fault plan's pushes) advances one sensor interval (``SENSOR_RATE_HZ``) on the rotor
   thrusts of PX4's last motor outputs;
2. PX4 gets that instant's HIL_SENSOR (IMU every step, magnetometer and barometer at their rates) and,
   when due, HIL_GPS (:mod:`.sensors`); PX4's clock is the HIL_SENSOR's timestamp, so it runs exactly
   as fast as the simulation;
3. PX4 runs its estimator and controllers on them and answers with HIL_ACTUATOR_CONTROLS: each motor's
   output 0..1 and its armed flag, which the next step flies (:class:`MotorLayout`).

Our ground station meets PX4's onboard MAVLink link through :class:`~.ground_link.GroundLink`, which
carries the fault plan's loss, latency, cuts and stalls; ``--link px4:udpin://0.0.0.0:14540`` connects
as to the imitation or to a real vehicle. The fault plan's clock starts at PX4's first arming (its
armed flag in HIL_ACTUATOR_CONTROLS), as the imitation's does.

PX4's airframe is its generic external-simulator quadrotor; the parameters that make its model our
vehicle (rotor positions and moment coefficients, its thrust curve and hover thrust) are set at boot
(:meth:`MotorLayout.parameters`), and the GNSS delay of our receiver (:data:`.sensors.SENSOR_PARAMETERS`),
with the user's on top.
"""

from __future__ import annotations

import logging
import math
import socket
import threading
import time
from dataclasses import dataclass, field

import numpy as np

from flightops.errors import FlightopsError
from flightops.sim.faults import FaultPlan
from flightops.sim.px4.geo import GeoOrigin
from flightops.sim.px4.motors import hover_setpoint, relative_thrust
from flightops.sim.px4_firmware import sensors as hil
from flightops.sim.px4_firmware.ground_link import GroundLink
from flightops.sim.px4_firmware.process import Px4Process, find_build, free_instance, instance_ports
from flightops.vehicle.profiles import GRAVITY, ROTOR_AZIMUTHS, ROTOR_DIRECTIONS

logger = logging.getLogger(__name__)

#: IMU rate PX4 gets (Hz; Gazebo Classic's IMU rate, and PX4's rate controller runs once per sample)
SENSOR_RATE_HZ = 250.0
PHYSICS_RATE_HZ = 1000.0
MAG_EVERY, BARO_EVERY, GNSS_EVERY = 2, 5, 25  # steps: 125 Hz, 50 Hz, 10 Hz
#: seconds a step waits for PX4's motor outputs once lockstep is established (then it goes on, counted)
LOCKSTEP_PATIENCE = 0.25
#: the faults this vehicle models (a battery sag does not reach PX4: its SITL battery is its own simulation)
FIRMWARE_PX4_FAULTS = ("loss", "latency", "jitter", "cuts", "stalls", "pushes")
#: PX4's start-up variables that pick its external-simulator interface with a plain quadrotor airframe
DEFAULT_ENVIRONMENT = {"PX4_SIM_MODEL": "none_iris"}
#: MAV_MODE_FLAG_SAFETY_ARMED
_ARMED_FLAG = 128


@dataclass(frozen=True)
class MotorLayout:
    """PX4's motors (outputs 1-4 of its quadrotor-X geometry) as our physics' rotors.

    PX4 numbers a quadrotor X's motors front-right, back-left, front-left, back-right (1-4), the
    first two turning counter-clockwise seen from above; our rotors lie at ``ROTOR_AZIMUTHS`` (body
    FLU). ``order[j]`` is our rotor for PX4's motor ``j``. Output ``x`` (0..1) gives a rotor the share
    ``relative_thrust(x, motor_factor)`` of its largest thrust.
    """

    arm_length: float
    torque_ratio: float
    thrust_max: float
    motor_factor: float
    hover_share: float
    order: tuple[int, int, int, int] = field(default=())

    @classmethod
    def for_profile(cls, profile) -> "MotorLayout":
        px4_azimuths = np.deg2rad([-45.0, 135.0, 45.0, -135.0])  # FR, BL, FL, BR in FLU
        order = []
        for azimuth in px4_azimuths:
            gap = np.abs(np.angle(np.exp(1j * (ROTOR_AZIMUTHS - azimuth))))
            order.append(int(np.argmin(gap)))
        rotors = profile.rotors
        hover_share = profile.mass * GRAVITY / (4.0 * rotors.thrust_max)
        return cls(arm_length=rotors.arm_length, torque_ratio=rotors.torque_ratio, thrust_max=rotors.thrust_max,
                   motor_factor=float(getattr(profile.thrust_map, "motor_factor", 0.0)), hover_share=hover_share,
                   order=tuple(order))

    def parameters(self) -> dict[str, float]:
        """PX4's control-allocation geometry, thrust curve and hover thrust for this vehicle.

        CA_ROTORn_PX/PY: rotor n's position (m, body FRD); CA_ROTORn_KM: its moment coefficient, positive
        for a counter-clockwise rotor (PX4's convention; ours: ``ROTOR_DIRECTIONS`` -1 turns
        counter-clockwise); THR_MDL_FAC: the rotors' curve; MPC_THR_HOVER: the output share that holds
        the nominal weight.
        """
        params: dict[str, float] = {"CA_ROTOR_COUNT": 4, "THR_MDL_FAC": round(self.motor_factor, 4),
                                    "MPC_THR_HOVER": round(hover_setpoint(self.hover_share, self.motor_factor,
                                                                          self.motor_factor), 4)}
        for j, ours in enumerate(self.order):
            azimuth = float(ROTOR_AZIMUTHS[ours])
            params[f"CA_ROTOR{j}_PX"] = round(self.arm_length * math.cos(azimuth), 4)
            params[f"CA_ROTOR{j}_PY"] = round(-self.arm_length * math.sin(azimuth), 4)
            params[f"CA_ROTOR{j}_KM"] = round(-float(ROTOR_DIRECTIONS[ours]) * self.torque_ratio, 4)
        return params

    def rotor_thrusts(self, outputs) -> np.ndarray:
        """Thrust (N) of each of our rotors (``ROTOR_AZIMUTHS`` order) for PX4's motor outputs 1-4."""
        thrusts = np.zeros(4)
        for j, ours in enumerate(self.order):
            value = float(outputs[j])
            thrusts[ours] = relative_thrust(value if math.isfinite(value) else 0.0, self.motor_factor) * self.thrust_max
        return thrusts


@dataclass(frozen=True)
class Px4FirmwareSnapshot:
    """The vehicle at one instant (truth, SI, world ENU) and the bridge's counters."""

    time: float
    position: np.ndarray
    velocity: np.ndarray
    quaternion: np.ndarray
    armed: bool
    crashed: bool
    motor_outputs: tuple[float, ...]
    steps: int
    sensor_steps: int  # the steps whose sensors PX4 was sent (from the one it connected on)
    actuator_messages: int
    lockstep_misses: int
    overruns: int
    firmware_alive: bool


class FirmwarePx4:
    """A PX4 SITL build on our physics, behind a MAVLink UDP port for the ground station.

    Parameters
    ----------
    build
        The PX4 SITL build folder (:func:`~.process.find_build`).
    port, host, listen
        Where the ground station is: ``listen=False`` sends to ``host:port`` (``udpin://`` clients, as
        PX4 SITL's 14540), ``listen=True`` binds it and answers the last sender.
    profile, seed, uncertainty, start, heading
        The physics core (:func:`~flightops.sim.quadrotor.build_quadrotor`): the vehicle, its seed
        (also the sensors' noise and the link's losses), ``"none"`` or ``"table1"``, where it rests
        (x, y m, ENU about ``origin``) and its yaw on the ground (rad).
    origin
        Where the ENU origin lies on Earth (the GNSS and the magnetic field follow from it).
    faults
        The fault plan (:data:`FIRMWARE_PX4_FAULTS`); its times count from PX4's first arming.
    params
        PX4 parameters {NAME: value} set at boot, after the vehicle's (:meth:`MotorLayout.parameters`).
    environment
        PX4's start-up variables (:data:`DEFAULT_ENVIRONMENT`).
    noise
        The sensors' noise (:class:`~.sensors.HilNoise`; None: none).
    stepped_externally
        No lockstep thread of its own: a fleet's world (:mod:`.fleet`) steps the physics and sends PX4 its
        sensors (:meth:`step_once`, with :attr:`external_force`), then waits for its motor outputs
        (:meth:`await_outputs`), for every vehicle on one clock, from before PX4 connects (its boot needs
        sensors) to after :meth:`stop`.
    avoid_ports
        UDP ports PX4's instance must not use as its onboard port (the fleet's other ground ports).
    keep_log
        Keep PX4's own ULogs (its working folder's ``log/``) after it stops; ``flightops sim px4`` does, the
        API by default does not (:class:`~.process.Px4Process`).
    """

    def __init__(self, build, *, port: int = 14540, host: str = "127.0.0.1", listen: bool = False,
                 profile="px4_x500", seed: int = 0, uncertainty: str = "none", start=(0.0, 0.0), heading: float = 0.0,
                 origin: GeoOrigin = GeoOrigin(), faults: FaultPlan | None = None, params: dict | None = None,
                 environment: dict | None = None, noise: hil.HilNoise | None = hil.HilNoise(),
                 boot_timeout: float = 120.0, max_catch_up: float = 0.05, stepped_externally: bool = False,
                 avoid_ports=(), keep_log: bool = False):
        from flightops.sim.quadrotor import build_quadrotor

        self.build = find_build(build)
        self._keep_log = keep_log  # PX4's ULogs kept after it stops (Px4Process)
        self.faults = faults or FaultPlan()
        self.faults.require_only(FIRMWARE_PX4_FAULTS, "PX4 SITL on our physics")
        self._physics = build_quadrotor(profile, seed, PHYSICS_RATE_HZ, uncertainty,
                                        start=(float(start[0]), float(start[1]), 0.0), heading=heading)
        self.profile = self._physics.profile
        self.layout = MotorLayout.for_profile(self.profile)
        self._rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0x9A4F]))
        self._sensors = hil.HilSensors(origin, self._rng, noise)
        self._origin_geo = origin
        self._port, self._host, self._listen = int(port), host, bool(listen)
        self._params = {**self.layout.parameters(), **hil.SENSOR_PARAMETERS,
                        **{k: float(v) for k, v in (params or {}).items()}}
        self._environment = dict(DEFAULT_ENVIRONMENT, **(environment or {}))
        self._boot_timeout = float(boot_timeout)
        self._dt = 1.0 / SENSOR_RATE_HZ
        self._max_catch_up_steps = max(1, int(round(max_catch_up / self._dt)))
        self._lock = threading.Lock()
        self._stopping = threading.Event()
        self._connected = threading.Event()
        self._errors: list[str] = []
        self._process: Px4Process | None = None
        self._server: socket.socket | None = None
        self._connection: socket.socket | None = None
        self._ground: GroundLink | None = None
        self._thread: threading.Thread | None = None
        self._mav = None
        self._steps = 0
        self._actuator_messages = 0
        self._sensor_steps = 0
        self._lockstep_misses = 0
        self.overruns = 0
        self._outputs: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0)
        self._armed = False
        self._armed_at: float | None = None
        self.instance: int | None = None
        self._stepped_externally = bool(stepped_externally)
        self._avoid_ports = frozenset(int(p) for p in avoid_ports) | {self._port}
        self.external_force = np.zeros(3)  # N, world: another vehicle's downwash (a fleet world sets it)
        self._lockstep = False  # PX4 answered a step with its motor outputs: every step waits for them now
        self._time_zero = 0.0  # s of physics time when PX4 connected (its clock starts there, stepped externally)

    # --- lifecycle ---------------------------------------------------------------------------------
    def start(self) -> "FirmwarePx4":
        """Bind the ports, boot PX4, run the lockstep loop and wait until PX4 is ready for take-off."""
        self.launch()
        return self.wait_ready()

    def launch(self) -> "FirmwarePx4":
        """Bind the ports and boot PX4 (and, not stepped externally, start the lockstep loop); returns at once."""
        from pymavlink.dialects.v20 import common as mavlink2

        if self._process is not None:
            raise RuntimeError("this PX4 is already running")
        self.instance = free_instance(avoid_ports=self._avoid_ports)
        ports = instance_ports(self.instance)
        self._mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=51)
        self._stopping.clear()
        try:
            self._server = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            self._server.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            self._server.bind(("127.0.0.1", ports["simulator_tcp"]))
            self._server.listen(1)
            self._server.settimeout(0.0 if self._stepped_externally else 0.2)
            self._ground = GroundLink(ports["onboard_remote"], ports["onboard_local"], self._host, self._port,
                                      self._listen, self.faults, self._rng, self.fault_time)
            if not self._stepped_externally:  # (a fleet's world steps it, and warms it before its clock starts)
                with self._lock:  # the first step loads the compiled physics: not inside the real-time loop
                    self._physics.advance(self._dt)
            self._process = Px4Process(self.build, self.instance, self._environment, self._params,
                                       keep_log=self._keep_log)
            if not self._stepped_externally:
                self._thread = threading.Thread(target=self._run, name="px4-firmware-lockstep", daemon=True)
                self._thread.start()
        except BaseException as exc:
            self._failed_to_start(exc)
        return self

    def wait_ready(self) -> "FirmwarePx4":
        """Block until PX4 (launched) is ready for take-off; FlightopsError with its last words if it is not."""
        try:
            self._process.wait_ready(self._boot_timeout, self._check_bridge)
        except BaseException as exc:
            self._failed_to_start(exc)
        return self

    def _failed_to_start(self, exc: BaseException):
        tail = self._process.console_tail() if self._process is not None else ""
        self.stop()
        if isinstance(exc, RuntimeError):
            raise FlightopsError(f"PX4 SITL ({self.build}) did not boot on our physics: {exc}") from None
        if isinstance(exc, OSError):
            raise FlightopsError(f"PX4 SITL on our physics: could not open its ports ({exc}); {tail}") from None
        raise exc

    def _check_bridge(self) -> None:
        if self._errors:
            raise RuntimeError("; ".join(self._errors[:3]))

    def stop(self) -> None:
        """Stop PX4, the loop and release the ports (idempotent)."""
        self._stopping.set()
        if self._process is not None:
            self._process.stop()
        if self._thread is not None:
            self._thread.join(timeout=3.0)
            self._thread = None
        for sock in (self._connection, self._server):
            if sock is not None:
                sock.close()
        self._connection = self._server = None
        if self._ground is not None:
            self._ground.close()
            self._ground = None

    def __enter__(self) -> "FirmwarePx4":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    # --- what tests and tools look at --------------------------------------------------------------
    def fault_time(self) -> float | None:
        """Seconds since PX4 first armed (the fault plan's clock; None before)."""
        armed_at = self._armed_at
        return None if armed_at is None else time.monotonic() - armed_at

    @property
    def physics(self):
        """The physics core (:class:`~flightops.sim.quadrotor.SimulatedQuadrotor`; a fleet's world reads it)."""
        return self._physics

    @property
    def ports(self) -> dict[str, int]:
        return instance_ports(self.instance) if self.instance is not None else {}

    @property
    def console_path(self):
        return None if self._process is None else self._process.console_path

    @property
    def log_folder(self):
        """Where PX4 writes its ULogs (:attr:`~.process.Px4Process.log_folder`); None before it starts."""
        return None if self._process is None else self._process.log_folder

    def console_tail(self, lines: int = 20) -> str:
        return "" if self._process is None else self._process.console_tail(lines)

    def cut_link(self, duration: float) -> None:
        """Cut the ground link from now for ``duration`` s (both ways, as the fault plan's cuts)."""
        if self._ground is None:
            raise RuntimeError("this PX4 is not running")
        self._ground.cut_for(duration)

    @property
    def ground_counters(self):
        return None if self._ground is None else self._ground.counters

    def errors(self) -> list[str]:
        with self._lock:
            return list(self._errors)

    def snapshot(self) -> Px4FirmwareSnapshot:
        with self._lock:
            truth = self._physics.state
            return Px4FirmwareSnapshot(time=truth.t, position=truth.position, velocity=truth.velocity,
                                       quaternion=truth.quaternion, armed=self._armed, crashed=truth.crashed,
                                       motor_outputs=self._outputs, steps=self._steps,
                                       sensor_steps=self._sensor_steps,
                                       actuator_messages=self._actuator_messages,
                                       lockstep_misses=self._lockstep_misses, overruns=self.overruns,
                                       firmware_alive=self._process is not None and self._process.alive())

    def _record_error(self, message: str) -> None:
        logger.warning("PX4 on our physics: %s", message)
        with self._lock:
            self._errors.append(message)

    # --- the lockstep loop -------------------------------------------------------------------------
    def _accept(self) -> bool:
        while not self._stopping.is_set():
            try:
                connection, _ = self._server.accept()
            except (socket.timeout, BlockingIOError):
                if self._stepped_externally:
                    return False
                if self._process is not None and not self._process.alive():
                    return False
                continue
            except OSError:
                return False
            connection.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            connection.settimeout(LOCKSTEP_PATIENCE)
            self._connection = connection
            self._connected.set()
            return True
        return False

    def _run(self) -> None:
        try:
            if not self._accept():
                return
            origin = time.monotonic()
            while not self._stopping.is_set():
                due = origin + self._steps * self._dt
                now = time.monotonic()
                if now < due:
                    time.sleep(due - now)
                elif now - due > self._max_catch_up_steps * self._dt:
                    skipped = int((now - due) / self._dt)
                    self.overruns += skipped
                    origin += skipped * self._dt
                self._send_sensors(self._advance())
                self._await_outputs()
        except (ConnectionError, OSError) as exc:
            if not self._stopping.is_set():
                self._record_error(f"the simulator link to PX4 failed: {exc}")
        except Exception as exc:  # a bug here: say so, stop feeding PX4 (its own failsafes act)
            logger.exception("PX4 on our physics: the lockstep loop failed")
            self._record_error(f"the lockstep loop failed: {type(exc).__name__}: {exc}")

    # --- stepped by a fleet's world (stepped_externally) ------------------------------------------
    def step_once(self) -> None:
        """One step: the physics (with :attr:`external_force` added to the fault plan's push), then, once PX4
        is connected, its sensors sent. A failed simulator link is recorded and PX4 fed no more."""
        truth = self._advance()
        if self._connection is None and self._server is not None and not self._errors:
            if self._accept():
                self._time_zero = truth.t - self._dt
        if self._connection is not None and not self._errors:
            self._guarded(self._send_sensors, truth)

    def await_outputs(self) -> None:
        """After :meth:`step_once`: PX4's motor outputs for that step (waited for, once in lockstep)."""
        if self._connection is not None and not self._errors:
            self._guarded(self._await_outputs)

    def _guarded(self, action, *args) -> None:
        try:
            action(*args)
        except (ConnectionError, OSError) as exc:
            if not self._stopping.is_set():
                self._record_error(f"the simulator link to PX4 failed: {exc}")

    # --- one step ------------------------------------------------------------------------------------
    def _advance(self):
        """Advance the physics one sensor interval; its true state."""
        with self._lock:
            push = self.faults.push_at(self.fault_time())
            self._physics.set_disturbance(push + self.external_force)
            self._physics.advance(self._dt)
            self._steps += 1
            return self._physics.state

    def _await_outputs(self) -> None:
        if self._receive(wait=self._lockstep):
            self._lockstep = True

    def _send_sensors(self, truth) -> None:
        mav = self._mav
        k = self._steps
        t_usec = int(round((truth.t - self._time_zero) * 1e6))
        reading = self._sensors.imu(truth.t, self._dt, truth.position, truth.velocity, truth.quaternion,
                                    truth.body_rates)
        fields = hil.ACCEL_BITS | hil.GYRO_BITS
        if k % MAG_EVERY == 0:
            fields |= hil.MAG_BITS
        if k % BARO_EVERY == 0:
            fields |= hil.ABS_PRESSURE_BIT | hil.PRESSURE_ALT_BIT | hil.TEMPERATURE_BIT
        a, g, m = reading.accelerometer, reading.gyroscope, reading.magnetometer
        frames = [mav.hil_sensor_encode(t_usec, a[0], a[1], a[2], g[0], g[1], g[2], m[0], m[1], m[2],
                                        reading.pressure_hpa, 0.0, reading.pressure_altitude, reading.temperature,
                                        fields, 0).pack(mav)]
        if k % GNSS_EVERY == 0:
            self._sensors.record_gnss(truth.t, truth.position, truth.velocity)
        fix = self._sensors.gnss_due(truth.t)
        if fix is not None:
            v = fix.velocity_ned
            frames.append(mav.hil_gps_encode(
                t_usec, 3, int(round(fix.latitude * 1e7)), int(round(fix.longitude * 1e7)),
                int(round(fix.altitude * 1000.0)), int(round(fix.horizontal_accuracy * 100)),
                int(round(fix.vertical_accuracy * 100)), int(round(math.hypot(v[0], v[1]) * 100)),
                int(round(v[0] * 100)), int(round(v[1] * 100)), int(round(v[2] * 100)),
                hil.course_over_ground_cdeg(v), hil.GNSS_SATELLITES, 0, 0).pack(mav))
        self._connection.sendall(b"".join(frames))
        self._sensor_steps += 1

    def _receive(self, wait: bool) -> bool:
        """Read PX4's messages; with ``wait``, block (up to LOCKSTEP_PATIENCE) for its motor outputs.
        Returns whether motor outputs came."""
        connection = self._connection
        got = False
        connection.settimeout(LOCKSTEP_PATIENCE if wait else 0.0)
        while True:
            try:
                data = connection.recv(4096)
            except (BlockingIOError, socket.timeout):
                if wait and not got:
                    self._lockstep_misses += 1
                return got
            if not data:
                raise ConnectionError("PX4 closed the simulator link")
            for message in self._mav.parse_buffer(data) or ():
                if message.get_msgId() == 93:  # HIL_ACTUATOR_CONTROLS
                    self._apply(message)
                    got = True
            if got:
                connection.settimeout(0.0)
                wait = False

    def _apply(self, message) -> None:
        armed = bool(message.mode & _ARMED_FLAG)
        outputs = tuple(float(c) for c in message.controls[:4])
        with self._lock:
            self._actuator_messages += 1
            self._outputs = outputs
            if armed:
                if self._armed_at is None:
                    self._armed_at = time.monotonic()
                self._physics.command_rotor_thrusts(self.layout.rotor_thrusts(outputs))
            elif self._armed:
                self._physics.command_motors_off()
            self._armed = armed
