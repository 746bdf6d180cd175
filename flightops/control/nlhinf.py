"""The cascade NLH∞ outer loop of eq. 25-29, discrete-time at the loop rate, batch-first.

The desired force (eq. 28, with the nominal parameters m̂, K̂_xi)::

    f = m̂ (xi_dd_d + u) + K̂_xi xi_dot_meas + m̂ g e_z

cancels the known terms and adds the robust term ``u`` of the H∞ synthesis
(:mod:`flightops.control.hinf`), a function of the estimate ``x̂`` of ``[∫(xi-xi_d), xi-xi_d,
xi_dot-xi_dot_d, inner-loop deviation states]`` from the estimator of eq. 29, driven by the
noisy position and velocity. (Eq. 28 as printed writes ``K_p e_dot + K_d e_dot + K_I ∫e_dot``, a
typesetting slip for ``K_p e + K_d e_dot + K_I ∫e``.)

Default design (:meth:`NLHinfDesign.for_profile`): every weight is a physical size, none tuned.

- e_max: the tracking error the mission tolerates (every flight of a mission, flown or simulated,
  uses d_arv / 3 but at least 0.1 m, :mod:`flightops.control.mission_design`: eq. 4 asks the vehicle to stay within
  d_arv of a target for delta t_DA; default 0.1 m).
- u_max: what the command envelope leaves the robust term: ``g tan(15°)`` (the paper's Fig. 13
  range for the commands) minus the mission's acceleration limit, which the feed-forward may spend.
  Vertically: the thrust error of Table I's ±30 % mass, 0.3 g.
- the time scale ``w = sqrt(u_max / e_max)`` sets the velocity (e w) and integral (4 e / w) maxima.
- the disturbance: Table I's force as an acceleration, (0.5 + 2 x 0.3) N / 0.75 kg (plus 0.3 g
  vertically), slowly varying (2 s, the gusts' correlation time); Table I's torque
  (0.05 + 2 x 0.05) N·m, scaled to the profile's inertia as the simulator scales it.
- the noise: the profile's sensor standard deviations (per sample, at the loop rate). Measured
  on the paper vehicle, the noise moves the commanded tilt by 1-2° at its peaks; the estimator's
  bandwidth is set by the disturbance-to-noise ratio, not by hand.
- the control-rate weight at the inner loop's -3 dB bandwidth (9.4 rad/s for the paper vehicle):
  commands faster than the attitude loop can follow are penalised.
- gamma = 1.2 x the bisection optimum (at the optimum the estimator gain is infinite).

The tilt envelope (15°) the weights were made for is enforced on the force direction, vertical
first (:func:`~flightops.control.command.force_to_attitude`): with the planner's acceleration
steps (jumps of up to 2.5 m/s² between segments) the unconstrained design commands brief kicks
to ~21° (nominal paper_sil); clipped at 15° the tracking is nearly unchanged (ISE +10 %).

**Envelope release** (not in the paper). A vehicle whose disturbance needs nearly all of the 15°
just to hover cannot also follow the plan inside it: one Table I vehicle (mass -29 %, a 1.34 N
push, 14.4° to hover) drifted 48 m with its command pinned at 15° in the right direction. A
vehicle more than ``envelope_release`` x e_max (0.5 m by default) off its setpoint may therefore
tilt up to the mission's own limit (``vehicle.max_tilt``) until it is back within 2 e_max. That
vehicle then stays within 0.95 m. Not for a spinning vehicle (heading turning faster than
``SPIN_RATE``, a yaw torque beyond the rotors' authority): its tilt loop resonates near this
loop's crossover (see the spin compensation below), and released, one such vehicle of 500 crashed. On paper_sil, 50 Table I seeds:
ISE x+y p90 2.43 -> 2.00 m²s, max error p90 0.73 -> 0.64 m, collisions unchanged, and 82 % of
the seeds (was 100 %) keep their commands within ±15° (``tools/compare_controllers.py``; Fig. 13
of the Monte Carlo reports the share). A release at 3 e_max tracked a little better (p90 1.91)
but kept only 56 % within ±15°. An earlier try, widening the envelope by each vehicle's steady
push, was worse on every figure.

**Spin compensation** (not in the paper, which has no yaw in its design). A vehicle whose yaw
torque exceeds the rotors' authority spins (12 of 500 robustness samples on paper_sil, 1.5-6.5
rad/s), and its body-frame attitude loop, seen from the world, has a slow lightly damped mode
inside this loop's crossover: designed for a still vehicle, the loop is unstable from about 3
rad/s, and 4 of the 500 crashed. Their horizontal force is therefore filtered by ``K_r = G_0 /
G_r`` (:mod:`flightops.control.spin`, r the measured heading's rate), so that they deliver what
eq. 28-29 expect of a still vehicle; the estimator and the anti-windup keep the unfiltered force.
Robustness study, paper_sil, 500 runs, seed 0: crashes 4 -> 0; the 12 spinning vehicles: 4 -> 0
crashes, 6 -> 0 collisions, 4 -> 9 successes, max error median 3.3 -> 0.34 m (worst 3.2 m, a
vehicle with a 0.96 N push); the other 488 flown: ISE x+y p50/p90/p99 1.94/2.77/9.20 m²s and max
error p50/p90/p99 0.32/0.47/0.76 m, unchanged (466 bit for bit; 22 turned faster than 1 rad/s for a
while: ISE -13 % to +2 %, median -0.07 %).

Discretisation (:func:`discretise`): the estimator is integrated exactly over one period with the
applied control held (zero-order hold, as the link holds it), the measurement taken as linear
between samples (first-order hold: the newest sample enters the control computed from it, no
sample of delay) and the setpoint's jerk constant over the period; the hold's own average delay
(half a period) is part of the inner-loop model. The control fed back into the estimator is the
one actually applied after saturation, so the estimate stays consistent when the tilt or thrust
limit cuts the command. Anti-windup is conditional: on a saturated axis the integral of the
measured error, and the rate of the robust term where that is a state, stop only when they would
drive the command further past its limit, and run when they lead it back (stopping them both ways
let full thrust hold while the drag feed-forward grew with the climb: every profile flew away from
a fall caught 0.3 m low, 50-140 m in 5 s; ``tests/test_hinf.py``). The integral is bounded by
``integral_limit``, and what it does not take is taken out of the estimator's copy of it too (a
reset of both), so the estimate of the error stays the measured one.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np
from scipy.linalg import expm

from flightops.angles import wrap_angle
from flightops.control import fast_nlhinf
from flightops.control.command import (YAW_LEAD, AttitudeBatch, AttitudeCommand, Limits, bounded_yaw,
                                      force_to_attitude, setpoint_arrays)
from flightops.control.hinf import HinfController, HinfWeights, synthesise
from flightops.control.inner_model import InnerModel, hold_delay, horizontal_model, vertical_model
from flightops.control.spin import KEYS, RATE_LIMIT, RATE_STEP, SpinCompensator
from flightops.setpoints import Setpoint
from flightops.vehicle import fast_step, table1
from flightops.vehicle.dynamics import row_times_matrix
from flightops.vehicle.profiles import GRAVITY, VehicleProfile


#: The tilt the commands should stay within (the paper's Fig. 13: ±15°), rad.
COMMAND_TILT = float(np.radians(15.0))
#: A vehicle turning faster than this (rad/s) is spinning: the envelope is not released for it.
SPIN_RATE = 1.0
#: The tracking error the design tolerates by default, m.
DEFAULT_POSITION_TOLERANCE = 0.1
#: Table I's disturbance force as an acceleration: (0.5 N + 2 x 0.3 N) / 0.75 kg (the simulator scales
#: the force with the vehicle's mass, so the same acceleration holds for every profile), m/s^2.
TABLE1_ACCELERATION = (table1.FORCE_MEAN + 2 * table1.FORCE_SIGMA) / table1.PAPER_MASS
#: Table I's disturbance torque, 0.05 N·m + 2 x 0.05 N·m, for the paper vehicle (Ixx = 4e-3 kg·m^2), N·m.
TABLE1_TORQUE = table1.TORQUE_MEAN + 2 * table1.TORQUE_SIGMA
_PAPER_IXX = table1.PAPER_IXX
#: Table I's mass uncertainty: the hover thrust of the nominal mass is off by up to this share of g.
TABLE1_MASS = table1.MASS
#: Correlation time of the slowly varying disturbance (the simulator's gusts, ASSUMED), s.
GUST_TIME_CONSTANT = table1.GUST_TIME_CONSTANT


@dataclass(frozen=True)
class NLHinfDesign:
    """The synthesis inputs: weights and inner-loop models per axis (x and y share), and gamma.

    gamma None: ``gamma_factor`` x the optimum. ``inner_horizontal`` / ``inner_vertical``: the
    inner loop as the outer loop sees it (:mod:`flightops.control.inner_model`); None designs for
    an instantaneous inner loop (the paper's), or for a first-order ``lag`` (s) if that is > 0.
    """

    horizontal: HinfWeights = field(default_factory=HinfWeights)
    vertical: HinfWeights = field(default_factory=HinfWeights)
    gamma: float | None = None
    gamma_factor: float = 1.2
    lag: float = 0.0
    inner_horizontal: InnerModel | None = None
    inner_vertical: InnerModel | None = None
    known_jerk: bool = True  # feed the setpoint's jerk to the estimator (see the module docstring)
    command_tilt: float | None = None  # rad: the tilt envelope the weights were made for, enforced (None: none)
    #: x e_max (the horizontal position_max): a vehicle this far off may tilt up to the mission's limit
    #: until it is back within 2 e_max (None: never; see the module docstring)
    envelope_release: float | None = 5.0
    #: filter the horizontal force of a spinning vehicle so that it flies as a still one
    #: (:mod:`flightops.control.spin`; needs ``inner_horizontal``)
    spin_compensation: bool = True

    def controllers(self) -> tuple[HinfController, HinfController, HinfController]:
        h = synthesise(self.horizontal, self.gamma, self.gamma_factor, self.lag, self.inner_horizontal)
        v = synthesise(self.vertical, self.gamma, self.gamma_factor, self.lag, self.inner_vertical)
        return h, h, v

    @classmethod
    def for_profile(cls, profile: VehicleProfile, rate_hz: float = 100.0, max_acceleration: float | None = None,
                    position_tolerance: float = DEFAULT_POSITION_TOLERANCE, command_tilt: float = COMMAND_TILT,
                    **weights) -> "NLHinfDesign":
        """The default design of ``profile`` at the outer-loop rate ``rate_hz``: physical scalings (module docstring).

        max_acceleration : the largest planned acceleration, m/s^2 (the setpoint file's
            ``max_acceleration``); default half the command budget ``g tan(command_tilt)``.
        position_tolerance : the tracking error the mission tolerates, m (e_max).
        command_tilt : the tilt the commands should stay within, rad (the paper's ±15°).
        weights : overrides of the horizontal :class:`HinfWeights` fields.
        """
        s = profile.sensor
        delay = hold_delay(rate_hz, s.latency)
        inner_h = horizontal_model(profile, delay)
        inner_v = vertical_model(profile, delay)
        budget = GRAVITY * np.tan(command_tilt)
        planned = 0.5 * budget if max_acceleration is None else float(max_acceleration)
        noise = dict(position_noise=max(s.position_sigma, 1e-3), velocity_noise=max(s.velocity_sigma, 5e-3),
                     integral_noise=max(s.position_sigma, 1e-3))
        u_h = max(budget - planned, 0.2 * budget)  # what the plan leaves of the tilt budget (at least a fifth)
        torque = TABLE1_TORQUE * float(profile.inertia[0, 0]) / _PAPER_IXX  # d_eta scaled as the simulator scales it
        h = replace(_bryson(position_tolerance, u_h, inner_h.bandwidth(), TABLE1_ACCELERATION, noise),
                    torque_disturbance=torque)
        u_v = TABLE1_MASS * GRAVITY  # the vertical robust term must cover the mass error: its budget
        v = _bryson(position_tolerance, u_v, inner_v.bandwidth(), TABLE1_ACCELERATION + TABLE1_MASS * GRAVITY, noise)
        if weights:
            h = replace(h, **weights)
        return cls(horizontal=h, vertical=v, inner_horizontal=inner_h, inner_vertical=inner_v,
                   command_tilt=float(command_tilt))


def _bryson(position_max: float, control_max: float, control_bandwidth: float, disturbance: float,
            noise: dict) -> HinfWeights:
    """Bryson maxima of one axis from the tolerated error e and the robust term's budget u.

    They set the loop's time scale ``w = sqrt(u / e)`` (a loop that spends u on an error e
    corrects it in ~1/w), and with it the velocity maximum ``e w`` and the integral maximum
    ``4 e / w`` (an error e held over the loop's settling time 4/w).
    """
    w = np.sqrt(control_max / position_max)
    return HinfWeights(integral_max=4.0 * position_max / w, position_max=position_max, velocity_max=position_max * w,
                       control_max=control_max, control_bandwidth=control_bandwidth, disturbance=disturbance,
                       disturbance_bandwidth=1.0 / GUST_TIME_CONSTANT, **noise)


def default_limits(profile: VehicleProfile, max_tilt: float = np.radians(25.0)) -> Limits:
    """Thrust between 20 % of the weight and 90 % of the largest thrust; tilt limit ``max_tilt`` rad."""
    return Limits(thrust_min=0.2 * profile.weight, thrust_max=0.9 * profile.thrust_max, max_tilt=float(max_tilt))


def discretise(c: HinfController, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The estimator of eq. 29 over one loop period ``dt``, exactly: (Phi, Gamma_u, Gamma_y0, Gamma_y1, Gamma_j).

    ``x̂_k = Phi x̂_k-1 + Gamma_u u_k-1 + Gamma_y0 y_k-1 + Gamma_y1 y_k + Gamma_j j_k``: the applied
    control is held over the period (it is, on the link: zero-order hold), the measurement is
    taken as linear between two samples (first-order hold, so the newest sample ``y_k`` enters
    the estimate the control ``u_k = F x̂_k`` is computed from: no sample of delay), and the
    setpoint's jerk is constant over the period (``j_k = (a_d,k - a_d,k-1) / dt``, exact for the
    piecewise-linear accelerations of the planner's cubic segments).
    """
    p = c.plant
    ns = c.states
    b3 = np.zeros((ns, 1)) if p.B3 is None else p.B3
    held = np.hstack([p.B2, b3])  # u, j: zero-order hold
    ny = c.G.shape[1]
    nh = held.shape[1]
    size = ns + nh + 2 * ny
    m = np.zeros((size, size))
    m[:ns, :ns] = c.estimator_matrix
    m[:ns, ns:ns + nh] = held
    m[:ns, ns + nh:ns + nh + ny] = c.G  # y's value at the start of the period ...
    m[ns + nh:ns + nh + ny, ns + nh + ny:] = np.eye(ny) / dt  # ... plus its slope, through a ramp state
    e = expm(m * dt)
    phi = e[:ns, :ns]
    gamma_u = e[:ns, ns:ns + 1]
    gamma_j = e[:ns, ns + 1:ns + 2]
    ramp_total = e[:ns, ns + nh:ns + nh + ny]  # response to a held y
    ramp_slope = e[:ns, ns + nh + ny:]  # response to y rising linearly from 0 to 1 over dt
    return phi, gamma_u, ramp_total - ramp_slope, ramp_slope, gamma_j


class NLHinfBatch:
    """The NLH∞ outer loop for N vehicles at ``rate_hz``.

    Parameters
    ----------
    profile : nominal parameters (m̂, K̂_xi) come from it, never from the vehicle's true ones.
    n : number of vehicles.
    rate_hz : loop rate, Hz.
    design : synthesis inputs (default :meth:`NLHinfDesign.for_profile` at ``rate_hz``).
    limits : saturation (default :func:`default_limits`).
    integral_limit : bound on |∫e| per axis, m·s.
    engine : ``"compiled"`` (:mod:`flightops.control.fast_nlhinf`, the default where numba is installed:
        what every flight, simulated or real, flies) or ``"numpy"`` (this module's reference). The same
        operations in the same order; they may differ in the last bit where numpy's own transcendental
        functions round differently from the C library's (see :mod:`flightops.control.fast_nlhinf`).
    """

    def __init__(self, profile: VehicleProfile, n: int, rate_hz: float, design: NLHinfDesign | None = None,
                 limits: Limits | None = None, integral_limit: float = 2.0, engine: str | None = None):
        if engine is None:
            engine = "compiled" if fast_step.AVAILABLE else "numpy"
        if engine not in ("compiled", "numpy") or (engine == "compiled" and not fast_step.AVAILABLE):
            raise ValueError(f"engine {engine!r}: expected 'numpy' or (with numba installed) 'compiled'")
        self.engine = engine
        self.profile = profile
        self.n = n
        self.dt = 1.0 / rate_hz
        self.design = design or NLHinfDesign.for_profile(profile, rate_hz=rate_hz)
        self.limits = limits or default_limits(profile)
        self.mission_tilt = float(self.limits.max_tilt)
        if self.design.command_tilt is not None and self.design.command_tilt < self.limits.max_tilt:
            # the design's tilt envelope is a hard limit on the force direction (anti-windup below)
            self.limits = replace(self.limits, max_tilt=self.design.command_tilt)
        self.integral_limit = integral_limit
        self.mass = profile.mass
        self.drag = np.asarray(profile.drag_translational, dtype=float)
        self.axes = self.design.controllers()
        ns = self.states = max(c.states for c in self.axes)  # the vertical axis may have fewer: padded with zeros
        self.Phi = np.zeros((3, ns, ns))
        self.Gu = np.zeros((3, ns))
        self.Gy0 = np.zeros((3, ns, 3))
        self.Gy1 = np.zeros((3, ns, 3))
        self.Gj = np.zeros((3, ns))
        self.F = np.zeros((3, ns))
        # where the robust term u is an estimator state (control-rate weight): its index per axis, else -1
        self.control_index = np.array([-1 if c.plant.control_state is None else c.plant.control_state
                                       for c in self.axes])
        for a, c in enumerate(self.axes):
            k = c.states
            phi, gu, gy0, gy1, gj = discretise(c, self.dt)
            self.Phi[a, :k, :k] = phi
            self.Gu[a, :k] = gu[:, 0]
            self.Gy0[a, :k] = gy0
            self.Gy1[a, :k] = gy1
            self.Gj[a, :k] = gj[:, 0] if self.design.known_jerk else 0.0
            self.F[a, :k] = c.F[0]
        # transposes laid out for row_times_matrix (fixed summation order: batch == single)
        self._phi_t = np.ascontiguousarray(self.Phi.transpose(0, 2, 1))
        self._gy0_t = np.ascontiguousarray(self.Gy0.transpose(0, 2, 1))
        self._gy1_t = np.ascontiguousarray(self.Gy1.transpose(0, 2, 1))
        self.gamma = max(c.gamma for c in self.axes)
        self.gamma_opt = max(c.gamma_opt for c in self.axes)
        self.spin_compensator = (SpinCompensator(self.design.inner_horizontal, n, self.dt)
                                 if self.design.spin_compensation and self.design.inner_horizontal is not None else None)
        self.design_vector = self._design_vector()
        self.reset(0.0, np.zeros((n, 3)), np.zeros((n, 3)))
        if self.engine == "compiled":  # compiled (or loaded from numba's cache) now, not at a real loop's first tick
            self._update_compiled(*[np.zeros((n, 3))] * 5, np.zeros(n), np.zeros(n), rows=np.arange(0))

    def _design_vector(self) -> np.ndarray:
        """The constants of the compiled step (:data:`flightops.control.fast_nlhinf.DESIGN`), each computed
        as this module's numpy step computes it (the tilt's cosine and tangent by numpy's own functions)."""
        limits, release = self.limits, self.design.envelope_release
        releasing = release is not None and self.mission_tilt > limits.max_tilt
        e_max = self.design.horizontal.position_max
        tilts = np.array([limits.max_tilt, self.mission_tilt])
        cos_t, tan_t = np.cos(tilts), np.tan(tilts)
        values = dict(dt=self.dt, integral_limit=self.integral_limit, mass=self.mass, drag_x=self.drag[0],
                      drag_y=self.drag[1], drag_z=self.drag[2], weight=self.mass * GRAVITY, release=float(releasing),
                      release_off=release * e_max if releasing else 0.0, release_back=2.0 * e_max,
                      low_thrust=limits.thrust_min * cos_t[0], tan_tilt=tan_t[0],
                      low_thrust_mission=limits.thrust_min * cos_t[1], tan_tilt_mission=tan_t[1],
                      thrust_max=limits.thrust_max, thrust_max_squared=limits.thrust_max ** 2, yaw_lead=YAW_LEAD,
                      spin_rate=SPIN_RATE, spin_filter=min(1.0, self.dt / 0.5),
                      compensate=float(self.spin_compensator is not None), rate_limit=RATE_LIMIT,
                      rate_step=RATE_STEP, rate_keys=float(KEYS))
        return np.array([float(values[name]) for name in fast_nlhinf.DESIGN])

    def reset(self, t: float, position: np.ndarray, velocity: np.ndarray, setpoint_position=None,
              setpoint_velocity=None) -> None:
        """Zero the integral; start the estimate at the measured error (zero if no setpoint is given)."""
        self.t = t
        self.integral = np.zeros((self.n, 3))
        self.xhat = np.zeros((self.n, 3, self.states))  # (vehicle, axis, [int, e, e_dot, inner..., disturbance])
        if setpoint_position is not None:
            self.xhat[:, :, 1] = np.asarray(position) - setpoint_position
        if setpoint_velocity is not None:
            self.xhat[:, :, 2] = np.asarray(velocity) - setpoint_velocity
        self.u_applied = np.zeros((self.n, 3))
        self.input = np.zeros((self.n, 3))  # what drives the estimator: u, or u_dot where u is a state
        self.saturated = np.zeros((self.n, 3), dtype=bool)
        self.excess = np.zeros((self.n, 3))
        self.released = np.zeros(self.n, dtype=bool)
        self.previous_yaw = None
        self.spin_rate = np.zeros(self.n)
        self.yaw_rate = np.zeros(self.n)
        if getattr(self, "spin_compensator", None) is not None:
            self.spin_compensator.reset(np.ones(self.n, dtype=bool))
        self.previous_y = None
        self.previous_acc = None
        # the compiled step's own copies of what the numpy step keeps as None-or-array
        self._started = self._has_yaw = False
        self._previous_y = np.zeros((self.n, 3, 3))
        self._previous_acc = np.zeros((self.n, 3))
        self._previous_yaw = np.zeros(self.n)

    def update(self, position: np.ndarray, velocity: np.ndarray, pos_d: np.ndarray, vel_d: np.ndarray,
               acc_d: np.ndarray, yaw_d: np.ndarray, yaw_meas: np.ndarray | None = None
               ) -> tuple[AttitudeBatch, np.ndarray, np.ndarray]:
        """One loop step for all vehicles: (command, error (N, 9), estimate (N, 9)).

        position m, velocity m/s (N, 3) measured; pos_d, vel_d, acc_d (N, 3) and yaw_d (N,) the setpoint;
        yaw_meas (N,) rad the measured heading, which bounds the yaw commanded (:func:`bounded_yaw`; None: no bound).
        """
        if self.engine == "compiled":
            return self._update_compiled(position, velocity, pos_d, vel_d, acc_d, yaw_d, yaw_meas)
        e_p = position - pos_d
        e_v = velocity - vel_d
        raw = self.integral + e_p * self.dt
        # conditional integration: frozen only where the error would drive the command further past its limit
        frozen = self.saturated & (self.F[:, 0] * e_p * self.excess > 0.0)
        kept = np.clip(np.where(frozen, self.integral, raw), -self.integral_limit, self.integral_limit)
        # What the integral did not take (frozen on a saturated axis, or clipped) is taken out of the
        # estimator's copy of it too, as a reset of both: otherwise the estimator, whose model keeps
        # integrating e, explains the stalled integral by a smaller e and under-reports the error.
        cut = raw - kept
        self.integral = kept
        y = np.stack([self.integral, e_p, e_v], axis=2)  # (N, 3 axes, 3)
        if self.previous_y is None:
            y0 = y
        else:
            y0 = self.previous_y.copy()
            y0[:, :, 0] -= cut
            self.xhat[:, :, 0] -= cut
        acc_d = np.asarray(acc_d, dtype=float)
        jerk = np.zeros((self.n, 3)) if self.previous_acc is None else (acc_d - self.previous_acc) / self.dt
        xhat = np.empty_like(self.xhat)
        u = np.empty((self.n, 3))
        drive = np.empty((self.n, 3))
        for a in range(3):  # per axis, fixed summation order (batch == single, see dynamics.row_times_matrix)
            xhat[:, a] = (row_times_matrix(self.xhat[:, a], self._phi_t[a]) + self.input[:, a:a + 1] * self.Gu[a]
                          + row_times_matrix(y0[:, a], self._gy0_t[a]) + row_times_matrix(y[:, a], self._gy1_t[a])
                          + jerk[:, a:a + 1] * self.Gj[a])
            feedback = row_times_matrix(xhat[:, a], self.F[a][:, None])[:, 0]
            k = self.control_index[a]
            if k >= 0:  # u is a state: F gives its rate, held over the next period
                u[:, a] = xhat[:, a, k]
                drive[:, a] = feedback
            else:
                u[:, a] = feedback
        self.xhat = xhat
        self.previous_y = y
        self.previous_acc = acc_d.copy()
        m = self.mass
        feedforward = m * acc_d + self.drag * velocity
        feedforward[:, 2] += m * GRAVITY
        force = feedforward + m * u
        limits = self.limits
        release = self.design.envelope_release
        spinning = self._spinning(yaw_meas)
        if release is not None and self.mission_tilt > limits.max_tilt:
            e_max = self.design.horizontal.position_max
            off = np.hypot(e_p[:, 0], e_p[:, 1])
            self.released = ((self.released | (off > release * e_max)) & ~(off < 2.0 * e_max)
                             & ~spinning)
            limits = replace(limits, max_tilt=np.where(self.released, self.mission_tilt, limits.max_tilt))
        yaw_cmd = yaw_d if yaw_meas is None else bounded_yaw(yaw_d, yaw_meas)
        cmd = force_to_attitude(force, yaw_cmd, limits)
        self.u_applied = (cmd.force - feedforward) / m
        self.saturated = cmd.saturated
        self.excess = force - cmd.force  # what the limits cut, signed
        if self.spin_compensator is not None:
            cmd = self._compensate_spin(cmd, yaw_cmd, spinning)
        for a in range(3):
            k = self.control_index[a]
            if k >= 0:
                # The estimator carries the applied (saturated) u, and its rate starts from there. The
                # rate is stopped only where it points further past the limit: stopped both ways, u
                # could never leave a limit the feed-forward keeps moving (full thrust held while the
                # drag term grows with the climb it causes: a fly-away).
                self.xhat[:, a, k] = self.u_applied[:, a]
                into_limit = self.saturated[:, a] & (drive[:, a] * self.excess[:, a] > 0.0)
                self.input[:, a] = np.where(into_limit, 0.0, drive[:, a])
            else:
                self.input[:, a] = self.u_applied[:, a]
        error = np.concatenate([self.integral, e_p, e_v], axis=1)
        estimate = np.concatenate([self.xhat[:, :, 0], self.xhat[:, :, 1], self.xhat[:, :, 2]], axis=1)
        return cmd, error, estimate

    def compiled_arguments(self) -> tuple:
        """The design and state arrays of :func:`flightops.control.fast_nlhinf.outer_block`, from ``design`` to
        ``tab_have`` (its arguments between the inputs and the outputs), in its order."""
        comp = self.spin_compensator
        if comp is None:  # no compensator: empty stand-ins of its state and grid
            state, active = np.zeros((self.n, 1), dtype=complex), np.zeros(self.n, dtype=bool)
            grid = (np.zeros((1, 1, 1), dtype=complex), np.zeros((1, 1), dtype=complex),
                    np.zeros((1, 1), dtype=complex), np.zeros(1, dtype=complex), np.zeros((1, 1), dtype=complex),
                    np.zeros(1, dtype=bool))
        else:
            state, active, grid = comp.state, comp.active, comp.grid
        return (self.design_vector, self.control_index, self.Phi, self.Gu, self.Gy0, self.Gy1, self.Gj, self.F,
                self.integral, self.xhat, self.input, self.u_applied, self.saturated, self.excess, self.released,
                self.spin_rate, self.yaw_rate, self._previous_yaw, self._previous_y, self._previous_acc, state,
                active, *grid)

    def compiled_done(self, used_yaw: bool) -> None:
        """What a compiled step leaves behind for the next one (its flags)."""
        self._started = True
        self._has_yaw = self._has_yaw or used_yaw

    def build_spin_filters(self, need: np.ndarray) -> np.ndarray:
        """Build the spin filters the vehicles of a compiled step asked for (``need`` >= 0); their rows."""
        rows = np.flatnonzero(need >= 0)
        if rows.size:
            self.spin_compensator.build(need[rows])
        return rows

    def _update_compiled(self, position, velocity, pos_d, vel_d, acc_d, yaw_d, yaw_meas, rows=None):
        """:meth:`update` by :func:`flightops.control.fast_nlhinf.outer_step` (of the vehicles ``rows``: all;
        none compiles it without a step). The inputs are copied, so that the compiled function always
        sees the same array types (a broadcast or read-only array would be compiled for again)."""
        n = self.n
        inputs = [np.array(np.broadcast_to(np.asarray(v, dtype=float), (n, 3))) for v in (position, velocity, pos_d,
                                                                                         vel_d, acc_d)]
        yaw_d = np.array(np.broadcast_to(np.asarray(yaw_d, dtype=float), (n,)))
        use_yaw = yaw_meas is not None
        yaw = np.array(np.broadcast_to(np.asarray(yaw_meas, dtype=float), (n,))) if use_yaw else yaw_d
        out = (np.empty(n), np.empty(n), np.empty(n), np.empty(n), np.empty((n, 3)), np.empty((n, 9)),
               np.empty((n, 9)), np.full(n, -1, dtype=np.int64))
        rows = np.arange(n) if rows is None else rows
        if not rows.size:
            fast_nlhinf.outer_step(rows, self._started, self._has_yaw, use_yaw, *inputs, yaw_d, yaw,
                                   *self.compiled_arguments(), *out)
            return None
        while True:
            fast_nlhinf.outer_step(rows, self._started, self._has_yaw, use_yaw, *inputs, yaw_d, yaw,
                                   *self.compiled_arguments(), *out)
            rows = self.build_spin_filters(out[-1])
            if not rows.size:
                break
        self.compiled_done(use_yaw)
        thrust, roll, pitch, yaw_cmd, force, error, estimate, _ = out
        cmd = AttitudeBatch(thrust, roll, pitch, yaw_cmd, force, self.saturated.copy())
        return cmd, error, estimate

    def _compensate_spin(self, cmd: AttitudeBatch, yaw_cmd, spinning: np.ndarray) -> AttitudeBatch:
        """The command of the spinning vehicles through the spin compensator (:mod:`flightops.control.spin`).

        The outer loop's own force (saturated, what its estimator and anti-windup carry) is filtered
        horizontally by K_r, so the spinning vehicle delivers what the design expects of a still one;
        the filtered force is limited to the mission's tilt (K_r may lead the command a little past
        the design's envelope). The other vehicles' commands are untouched.
        """
        comp = self.spin_compensator
        comp.reset(~spinning)
        rows = np.flatnonzero(spinning)
        if rows.size == 0:
            return cmd
        f = cmd.force[rows]
        out = comp.step(rows, self.yaw_rate, f[:, 0] + 1j * f[:, 1])
        g = np.column_stack([out.real, out.imag, f[:, 2]])
        limits = replace(self.limits, max_tilt=self.mission_tilt)
        spun = force_to_attitude(g, np.asarray(yaw_cmd, dtype=float)[rows], limits)
        thrust, roll, pitch, force = cmd.thrust.copy(), cmd.roll.copy(), cmd.pitch.copy(), cmd.force.copy()
        thrust[rows], roll[rows], pitch[rows], force[rows] = spun.thrust, spun.roll, spun.pitch, spun.force
        return replace(cmd, thrust=thrust, roll=roll, pitch=pitch, force=force)

    def _spinning(self, yaw_meas) -> np.ndarray:
        """Which vehicles turn faster than ``SPIN_RATE`` (rad/s), from the measured heading (low-passed, 0.5 s).

        A vehicle whose yaw torque exceeds the rotors' authority spins, and its tilt loop resonates
        near this loop's crossover: the envelope stays closed for it (released, one such vehicle of
        500 went from a rough flight to a crash).
        """
        if yaw_meas is None:
            return np.zeros(self.n, dtype=bool)
        yaw = np.asarray(yaw_meas, dtype=float)
        if self.previous_yaw is not None:
            signed = wrap_angle(yaw - self.previous_yaw) / self.dt
            rate = np.abs(signed)
            self.spin_rate += (rate - self.spin_rate) * min(1.0, self.dt / 0.5)
            self.yaw_rate += (signed - self.yaw_rate) * min(1.0, self.dt / 0.5)
        self.previous_yaw = yaw
        return self.spin_rate > SPIN_RATE


def measured_yaw(yaw_meas) -> np.ndarray | None:
    """A single vehicle's measured yaw as the batch takes it: (1,), or None if it is unknown (None or NaN)."""
    if yaw_meas is None or not np.isfinite(yaw_meas):
        return None
    return np.array([float(yaw_meas)])


class SingleOuterLoop:
    """An :class:`~flightops.control.command.OuterLoop` for one vehicle around a batch loop of size 1.

    The arithmetic is the batch's, so a single run and a batch run of the same vehicle agree.
    """

    def __init__(self, batch):
        if batch.n != 1:
            raise ValueError("SingleOuterLoop wraps a batch of one vehicle")
        self.batch = batch

    def reset(self, t: float, position, velocity, setpoint: Setpoint | None = None) -> None:
        """Restart at the measured state; with ``setpoint``, the estimate starts at the true error
        (without it, at zero error: right on the ground before take-off, wrong for a moving vehicle)."""
        p = np.asarray(position, dtype=float).reshape(1, 3)
        v = np.asarray(velocity, dtype=float).reshape(1, 3)
        if setpoint is None:
            self.batch.reset(t, p, v)
        else:
            self.batch.reset(t, p, v, np.asarray(setpoint.position, dtype=float).reshape(1, 3),
                             np.asarray(setpoint.velocity, dtype=float).reshape(1, 3))

    def update(self, t: float, position_meas, velocity_meas, yaw_meas: float, setpoint: Setpoint) -> AttitudeCommand:
        pos_d, vel_d, acc_d, yaw_d = setpoint_arrays(setpoint, 1)
        cmd, error, estimate = self.batch.update(np.asarray(position_meas, dtype=float).reshape(1, 3),
                                                 np.asarray(velocity_meas, dtype=float).reshape(1, 3),
                                                 pos_d, vel_d, acc_d, yaw_d, measured_yaw(yaw_meas))
        return AttitudeCommand(t=float(t), roll=float(cmd.roll[0]), pitch=float(cmd.pitch[0]), yaw=float(cmd.yaw[0]),
                               yaw_rate=0.0, thrust=float(cmd.thrust[0]), error=error[0], estimate=estimate[0])


def nlhinf_outer_loop(profile: VehicleProfile, rate_hz: float, design: NLHinfDesign | None = None,
                      limits: Limits | None = None) -> SingleOuterLoop:
    """The NLH∞ outer loop of one vehicle (what the executor calls)."""
    return SingleOuterLoop(NLHinfBatch(profile, 1, rate_hz, design, limits))
