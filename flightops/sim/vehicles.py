"""N simulated vehicles advanced together: physics, inner loop, disturbances, sensors, battery, crashes.

This is the one physics core behind the batch Monte Carlo runner, the in-process closed loop and
the real-time :class:`~flightops.sim.quadrotor.SimulatedQuadrotor` the protocol peers drive.
Each physics step (fixed ``dt``): advance the gusts, run the inner attitude loop on the held
attitude setpoint, integrate eq. 3 by RK4 with the rotor commands held, apply the ground,
update crash detection and the battery, and store the true state for delayed measurements.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

import numpy as np

from flightops.sim.randomness import ChunkedNormal, split_streams
from flightops.sim.uncertainty import Gusts, UncertaintyModel
from flightops.vehicle import dynamics as dyn
from flightops.vehicle import fast_step
from flightops.vehicle.attitude import InnerLoop
from flightops.vehicle.profiles import VehicleProfile
from flightops.vehicle.sensors import DelayLine, SensorModel, measure

STREAMS = ("parameters", "gusts", "noise", "obstacles")


class CrashReason(enum.IntEnum):
    """Why a vehicle is out of the flight, with a sentence a person understands."""

    NONE = 0
    HARD_LANDING = 1
    TIPPED_OVER = 2
    TUMBLED = 3
    COLLISION = 4

    @property
    def message(self) -> str:
        return {0: "flying or landed normally", 1: "hit the ground faster than the profile's crash speed",
                2: "came to rest on the ground tilted beyond the tip angle",
                3: "tilted beyond the tumble angle for longer than the tumble time",
                4: "hit an obstacle"}[int(self)]


@dataclass(frozen=True)
class SimEvent:
    """Something that happened to one vehicle: time s, vehicle index, kind, message."""

    t: float
    vehicle: int
    kind: str
    message: str


class VehicleBatch:
    """N vehicles of one profile, each with its own random streams.

    Parameters
    ----------
    profile : the vehicle profile (its nominal parameters are perturbed per vehicle by ``uncertainty``).
    rngs : one generator per vehicle (``flightops.sim.randomness.vehicle_rngs``).
    initial_state : (N, 17) states.
    physics_rate_hz : the integration rate, Hz (>= 500 recommended).
    uncertainty : Table I sampling, or None for the nominal vehicle without disturbance or noise.
    sensor : the measurement model (default: the uncertainty model's reading of the profile's).
    engine : ``"compiled"`` (the numba step of :mod:`flightops.vehicle.fast_step`, the default
        when numba is installed) or ``"numpy"`` (the reference of :mod:`flightops.vehicle.attitude`
        and :mod:`flightops.vehicle.dynamics`). Both give the same flight to rounding.
    threads : threads of the compiled step (above 1, numba's parallel loop over the vehicles; its
        threading layer here is not fork-safe, see :data:`flightops.vehicle.fast_step.advance_serial`;
        default 1: the Monte Carlo runner is parallel across processes). A speed setting only: every
        vehicle's numbers are the same, bit for bit, on any number of threads and in any batch.
    """

    def __init__(self, profile: VehicleProfile, rngs: list[np.random.Generator], initial_state: np.ndarray,
                 physics_rate_hz: float = 500.0, uncertainty: UncertaintyModel | None = None,
                 sensor: SensorModel | None = None, engine: str | None = None, threads: int = 1):
        if engine is None:
            engine = "compiled" if fast_step.AVAILABLE else "numpy"
        if engine not in ("compiled", "numpy") or (engine == "compiled" and not fast_step.AVAILABLE):
            raise ValueError(f"engine {engine!r}: expected 'numpy' or (with numba installed) 'compiled'")
        self.engine = engine
        self.threads = max(1, int(threads))
        self.profile = profile
        self.n = n = len(rngs)
        self.dt = 1.0 / float(physics_rate_hz)
        model = uncertainty or UncertaintyModel.none()
        self.uncertainty = model
        streams = [split_streams(rng, STREAMS) for rng in rngs]
        self.obstacle_rngs = [s["obstacles"] for s in streams]
        samples = [model.sample(profile, s["parameters"]) for s in streams]
        self.samples = samples
        self.params = dyn.BatchParameters.from_profile(
            profile, n, mass=[s.mass for s in samples], inertia=[s.inertia for s in samples],
            drag_translational=[s.drag_translational for s in samples], drag_rotational=[s.drag_rotational for s in samples])
        self.constant_force = np.array([s.force for s in samples]).reshape(n, 3)
        self.constant_torque = np.array([s.torque for s in samples]).reshape(n, 3)
        self.extra_force = np.zeros((n, 3))
        self.extra_torque = np.zeros((n, 3))
        self.gust_noise = ChunkedNormal([s["gusts"] for s in streams], 6)
        self.gusts = Gusts(model, profile, n, self.dt, self.gust_noise.next())
        self.measurement_noise = ChunkedNormal([s["noise"] for s in streams], 6)
        self.sensor = sensor or model.sensor(profile)
        self.x = np.array(initial_state, dtype=float).reshape(n, dyn.STATE_SIZE)
        self.delay = DelayLine(round(self.sensor.latency / self.dt), self.x[:, :6])
        self.inner = InnerLoop(profile, n)
        self.on_ground = self.x[:, 2] <= 0.0
        self.crashed = np.zeros(n, dtype=bool)
        self.crash_reason = np.zeros(n, dtype=int)
        self.tumble_timer = np.zeros(n)
        self.motors_on = np.zeros(n, dtype=bool)
        self.charge_used = np.zeros(n)  # Ah
        self.voltage_sag = np.zeros(n)  # V, injected
        self.events: list[SimEvent] = []
        self.t = 0.0
        self.steps = 0
        # the held attitude setpoint
        self.roll = np.zeros(n)
        self.pitch = np.zeros(n)
        self.yaw = dyn.euler_from_quaternion(self.x[:, dyn.QUAT])[:, 2].copy()
        self.yaw_rate = np.zeros(n)
        self.yaw_absolute = np.ones(n, dtype=bool)
        self.thrust = np.zeros(n)
        # each rotor's thrust (N), flown instead of the inner loop while direct_rotors is set
        self.rotor_thrust = np.zeros((n, 4))
        self.direct_rotors = False
        self._scalars = None  # the compiled step's constants, packed on first use

    # ----------------------------------------------------------------------------------------
    def set_attitude(self, roll, pitch, yaw, yaw_rate, yaw_absolute, thrust, mask: np.ndarray | None = None) -> None:
        """Hold a new attitude setpoint (arrays (N,) or scalars) for all vehicles or those in ``mask``; arms them."""
        sel = slice(None) if mask is None else mask

        def pick(value):
            return np.broadcast_to(np.asarray(value), (self.n,))[sel]

        self.roll[sel] = pick(roll)
        self.pitch[sel] = pick(pitch)
        self.yaw[sel] = pick(yaw)
        self.yaw_rate[sel] = pick(yaw_rate)
        self.yaw_absolute[sel] = pick(yaw_absolute)
        self.thrust[sel] = pick(thrust)
        self.motors_on[sel] = True
        self.direct_rotors = False

    def set_rotor_thrusts(self, thrusts) -> None:
        """Fly each rotor's thrust (N, shape (N, 4) or (4,), in the order of ``ROTOR_AZIMUTHS``) from now
        on, with no inner loop: for a firmware in the loop, whose own controller is the inner loop. Arms."""
        self.rotor_thrust[:] = np.broadcast_to(np.asarray(thrusts, dtype=float), (self.n, 4))
        self.direct_rotors = True
        self.motors_on[:] = True

    def motors_off(self, mask: np.ndarray | None = None) -> None:
        sel = slice(None) if mask is None else mask
        self.motors_on[sel] = False
        self.thrust[sel] = 0.0
        self.inner.reset(None if mask is None else mask)

    def _crash(self, which: np.ndarray, reason: CrashReason) -> None:
        new = which & ~self.crashed
        for i in np.flatnonzero(new):
            self.events.append(SimEvent(self.t, int(i), f"crash:{reason.name.lower()}", reason.message))
        self.crashed |= new
        self.crash_reason[new] = int(reason)
        self.motors_on[new] = False

    def crash(self, which: np.ndarray, reason: CrashReason) -> None:
        """Mark vehicles crashed (e.g. by a collision found outside the physics)."""
        self._crash(np.asarray(which, dtype=bool), reason)

    def step(self) -> None:
        """Advance one physics step with the held attitude setpoints."""
        self.advance(1)

    def advance(self, steps: int) -> None:
        """Advance ``steps`` physics steps with the held attitude setpoints: exactly ``steps`` calls of
        :meth:`step` (the same numbers, draws and events), in one compiled call per block of draws."""
        if self.engine == "numpy":
            for _ in range(int(steps)):
                self._step_reference()
            return
        done = 0
        while done < steps:
            noise = self.gust_noise.take(int(steps) - done)
            self._advance_compiled(noise)
            done += noise.shape[1]

    def _step_reference(self) -> None:
        """One step of the numpy reference engine."""
        gust = self.gusts.step(self.gust_noise.next())
        force = self.constant_force + gust[:, :3] + self.extra_force
        torque = self.constant_torque + gust[:, 3:] + self.extra_torque
        active = self.motors_on & ~self.crashed
        hard, tipped, tumbled = self._step_numpy(force, torque, active)
        self.steps += 1
        self.t = self.steps * self.dt
        if hard.any():
            self._crash(hard, CrashReason.HARD_LANDING)
        if tipped.any():
            self._crash(tipped, CrashReason.TIPPED_OVER)
        if tumbled.any():
            self._crash(tumbled, CrashReason.TUMBLED)
        self.delay.push(self.x[:, :6])

    def _step_numpy(self, force, torque, active):
        x = self.x
        if self.direct_rotors:
            thrusts = np.clip(self.rotor_thrust, 0.0, None)
        else:
            thrusts = self.inner.update(x[:, dyn.QUAT], x[:, dyn.RATES], self.roll, self.pitch, self.yaw,
                                        self.yaw_rate, self.yaw_absolute, self.thrust, self.dt,
                                        integrate=~self.on_ground)
        if not active.all():
            thrusts[~active] = 0.0
        speed_cmd = dyn.speeds_for_thrusts(thrusts, self.params, armed=active)
        x = dyn.rk4_step(x, speed_cmd, self.params, force, torque, self.dt)
        contact = dyn.ground_contact(x, self.on_ground, self.profile.crash_speed, self.profile.tip_angle)
        self.x = x
        self.on_ground = contact.on_ground
        resting = contact.on_ground & (x[:, 5] <= 0.0)
        tilt = dyn.tilt_angle(x[:, dyn.QUAT])
        self.tumble_timer = np.where(tilt > self.profile.tumble_angle, self.tumble_timer + self.dt, 0.0)
        total = dyn.rotor_thrusts(x, self.params).sum(axis=1)
        self.charge_used += self.profile.battery.current(total) * self.dt / 3600.0
        return contact.hard_landing, contact.tipped & resting, self.tumble_timer > self.profile.tumble_time

    def _advance_compiled(self, gust_noise: np.ndarray) -> None:
        """``gust_noise.shape[1]`` steps of the compiled engine (:func:`flightops.vehicle.fast_step.advance`)."""
        k = gust_noise.shape[1]
        args = self.compiled_arguments(k, gust_noise)
        before = self.crashed.copy()
        kernel = fast_step.advance if self.threads > 1 else fast_step.advance_serial
        with fast_step.threads(self.threads):
            kernel(*args)
        self.compiled_done(k, before)

    def compiled_arguments(self, k: int, gust_noise: np.ndarray) -> tuple:
        """The arguments of :func:`flightops.vehicle.fast_step.advance` for ``k`` steps with these gust draws
        (N, k, 6), in its order (the compiled closed loop, :mod:`flightops.sim.fast_loop`, passes them on)."""
        inner, p, prof, gusts, delay = self.inner, self.params, self.profile, self.gusts, self.delay
        has_prev = inner.prev_rates is not None
        if not has_prev:
            inner.prev_rates = np.zeros((self.n, 3))
        if self._scalars is None:
            battery = prof.battery
            values = dict(thrust_lo=inner.thrust_lo, thrust_hi=inner.thrust_hi, kf=p.thrust_coefficient,
                          speed_min=p.speed_min, speed_max=p.speed_max, tau_up=p.time_constant_up,
                          tau_down=p.time_constant_down, dt=self.dt, crash_speed=prof.crash_speed,
                          tip_angle=prof.tip_angle, tumble_angle=prof.tumble_angle, tumble_time=prof.tumble_time,
                          idle_current=battery.idle_current, current_per_newton=battery.current_per_newton,
                          gust_decay=gusts.decay, gust_active=float(gusts.active))
            self._scalars = np.array([float(values[name]) for name in fast_step.SCALARS])
            self._speed_cmd = np.zeros((self.n, 4))
            self._crash_step = np.zeros(self.n, dtype=np.int64)
            self._spin_reaction = np.ascontiguousarray(p.spin_reaction, dtype=float)
            self.on_ground = np.array(self.on_ground, dtype=bool)
            gusts.value = np.ascontiguousarray(gusts.value, dtype=float)
        if self.direct_rotors:
            kind = fast_step.KIND_DIRECT
        else:
            kind = fast_step.KIND_CRAZYFLIE if inner.kind == "crazyflie" else fast_step.KIND_PX4
        return (k, self.x, self._speed_cmd, kind, inner.gain_table, inner.mix_torque, self._scalars,
                inner.att_integral, inner.rate_integral, inner.prev_rates, has_prev, self.roll, self.pitch, self.yaw,
                self.yaw_rate, self.yaw_absolute, self.thrust, self.rotor_thrust, self.motors_on, self.crashed,
                self.crash_reason, self._crash_step, self.on_ground, p.torque_matrix, self._spin_reaction, p.mass,
                p.inertia, p.inertia_inv, p.drag_translational, p.drag_rotational, self.constant_force,
                self.constant_torque, self.extra_force, self.extra_torque, gusts.value, gust_noise, gusts.innovation,
                self.tumble_timer, self.charge_used, delay.buffer, delay.head)

    def compiled_done(self, k: int, before: np.ndarray) -> None:
        """The clock, the delay line's head and the crash events after ``k`` compiled steps (``before``: who
        had crashed before them)."""
        delay = self.delay
        first = self.steps
        self.steps += k
        self.t = self.steps * self.dt
        delay.head = (delay.head + k) % (delay.steps + 1)  # where DelayLine.push would have left it
        new = np.flatnonzero(self.crashed & ~before)
        # the events in the order step() by step() gives them: by step, then reason, then vehicle
        for i in sorted(new, key=lambda i: (self._crash_step[i], self.crash_reason[i], i)):
            reason = CrashReason(int(self.crash_reason[i]))
            self.events.append(SimEvent((first + int(self._crash_step[i]) + 1) * self.dt, int(i),
                                        f"crash:{reason.name.lower()}", reason.message))

    # ----------------------------------------------------------------------------------------
    def measure(self) -> tuple[np.ndarray, np.ndarray]:
        """Noisy, delayed position (N, 3) m and velocity (N, 3) m/s."""
        return measure(self.delay.delayed(), self.sensor, self.measurement_noise.next())

    def landed(self, total_thrust: np.ndarray | None = None) -> np.ndarray:
        """On the ground with a collective thrust below the weight (N,) bool; ``total_thrust`` (N,) N if
        the caller has it (the rotor thrusts summed), else computed."""
        total = dyn.rotor_thrusts(self.x, self.params).sum(axis=1) if total_thrust is None else total_thrust
        return self.on_ground & (total < self.params.mass * dyn.GRAVITY)

    def battery_voltage(self, total_thrust: np.ndarray | None = None) -> np.ndarray:
        """Terminal voltage (N,) V under the present load; ``total_thrust`` as for :meth:`landed`."""
        total = dyn.rotor_thrusts(self.x, self.params).sum(axis=1) if total_thrust is None else total_thrust
        return self.profile.battery.voltage(self.charge_used, total, self.voltage_sag)
