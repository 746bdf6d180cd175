"""The real Crazyflie firmware flying our physics: stock cflib connects at ``udp://HOST:PORT`` as to the imitation.

:class:`FirmwareCrazyflie` takes the simulator's side of the SITL firmware's socket (:mod:`.wire`) and
the Crazyflie's side of cflib's UDP link, and runs the physics core between them:

- **physics** (one thread, real time, 1 kHz: the firmware's stabilizer runs once per IMU reading):
  the rotors fly the thrusts of the firmware's last motor command (:class:`~.wire.MotorModel`), the
  physics core (:func:`~flightops.sim.quadrotor.build_quadrotor`, the ``crazyflie21`` profile, Table I
  and gusts when asked) advances one step, and the firmware gets the IMU reading of that step
  (specific force and body rates, with the accelerometer's and gyroscope's noise), a barometer reading
  at 50 Hz and an external pose at ``pose_rate_hz``;
- **the firmware's packets** (one thread): motor commands go to the physics, the rest to the client;
- **the client's packets** (one thread): to the firmware, except cflib's UDP scan probe (answered
  here) and port 9 (the simulator's port on this firmware; see :mod:`.wire`).

The pose reaches the firmware directly, as an onboard positioning system does (Lighthouse, a Loco
deck): a cut radio link does not cut the vehicle's knowledge of where it is. Mocap positions sent
by a ground station would cross the radio and share its faults; that is the client's business.

The fault plan (:class:`~flightops.sim.faults.FaultPlan`) applies to the radio link between the client
and the firmware (loss, latency, jitter, cuts; a stall drops the log packets, port 5, the state stream
a client reads), and to the physics (pushes, battery sags: the battery voltage does not reach this
firmware, which measures none in SITL, so a sag is logged by the physics only).

If the host stalls for more than ``max_catch_up`` seconds, the physics skips ahead rather than feed the
firmware a burst of stale readings; :attr:`FirmwareSnapshot.overruns` counts the skipped steps.
"""

from __future__ import annotations

import heapq
import itertools
import logging
import socket
import threading
import time
from dataclasses import dataclass

import numpy as np

from flightops.errors import FlightopsError
from flightops.sim.crazyflie.faults import FaultInjector, LinkCounters
from flightops.sim.crazyflie.radio import SimulatedRadio
from flightops.sim.crazyflie_firmware import wire
from flightops.sim.crazyflie_firmware.client_queue import ClientQueue
from flightops.sim.crazyflie_firmware.process import FirmwareProcess, find_firmware
from flightops.sim.crazyflie_firmware.resend import RequestResend
from flightops.sim.faults import FaultPlan
from flightops.sim.gc_pauses import freeze_for_real_time
from flightops.vehicle.dynamics import world_to_body

logger = logging.getLogger(__name__)

DEFAULT_PORT = 19850
IMU_RATE_HZ = 1000.0
BARO_RATE_HZ = 50.0
LOG_PORT = 5
BOOT_ATTEMPTS = 3
#: datagrams sent to the firmware per wake-up of the bridge loop at most, and IMU readings among them
#: (see FirmwareCrazyflie._bridge_loop)
SENDS_PER_STEP = 5
IMU_BURST = 3
#: steps between a command's copies (:data:`~.resend.COMMAND_COPIES`)
COPY_SPACING = 3


@dataclass(frozen=True)
class ImuNoise:
    """White noise on each IMU reading: accelerometer m/s^2, gyroscope rad/s (1-sigma, per sample at 1 kHz).

    The defaults are a Crazyflie 2.1's BMI088 at 1 kHz: 175 ug/sqrt(Hz) and 0.014 deg/s/sqrt(Hz) over a
    500 Hz band (Bosch's data sheet), about 0.04 m/s^2 and 0.005 rad/s.
    """

    accelerometer: float = 0.04
    gyroscope: float = 0.005


@dataclass(frozen=True)
class FirmwareSnapshot:
    """The vehicle at one instant (truth, SI, world ENU) and the bridge's counters."""

    time: float
    position: np.ndarray
    velocity: np.ndarray
    quaternion: np.ndarray
    motor_commands: tuple[int, int, int, int]
    motor_packets: int
    imu_packets: int
    crashed: bool
    overruns: int
    firmware_alive: bool


class FirmwareCrazyflie:
    """The SITL firmware ``cf2`` on our physics, behind a cflib UDP port.

    Parameters
    ----------
    firmware
        The ``cf2`` binary, or a folder holding it (:func:`~.process.find_firmware`).
    port, host
        Where cflib connects (``udp://HOST:PORT``); 0 picks a free port (see :attr:`port`).
    faults
        The fault plan on the radio link and the physics; its times count from :meth:`start`.
    seed, uncertainty, start, heading
        The physics core (:func:`~flightops.sim.quadrotor.build_quadrotor`): its seed, ``"none"`` or
        ``"table1"``, where it rests (x, y m) and its yaw on the ground (rad). The seed also seeds the
        IMU noise.
    pose_rate_hz
        How often the positioning system gives the firmware the pose.
    imu_noise
        The IMU's noise (None: none).
    boot_timeout
        Seconds for the firmware to answer the handshake and find its gyroscope bias.
    client_observer
        Called as ``client_observer(monotonic_time, datagram)`` as each of the client's datagrams goes to
        the firmware (from the bridge loop; for latency benchmarks).
    stepped_externally
        No bridge thread of its own: a fleet's world (:mod:`.fleet`) hears the firmware (:meth:`drain`),
        steps the physics (:meth:`step_once`, with :attr:`external_force`) and feeds it (:meth:`feed`)
        for every vehicle on one clock, from before :meth:`start` (the boot needs IMU readings) to after
        :meth:`stop`.
    """

    def __init__(self, firmware, *, port: int = DEFAULT_PORT, host: str = "127.0.0.1",
                 faults: FaultPlan | None = None, seed: int = 0, uncertainty: str = "none", start=(0.0, 0.0),
                 heading: float = 0.0, pose_rate_hz: float = 100.0, imu_noise: ImuNoise | None = ImuNoise(),
                 boot_timeout: float = 8.0, max_catch_up: float = 0.05, client_observer=None,
                 stepped_externally: bool = False):
        from flightops.sim.quadrotor import build_quadrotor

        self.binary = find_firmware(firmware)
        if not 1.0 <= pose_rate_hz <= IMU_RATE_HZ:
            raise ValueError(f"pose_rate_hz must be within 1-{IMU_RATE_HZ:g} Hz, got {pose_rate_hz}")
        self._physics = build_quadrotor("crazyflie21", seed, IMU_RATE_HZ, uncertainty,
                                        start=(float(start[0]), float(start[1]), 0.0), heading=heading,
                                        onboard_estimator=True)  # the firmware's Kalman filter makes its lag
        self._motors = wire.MotorModel.for_profile(self._physics.profile)
        self._dt = 1.0 / IMU_RATE_HZ
        self._pose_every = max(1, int(round(IMU_RATE_HZ / pose_rate_hz)))
        self._baro_every = max(1, int(round(IMU_RATE_HZ / BARO_RATE_HZ)))
        self._max_catch_up_steps = max(1, int(round(max_catch_up / self._dt)))
        self._noise = imu_noise
        self._rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0xC2F1]))
        self._boot_timeout = float(boot_timeout)
        self._faults = FaultInjector(faults or FaultPlan(), time.monotonic())
        self._lock = threading.Lock()
        self._stopping = threading.Event()
        self._errors: list[str] = []
        self._radio = SimulatedRadio(host, port, self._faults, self._from_client, self._record_error,
                                     "firmware-crazyflie")
        self._firmware_socket: socket.socket | None = None
        self._firmware_address: tuple[str, int] | None = None
        self._process: FirmwareProcess | None = None
        self._threads: list[threading.Thread] = []
        self._handshake = threading.Event()
        self._stabilizing = threading.Event()  # the firmware found its gyro bias and runs its stabilizer
        self._motor_command: tuple[int, int, int, int] = (0, 0, 0, 0)
        self._motor_packets = 0
        self._imu_packets = 0
        self._dropped_port9 = 0
        self._pace_first: tuple[float, int] | None = None  # (host s, firmware ms) of the first log packet
        self._pace_last: tuple[float, int] | None = None
        self._steps = 0
        self._origin = 0.0
        self.overruns = 0
        self._previous_velocity = np.zeros(3)
        self._client_queue = ClientQueue()  # the client's packets, sent by the bridge loop
        self._resend = RequestResend()
        self._client_observer = client_observer
        self._copies: list[tuple[int, int, bytes]] = []  # heap of (step due, order, datagram): commands' copies
        self._copy_order = itertools.count()
        self._stepped_externally = bool(stepped_externally)
        self.external_force = np.zeros(3)  # N, world: another vehicle's downwash (a fleet world sets it)

    # --- lifecycle ---------------------------------------------------------------------------------
    def start(self) -> "FirmwareCrazyflie":
        """Bind the ports, boot the firmware, wait until it runs its stabilizer; returns self.

        A firmware that does not get as far as its stabilizer within ``boot_timeout`` is stopped and
        booted afresh, ``BOOT_ATTEMPTS`` times in all (on a busy host the SITL build now and then never
        finds its gyroscope bias: no tick-driven task of it runs). Raises FlightopsError, saying what
        the firmware printed last, when none boots.
        """
        for attempt in range(1, BOOT_ATTEMPTS + 1):
            try:
                return self._start_once()
            except FlightopsError as exc:
                if attempt == BOOT_ATTEMPTS:
                    raise
                logger.warning("firmware Crazyflie: boot %d of %d failed (%s); booting it again", attempt,
                               BOOT_ATTEMPTS, exc)
        raise AssertionError("unreachable")

    def _start_once(self) -> "FirmwareCrazyflie":
        if self._firmware_socket is not None:
            raise RuntimeError("the firmware Crazyflie is already running")
        self._handshake.clear()
        self._stabilizing.clear()
        self._firmware_address = None
        firmware = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        firmware.bind(("127.0.0.1", 0))
        firmware.setblocking(False)
        self._firmware_socket = firmware
        self._stopping.clear()
        with self._lock:  # the first step loads the compiled physics: not inside the real-time loop
            self._step()
            self._imu_packets += 1
        self._process = FirmwareProcess(self.binary, firmware.getsockname()[1])
        self._origin = time.monotonic() - self._steps * self._dt
        if not self._stepped_externally:
            freeze_for_real_time()
            self._threads = [threading.Thread(target=self._bridge_loop, name="firmware-crazyflie-bridge",
                                              daemon=True)]
            self._threads[0].start()
        try:
            deadline = time.monotonic() + self._boot_timeout
            while not self._handshake.wait(0.05):
                self._check_booting(deadline, "answer the simulator's handshake")
            while not self._stabilizing.wait(0.05):
                self._check_booting(deadline, "find its gyroscope bias (its stabilizer waits for it)")
        except BaseException:
            self.stop()
            raise
        self._faults.replace(self._faults.plan, time.monotonic())
        try:
            self._radio.open()
        except OSError:
            self.stop()
            raise
        return self

    def _check_booting(self, deadline: float, what: str) -> None:
        process = self._process
        if process is not None and not process.alive():
            raise FlightopsError(f"the Crazyflie firmware {self.binary} exited with code {process.returncode} before "
                                 f"it could {what}; it printed: {process.console_tail()}")
        if time.monotonic() > deadline:
            tail = process.console_tail() if process is not None else ""
            errors = "; ".join(self.errors()[:3])
            raise FlightopsError(f"the Crazyflie firmware {self.binary} did not {what} within {self._boot_timeout:g} s "
                                 f"({self._imu_packets} IMU readings sent, {self._motor_packets} motor commands "
                                 f"heard{'; ' + errors if errors else ''}); it printed: {tail or 'nothing'}")

    def stop(self) -> None:
        """Stop the firmware, the threads and release the ports (idempotent)."""
        self._stopping.set()
        if self._process is not None:
            self._process.stop()
        for thread in self._threads:
            thread.join(timeout=3.0)
        self._threads = []
        self._radio.close()
        if self._firmware_socket is not None:
            self._firmware_socket.close()
        self._firmware_socket = None

    def __enter__(self) -> "FirmwareCrazyflie":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    @property
    def port(self) -> int:
        return self._radio.port

    @property
    def uri(self) -> str:
        return self._radio.uri

    @property
    def console_path(self):
        """The file the firmware's console is written to."""
        return None if self._process is None else self._process.console_path

    # --- what tests and tools look at --------------------------------------------------------------
    def set_faults(self, plan: FaultPlan) -> None:
        """Replace the fault plan; its times count from now."""
        self._faults.replace(plan, time.monotonic())

    def _note_firmware_time(self, datagram: bytes) -> None:
        """A log data packet (port 5, channel 2: block id, 24-bit millisecond timestamp) dates the firmware's
        clock; the first and the newest give :meth:`firmware_pace`."""
        if len(datagram) >= 5 and datagram[0] >> 4 == LOG_PORT and datagram[0] & 0x03 == 2:
            stamp = (time.monotonic(), int.from_bytes(datagram[2:5], "little"))
            if self._pace_first is None or stamp[1] < self._pace_first[1]:  # the first, or the 24 bits wrapped
                self._pace_first = stamp
            self._pace_last = stamp

    def firmware_pace(self) -> float:
        """Firmware seconds per host second over the log packets relayed so far (nan before two seconds of
        them). Its clock is the FreeRTOS tick, which a busy host slows (0.67-0.97 measured here); the
        physics runs in real time regardless, so a slow firmware is a slow controller, not a slow world."""
        first, last = self._pace_first, self._pace_last
        if first is None or last is None or last[0] - first[0] < 2.0:
            return float("nan")
        return (last[1] - first[1]) * 1e-3 / (last[0] - first[0])

    def client_queue_figures(self) -> tuple[int, float]:
        """(streamed setpoints superseded while they waited, the longest wait in s) of the client's
        datagrams so far (:mod:`.client_queue`)."""
        return self._client_queue.superseded, self._client_queue.max_wait

    def link_counters(self) -> LinkCounters:
        return self._faults.snapshot()

    def errors(self) -> list[str]:
        with self._lock:
            return list(self._errors)

    @property
    def physics(self):
        return self._physics

    def drain(self) -> None:
        """Hear the firmware: handle every datagram it sent since the last call (never blocks)."""
        self._drain_firmware()

    def snapshot(self) -> FirmwareSnapshot:
        with self._lock:
            truth = self._physics.state
            return FirmwareSnapshot(time=truth.t, position=truth.position, velocity=truth.velocity,
                                    quaternion=truth.quaternion, motor_commands=self._motor_command,
                                    motor_packets=self._motor_packets, imu_packets=self._imu_packets,
                                    crashed=truth.crashed, overruns=self.overruns,
                                    firmware_alive=self._process is not None and self._process.alive())

    def _record_error(self, message: str) -> None:
        logger.warning("firmware Crazyflie: %s", message)
        with self._lock:
            self._errors.append(message)

    # --- the firmware's side -----------------------------------------------------------------------
    def _to_firmware(self, datagram: bytes) -> None:
        sock, address = self._firmware_socket, self._firmware_address
        if sock is None or address is None:
            return
        try:
            sock.sendto(datagram, address)
        except BlockingIOError:
            self._record_error("the firmware's socket buffer is full: a datagram was not sent")
        except OSError as exc:
            if not self._stopping.is_set():
                self._record_error(f"could not send to the firmware: {exc}")

    def _drain_firmware(self) -> None:
        """Handle every datagram the firmware sent since the last call (never blocks)."""
        sock = self._firmware_socket
        while sock is not None:
            try:
                datagram, address = sock.recvfrom(64)
            except (BlockingIOError, InterruptedError):
                return
            except OSError as exc:
                if not self._stopping.is_set():
                    self._record_error(f"receive from the firmware failed: {exc}")
                return
            if not datagram:
                continue
            if datagram == wire.HANDSHAKE:
                self._firmware_address = address
                self._to_firmware(wire.HANDSHAKE)
                self._handshake.set()
                continue
            motors = wire.motor_command(datagram)
            if motors is not None:
                with self._lock:
                    self._motor_command = motors
                    self._motor_packets += 1
                    self._physics.command_rotor_thrusts(self._motors.rotor_thrusts(motors))
                self._stabilizing.set()  # the stabilizer loop runs (its bias-found packet may be lost)
                continue
            if wire.is_simulator_packet(datagram):
                if len(datagram) == 2 and datagram[1]:
                    self._stabilizing.set()
                continue
            self._resend.answered(datagram)
            self._note_firmware_time(datagram)
            self._to_client(datagram)

    # --- the client's side (the radio link) --------------------------------------------------------
    def _to_client(self, datagram: bytes) -> None:
        if wire.port_of(datagram) == LOG_PORT and self._faults.log_stalled(time.monotonic()):
            return  # a stalled log task: the state stream stops, the rest of the link works
        self._radio.send(datagram)

    def _from_client(self, datagram: bytes, _address) -> None:
        """A datagram from the client that the fault plan let through (the radio's receive thread)."""
        if wire.port_of(datagram) == wire.SIM_PORT:
            self._dropped_port9 += 1
            return
        self._client_queue.append(datagram)  # the bridge loop sends it between sensor readings

    # --- the physics -------------------------------------------------------------------------------
    def _step(self) -> tuple[bytes, bytes | None]:
        """One physics step: its IMU reading, and the pose or barometer reading due at it (lock held)."""
        wall = time.monotonic()
        physics = self._physics
        physics.set_disturbance(self._faults.disturbance(wall) + self.external_force)
        physics.set_battery_sag(self._faults.battery_offset(wall))
        physics.advance(self._dt)
        self._steps += 1
        x = physics.kinematics()  # not physics.state: this runs a thousand times a second per vehicle
        velocity, quaternion = x[3:6], x[6:10]
        acceleration = (velocity - self._previous_velocity) / self._dt
        self._previous_velocity = velocity
        specific_force = np.array(world_to_body(quaternion, acceleration + (0.0, 0.0, wire.FIRMWARE_GRAVITY)))
        rates = x[10:13]
        if self._noise is not None:
            specific_force = specific_force + self._rng.normal(0.0, self._noise.accelerometer, 3)
            rates = rates + self._rng.normal(0.0, self._noise.gyroscope, 3)
        extra = None
        if self._steps % self._pose_every == 0:
            position, _ = physics.measure()
            extra = wire.ext_pose_datagram(position, quaternion)
        elif self._steps % self._baro_every == 1:
            extra = wire.barometer_datagram(float(x[2]))
        return wire.imu_datagram(specific_force, rates), extra

    def _bridge_loop(self) -> None:
        """Step the physics in real time, and between steps hear the firmware and feed it.

        The firmware's socket task reads its socket in a burst once per tick into a 5-deep queue and drops
        what does not fit (``socketlink.c``), so a burst from here loses packets. So each step sends its
        IMU reading, the pose or barometer reading due, and then the client's packets waiting (and the
        requests :class:`~.resend.RequestResend` sends again), up to ``SENDS_PER_STEP`` in all. A late
        wake-up integrates the steps it missed and sends their IMU readings, the last ``IMU_BURST`` of
        them (after a longer stall the firmware runs one stabilizer step for several, as when readings
        are lost). The
        firmware's datagrams are read here too, once per step: one thread less to share the
        interpreter with, and the motors answer within a step, as an ESC's update does.
        """
        while not self._stopping.is_set():
            self._drain_firmware()
            due = int((time.monotonic() - self._origin) / self._dt) - self._steps
            if due <= 0:
                time.sleep(max(0.0, self._origin + (self._steps + 1) * self._dt - time.monotonic()))
                continue
            if due > self._max_catch_up_steps:
                skipped = due - self._max_catch_up_steps
                self.overruns += skipped
                self._origin += skipped * self._dt
                due = self._max_catch_up_steps
            try:
                readings, extras = [], []
                for _ in range(due):
                    imu, extra = self.step_once()
                    readings.append(imu)
                    if extra is not None:
                        extras.append(extra)
            except Exception as exc:
                logger.exception("firmware Crazyflie: physics step failed")
                self._record_error(f"physics step failed: {type(exc).__name__}: {exc}")
                self._stopping.wait(0.1)
                continue
            self.feed(readings, extras)

    def step_once(self) -> tuple[bytes, bytes | None]:
        """One physics step (with :attr:`external_force` added to the fault plan's push): its IMU reading and
        the pose or barometer reading due at it (the bridge loop's step, or a fleet world's)."""
        with self._lock:
            return self._step()

    def feed(self, readings: list[bytes], extras: list[bytes]) -> None:
        """After the steps of one wake-up: send the firmware the last ``IMU_BURST`` of their IMU ``readings``,
        the newest of their pose/barometer ``extras``, and the client's packets waiting (see
        :meth:`_bridge_loop`)."""
        readings = readings[-IMU_BURST:]
        with self._lock:
            self._imu_packets += len(readings)
        if self._firmware_address is None:
            return
        now = time.monotonic()
        # the newest pose of these steps, else the newest barometer reading: one wake-up covering the step
        # of a pose and the next one's barometer reading must not drop the pose (a fleet's world, stepping
        # several vehicles, wakes up less often per step than one bridge: its firmwares' Kalman filters
        # then got half their poses and did not settle); the Kalman filter fuses no barometer by default
        poses = [d for d in extras if wire.port_of(d) == wire.LOCALIZATION_PORT]
        outgoing = [*readings, *(poses or extras)[-1:]]
        queue = self._client_queue
        queue.extend(self._resend.due(now))
        while self._copies and self._copies[0][0] <= self._steps and len(outgoing) < SENDS_PER_STEP:
            outgoing.append(heapq.heappop(self._copies)[2])
        while len(outgoing) < SENDS_PER_STEP:
            datagram = queue.pop(now)
            if datagram is None:
                break
            self._resend.sent(datagram, now)
            if self._client_observer is not None:
                self._client_observer(now, datagram)
            for k in range(1, self._resend.copies(datagram)):
                heapq.heappush(self._copies, (self._steps + COPY_SPACING * k, next(self._copy_order), datagram))
            outgoing.append(datagram)
        for datagram in outgoing:
            self._to_firmware(datagram)
