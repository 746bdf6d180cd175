"""The closed loop: setpoint tables flown by N simulated vehicles with an outer loop on the "ground".

Timing as on a real link: the outer loop runs at ``control_rate_hz`` on the (noisy, delayed)
measurements, its attitude command is held (zero-order hold) over the physics steps between two
loop ticks, and the inner loop and RK4 run at ``physics_rate_hz``. The vehicles start hovering
at the first setpoint (the executor's take-off is not part of this loop).

:func:`fly_batch` is the one loop (vehicle i flies table i). :func:`fly` flies one table with N
vehicles through it and returns a :class:`SimResult` of arrays (vehicle axis first), with the
trajectories when ``record`` is set (a batch of hundreds of long flights would not fit in memory
otherwise) and the metrics of :mod:`flightops.sim.metrics` always;
:func:`flightops.sim.multi.fly_tables` flies N tables through it for the Monte Carlo studies.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Callable, Sequence

import numpy as np

from flightops.control.mission_design import MissionDesignInputs, mission_design
from flightops.control.nlhinf import NLHinfBatch, NLHinfDesign, default_limits
from flightops.control.pid import PIDBatch, PIDGains
from flightops.setpoints import SetpointTable
from flightops.sim.fast_loop import CompiledLoop
from flightops.sim.metrics import MetricsAccumulator, SimMetrics, target_positions
from flightops.sim.obstacles import (ELLIPSE_COLUMNS, TrueObstacle, collisions, contacts, ellipse_row,
                                     nominal_obstacles, true_obstacles)
from flightops.sim.randomness import vehicle_rngs
from flightops.sim.recording import RECORDED, Recorder, Recording
from flightops.sim.uncertainty import UncertaintyModel, VehicleSample
from flightops.sim.vehicles import CrashReason, SimEvent, VehicleBatch
from flightops.vehicle import dynamics as dyn
from flightops.vehicle import fast_step
from flightops.vehicle.profiles import VehicleProfile

CONTROLLERS = ("nlhinf", "pid")
#: Default hover before the mission clock starts, s (see :func:`fly`).
LEAD_IN = 5.0
#: recorded arrays a :class:`SimResult` holds once (T, ...) for all vehicles: they fly one table
SHARED = ("setpoint_position", "setpoint_velocity", "setpoint_acceleration", "setpoint_yaw", "setpoint_target")
RESULT_FIELDS = ("time", *RECORDED)


@dataclass(frozen=True)
class SimResult:
    """A simulated flight of N vehicles. Time axis T at the control rate.

    time (T,) s; position, velocity (N, T, 3) true, m and m/s; quaternion (N, T, 4) w, x, y, z;
    body_rates (N, T, 3) rad/s; motor_thrusts (N, T, 4) N; battery_voltage (N, T) V;
    measured_position, measured_velocity (N, T, 3); setpoint_position/velocity/acceleration
    (T, 3), setpoint_yaw (T,), setpoint_target (T,) int (-1 while travelling); command_roll/pitch/yaw
    (N, T) rad, command_thrust (N, T) N, command_force (N, T, 3) N; error, estimate (N, T, 9) (see
    AttitudeCommand). Trajectory fields are None when the flight was not recorded. events: what
    happened; metrics: the figures.
    """

    controller: str
    profile: str
    seed: int
    n: int
    physics_rate_hz: float
    control_rate_hz: float
    gamma: float | None
    gamma_opt: float | None
    time: np.ndarray | None
    position: np.ndarray | None
    velocity: np.ndarray | None
    quaternion: np.ndarray | None
    body_rates: np.ndarray | None
    motor_thrusts: np.ndarray | None
    battery_voltage: np.ndarray | None
    measured_position: np.ndarray | None
    measured_velocity: np.ndarray | None
    setpoint_position: np.ndarray | None
    setpoint_velocity: np.ndarray | None
    setpoint_acceleration: np.ndarray | None
    setpoint_yaw: np.ndarray | None
    setpoint_target: np.ndarray | None
    command_roll: np.ndarray | None
    command_pitch: np.ndarray | None
    command_yaw: np.ndarray | None
    command_thrust: np.ndarray | None
    command_force: np.ndarray | None
    error: np.ndarray | None
    estimate: np.ndarray | None
    events: tuple[SimEvent, ...]
    metrics: SimMetrics
    obstacles: tuple[tuple[TrueObstacle, ...], ...]

    def recording(self, i: int) -> Recording:
        """Vehicle ``i``'s recorded flight (views, not copies)."""
        if self.time is None:
            raise ValueError("the flight was not recorded (fly(..., record=True))")
        own = {name: getattr(self, name) if name in SHARED else getattr(self, name)[i] for name in RECORDED}
        return Recording(time=self.time, thrust=own["motor_thrusts"].sum(axis=1), **own)


class CollisionChecker:
    """Collision tests of N vehicles, each against its own true obstacles: bounding boxes, then the exact
    test of :func:`~flightops.sim.obstacles.collisions` (for a fitted ellipse compiled,
    :func:`~flightops.sim.obstacles.contacts`, with its arithmetic: the same answer)."""

    def __init__(self, obstacle_sets: list[tuple[TrueObstacle, ...]], radius: float):
        self.sets = obstacle_sets
        self.radius = radius
        k = max((len(s) for s in obstacle_sets), default=0)
        self.boxes = np.full((len(obstacle_sets), k, 6), np.nan)  # xmin, ymin, xmax, ymax, top, floor
        self.ellipses = np.zeros((len(obstacle_sets), k, len(ELLIPSE_COLUMNS)))
        for i, s in enumerate(obstacle_sets):
            for j, o in enumerate(s):
                lo, hi = o.polygon.min(axis=0) - radius, o.polygon.max(axis=0) + radius
                self.boxes[i, j] = [lo[0], lo[1], hi[0], hi[1], o.top, o.floor if o.floor > 0.0 else -np.inf]
                self.ellipses[i, j] = ellipse_row(o)
        self.active = k > 0
        #: every obstacle in reach a fitted ellipse: the test needs no Python (flightops.sim.fast_loop)
        self.compiled = bool(np.all(self.ellipses[..., 0][~np.isnan(self.boxes[..., 0])] == 1.0))

    def check(self, positions: np.ndarray) -> np.ndarray:
        hit = np.zeros(positions.shape[0], dtype=bool)
        if not self.active:
            return hit
        if fast_step.AVAILABLE:
            pending = np.zeros(self.boxes.shape[:2], dtype=bool)
            contacts(0, len(hit), positions, self.boxes, self.ellipses, self.radius, hit, pending, True)
        else:
            p = positions[:, None, :]
            b = self.boxes
            with np.errstate(invalid="ignore"):
                pending = ((p[..., 0] >= b[..., 0]) & (p[..., 0] <= b[..., 2]) & (p[..., 1] >= b[..., 1])
                           & (p[..., 1] <= b[..., 3]) & (p[..., 2] < b[..., 4]) & (p[..., 2] > b[..., 5]))
        for i, j in zip(*np.nonzero(pending)):
            if collisions((self.sets[i][j],), positions[i:i + 1], self.radius)[0]:
                hit[i] = True
        return hit


def make_outer_loop(controller: str, profile: VehicleProfile, n: int, rate_hz: float, max_tilt: float | None = None,
                    design: NLHinfDesign | None = None, gains: PIDGains | None = None):
    """The batch outer loop called ``controller`` ("nlhinf" or "pid")."""
    limits = default_limits(profile) if max_tilt is None else default_limits(profile, max_tilt)
    if controller == "nlhinf":
        return NLHinfBatch(profile, n, rate_hz, design, limits)
    if controller == "pid":
        return PIDBatch(profile, n, rate_hz, gains, limits)
    raise ValueError(f"unknown controller {controller!r}: expected one of {CONTROLLERS}")


def heading(batch: VehicleBatch) -> np.ndarray:
    """The vehicles' yaw (rad, (N,)) as the attitude estimate gives it (the true attitude: its error is small)."""
    return dyn.euler_from_quaternion(batch.x[:, dyn.QUAT])[:, 2]


#: control steps of setpoints evaluated at once per table
CHUNK = 512
#: the most control ticks one compiled call flies (flightops.sim.fast_loop.CompiledLoop.periods)
TICKS_PER_CALL = 100


@dataclass(frozen=True)
class SetpointArrays:
    """Setpoints at M times: position, velocity, acceleration (M, 3), yaw (M,), target (M,) int."""

    position: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray
    yaw: np.ndarray
    target: np.ndarray


def setpoints_at(table: SetpointTable, times: np.ndarray) -> SetpointArrays:
    """:meth:`SetpointTable.at` at many times (s, (M,)), with its arithmetic, element for element.

    Linear interpolation between samples; the first sample before the start; past the end the
    last position at rest (zero velocity and acceleration) and the last yaw. The operations are
    those of ``at`` in the same order, so the results are bit-identical to calling it per time.
    """
    t = np.asarray(times, dtype=float)
    n = len(table)
    end = t >= table.t[-1]
    s = t * table.meta.rate_hz
    k = np.minimum(np.floor(s), n - 2).astype(np.int64)
    w = s - k
    start = t <= 0.0
    k[start] = 0
    w[start] = 0.0
    k = np.clip(k, 0, max(n - 2, 0))
    b = np.minimum(k + 1, n - 1)
    ww = w[:, None]

    def mix(v: np.ndarray) -> np.ndarray:
        va = v[k]
        return va + ww * (v[b] - va)

    position = mix(table.position)
    velocity = mix(table.velocity)
    acceleration = mix(table.acceleration)
    ya = table.yaw[k]
    yaw = ya + w * (np.mod(table.yaw[b] - ya + math.pi, 2.0 * math.pi) - math.pi)
    target = np.asarray(table.target)[k].astype(np.int64)
    if end.any():
        position[end] = table.position[-1]
        velocity[end] = 0.0
        acceleration[end] = 0.0
        yaw[end] = table.yaw[-1]
        target[end] = int(table.target[-1])
    return SetpointArrays(position, velocity, acceleration, yaw, target)


def control_steps(table: SetpointTable, control_rate_hz: float, settle_time: float = 0.0) -> int:
    """Control steps a table is flown for (from mission time 0 to its end plus ``settle_time``, s)."""
    return int(np.floor((table.duration + settle_time) * control_rate_hz + 1e-9)) + 1


@dataclass(frozen=True)
class BatchFlight:
    """What :func:`fly_batch` returns: N vehicles, vehicle i flying table i.

    metrics : the figures of every vehicle at the last control step (N rows).
    ends (N,) int : control steps of each vehicle's own flight (its table plus the settle time).
    early : vehicle -> its figures (one row) taken at its own last step, for those that end before
        the batch does (later steps change the accumulator).
    events : everything that happened, on the mission clock (the lead-in before 0).
    obstacles : each vehicle's true obstacles; samples : each vehicle's drawn parameters.
    gamma, gamma_opt : the NLH∞ design's attenuation (None for the PID).
    positions (N, T, 3) m : true positions at the control rate, if kept; recorder : the trajectories, if recorded.
    """

    metrics: SimMetrics
    ends: np.ndarray
    early: dict[int, SimMetrics]
    events: tuple[SimEvent, ...]
    obstacles: tuple[tuple[TrueObstacle, ...], ...]
    samples: tuple[VehicleSample, ...]
    gamma: float | None
    gamma_opt: float | None
    positions: np.ndarray | None
    recorder: Recorder | None

    def vehicle_metrics(self, i: int) -> SimMetrics:
        """Vehicle ``i``'s figures (one row) at the end of its own flight."""
        return self.early[i] if i in self.early else self.metrics.vehicle(i)


def fly_batch(tables: Sequence[SetpointTable], profile: VehicleProfile, rngs: Sequence[np.random.Generator],
              controller: str = "nlhinf", uncertainty: UncertaintyModel | None = None,
              physics_rate_hz: float = 500.0, control_rate_hz: float = 100.0, obstacles=None,
              arrival_distance: float = 0.3, dwell: float = 1.0, max_tilt: float | None = None,
              record: bool = False, settle_time: float = 0.0, design: NLHinfDesign | None = None,
              gains: PIDGains | None = None, stop_on_collision: bool = False, lead_in: float = LEAD_IN,
              targets: tuple[np.ndarray, np.ndarray] | None = None, keep_positions: bool = False,
              progress: Callable[[float], None] | None = None, threads: int = 1) -> BatchFlight:
    """The closed loop: table i flown by vehicle i (generator ``rngs[i]``), all in one batch.

    :func:`fly` (one table, N vehicles) and :func:`flightops.sim.multi.fly_tables` (N tables)
    are its two front ends. The tables may differ in length: the batch runs to the longest; after
    its own end a vehicle holds its last setpoint at rest (what :meth:`SetpointTable.at` gives
    past the end) and keeps flying, but its figures are taken at its own end (``early``), so what
    the others do later changes nothing of its own. Every operation is row by row, so vehicle i's
    figures are bit for bit those of the same table and generator flown alone.

    Parameters
    ----------
    tables : one setpoint table per vehicle (mission time from 0 each; the same object may repeat).
    profile : the vehicle profile (nominal; ``uncertainty`` perturbs it per vehicle).
    rngs : one generator per vehicle; vehicle i draws everything from ``rngs[i]`` alone.
    controller : "nlhinf" (then ``design`` is required) or "pid" (``gains``, default the PID's).
    uncertainty : Table I sampling (None: nominal vehicle, no disturbance, no noise).
    physics_rate_hz, control_rate_hz : Hz; the physics steps per loop tick must be a whole number.
    obstacles : the mission's prior obstacles (``MissionSpec.obstacles``), shared: each vehicle draws
        its own truth from them (nominal ones without uncertainty); None: no collision checks.
    arrival_distance, dwell : d_arv (m) and delta t_DA (s) of eq. 4 for the accumulator's targets.
    max_tilt : tilt limit of the outer loop, rad (default 25°).
    record : keep the trajectories (:class:`~flightops.sim.recording.Recorder`).
    settle_time : s flown holding each table's last setpoint.
    stop_on_collision : a vehicle that touches a true obstacle crashes (:attr:`CrashReason.COLLISION`).
    lead_in : s hovered at each table's first setpoint, with the outer loop running, before the
        mission clock starts (not recorded, not in the metrics). A real flight takes off and
        hovers before its mission; without it every Table I disturbance would switch on at
        mission time 0 against integrators at zero (a 0.13 N·m torque step pitches the paper
        vehicle 20° before its rate integrator catches up), a transient no real mission starts with.
    targets : (ids (K,), positions (K, 3) m) every vehicle's accumulator checks by eq. 4 while flying
        (:func:`~flightops.sim.metrics.target_positions` of a shared table); None: none.
    keep_positions : keep the true positions at the control rate (``positions``).
    progress : called now and then with the fraction of the control steps done (0..1).
    threads : threads of the compiled physics step (a speed setting: the numbers do not depend on it).
    """
    n = len(tables)
    if len(rngs) != n:
        raise ValueError(f"{len(rngs)} generators for {n} tables")
    ratio = physics_rate_hz / control_rate_hz
    substeps = int(round(ratio))
    if substeps < 1 or abs(ratio - substeps) > 1e-9:
        raise ValueError("physics_rate_hz must be a whole multiple of control_rate_hz")
    dt_c = 1.0 / control_rate_hz
    ends = np.array([control_steps(tb, control_rate_hz, settle_time) for tb in tables])  # steps per vehicle
    total = int(ends.max())
    first = _setpoints(tables, np.zeros(1))
    p_first, v_first, yaw_first = first.position[0], first.velocity[0], first.yaw[0]
    batch = VehicleBatch(profile, list(rngs), dyn.hover_state(profile, p_first, n, yaw_first, mass=None),
                         physics_rate_hz, uncertainty, threads=threads)
    # hover at the vehicle's own (perturbed) mass: rotors at its hover speed
    batch.x[:, dyn.ROTORS] = np.sqrt(batch.params.mass * dyn.GRAVITY / 4.0 / profile.rotors.thrust_coefficient)[:, None]
    batch.motors_on[:] = True
    if obstacles:
        model = uncertainty or UncertaintyModel.none()
        perturb = model.name != "none"
        sets = [true_obstacles(obstacles, r) if perturb else nominal_obstacles(obstacles) for r in batch.obstacle_rngs]
    else:
        sets = [() for _ in range(n)]
    checker = CollisionChecker(sets, profile.body_radius)
    outer = make_outer_loop(controller, profile, n, control_rate_hz, max_tilt, design, gains)
    p0, v0 = batch.measure()
    outer.reset(0.0, p0, v0, p_first, v_first)
    if isinstance(outer, NLHinfBatch) and outer.engine == "compiled" and batch.engine == "compiled":
        loop = CompiledLoop(batch, outer)  # a control period in one compiled call
    else:
        loop = StepwiseLoop(batch, outer)
    loop.start(p0, v0)
    still = np.zeros((n, 3))
    ticks = int(round(lead_in * control_rate_hz))
    for j in range(ticks):
        loop.period(substeps if j else 0, p_first, still, still, yaw_first)
    ids, positions = targets if targets is not None else (np.zeros(0, dtype=int), np.zeros((0, 3)))
    acc = MetricsAccumulator(n, dt_c, ids, positions, arrival_distance, dwell, checker.active)
    flown = np.zeros((n, total, 3)) if keep_positions else None
    rec = Recorder(n, total) if record else None
    early: dict[int, SimMetrics] = {}
    chunk: SetpointArrays | None = None
    chunk_start = 0
    report_every = max(1, total // 100)
    # several ticks per compiled call where nothing but the metrics and the true positions is kept per tick
    fused = (isinstance(loop, CompiledLoop) and rec is None and not stop_on_collision
             and (checker.compiled or not checker.active))
    k = 0
    while k < total:
        j = k - chunk_start
        if chunk is None or j >= CHUNK:
            chunk_start, j = k, 0
            chunk = _setpoints(tables, np.arange(k, k + min(CHUNK, total - k)) * dt_c)
        steps = substeps if (k or ticks) else 0  # the last hold flown first (none at 0 without a lead-in)
        if k == 0:
            lead_time = (batch.steps + steps) * batch.dt  # mission time 0 on the physics clock
        if fused and steps:
            later = ends[ends > k]  # a block ends where a vehicle's flight does (its figures are taken there)
            count = int(min(total, chunk_start + len(chunk.yaw), k + TICKS_PER_CALL, later.min(initial=total))) - k
            sl = slice(j, j + count)
            loop.periods(count, steps, chunk.position[sl], chunk.velocity[sl], chunk.acceleration[sl], chunk.yaw[sl],
                         checker, acc, flown, k, dt_c)
        else:
            count = 1
            _tick(k, k * dt_c, steps, loop, batch, checker, stop_on_collision, acc, flown, rec, chunk, j)
        last = k + count - 1
        done = np.flatnonzero(ends == last + 1)
        if done.size and last < total - 1:
            snapshot = acc.result(batch.crashed, batch.crash_reason)
            early.update((int(i), snapshot.vehicle(int(i))) for i in done)
        if progress is not None and (last // report_every != (k - 1) // report_every or last == total - 1):
            progress((last + 1) / total)
        k += count
    return BatchFlight(metrics=acc.result(batch.crashed, batch.crash_reason), ends=ends, early=early,
                       events=tuple(replace(e, t=e.t - lead_time) for e in batch.events), obstacles=tuple(sets),
                       samples=tuple(batch.samples), gamma=getattr(outer, "gamma", None),
                       gamma_opt=getattr(outer, "gamma_opt", None), positions=flown, recorder=rec)


def _tick(k: int, t: float, steps: int, loop, batch: VehicleBatch, checker: CollisionChecker, stop_on_collision: bool,
          acc: MetricsAccumulator, flown, rec, chunk: SetpointArrays, j: int) -> None:
    """Tick ``k`` (mission time ``t`` s) of :func:`fly_batch`: the last hold's ``steps`` flown and the outer
    loop's step (``loop.period``), then the collision test, the metrics and the recording of the state."""
    pos_d, vel_d, acc_d, yaw_d = chunk.position[j], chunk.velocity[j], chunk.acceleration[j], chunk.yaw[j]
    cmd, error, estimate = loop.period(steps, pos_d, vel_d, acc_d, yaw_d)
    x = batch.x
    hit = checker.check(x[:, :3]) if checker.active else None
    if hit is not None and stop_on_collision and hit.any():
        batch.crash(hit, CrashReason.COLLISION)
    flown_attitude = dyn.euler_from_quaternion(x[:, dyn.QUAT])
    acc.add(t, x[:, :3], pos_d, dyn.tilt_angle(x[:, dyn.QUAT]), cmd.force, cmd.roll, cmd.pitch, cmd.thrust, hit,
            flown_attitude[:, 0], flown_attitude[:, 1])
    if flown is not None:
        flown[:, k] = x[:, :3]
    if rec is not None:
        rec.add(k, t, batch, loop.position, loop.velocity, pos_d, vel_d, acc_d, yaw_d, chunk.target[j], cmd, error,
                estimate)


class StepwiseLoop:
    """A control period as separate calls (any outer loop, any engine): the held command flown
    (``VehicleBatch.advance``), measured, the outer loop's step, its command held (``set_attitude``);
    what :class:`~flightops.sim.fast_loop.CompiledLoop` does in one compiled call, with its interface."""

    def __init__(self, batch: VehicleBatch, outer):
        self.batch, self.outer = batch, outer
        self.position = self.velocity = None

    def start(self, position: np.ndarray, velocity: np.ndarray) -> None:
        """The first measurement (N, 3) m and m/s."""
        self.position, self.velocity = position, velocity

    def period(self, steps: int, pos_d, vel_d, acc_d, yaw_d):
        """``steps`` physics steps, then the outer loop's step for the setpoints: (command, error, estimate)."""
        batch = self.batch
        if steps:
            batch.advance(steps)
            self.position, self.velocity = batch.measure()
        cmd, error, estimate = self.outer.update(self.position, self.velocity, pos_d, vel_d, acc_d, yaw_d,
                                                 heading(batch))
        batch.set_attitude(cmd.roll, cmd.pitch, cmd.yaw, 0.0, True, cmd.thrust, mask=~batch.crashed)
        return cmd, error, estimate


def _setpoints(tables: Sequence[SetpointTable], times: np.ndarray) -> SetpointArrays:
    """Setpoints of every table at ``times`` (s, (M,)): arrays (M, N, ...); a repeated table is evaluated once."""
    once: dict[int, SetpointArrays] = {}
    for tb in tables:
        if id(tb) not in once:
            once[id(tb)] = setpoints_at(tb, times)
    parts = [once[id(tb)] for tb in tables]
    return SetpointArrays(position=np.stack([p.position for p in parts], axis=1),
                          velocity=np.stack([p.velocity for p in parts], axis=1),
                          acceleration=np.stack([p.acceleration for p in parts], axis=1),
                          yaw=np.stack([p.yaw for p in parts], axis=1),
                          target=np.stack([p.target for p in parts], axis=1))


def fly(table: SetpointTable, profile: VehicleProfile, controller: str = "nlhinf", n: int = 1, seed: int = 0,
        uncertainty: UncertaintyModel | None = None, physics_rate_hz: float = 500.0, control_rate_hz: float = 100.0,
        obstacles=None, arrival_distance: float = 0.3, dwell: float = 1.0, max_tilt: float | None = None,
        record: bool = True, settle_time: float = 0.0, design: NLHinfDesign | None = None,
        gains: PIDGains | None = None, rngs: list[np.random.Generator] | None = None,
        stop_on_collision: bool = False, lead_in: float = LEAD_IN) -> SimResult:
    """Fly ``table`` with N vehicles (vehicle i uses ``vehicle_rng(seed, i)`` unless ``rngs`` is given).

    :func:`fly_batch` of N copies of ``table``, with its parameters (``record`` here defaults to
    True) but for ``n`` and ``seed`` (the vehicles, unless ``rngs`` is given) and ``design``
    (default :func:`~flightops.control.mission_design.mission_design` of the
    table's mission: its acceleration limit and d_arv, ``arrival_distance`` where the file has none). The targets (eq. 4) are the table's, counted
    by the streaming accumulator (:class:`~flightops.sim.metrics.MetricsAccumulator`).
    """
    if rngs is None:
        rngs = vehicle_rngs(seed, n)
    n = len(rngs)
    if controller == "nlhinf" and design is None:
        design = mission_design(profile, control_rate_hz, MissionDesignInputs.of_table(table, arrival_distance))
    flight = fly_batch([table] * n, profile, rngs, controller, uncertainty, physics_rate_hz, control_rate_hz,
                       obstacles, arrival_distance, dwell, max_tilt, record, settle_time, design, gains,
                       stop_on_collision, lead_in, targets=target_positions(table))
    if flight.recorder is not None:
        fields = flight.recorder.arrays()
        for name in SHARED:  # the same table for every vehicle: one row of setpoints
            fields[name] = fields[name][0]
    else:
        fields = dict.fromkeys(RESULT_FIELDS)
    return SimResult(controller=controller, profile=profile.name, seed=seed, n=n, physics_rate_hz=physics_rate_hz,
                     control_rate_hz=control_rate_hz, gamma=flight.gamma, gamma_opt=flight.gamma_opt,
                     events=flight.events, metrics=flight.metrics, obstacles=flight.obstacles, **fields)
