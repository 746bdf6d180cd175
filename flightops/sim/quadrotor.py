"""One simulated quadrotor with its onboard firmware, for the protocol peers and the executor.

The peers (a Crazyflie over CRTP, a PX4 over MAVLink) translate their wire commands into the
calls below and stream :attr:`SimulatedQuadrotor.state` and :meth:`SimulatedQuadrotor.measure`
back. Time advances only through :meth:`advance`, in whole physics steps (the remainder is kept
for the next call), so a peer can run it in real time from a wall clock or as fast as it likes.

Modes, as the firmware has them:
- motors off (the initial state, and after :meth:`command_motors_off` or a crash);
- attitude: roll, pitch (rad), yaw (rad) or yaw rate (rad/s), collective thrust (N), held
  until the next command;
- position: a full-state setpoint tracked by the onboard position controller (the PX4-style PID
  baseline of :mod:`flightops.control.pid`, at ``position_rate_hz``), as PX4's offboard position
  mode and the Crazyflie's position commander do.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from flightops.control.nlhinf import SingleOuterLoop
from flightops.control.pid import PIDBatch
from flightops.setpoints import Setpoint
from flightops.sim.uncertainty import UncertaintyModel
from flightops.sim.vehicles import CrashReason, VehicleBatch
from flightops.vehicle import dynamics as dyn
from flightops.vehicle.profiles import VehicleProfile
from flightops.vehicle.sensors import SensorModel


@dataclass(frozen=True)
class VehicleState:
    """The true state. t s; position m, velocity m/s (3,) ENU; quaternion (4,) w, x, y, z body FLU
    to world ENU; body_rates rad/s (3,); motor_thrusts N (4,); battery_voltage V; landed: on the
    ground with thrust below the weight; crashed (see crash_reason)."""

    t: float
    position: np.ndarray
    velocity: np.ndarray
    quaternion: np.ndarray
    body_rates: np.ndarray
    motor_thrusts: np.ndarray
    battery_voltage: float
    landed: bool
    crashed: bool
    crash_reason: CrashReason
    armed: bool


class SimulatedQuadrotor:
    """A real-time-capable simulated vehicle.

    Parameters
    ----------
    profile : the vehicle profile.
    rng : its random generator (parameters, gusts, noise, all drawn from it).
    physics_rate_hz : integration rate (RK4), Hz.
    uncertainty : Table I sampling (``UncertaintyModel.table1()``) or None (nominal, no disturbance,
        but the profile's sensor noise).
    start : where it rests on the ground, (x, y, 0) m (z is ignored: it starts on the ground).
    position_rate_hz : rate of the onboard position controller, Hz.
    heading : its yaw on the ground, rad.
    onboard_estimator : whether :meth:`measure` feeds an estimator the simulated vehicle runs itself
        (the Crazyflie firmware in the loop, the Crazyflie imitation's Kalman filter): its readings
        are then the position source's, late by the profile's ``sensor.source_latency`` only, the
        estimator making the rest of ``sensor.latency``. False: they are the state the ground receives,
        late by all of ``sensor.latency`` (:class:`~flightops.vehicle.profiles.SensorNoise`).
    """

    def __init__(self, profile: VehicleProfile, rng: np.random.Generator, physics_rate_hz: float = 500.0,
                 uncertainty: UncertaintyModel | None = None, start=(0.0, 0.0, 0.0), position_rate_hz: float = 100.0,
                 heading: float = 0.0, onboard_estimator: bool = False):
        self.profile = profile
        start = np.asarray(start, dtype=float).reshape(3)
        model = uncertainty if uncertainty is not None else UncertaintyModel.none()
        s = profile.sensor
        sensor = model.sensor(profile) if uncertainty is not None else SensorModel(s.position_sigma, s.velocity_sigma,
                                                                                   s.latency)
        if onboard_estimator:
            sensor = replace(sensor, latency=s.source_latency)
        ground = dyn.ground_state(profile, start, yaw=float(heading))
        self._batch = VehicleBatch(profile, [rng], ground, physics_rate_hz, model, sensor)
        self._remainder = 0.0
        self._mode = "off"
        self._position_every = max(int(round(physics_rate_hz / position_rate_hz)), 1)
        self._position_loop = SingleOuterLoop(PIDBatch(profile, 1, physics_rate_hz / self._position_every))
        self._setpoint: Setpoint | None = None
        self._since_position = 0

    # ------------------------------------------------------------------ commands
    def command_attitude(self, roll: float, pitch: float, thrust_n: float, yaw: float | None = None,
                         yaw_rate: float | None = None) -> None:
        """Hold an attitude setpoint: roll, pitch, yaw rad (or yaw_rate rad/s; neither: hold the current yaw), thrust N."""
        b = self._batch
        if b.crashed[0]:
            return
        if yaw is None and yaw_rate is None:
            current = float(dyn.euler_from_quaternion(b.x[:, dyn.QUAT])[0, 2]) if self._mode == "off" else float(b.yaw[0])
            yaw, yaw_absolute, rate = current, True, 0.0
        elif yaw is not None:
            yaw_absolute, rate = True, 0.0
        else:
            yaw, yaw_absolute, rate = float(b.yaw[0]), False, float(yaw_rate)
        b.set_attitude(float(roll), float(pitch), float(yaw), rate, yaw_absolute, max(float(thrust_n), 0.0))
        self._mode = "attitude"

    def command_position(self, setpoint: Setpoint) -> None:
        """Track a full-state setpoint with the onboard position controller (held until the next command)."""
        if self._batch.crashed[0]:
            return
        if self._mode != "position":
            self._position_loop.reset(self._batch.t, self._batch.x[0, 0:3], self._batch.x[0, 3:6])
            self._since_position = 0
        self._setpoint = setpoint
        self._mode = "position"
        self._batch.motors_on[:] = True

    def command_rotor_thrusts(self, thrusts) -> None:
        """Fly each rotor's thrust (N, (4,), in the order of ``profiles.ROTOR_AZIMUTHS``), held until the next
        command, with no onboard inner loop: the firmware in the loop is the inner loop (mode "rotors")."""
        if self._batch.crashed[0]:
            return
        self._batch.set_rotor_thrusts(np.asarray(thrusts, dtype=float).reshape(1, 4))
        self._mode = "rotors"

    def command_motors_off(self) -> None:
        """Stop the motors (disarm)."""
        self._batch.motors_off()
        self._mode = "off"

    def crash(self, reason: CrashReason = CrashReason.COLLISION) -> None:
        """Mark it crashed by something found outside its physics (another vehicle): its motors stop."""
        self._batch.crash(np.array([True]), reason)
        self._mode = "off"

    def set_disturbance(self, force, torque=(0.0, 0.0, 0.0)) -> None:
        """An extra disturbance force (N, world, (3,)) and torque (N·m, body, (3,)) from now on."""
        self._batch.extra_force[0] = np.asarray(force, dtype=float)
        self._batch.extra_torque[0] = np.asarray(torque, dtype=float)

    def set_battery_sag(self, volts: float) -> None:
        """Inject an extra battery voltage drop (V), e.g. to trigger a low-battery failsafe."""
        self._batch.voltage_sag[0] = float(volts)

    # ------------------------------------------------------------------ time
    def advance(self, dt: float) -> int:
        """Advance by ``dt`` seconds in whole physics steps (the remainder carries over). Returns the steps taken."""
        b = self._batch
        self._remainder += float(dt)
        steps = int(np.floor(self._remainder / b.dt + 1e-9))
        self._remainder -= steps * b.dt
        for _ in range(steps):
            if self._mode == "position" and self._setpoint is not None and not b.crashed[0]:
                if self._since_position % self._position_every == 0:
                    p, v = b.x[0, 0:3].copy(), b.x[0, 3:6].copy()
                    yaw = float(dyn.euler_from_quaternion(b.x[:, dyn.QUAT])[0, 2])
                    cmd = self._position_loop.update(b.t, p, v, yaw, self._setpoint)
                    b.set_attitude(cmd.roll, cmd.pitch, cmd.yaw, 0.0, True, cmd.thrust)
                self._since_position += 1
            b.step()
            if b.crashed[0] and self._mode != "off":
                self._mode = "off"
        return steps

    # ------------------------------------------------------------------ outputs
    @property
    def t(self) -> float:
        return self._batch.t

    @property
    def mode(self) -> str:
        """"off", "attitude", "position" or "rotors"."""
        return self._mode

    @property
    def state(self) -> VehicleState:
        b = self._batch
        x = b.x[0]
        thrusts = dyn.rotor_thrusts(b.x, b.params)
        total = thrusts.sum(axis=1)
        return VehicleState(t=b.t, position=x[0:3].copy(), velocity=x[3:6].copy(), quaternion=x[6:10].copy(),
                            body_rates=x[10:13].copy(), motor_thrusts=thrusts[0].copy(),
                            battery_voltage=float(b.battery_voltage(total)[0]), landed=bool(b.landed(total)[0]),
                            crashed=bool(b.crashed[0]), crash_reason=CrashReason(int(b.crash_reason[0])),
                            armed=bool(b.motors_on[0] and not b.crashed[0]))

    def kinematics(self) -> np.ndarray:
        """The true position, velocity, quaternion and body rates as one (13,) copy (the layout of
        :mod:`flightops.vehicle.dynamics`: [0:3], [3:6], [6:10], [10:13]): what a per-step consumer
        (an IMU model) needs, without :attr:`state`'s rotor thrusts, battery and contact."""
        return self._batch.x[0, :13].copy()

    def body_summary(self) -> tuple[np.ndarray, float, bool]:
        """(true position (3,) m, total rotor thrust N with the motors on (0 off), crashed): what a fleet's
        world needs of each vehicle every step (:class:`~flightops.sim.fleet_world.FleetWorld`)."""
        b = self._batch
        crashed = bool(b.crashed[0])
        armed = bool(b.motors_on[0]) and not crashed
        thrust = float(dyn.rotor_thrusts(b.x, b.params)[0].sum()) if armed else 0.0
        return b.x[0, 0:3].copy(), thrust, crashed

    def measure(self) -> tuple[np.ndarray, np.ndarray]:
        """Noisy (and, if the sensor model says so, delayed) position (3,) m and velocity (3,) m/s."""
        p, v = self._batch.measure()
        return p[0].copy(), v[0].copy()

    @property
    def events(self):
        return tuple(self._batch.events)


def build_quadrotor(profile: VehicleProfile | str, seed: int = 0, physics_rate_hz: float = 500.0,
                    uncertainty: UncertaintyModel | str | None = None, start=(0.0, 0.0, 0.0),
                    heading: float = 0.0, onboard_estimator: bool = False) -> SimulatedQuadrotor:
    """The simulated vehicle the protocol peers and the in-process link fly, built the one way.

    Parameters
    ----------
    profile : a vehicle profile, or its name (``crazyflie21``, ``px4_x500``, ...).
    seed : seeds its generator (parameters, gusts, sensor noise).
    physics_rate_hz : integration rate, Hz.
    uncertainty : None or ``"none"`` (the nominal vehicle with the profile's sensor noise),
        ``"table1"`` (the paper's Table I parameter spread, gusts and noise), or an ``UncertaintyModel``.
    start : where it rests on the ground, (x, y, z) m world ENU (z is ignored).
    heading : its yaw on the ground, rad.
    onboard_estimator : see :class:`SimulatedQuadrotor`.
    """
    if isinstance(profile, str):
        from flightops.vehicle.profiles import get_profile

        profile = get_profile(profile)
    if isinstance(uncertainty, str):
        uncertainty = None if uncertainty == "none" else UncertaintyModel.named(uncertainty)
    return SimulatedQuadrotor(profile, np.random.default_rng(seed), physics_rate_hz=physics_rate_hz,
                              uncertainty=uncertainty, start=start, heading=heading,
                              onboard_estimator=onboard_estimator)
