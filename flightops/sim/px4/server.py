"""The simulated PX4: a MAVLink vehicle on one UDP socket, in real time, over the physics core.

:class:`SimulatedPx4` owns two threads besides the socket's: the receiver (in
:mod:`~flightops.sim.px4.transport`) decodes datagrams with pymavlink's common dialect and hands
each message to the handler of its family; the physics thread ticks at ``tick_hz`` (250 Hz by
default), runs the commander (modes, land detector, failsafes), commands the physics core,
advances it by the wall-clock time elapsed, and lets the telemetry streams and the heartbeat
send what is due. One lock serialises the two, so a handler always sees one consistent vehicle.

Handlers, one module per MAVLink message family:

==========================  ===================================================================
:mod:`.heartbeat`           HEARTBEAT in/out, PING, TIMESYNC
:mod:`.telemetry`           the streams, SET_MESSAGE_INTERVAL, REQUEST_MESSAGE, AUTOPILOT_VERSION
:mod:`.commands`            COMMAND_LONG / COMMAND_INT -> COMMAND_ACK
:mod:`.parameters`          PARAM_REQUEST_LIST / PARAM_REQUEST_READ / PARAM_SET -> PARAM_VALUE
:mod:`.offboard`            SET_ATTITUDE_TARGET, SET_POSITION_TARGET_LOCAL_NED
:mod:`.mission`             the mission protocol and AUTO.MISSION
:mod:`.commander`           arming, modes, land detector, failsafes (no messages of its own)
==========================  ===================================================================
"""

from __future__ import annotations

import collections
import logging
import os
import threading
import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

os.environ.setdefault("MAVLINK20", "1")  # before pymavlink is imported anywhere

import numpy as np  # noqa: E402
from pymavlink.dialects.v20 import common as mavlink  # noqa: E402

from flightops.sim.faults import WIRE_FAULTS, FaultPlan, Window  # noqa: E402
from flightops.sim.px4 import modes  # noqa: E402
from flightops.sim.px4.commander import Commander  # noqa: E402
from flightops.sim.px4.commands import CommandHandler  # noqa: E402
from flightops.sim.px4.flight_tasks import AttitudeCommand, MotorsOff, PositionCommand  # noqa: E402
from flightops.sim.px4.geo import GeoOrigin  # noqa: E402
from flightops.sim.px4.heartbeat import Heartbeats  # noqa: E402
from flightops.sim.px4.mission import MissionProtocol  # noqa: E402
from flightops.sim.px4.offboard import OffboardInput, OffboardTask  # noqa: E402
from flightops.sim.px4.parameters import ParameterProtocol, ParameterTable  # noqa: E402
from flightops.sim.px4.telemetry import Telemetry  # noqa: E402
from flightops.sim.px4.transport import UdpTransport, WireCounters  # noqa: E402
from flightops.setpoints import Setpoint  # noqa: E402
from flightops.sim.px4.motors import hover_setpoint, mixer_output, relative_thrust  # noqa: E402
from flightops.sim.px4.attitude_reference import AttitudeReference  # noqa: E402
from flightops.sim.px4.estimator import Ekf2Error  # noqa: E402
from flightops.sim.px4.vehicle_model import estimate_of, normalised_thrust_of  # noqa: E402

if TYPE_CHECKING:
    from flightops.sim.quadrotor import SimulatedQuadrotor

log = logging.getLogger(__name__)

#: What the simulated PX4 models of a fault plan.
PX4_FAULTS = (*WIRE_FAULTS, "refuse_arming", "refuse_modes")


@dataclass
class FaultClock:
    """The peer's fault time: seconds since the first arming (None before it).

    A connection takes a variable time to come up on a loaded machine, so "five seconds into the
    flight" is what a plan means. The link faults (loss, latency, jitter) read fault time 0 before
    the first arming, so their default window (the whole run) holds from the start; the timed
    events (cuts, stalls, sags, pushes) wait for the arming.
    """

    armed_at: float | None = None

    def since_arming(self, now: float) -> float | None:
        return None if self.armed_at is None else now - self.armed_at

    def link_time(self, now: float) -> float:
        return 0.0 if self.armed_at is None else now - self.armed_at


@dataclass(frozen=True)
class Px4PeerConfig:
    """How the simulated PX4 meets its ground station, and its fixed settings.

    port/host: the ground station's UDP port and address (``listen=False``: we send there, as
    PX4's onboard link sends to 14540) or our own (``listen=True``: we bind it and answer the
    last sender). tick_hz: commander and physics tick. origin: the local frame's place on Earth.
    params: PX4 parameter overrides (name -> value). offboard_proof_time: how long (s) the
    setpoint stream must have run before OFFBOARD is granted. record_setpoints: keep a decode
    log of every setpoint (for the benchmark).
    """

    port: int = 14540
    host: str = "127.0.0.1"
    listen: bool = False
    local_port: int = 0
    system_id: int = 1
    component_id: int = 1
    tick_hz: float = 250.0
    origin: GeoOrigin = field(default_factory=GeoOrigin)
    params: tuple[tuple[str, float], ...] = ()
    offboard_proof_time: float = 1.0
    record_setpoints: bool = False
    seed: int = 0


class SimulatedPx4:
    """A PX4 multicopter on the wire. Use as a context manager, or :meth:`start` / :meth:`stop`.

    Parameters
    ----------
    model
        The physics core (:class:`~flightops.sim.quadrotor.SimulatedQuadrotor`, from
        :func:`~flightops.sim.quadrotor.build_quadrotor`), already placed at its starting point on
        the ground.
    profile
        Its vehicle profile (:class:`flightops.vehicle.profiles.VehicleProfile`): its PX4 thrust
        map turns SET_ATTITUDE_TARGET's normalised thrust into newtons, and its hover command is
        the MPC_THR_HOVER the vehicle reports.
    config, faults
        :class:`Px4PeerConfig` and :class:`~flightops.sim.faults.FaultPlan` (its times count from
        the first arming: :class:`FaultClock`).
    stepped_externally
        Start no physics thread: whoever owns the clock calls :meth:`step_once` (a fleet's one physics
        world, :mod:`flightops.sim.px4.fleet_server`); :attr:`external_force` (N, world ENU) is added to
        the fault plan's push at every tick (the world's downwash).
    """

    def __init__(self, model: SimulatedQuadrotor, profile, config: Px4PeerConfig | None = None,
                 faults: FaultPlan | None = None, stepped_externally: bool = False):
        self.model = model
        self._stepped_externally = bool(stepped_externally)
        self.external_force = np.zeros(3)  # N, world ENU: set by a fleet's world between ticks
        self.profile = profile
        self.config = config or Px4PeerConfig()
        self.faults = faults or FaultPlan()
        self.faults.require_only(PX4_FAULTS, "the simulated PX4")
        self.system_id = self.config.system_id
        self.component_id = self.config.component_id
        self.geo = self.config.origin
        self.modes = modes
        hover_command, self.hover_newtons = normalised_thrust_of(profile)
        # newtons at full thrust: the profile's hover command holds its weight on a vehicle whose
        # THR_MDL_FAC matches its rotors (motors.py); its MPC_THR_HOVER is where its own curve does
        self.max_thrust = self.hover_newtons / hover_command
        self.motor_factor = float(getattr(profile.thrust_map, "motor_factor", 0.0))
        overrides = {"MAV_SYS_ID": self.system_id, **dict(self.config.params)}
        self.params = ParameterTable(overrides)
        if "MPC_THR_HOVER" not in overrides:
            self.params.set("MPC_THR_HOVER", hover_setpoint(hover_command, self.params["THR_MDL_FAC"],
                                                            self.motor_factor))
        self.events: collections.deque = collections.deque(maxlen=1000)
        self.takeoff_altitude: float | None = None
        self._lock = threading.RLock()
        self._out_lock = threading.Lock()
        self.mav = mavlink.MAVLink(None, srcSystem=self.system_id, srcComponent=self.component_id)
        self._parser = mavlink.MAVLink(None)
        self._parser.robust_parsing = True
        self._boot = time.monotonic()
        self.fault_clock = FaultClock()
        self._runtime_cuts: list[Window] = []
        self.unknown_messages: collections.Counter = collections.Counter()
        self.received_messages: collections.Counter = collections.Counter()
        # EKF2's error, its own generator (the peer's seed); noiseless where the profile's sensors are
        sensor = getattr(profile, "sensor", None)
        self._estimate_error = Ekf2Error(np.random.default_rng(np.random.SeedSequence([int(self.config.seed), 0xE2F2])),
                                         noise=sensor is None or sensor.position_sigma > 0.0)
        self._truth = model.state
        self._estimate = estimate_of(self._truth, self._estimate_error)
        self._push = np.zeros(3)
        self._sag = 0.0
        self._attitude_reference = AttitudeReference(self.params["MC_REF_W_N"])

        self.offboard = OffboardInput(self.config.offboard_proof_time, self.config.record_setpoints)
        self.offboard_task = OffboardTask(self.offboard, self.thrust_newtons)
        self.heartbeats = Heartbeats(self)
        self.telemetry = Telemetry(self)
        self.commands = CommandHandler(self)
        self.parameters = ParameterProtocol(self.params)
        self.mission = MissionProtocol(self)
        self.commander = Commander(self, preflight_ok=not self.faults.refuse_arming)
        ground = np.array(self._estimate.position, dtype=float)
        self.commander.home = np.array([ground[0], ground[1], 0.0])
        # a real PX4's local frame starts where its estimator initialised: where it boots, on the ground
        self.local_origin = np.array([ground[0], ground[1], 0.0])
        self._handlers = {}
        for handler in (self.heartbeats, self.commands, self.parameters, self.offboard, self.mission):
            for kind in handler.handles:
                self._handlers[kind] = handler

        self._rng = np.random.default_rng(self.faults.seed)
        self.transport: UdpTransport | None = None
        self.wire = WireCounters()
        self._thread: threading.Thread | None = None
        self._running = False
        self.tick_overruns = 0
        self.error: BaseException | None = None

    # ------------------------------------------------------------------ lifecycle

    def start(self) -> "SimulatedPx4":
        if self._running:
            return self
        self._running = True
        self.transport = UdpTransport(self.config.host, self.config.port, self.config.listen, self._on_datagram,
                                      self.faults, self._rng, self._link_is_cut, self.config.local_port,
                                      link_time=lambda: self.fault_clock.link_time(self.now()))
        self.wire = self.transport.counters
        if not self._stepped_externally:
            self._thread = threading.Thread(target=self._physics_loop, name="px4-sim-physics", daemon=True)
            self._thread.start()
        return self

    def stop(self) -> None:
        self._running = False
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
        if self.transport is not None:
            self.transport.close()
            self.transport = None

    def __enter__(self) -> "SimulatedPx4":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    # ------------------------------------------------------------------ what handlers use

    def now(self) -> float:
        return time.monotonic()

    def boot_ms(self) -> int:
        return int((time.monotonic() - self._boot) * 1000) & 0xFFFFFFFF

    def boot_us(self) -> int:
        return int((time.monotonic() - self._boot) * 1e6)

    def send(self, message) -> None:
        """Pack and send one message (thread-safe; never blocks)."""
        with self._out_lock:
            data = message.pack(self.mav)
            self.mav.seq = (self.mav.seq + 1) % 256  # pack() uses the sequence number, send() would advance it
        if self.transport is not None:
            self.transport.send(data)

    def statustext(self, text: str, severity: int = 6) -> None:
        self.send(self.mav.statustext_encode(severity, text.encode("ascii", "replace")[:50]))

    def addressed_to_me(self, msg) -> bool:
        target_system = getattr(msg, "target_system", 0)
        target_component = getattr(msg, "target_component", 0)
        return target_system in (0, self.system_id) and target_component in (0, self.component_id)

    def estimate(self):
        """The vehicle's current estimate (the physics core's latest measurement)."""
        return self._estimate

    def true_state(self):
        """The physics core's true state as of the last tick."""
        return self._truth

    def gcs_silence(self, now: float) -> float:
        return self.heartbeats.silence(now)

    def thrust_newtons(self, setpoint: float) -> float:
        """The collective thrust (N) of a normalised thrust setpoint, through PX4's mixer (THR_MDL_FAC, read
        as it is now) and the rotors' own curve (:mod:`.motors`)."""
        output = mixer_output(setpoint, self.params["THR_MDL_FAC"])
        return self.max_thrust * relative_thrust(output, self.motor_factor)

    def collective_thrust(self) -> float:
        """The thrust (N) the motors produce now."""
        return float(np.sum(self._truth.motor_thrusts))

    def battery_voltage(self) -> float:
        """The pack voltage (V), with any injected sag (the physics core applies it)."""
        return float(self._truth.battery_voltage)

    def battery_remaining(self) -> float:
        cells = self.params["BAT1_N_CELLS"]
        full, empty = self.params["BAT1_V_CHARGED"], self.params["BAT1_V_EMPTY"]
        per_cell = self.battery_voltage() / max(1.0, cells)
        return float(min(1.0, max(0.0, (per_cell - empty) / max(1e-6, full - empty))))

    def on_armed(self, now: float) -> None:
        if self.fault_clock.armed_at is None:
            self.fault_clock.armed_at = now

    def on_param_changed(self, name: str) -> None:
        self.events.append((self.now(), f"parameter {name} = {self.params[name]:g}"))

    def _link_is_cut(self) -> bool:
        now = self.now()
        if any(cut.contains(now) for cut in self._runtime_cuts):
            return True
        return self.faults.is_cut(self.fault_clock.since_arming(now))

    def state_stream_stalled(self, now: float) -> bool:
        """Whether the fault plan stalls the estimate streams now (the link itself works)."""
        return self.faults.is_stalled(self.fault_clock.since_arming(now))

    # ------------------------------------------------------------------ the Python API (tests, tools)

    def cut_link(self, duration: float) -> None:
        """Cut the link from now for ``duration`` seconds."""
        self._runtime_cuts.append(Window(self.now(), duration))

    def set_param(self, name: str, value: float) -> None:
        self.params.set(name, value)

    def truth(self):
        """The true state of the vehicle (the physics core's)."""
        with self._lock:
            return self._truth

    @property
    def mode_name(self) -> str:
        return self.commander.mode.name

    @property
    def armed(self) -> bool:
        return self.commander.armed

    @property
    def setpoint_log(self):
        """Decoded setpoints (when ``record_setpoints``), oldest first."""
        return list(self.offboard.decoded or ())

    # ------------------------------------------------------------------ receive

    def _on_datagram(self, data: bytes, address: tuple) -> None:
        try:
            messages = self._parser.parse_buffer(data) or []
        except mavlink.MAVError as exc:
            log.debug("undecodable datagram from %s: %s", address, exc)
            return
        for msg in messages:
            kind = msg.get_type()
            if kind == "BAD_DATA":
                continue
            self.received_messages[kind] += 1
            handler = self._handlers.get(kind)
            if handler is None:
                self.unknown_messages[kind] += 1
                continue
            with self._lock:
                handler.on_message(msg, self)

    # ------------------------------------------------------------------ the physics thread

    def _physics_loop(self) -> None:
        period = 1.0 / self.config.tick_hz
        last = time.monotonic()
        deadline = last
        while self._running:
            now = time.monotonic()
            dt = min(0.05, max(0.0, now - last))
            last = now
            self._locked_tick(now, dt)
            deadline += period
            lag = time.monotonic() - deadline
            if lag > period:
                self.tick_overruns += 1
                deadline = time.monotonic()
            else:
                time.sleep(max(0.0, -lag))

    def step_once(self, dt: float) -> bool:
        """One tick of ``dt`` s (a fleet world's step; the vehicle's clock for messages stays the host's
        monotonic one); False if it failed (the error is kept in :attr:`error`)."""
        return self._locked_tick(time.monotonic(), dt)

    def _locked_tick(self, now: float, dt: float) -> bool:
        try:
            with self._lock:
                self._tick(now, dt)
        except Exception as exc:  # a bug: say it loudly, keep the vehicle ticking
            if self.error is None:
                self.error = exc
                log.exception("the simulated PX4's tick failed")
            return False
        return True

    def _tick(self, now: float, dt: float) -> None:
        command = self.commander.update(now, dt)
        if not isinstance(command, AttitudeCommand):
            self._attitude_reference.reset()
        if isinstance(command, PositionCommand):
            self.model.command_position(Setpoint(now, command.position, command.velocity, command.acceleration,
                                                 command.yaw, -1))
        elif isinstance(command, AttitudeCommand):
            self._attitude_reference.bandwidth = self.params["MC_REF_W_N"]  # a parameter set in flight takes effect
            roll, pitch, yaw = self._attitude_reference.update(command.roll, command.pitch, command.yaw, dt)
            self.model.command_attitude(roll, pitch, command.thrust, yaw=yaw)
        elif isinstance(command, MotorsOff):
            self.model.command_motors_off()
        push = self.faults.push_at(self.fault_clock.since_arming(now)) + self.external_force
        if not np.array_equal(push, self._push):
            self._push = push
            self.model.set_disturbance(push)
        sag = self.faults.voltage_drop_at(self.fault_clock.since_arming(now))
        if sag != self._sag:
            self._sag = sag
            self.model.set_battery_sag(sag)
        resting = (not self.commander.armed and self._truth.landed and not self._push.any()
                   and not np.any(self._truth.velocity))
        if dt > 0 and not resting:  # a disarmed vehicle at rest on the ground: nothing to integrate
            self.model.advance(dt)
        self._truth = self.model.state
        self._estimate_error.advance(dt)
        self._estimate = estimate_of(self._truth, self._estimate_error)
        self.heartbeats.tick(now)
        self.telemetry.tick(now)
        self.mission.tick(now)


def find_free_port(host: str = "127.0.0.1") -> int:
    """A UDP port nobody is bound to right now (for tests and tools)."""
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        probe.bind((host, 0))
        return probe.getsockname()[1]


__all__ = ["SimulatedPx4", "Px4PeerConfig", "find_free_port"]
