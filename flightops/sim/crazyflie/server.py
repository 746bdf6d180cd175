"""The simulated Crazyflie: a UDP server that stock cflib connects to with ``udp://HOST:PORT``.

It answers each datagram to the address it came from (cflib's UDP driver uses a connected socket on a
random local port), one CRTP packet per datagram, and answers cflib's scan probe. Each CRTP port has
its module (:mod:`.link`, :mod:`.platform`, :mod:`.log`, :mod:`.param`, :mod:`.mem`, :mod:`.commander`,
:mod:`.generic_commander`, :mod:`.high_level_commander`, :mod:`.supervisor`, :mod:`.localization`);
this module owns the socket, the threads and the clock:

- the radio (:class:`~flightops.sim.crazyflie.radio.SimulatedRadio`: the UDP socket, its receive
  thread and the fault plan on it: loss, latency, a cut) hands each datagram to its port;
- a physics thread runs the stabilizer step (:mod:`.stabilizer`) and advances the physics core in
  fixed steps at ``physics_rate_hz``, in real time, then sends the log blocks that are due;

The vehicle's clock (log timestamps, setpoint ages, the high-level planner) is the physics time: the
number of steps taken times the step. It follows the host's monotonic clock; if the host stalls for
more than ``max_catch_up`` seconds the physics skips ahead no further (the vehicle's time then lags,
and ``overruns`` counts the skipped steps) rather than integrating a burst.

An exception in a port handler never reaches the socket thread unseen: it is logged with the packet
that caused it and kept in :meth:`SimulatedCrazyflie.errors`.
"""

from __future__ import annotations

import logging
import threading
import time
from dataclasses import dataclass
from typing import TYPE_CHECKING, Callable

import numpy as np

from flightops.sim.crazyflie.commander import LegacyCommander
from flightops.sim.crazyflie.crtp import CrtpPacket, Port
from flightops.sim.crazyflie.estimator import CrazyflieKalman
from flightops.sim.crazyflie.faults import FaultInjector, LinkCounters
from flightops.sim.crazyflie.generic_commander import GenericCommander, UnsupportedSetpoint
from flightops.sim.crazyflie.high_level_commander import EstimatedState, HighLevelCommander, PlannerState
from flightops.sim.crazyflie.link import LinkControlPort
from flightops.sim.crazyflie.localization import LocalizationPort
from flightops.sim.crazyflie.log import LogPort
from flightops.sim.crazyflie.mem import TRAJECTORY_MEMORY_BYTES, MemoryPort
from flightops.sim.crazyflie.param import ParamPort
from flightops.sim.crazyflie.platform import PlatformPort
from flightops.sim.crazyflie.radio import SimulatedRadio
from flightops.sim.crazyflie.setpoint import PRIORITY_HIGH_LEVEL, Setpoint, SetpointArbiter
from flightops.sim.crazyflie.stabilizer import StabilizerBridge, yaw_of_wxyz
from flightops.sim.crazyflie.supervisor import Supervisor, SupervisorState
from flightops.sim.crazyflie.thrust_map import ThrustMap, crazyflie_thrust_map
from flightops.sim.crazyflie.variables import ParameterHooks, Telemetry, log_variables, parameters
from flightops.sim.faults import FaultPlan

if TYPE_CHECKING:
    from flightops.sim.quadrotor import SimulatedQuadrotor

logger = logging.getLogger(__name__)

DEFAULT_PORT = 19850


@dataclass(frozen=True)
class PeerSnapshot:
    """The simulated Crazyflie at one instant (for tests and benchmarks; SI, world ENU)."""

    time: float  # s, the vehicle's clock
    position: np.ndarray
    velocity: np.ndarray
    quaternion: np.ndarray  # w, x, y, z
    battery_voltage: float
    supervisor_state: SupervisorState
    armed: bool
    planner_state: PlannerState
    setpoint: Setpoint  # what the controller got after the supervisor (the last step)
    motors_running: bool
    thrust_command: float
    thrust_locked: bool
    overruns: int


class SimulatedCrazyflie:
    """A Crazyflie 2.1 behind the real CRTP protocol, on a UDP port.

    Parameters
    ----------
    physics
        The physics core to fly: the simulator's :class:`~flightops.sim.quadrotor.SimulatedQuadrotor`
        (the peer is only the firmware's protocol side and never integrates motion itself), or a
        test double with its methods; None builds it with the ``crazyflie21`` profile and its onboard
        inner loop (:func:`~flightops.sim.quadrotor.build_quadrotor`, as the simulated PX4 does).
    port
        UDP port to listen on; 0 picks a free one (see :attr:`port`). cflib's scan looks at 19850-19859.
    host
        Address to bind (loopback by default).
    physics_rate_hz
        Physics steps per second (Hz); the step is ``1 / physics_rate_hz`` s.
    faults
        The fault plan to start with (its times count from :meth:`start`).
    seed, uncertainty, start
        Seed the physics core when it is built here, choose its uncertainty (``"none"``: the
        nominal Crazyflie with its sensor noise; ``"table1"``: the paper's Table I), and where it
        rests on the ground (x, y m world ENU; a mission's first setpoint must be above it).
    heading
        Its yaw on the ground, rad (when the physics core is built here).
    auto_arming
        Arm when the pre-flight checks pass (a brushed Crazyflie 2.x); False needs an arming request.
    trajectory_memory_bytes
        Size of the trajectory memory (4096 on a Crazyflie 2.1: 31 poly4d pieces); smaller makes a
        short trajectory need splitting, for tests of the uploads in flight.
    decode_observer
        Called as ``decode_observer(monotonic_time, setpoint)`` for every streamed setpoint decoded
        (legacy and generic commanders), from the receive thread; for tests and latency benchmarks.
    max_catch_up
        Longest stretch (s) of physics integrated at once after a stall of the host.
    stepped_externally
        Start no physics thread: whoever owns the clock calls :meth:`step_once` (a fleet's one physics
        world, :mod:`flightops.sim.crazyflie.fleet_server`); :attr:`external_force` (N, world) is added to
        the fault plan's push at every step (the world's downwash).
    """

    def __init__(self, physics: SimulatedQuadrotor | None = None, *, port: int = DEFAULT_PORT,
                 host: str = "127.0.0.1", physics_rate_hz: float = 500.0, faults: FaultPlan | None = None,
                 seed: int = 0, uncertainty: str = "none", start=(0.0, 0.0), heading: float = 0.0,
                 auto_arming: bool = True,
                 thrust_map: ThrustMap | None = None, trajectory_memory_bytes: int = TRAJECTORY_MEMORY_BYTES,
                 decode_observer: Callable[[float, Setpoint], None] | None = None, max_catch_up: float = 0.1,
                 stepped_externally: bool = False):
        if not physics_rate_hz > 0:
            raise ValueError(f"physics_rate_hz must be > 0, got {physics_rate_hz}")
        if physics is None:
            from flightops.sim.quadrotor import build_quadrotor

            ground = (float(start[0]), float(start[1]), 0.0)
            physics = build_quadrotor("crazyflie21", seed, physics_rate_hz, uncertainty, start=ground,
                                      heading=heading, onboard_estimator=True)  # its Kalman filter lags
        self._physics = physics
        self._dt = 1.0 / physics_rate_hz
        self._max_catch_up_steps = max(1, int(round(max_catch_up / self._dt)))
        self._thrust_map = thrust_map or crazyflie_thrust_map("crazyflie21")
        self._observer = decode_observer
        self._lock = threading.RLock()
        self._errors: list[str] = []
        self._stopping = threading.Event()
        self._threads: list[threading.Thread] = []
        self._faults = FaultInjector(faults or FaultPlan(), time.monotonic())
        self._radio = SimulatedRadio(host, port, self._faults, self._dispatch, self._record_error, "sim-crazyflie")
        self._running = False
        self._steps = 0
        self.overruns = 0
        self._wall_origin = 0.0
        self._stepped_externally = bool(stepped_externally)
        self.external_force = np.zeros(3)  # N, world ENU: set by a fleet's world between steps

        # the firmware's subsystems, one per port
        self.memory = MemoryPort.with_trajectory_memory(trajectory_memory_bytes)
        self.high_level = HighLevelCommander(self.memory.trajectory_memory)
        self.arbiter = SetpointArbiter(stop_high_level=self.high_level.stop, relax_high_level=self._relax_high_level)
        self.supervisor = Supervisor(self._high_level_flags, auto_arming=auto_arming)
        self.bridge = StabilizerBridge(self._physics, self._thrust_map)
        observer = self._observe if decode_observer is not None else None
        self.legacy_commander = LegacyCommander(self.arbiter, observer)
        self.generic_commander = GenericCommander(self.arbiter, observer)
        self.telemetry = Telemetry()
        self._last_setpoint: Setpoint = self.arbiter.setpoint
        self._previous_velocity = np.array(self._physics.state.velocity, dtype=float)
        # the firmware's Kalman filter on the IMU and a positioning system: what stateEstimate logs
        self.estimator = CrazyflieKalman(np.random.default_rng((int(seed), 0x4B414C4D)))
        self.estimator.reset(self._physics.measure()[0])
        self.log = LogPort(log_variables(lambda: self.telemetry))
        self.param = ParamPort(parameters(ParameterHooks(
            emergency_stop=self._parameter_stop, reset_estimator=self._reset_estimator,
            takeoff_velocity=lambda v: setattr(self.high_level, "default_takeoff_velocity", float(v)),
            landing_velocity=lambda v: setattr(self.high_level, "default_landing_velocity", float(v)),
            tumble_check=lambda on: setattr(self.supervisor, "tumble_check", bool(on))), self._thrust_map))
        self._ports = {
            Port.LINK_CONTROL: LinkControlPort(),
            Port.PLATFORM: PlatformPort(self.supervisor.request_arming, self.supervisor.recover),
            Port.LOG: self.log,
            Port.PARAM: self.param,
            Port.MEM: self.memory,
            Port.COMMANDER: self.legacy_commander,
            Port.GENERIC_COMMANDER: self.generic_commander,
            Port.HIGH_LEVEL_COMMANDER: self.high_level,
            Port.SUPERVISOR: self.supervisor,
            Port.LOCALIZATION: LocalizationPort(self.supervisor.emergency_stop,
                                                self.supervisor.feed_emergency_stop_watchdog),
        }
        self._refresh_telemetry(self._physics.state)

    # --- lifecycle ---------------------------------------------------------------------------------
    def start(self) -> "SimulatedCrazyflie":
        """Bind the port and start the threads; returns self."""
        if self._running:
            raise RuntimeError("the simulated Crazyflie is already running")
        self._stopping.clear()
        self._faults.replace(self._faults.plan, time.monotonic())
        self._wall_origin = time.monotonic() - self._steps * self._dt
        self._radio.open()
        self._running = True
        self._threads = [] if self._stepped_externally else [
            threading.Thread(target=self._physics_loop, name="sim-crazyflie-physics", daemon=True)]
        for thread in self._threads:
            thread.start()
        return self

    def stop(self) -> None:
        """Stop the threads and release the port (idempotent)."""
        self._stopping.set()
        for thread in self._threads:
            thread.join(timeout=3.0)
        self._threads = []
        self._radio.close()
        self._running = False

    def __enter__(self) -> "SimulatedCrazyflie":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    @property
    def port(self) -> int:
        """The UDP port actually bound (useful with ``port=0``)."""
        return self._radio.port

    @property
    def uri(self) -> str:
        """The cflib URI of this vehicle, ``udp://HOST:PORT``."""
        return self._radio.uri

    # --- what tests and tools look at --------------------------------------------------------------
    def set_faults(self, plan: FaultPlan) -> None:
        """Replace the fault plan; its times count from now."""
        self._faults.replace(plan, time.monotonic())

    @property
    def faults(self) -> FaultPlan:
        return self._faults.plan

    def link_counters(self) -> LinkCounters:
        """Datagrams received, sent and dropped by the fault plan so far."""
        return self._faults.snapshot()

    def errors(self) -> list[str]:
        """Errors the port handlers met (each with the packet that caused it)."""
        with self._lock:
            return list(self._errors)

    def snapshot(self) -> PeerSnapshot:
        with self._lock:
            t = self.telemetry
            return PeerSnapshot(time=t.time, position=t.position.copy(), velocity=t.velocity.copy(),
                                quaternion=t.quaternion.copy(), battery_voltage=t.battery_voltage,
                                supervisor_state=self.supervisor.state, armed=self.supervisor.armed,
                                planner_state=self.high_level.state, setpoint=self._last_setpoint,
                                motors_running=self.bridge.motors_running, thrust_command=self.bridge.thrust_command,
                                thrust_locked=self.legacy_commander.thrust_locked, overruns=self.overruns)

    @property
    def physics(self) -> SimulatedQuadrotor:
        return self._physics

    @property
    def last_state(self):
        """The physics core's true state after the last step (no copy made: for a fleet's world, between steps)."""
        return self._truth

    # --- hooks the subsystems call -----------------------------------------------------------------
    def _observe(self, setpoint: Setpoint) -> None:
        if self._observer is not None:
            self._observer(time.monotonic(), setpoint)

    def _estimate(self) -> EstimatedState:
        t = self.telemetry
        return EstimatedState(t.position.copy(), t.velocity.copy(), yaw_of_wxyz(t.quaternion))

    def _relax_high_level(self) -> None:
        self.high_level.tell_state(self._estimate())

    def _high_level_flags(self) -> tuple[bool, bool, bool]:
        now = self._steps * self._dt
        hl = self.high_level
        return hl.is_active, hl.trajectory is not None and hl.is_finished(now), hl.state == PlannerState.DISABLED

    def _parameter_stop(self, on: bool) -> None:
        self.supervisor.parameter_stop = on

    def _reset_estimator(self) -> None:
        self.estimator.reset(self._physics.measure()[0])

    def _record_error(self, message: str) -> None:
        logger.warning("simulated Crazyflie: %s", message)
        with self._lock:
            self._errors.append(message)

    # --- the link ----------------------------------------------------------------------------------
    def _emit(self, datagram: bytes, address: tuple[str, int]) -> None:
        self._radio.send(datagram, address)

    def _dispatch(self, datagram: bytes, address: tuple[str, int]) -> None:
        try:
            packet = CrtpPacket.decode(datagram)
        except ValueError as exc:
            self._record_error(f"bad datagram {datagram.hex()} from {address}: {exc}")
            return
        handler = self._ports.get(packet.port)
        if handler is None:
            return
        try:
            with self._lock:
                replies = handler.handle(packet, self._steps * self._dt)
        except UnsupportedSetpoint as exc:
            self._record_error(f"port {packet.port} channel {packet.channel}: {exc}")
            return
        except Exception as exc:  # a handler bug must not kill the receive thread, nor pass unseen
            logger.exception("simulated Crazyflie: port %d handler failed", packet.port)
            self._record_error(f"port {packet.port} channel {packet.channel} payload {packet.data.hex()}: "
                               f"{type(exc).__name__}: {exc}")
            return
        for reply in replies:
            self._emit(reply.encode(), address)

    # --- the physics -------------------------------------------------------------------------------
    def _refresh_telemetry(self, truth) -> None:
        """The firmware's telemetry after a step, from the true state ``truth`` then."""
        t = self.telemetry
        t.time = self._steps * self._dt
        t.position = self.estimator.position.copy()
        t.velocity = self.estimator.velocity.copy()
        t.position_variances = self.estimator.position_variances()
        t.quaternion = np.array(truth.quaternion, dtype=float)  # the attitude estimate is the truth here
        t.body_rates = np.array(truth.body_rates, dtype=float)
        t.battery_voltage = float(truth.battery_voltage)
        if self.bridge.thrust_command > 0 or not self.bridge.motors_running:
            t.thrust_command = self.bridge.thrust_command
        else:  # a position setpoint: the controller's thrust, as a 16-bit command
            t.thrust_command = self._thrust_map.pwm(float(np.sum(truth.motor_thrusts)))
        t.supervisor_bits = self.supervisor.bitfield()
        t.can_fly = self.supervisor.motors_allowed
        t.is_flying = self.supervisor.is_flying
        t.is_tumbled = self.supervisor.tumbled
        self._truth = truth

    def _estimate_step(self, truth) -> None:
        """The IMU's reading of the step just taken (``truth``: the true state after it) and the
        positioning system's reading, to the filter."""
        velocity = np.array(truth.velocity, dtype=float)
        acceleration = (velocity - self._previous_velocity) / self._dt
        self._previous_velocity = velocity
        self.telemetry.acceleration = acceleration
        position, _ = self._physics.measure()
        self.estimator.step(self._dt, acceleration, truth.quaternion, position, self.supervisor.is_flying)

    def _step(self) -> None:
        """One stabilizer step and one physics step (called with the lock held)."""
        now = self._steps * self._dt
        truth = self._truth
        estimate = self._estimate()
        contribution = self.high_level.setpoint(now, estimate)
        if contribution is not None:
            self.arbiter.submit(contribution, PRIORITY_HIGH_LEVEL, now)
        self.supervisor.update(now, self.bridge.motors_running, np.asarray(truth.quaternion, dtype=float),
                               bool(truth.crashed), self.arbiter.age(now))
        setpoint = self.supervisor.override(self.arbiter.setpoint, estimate.position)
        self._last_setpoint = setpoint
        wall = time.monotonic()
        self._physics.set_disturbance(self._faults.disturbance(wall) + self.external_force)
        self._physics.set_battery_sag(self._faults.battery_offset(wall))
        self.bridge.apply(setpoint, estimate.position, self.telemetry.quaternion, self._dt, now)
        self._physics.advance(self._dt)
        self._steps += 1
        after = self._physics.state
        self._estimate_step(after)
        self._refresh_telemetry(after)

    def _physics_loop(self) -> None:
        while not self._stopping.is_set():
            due = int((time.monotonic() - self._wall_origin) / self._dt) - self._steps
            if due <= 0:
                next_step = self._wall_origin + (self._steps + 1) * self._dt
                self._stopping.wait(max(0.0, next_step - time.monotonic()))
                continue
            if due > self._max_catch_up_steps:
                skipped = due - self._max_catch_up_steps
                self.overruns += skipped
                self._wall_origin += skipped * self._dt
                due = self._max_catch_up_steps
            for _ in range(due):  # one step per lock hold, so commands get in between steps
                if not self.step_once():
                    self._stopping.wait(0.1)
                    break

    def step_once(self) -> bool:
        """One physics step and the log blocks then due (the physics thread's step, or a fleet world's);
        False if it failed (the error is recorded)."""
        try:
            with self._lock:
                self._step()
                packets = self.log.due(self._steps * self._dt)
                client = self._radio.client
        except Exception as exc:
            logger.exception("simulated Crazyflie: physics step failed")
            self._record_error(f"physics step failed: {type(exc).__name__}: {exc}")
            return False
        if client is not None and not (packets and self._faults.log_stalled(time.monotonic())):
            for packet in packets:
                self._emit(packet.encode(), client)
        return True
