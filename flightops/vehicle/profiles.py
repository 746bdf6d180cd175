"""Vehicle profiles: the physical parameters of each quadrotor flightops can simulate or fly.

A :class:`VehicleProfile` carries what the 6-DOF model of eq. 3 needs (mass, inertia with its
cross terms, translational and rotational drag), the rotors (geometry of the X configuration,
thrust and torque coefficients, speed limits, motor time constants), the gains of the onboard
inner attitude loop, the map between newtons and the command a real link carries (Crazyflie
16-bit thrust, PX4 normalised thrust), a battery model, the sensor noise of the usual position
source, and the thresholds of the crash detector.

Frames and units: body FLU (x forward, y left, z up), SI. Rotor ``i`` sits at
``arm_length * (cos a_i, sin a_i, 0)`` with ``a = 45°, -45°, -135°, 135°`` (front-left,
front-right, back-right, back-left, as RotorPy orders them) and its reaction torque about body z
is ``direction_i * torque_ratio * thrust_i``.

Sources are cited beside each figure. Where no source gives a figure (the paper's vehicle has
no published rotor data), the value is marked ASSUMED with the reasoning.
"""

from __future__ import annotations

import functools

import math
import os
from dataclasses import dataclass, field

import numpy as np

from flightops.errors import InputError
from flightops.vehicle import PROFILE_NAMES

#: Gravity, m/s^2 (the value RotorPy and Gazebo use; PX4 uses 9.80665, a 0.03 % difference).
GRAVITY = 9.81

#: Rotor azimuths in the body frame (rad): front-left, front-right, back-right, back-left.
ROTOR_AZIMUTHS = np.deg2rad([45.0, -45.0, -135.0, 135.0])
#: Spin directions: +1 gives a positive (counter-clockwise seen from above) reaction torque.
ROTOR_DIRECTIONS = np.array([1.0, -1.0, 1.0, -1.0])


def _frozen(values, shape=None) -> np.ndarray:
    array = np.array(values, dtype=float)
    if shape is not None:
        array = array.reshape(shape)
    array.flags.writeable = False
    return array


@dataclass(frozen=True)
class RotorSet:
    """Four rotors in X configuration with first-order motor (rotor speed) lag.

    thrust per rotor = ``thrust_coefficient * omega**2`` (N, omega in rad/s); reaction torque =
    ``direction * (torque_ratio * thrust + rotor_inertia * d omega/dt)`` (N·m): the drag torque the
    motor holds against, and the torque that spins the rotor up, both react on the body. The rotor
    speed follows its command with time constant ``time_constant_up`` when speeding up and
    ``time_constant_down`` when slowing down.
    """

    arm_length: float  # m, centre of mass to rotor axis
    thrust_coefficient: float  # N/(rad/s)^2
    torque_ratio: float  # m: yaw reaction torque per newton of thrust (k_m / k_f)
    speed_min: float  # rad/s while armed (idle)
    speed_max: float  # rad/s
    time_constant_up: float  # s
    time_constant_down: float  # s
    rotor_inertia: float = 0.0  # kg·m^2: one rotor with its propeller, about its spin axis

    def spin_reaction(self) -> np.ndarray:
        """Yaw torque on the body per rotor's spin-up (N·m per rad/s^2), shape (4,), signed as the drag torque."""
        return ROTOR_DIRECTIONS * self.rotor_inertia

    @property
    def positions(self) -> np.ndarray:
        """Rotor hub positions in the body frame, m, shape (4, 3)."""
        return np.column_stack([self.arm_length * np.cos(ROTOR_AZIMUTHS), self.arm_length * np.sin(ROTOR_AZIMUTHS),
                                np.zeros(4)])

    @property
    def thrust_max(self) -> float:
        """Largest thrust of one rotor, N."""
        return self.thrust_coefficient * self.speed_max ** 2

    @property
    def thrust_min(self) -> float:
        """Idle thrust of one armed rotor, N."""
        return self.thrust_coefficient * self.speed_min ** 2

    def allocation(self) -> np.ndarray:
        """The mixer of the X configuration: ``[T, tx, ty, tz] = A @ f``, shape (4, 4).

        Row 0 sums the rotor thrusts f (N); rows 1-3 are the body torques (N·m) of ``r_i x f_i
        e_z`` plus the reaction torques.
        """
        r = self.positions
        return np.vstack([np.ones(4), r[:, 1], -r[:, 0], ROTOR_DIRECTIONS * self.torque_ratio])


@dataclass(frozen=True)
class InnerLoopGains:
    """Gains of the onboard attitude loop, in SI (rad, rad/s, N·m).

    ``kind`` selects the structure (see :mod:`flightops.vehicle.attitude`): ``"crazyflie"`` is
    the firmware's cascaded PID (attitude PID on Euler angles -> rate PID), ``"px4"`` is PX4's
    quaternion attitude P -> rate PID. Per axis (roll, pitch, yaw), shape (3,) each.
    """

    kind: str
    attitude_p: np.ndarray  # 1/s: rate setpoint per rad of attitude error
    attitude_i: np.ndarray  # 1/s^2
    attitude_i_limit: np.ndarray  # rad·s
    rate_p: np.ndarray  # N·m/(rad/s)
    rate_i: np.ndarray  # N·m/rad
    rate_d: np.ndarray  # N·m/(rad/s^2)
    rate_i_limit: np.ndarray  # N·m (limit on the integral term's torque)
    rate_max: np.ndarray  # rad/s, limit on the rate setpoint


@dataclass(frozen=True)
class ThrustMap:
    """Newtons of collective thrust <-> the thrust command a real link carries.

    ``kind``:
    - ``"crazyflie_pwm"``: the 16-bit thrust of the Crazyflie commander (0-65535). With no torque
      demand each motor gets PWM ratio ``p = command / 65535`` and gives ``a p^2 + b p`` newtons
      (Bitcraze's PWM-to-thrust fit), so collective thrust is ``4 (a p^2 + b p)``.
    - ``"px4_normalised"``: PX4's normalised thrust 0..1, scaled so that ``hover_command`` holds the
      nominal weight on a vehicle whose THR_MDL_FAC matches its rotors, where thrust is linear in the
      command (what ``to_command``/``to_newtons`` give). ``motor_factor`` is the rotors' own curve
      (relative thrust ``f x^2 + (1 - f) x`` of the relative signal ``x``; 0: linear): with PX4's
      THR_MDL_FAC set otherwise the thrust is not linear in the command (``flightops.sim.px4.motors``,
      ``flightops.fly.links.px4_thrust``).
    - ``"newton"``: the command is the collective thrust in newtons.
    """

    kind: str
    pwm_a: float = 0.0  # N per motor at p^2 (crazyflie_pwm)
    pwm_b: float = 0.0  # N per motor at p (crazyflie_pwm)
    hover_command: float = 0.0  # normalised thrust at hover (px4_normalised)
    hover_newtons: float = 0.0  # collective thrust at hover, N (px4_normalised)
    motor_factor: float = 0.0  # the rotors' thrust curve, PX4's THR_MDL_FAC model (px4_normalised)
    command_max: float = 1.0

    def to_command(self, thrust_n):
        """Collective thrust (N, scalar or array) to the link's command (clipped to its range)."""
        thrust = np.maximum(np.asarray(thrust_n, dtype=float), 0.0)
        if self.kind == "crazyflie_pwm":
            per_motor = thrust / 4.0
            p = (-self.pwm_b + np.sqrt(self.pwm_b ** 2 + 4.0 * self.pwm_a * per_motor)) / (2.0 * self.pwm_a)
            out = np.clip(p, 0.0, 1.0) * 65535.0
        elif self.kind == "px4_normalised":
            out = np.clip(thrust * self.hover_command / self.hover_newtons, 0.0, 1.0)
        else:
            out = thrust
        return out if out.ndim else float(out)

    def to_newtons(self, command):
        """The link's thrust command (scalar or array) to collective thrust, N."""
        c = np.asarray(command, dtype=float)
        if self.kind == "crazyflie_pwm":
            p = np.clip(c / 65535.0, 0.0, 1.0)
            out = 4.0 * (self.pwm_a * p ** 2 + self.pwm_b * p)
        elif self.kind == "px4_normalised":
            out = np.clip(c, 0.0, 1.0) * self.hover_newtons / self.hover_command
        else:
            out = np.maximum(c, 0.0)
        return out if out.ndim else float(out)


@dataclass(frozen=True)
class BatteryModel:
    """A LiPo pack: open-circuit voltage from the state of charge, minus the sag of the load.

    ``V = cells * ocv(charge) - current * internal_resistance - injected_sag`` with
    ``current = idle_current + current_per_newton * collective_thrust`` (power is close to linear
    in thrust: Bitcraze's thrust-stand table). ``ocv`` interpolates a typical LiPo cell curve.
    """

    cells: int
    capacity_ah: float
    internal_resistance: float  # ohm, whole pack
    idle_current: float  # A with motors stopped
    current_per_newton: float  # A per N of collective thrust
    # per-cell open-circuit voltage (V) at state of charge 0, 0.1, ..., 1 (typical LiPo discharge curve)
    cell_ocv: tuple[float, ...] = (3.27, 3.61, 3.69, 3.71, 3.73, 3.77, 3.79, 3.82, 3.87, 3.97, 4.15)

    def current(self, thrust_n):
        """Pack current (A) for a collective thrust (N)."""
        return self.idle_current + self.current_per_newton * np.maximum(thrust_n, 0.0)

    def voltage(self, charge_used_ah, thrust_n, sag_v=0.0):
        """Terminal voltage (V) after ``charge_used_ah`` at the load of ``thrust_n`` newtons."""
        # np.minimum/np.maximum rather than np.clip: the same values, without np.clip's Python-level
        # overhead, which dominated a one-vehicle simulation's step
        soc = np.minimum(np.maximum(1.0 - np.asarray(charge_used_ah, dtype=float) / self.capacity_ah, 0.0), 1.0)
        grid, ocv_table = self._ocv_table
        ocv = self.cells * np.interp(soc, grid, ocv_table)
        return ocv - self.current(thrust_n) * self.internal_resistance - sag_v

    @functools.cached_property
    def _ocv_table(self) -> tuple[np.ndarray, np.ndarray]:
        """(state-of-charge grid, per-cell OCV) as arrays, made once: a simulated vehicle asks for its
        voltage every physics step."""
        return np.linspace(0.0, 1.0, len(self.cell_ocv)), np.asarray(self.cell_ocv, dtype=float)


@dataclass(frozen=True)
class SensorNoise:
    """The state the ground loop receives: its noise (standard deviations per axis) and how late it is.

    ``latency`` is the whole delay between the vehicle's true state and the estimate that reaches
    the ground loop: the position source (motion capture, GNSS), the vehicle's own estimator and its
    telemetry stream together. The NLH∞ design is made for it, and the in-process simulator, which has
    no estimator, delays its measurements by all of it.

    ``source_latency`` is the part of it before the vehicle's estimator: how late the position
    source's readings reach the vehicle. A simulated vehicle that runs an estimator of its own (the
    Crazyflie firmware in the loop, the Crazyflie imitation's Kalman filter) feeds it readings this
    late, and its estimator makes the rest; delayed by the whole ``latency`` there, the estimator's lag
    would be counted twice. It is at most ``latency``.
    """

    position_sigma: float  # m
    velocity_sigma: float  # m/s
    latency: float = 0.0  # s
    source_latency: float = 0.0  # s, <= latency

    def __post_init__(self):
        if not 0.0 <= self.source_latency <= self.latency:
            raise ValueError(f"sensor source_latency {self.source_latency} s must lie between 0 and the "
                             f"latency {self.latency} s")


@dataclass(frozen=True)
class VehicleProfile:
    """Everything the simulator and the controllers need to know about one quadrotor type.

    mass kg; inertia kg·m^2 (3, 3) in the body frame (FLU), full matrix with products of
    inertia; drag_translational N/(m/s) per world axis (K_xi of eq. 3); drag_rotational
    N·m/(rad/s) per body axis (the rotational-drag part of C_m in eq. 3).
    """

    name: str
    description: str
    mass: float
    inertia: np.ndarray
    drag_translational: np.ndarray
    drag_rotational: np.ndarray
    rotors: RotorSet
    inner: InnerLoopGains
    thrust_map: ThrustMap
    battery: BatteryModel
    sensor: SensorNoise
    crash_speed: float  # m/s: a touch-down faster than this is a crash
    tip_angle: float  # rad: resting on the ground tilted more than this is a crash (tipped over)
    tumble_angle: float  # rad: a tilt beyond this in flight ...
    tumble_time: float  # s: ... held this long is a tumble (a crash)
    body_radius: float  # m, horizontal radius of the vehicle incl. propellers (collision checks)
    sources: dict[str, str] = field(default_factory=dict)

    @property
    def weight(self) -> float:
        """Nominal weight, N."""
        return self.mass * GRAVITY

    @property
    def thrust_max(self) -> float:
        """Largest collective thrust, N."""
        return 4.0 * self.rotors.thrust_max


def _diag3(x, y, z) -> np.ndarray:
    return _frozen([x, y, z])


def _crazyflie_gains(inertia: np.ndarray, rotors: RotorSet, pwm_a: float, pwm_b: float, mass: float) -> InnerLoopGains:
    """The Crazyflie firmware's default PID gains converted to SI.

    The firmware's gains (platform_defaults_cf2.h, bitcraze/crazyflie-firmware) act on degrees
    and produce int16 "commands" that the legacy power distribution adds to each motor's 16-bit
    PWM (roll and pitch as +-u/2 per motor, yaw as +-u). Linearising the PWM-to-thrust curve
    at hover converts one command count into newtons per motor, hence torque:
    ``tx = 4 * (l/sqrt 2) * dF/dcount * u/2`` and ``tz = 4 * torque_ratio * dF/dcount * u``.
    Attitude gains (deg/s per deg) are the same in rad/s per rad.
    """
    hover_per_motor = mass * GRAVITY / 4.0
    p_hover = (-pwm_b + math.sqrt(pwm_b ** 2 + 4.0 * pwm_a * hover_per_motor)) / (2.0 * pwm_a)
    newton_per_count = (2.0 * pwm_a * p_hover + pwm_b) / 65535.0
    xy = 4.0 * rotors.arm_length / math.sqrt(2.0) * newton_per_count / 2.0  # N·m per count
    z = 4.0 * rotors.torque_ratio * newton_per_count  # N·m per count
    per_rad = 180.0 / math.pi  # the firmware's rate errors are in deg/s
    scale = np.array([xy, xy, z]) * per_rad
    # platform_defaults_cf2.h: PID_ROLL_RATE_KP/KI/KD 250/500/2.5, PID_YAW_RATE 120/16.7/0,
    # integration limits 33.3 (deg, rate loop) and 166.7 (yaw), attitude PID 6/3/0 (yaw 6/1/0.35).
    return InnerLoopGains(
        kind="crazyflie",
        attitude_p=_diag3(6.0, 6.0, 6.0),
        attitude_i=_diag3(3.0, 3.0, 1.0),
        attitude_i_limit=_frozen(np.deg2rad([20.0, 20.0, 360.0])),
        rate_p=_frozen(np.array([250.0, 250.0, 120.0]) * scale),
        rate_i=_frozen(np.array([500.0, 500.0, 16.7]) * scale),
        rate_d=_frozen(np.array([2.5, 2.5, 0.0]) * scale),
        # the firmware limits the integral itself (33.3 deg·s -> 33.3*500 counts); in torque:
        rate_i_limit=_frozen(np.array([33.3 * 500.0, 33.3 * 500.0, 166.7 * 16.7]) * scale / per_rad),
        rate_max=_frozen(np.deg2rad([720.0, 720.0, 400.0])),
    )


def px4_torque_per_unit(rotors: RotorSet) -> np.ndarray:
    """N·m of body torque per unit of PX4's normalised torque setpoint, per axis (roll, pitch, yaw).

    PX4's control allocator (``ControlAllocationPseudoInverse``) inverts the rotors' effectiveness
    ``B`` (actuator 0..1 -> torque; a unit actuator is the rotor's full thrust where THR_MDL_FAC
    matches the rotors) and, on a multirotor (``normalize_rpy``), divides the mixer's roll and pitch
    columns by one scale, ``max_k sqrt(|m_k|^2 / (n_k / 2))`` over both (``n_k`` the rotors the
    column moves), and its yaw column by its largest entry. A unit torque setpoint then gives
    ``1 / scale`` N·m: 4.2 N·m roll for the x500, 0.55 N·m yaw. (CA_ROTORn_CT cancels.)
    """
    effectiveness = rotors.allocation()[1:] * rotors.thrust_max  # (3, 4): torque per unit actuator
    mix = np.linalg.pinv(effectiveness)  # (4, 3)
    moving = (np.abs(mix) > 1e-3 * np.abs(mix).max()).sum(axis=0)
    roll_pitch = max(math.sqrt(float(mix[:, k] @ mix[:, k]) / (moving[k] / 2.0)) for k in (0, 1))
    return np.array([1.0 / roll_pitch, 1.0 / roll_pitch, 1.0 / float(mix[:, 2].max())])


def _px4_gains(inertia: np.ndarray, reference_inertia: np.ndarray, reference_torque_per_unit,
               torque_per_unit=None, attitude_p=(4.0, 4.0, 2.8)) -> InnerLoopGains:
    """PX4's default multicopter attitude and rate gains in SI, scaled to ``inertia``.

    PX4 defaults (mc_att_control, mc_rate_control parameter reference): MC_ROLL_P = MC_PITCH_P =
    4.0 (6.5 before PX4-Autopilot c7ef12545c, 2025-06-04), MC_YAW_P = 2.8;
    MC_ROLLRATE_P/I/D = MC_PITCHRATE_P/I/D = 0.15/0.2/0.003, MC_YAWRATE_P/I = 0.2/0.1, rate
    integrator limits 0.3 (normalised torque), MC_ROLLRATE_MAX = MC_PITCHRATE_MAX = 220 deg/s,
    MC_YAWRATE_MAX = 200 deg/s. The rate gains produce a normalised torque;
    ``reference_torque_per_unit`` (N·m per unit per axis, :func:`px4_torque_per_unit` of the
    reference vehicle) converts it. For another vehicle the SI gains are scaled by the inertia
    ratio, which keeps the loop's bandwidth: the onboard firmware of a differently sized PX4
    vehicle would be tuned so. The integrator limit is a share of the vehicle's own torque
    authority (``torque_per_unit``), not of the scaled gains.
    """
    ratio = np.diag(inertia) / np.diag(reference_inertia)
    unit = np.asarray(reference_torque_per_unit, dtype=float) * ratio
    own_unit = np.asarray(reference_torque_per_unit if torque_per_unit is None else torque_per_unit, dtype=float)
    return InnerLoopGains(
        kind="px4",
        attitude_p=_diag3(*attitude_p),
        attitude_i=_diag3(0.0, 0.0, 0.0),
        attitude_i_limit=_diag3(0.0, 0.0, 0.0),
        rate_p=_frozen(np.array([0.15, 0.15, 0.2]) * unit),
        rate_i=_frozen(np.array([0.2, 0.2, 0.1]) * unit),
        rate_d=_frozen(np.array([0.003, 0.003, 0.0]) * unit),
        rate_i_limit=_frozen(np.array([0.3, 0.3, 0.3]) * own_unit),
        rate_max=_frozen(np.deg2rad([220.0, 220.0, 200.0])),
    )


# --------------------------------------------------------------------------------------------
# Crazyflie 2.1

# bitcraze/crazyflie-firmware power distribution and physical constants ("based on Julian
# Förster's System Identification of a Crazyflie", Förster 2015, ETH Zurich BSc thesis):
# per-motor thrust = a p^2 + b p for PWM ratio p in [0, 1]; yaw torque = 0.005964552 m x thrust;
# arm length 0.046 m; inertia matrix with products of inertia.
_CF_PWM_A = 0.091492681  # N
_CF_PWM_B = 0.067673604  # N
_CF_MASS = 0.029  # kg, CF_MASS in platform_defaults_cf2.h (Crazyflie 2.1 with battery)
_CF_INERTIA = _frozen([[16.6e-6, 0.83e-6, 0.72e-6],
                       [0.83e-6, 16.6e-6, 1.8e-6],
                       [0.72e-6, 1.8e-6, 29.3e-6]])
# Bitcraze "PWM to thrust" page (crazyflie docs): total thrust (g) = 1.0942e-7 rpm^2 - ...;
# the quadratic term per motor in SI: 1.0942e-7 * 9.81e-3 / 4 * (60 / 2 pi)^2 = 2.447e-8 N/(rad/s)^2.
_CF_KF = 1.0942e-7 * 9.81e-3 / 4.0 * (60.0 / (2.0 * math.pi)) ** 2
# Largest rotor speed: the speed at which a motor gives the PWM curve's full-scale thrust a + b.
_CF_SPEED_MAX = math.sqrt((_CF_PWM_A + _CF_PWM_B) / _CF_KF)  # ~2550 rad/s (table: 23 882 rpm at 93.75 %)
_CF_ROTORS = RotorSet(
    arm_length=0.046,
    thrust_coefficient=_CF_KF,
    torque_ratio=0.005964552,
    speed_min=0.0,  # brushed motors stop at zero PWM
    speed_max=_CF_SPEED_MAX,
    # RotorPy's crazyflie_params (tau_m, citing Eschmann et al. 2024, "Data-driven system
    # identification of quadrotors subject to motor delays") gives 0.072 s for the rotor speed.
    time_constant_up=0.072,
    time_constant_down=0.072,
    # ASSUMED, estimated (no measurement found): a 45 mm propeller of about 0.2 g as a rod (m L^2 / 12 =
    # 3.4e-8), times 0.6 for a mass that gathers at the hub, plus the coreless motor's rotor (about 0.5 g
    # at 3 mm: 4.5e-9). At 3 Hz its spin-up torque is about as large as the drag-torque change it comes
    # with, so a yaw model without it lags by tens of degrees: the real firmware's Mellinger yaw loop,
    # tuned on the real vehicle, then grew a 3 Hz oscillation to the motors' limits within 30 s of the
    # lab mission on our physics (uploaded mode, real firmware SITL); with it, none.
    rotor_inertia=2.5e-8,
)

CRAZYFLIE21 = VehicleProfile(
    name="crazyflie21",
    description="Bitcraze Crazyflie 2.1 (brushed, legacy propellers), Förster 2015 / Bitcraze figures",
    mass=_CF_MASS,
    inertia=_CF_INERTIA,
    # Förster 2015 identifies rotor-drag terms of order 1e-7 kg/rad x rotor speed ~ 1e-3..1e-2
    # N/(m/s) for the whole vehicle; a linear K_xi of 0.003 N/(m/s) per axis stands for them.
    drag_translational=_diag3(0.003, 0.003, 0.003),
    drag_rotational=_diag3(1e-7, 1e-7, 1e-7),  # ASSUMED: negligible, kept for eq. 3's structure
    rotors=_CF_ROTORS,
    inner=_crazyflie_gains(_CF_INERTIA, _CF_ROTORS, _CF_PWM_A, _CF_PWM_B, _CF_MASS),
    thrust_map=ThrustMap(kind="crazyflie_pwm", pwm_a=_CF_PWM_A, pwm_b=_CF_PWM_B, command_max=65535.0),
    # 1S 250 mAh LiPo; Bitcraze's thrust-stand table: 0.24 A at rest, 4.44 A at 57.9 g -> 7.4 A/N;
    # the voltage drop 4.01 V -> 3.30 V over that current gives ~0.17 ohm (cables + cell).
    battery=BatteryModel(cells=1, capacity_ah=0.25, internal_resistance=0.17, idle_current=0.24,
                         current_per_newton=(4.44 - 0.24) / (57.9e-3 * 9.81)),
    # motion capture through the Kalman filter: ~1 mm position, ~1 cm/s velocity (ASSUMED typical).
    # Latency MEASURED on the firmware (CrazySim SITL on our physics, docs/real-firmware.md): the Kalman
    # filter's velocity estimate 11-12 ms behind the truth, plus half the 100 Hz log stream's period.
    # The simulated motion capture delivers at once (source_latency 0); a real one adds its own few ms.
    sensor=SensorNoise(position_sigma=0.001, velocity_sigma=0.01, latency=0.016, source_latency=0.0),
    crash_speed=1.5,
    tip_angle=math.radians(60.0),
    tumble_angle=math.radians(80.0),  # the firmware supervisor reports "tumbled" past ~60-90 deg
    tumble_time=0.5,
    body_radius=0.046 + 0.023,  # arm + 46 mm propeller radius
    sources={
        "pwm_to_thrust, torque_ratio, arm_length, inertia": "bitcraze/crazyflie-firmware physical constants "
        "('based on Julian Förster's System Identification of a Crazyflie', ETH 2015)",
        "mass, inner-loop gains": "bitcraze/crazyflie-firmware src/platform/interface/platform_defaults_cf2.h",
        "thrust_coefficient, battery current": "Bitcraze docs, 'PWM to Thrust' (thrust-stand table, rpm fit)",
        "motor time constant": "RotorPy crazyflie_params tau_m (Eschmann et al. 2024)",
        "sensor latency": "measured on the firmware's SITL build (docs/real-firmware.md, Kalman filter)",
    },
)

# --------------------------------------------------------------------------------------------
# PX4 x500 (Gazebo)

# PX4/PX4-gazebo-models models/x500_base/model.sdf: base_link mass 2.0 kg plus four rotors of
# 0.016077 kg; inertia diag(0.021667, 0.021667, 0.04) kg m^2; rotors at (+-0.174, +-0.174) m.
# models/x500/model.sdf MulticopterMotorModel: motorConstant 8.54858e-06 N/(rad/s)^2,
# momentConstant 0.016 m, maxRotVelocity 1000 rad/s, timeConstantUp 0.0125 s, timeConstantDown
# 0.025 s. PX4-Autopilot airframe 4001_gz_x500: SIM_GZ_EC_MIN 150 rad/s, MPC_THR_HOVER 0.60.
_X500_MASS = 2.0 + 4 * 0.016076923076923075
_X500_INERTIA = _frozen(np.diag([0.02166666666666667, 0.02166666666666667, 0.04000000000000001]))
_X500_ROTORS = RotorSet(arm_length=math.hypot(0.174, 0.174), thrust_coefficient=8.54858e-06, torque_ratio=0.016,
                        speed_min=150.0, speed_max=1000.0, time_constant_up=0.0125, time_constant_down=0.025)
# N·m per unit normalised torque of PX4's allocator for the x500 (roll, pitch, yaw)
_X500_TORQUE_PER_UNIT = px4_torque_per_unit(_X500_ROTORS)
# What the paper's vehicle was validated with (its Monte Carlo figures): the per-unit torque taken
# as thrust_max / CA_ROTORn_CT, without PX4's normalisation (a rate loop about 3x softer in roll and
# pitch than PX4's allocator gives), and PX4 v1.15's MC_ROLL_P = MC_PITCH_P = 6.5. Kept so until
# the paper vehicle's inner loop is re-validated.
_PAPER_REFERENCE_TORQUE_PER_UNIT = np.full(3, _X500_ROTORS.thrust_max / 6.5)

PX4_X500 = VehicleProfile(
    name="px4_x500",
    description="Holybro X500 as PX4's Gazebo model x500 (gz-sim MulticopterMotorModel figures)",
    mass=_X500_MASS,
    inertia=_X500_INERTIA,
    drag_translational=_diag3(0.1, 0.1, 0.1),  # ASSUMED: gz's rotorDragCoefficient 8.06e-5 x ~770 rad/s x 4 rotors / 2.5
    drag_rotational=_diag3(1e-3, 1e-3, 1e-3),  # ASSUMED small
    rotors=_X500_ROTORS,
    inner=_px4_gains(_X500_INERTIA, _X500_INERTIA, _X500_TORQUE_PER_UNIT),
    thrust_map=ThrustMap(kind="px4_normalised", hover_command=0.60, hover_newtons=_X500_MASS * GRAVITY),
    # 4S 5000 mAh LiPo (X500 kit); ~0.6 A/N (hover ~12 A at 20 N, ASSUMED typical), 0.06 ohm pack.
    battery=BatteryModel(cells=4, capacity_ah=5.0, internal_resistance=0.06, idle_current=0.5,
                         current_per_newton=0.6),
    # PX4 EKF2 with GNSS/vision: ~2 cm position, ~5 cm/s velocity (ASSUMED typical vision fusion).
    # Latency DERIVED from what was measured on PX4 SITL (docs/real-firmware.md): both links ask for a
    # 50 Hz position stream (LOCAL_POSITION_NED), 10 ms old on average, plus ~2 ms for EKF2's output and
    # the link (its round trip 0.3-1.3 ms there). EKF2 compensates the GNSS delay it is told
    # (EKF2_GPS_DELAY), so nothing is counted before the estimator (source_latency 0).
    sensor=SensorNoise(position_sigma=0.02, velocity_sigma=0.05, latency=0.012, source_latency=0.0),
    crash_speed=2.5,
    tip_angle=math.radians(60.0),
    tumble_angle=math.radians(80.0),
    tumble_time=0.5,
    body_radius=math.hypot(0.174, 0.174) + 0.165,  # arm + 13 in propeller radius
    sources={
        "mass, inertia, rotor geometry": "PX4/PX4-gazebo-models models/x500_base/model.sdf",
        "motor constants": "PX4/PX4-gazebo-models models/x500/model.sdf (MulticopterMotorModel)",
        "idle speed, hover thrust": "PX4-Autopilot ROMFS airframe 4001_gz_x500",
        "inner-loop gains": "PX4 parameter reference defaults (MC_*_P, MC_*RATE_*)",
        "sensor latency": "the links' 50 Hz position stream on PX4 SITL (docs/real-firmware.md)",
    },
)

# --------------------------------------------------------------------------------------------
# The paper's vehicle (Table I)

_PAPER_MASS = 0.75
_PAPER_INERTIA = _frozen([[4e-3, 1e-3, 0.0], [1e-3, 4e-3, 0.0], [0.0, 0.0, 8e-3]])
# Table I gives no rotor data. ASSUMED: a 0.75 kg quadrotor of ~0.35 m diagonal with a
# thrust-to-weight ratio of 2.5 (max 4.6 N per rotor at 1100 rad/s), a 30 ms rotor time constant
# and the x500's torque ratio.
_PAPER_ROTORS = RotorSet(arm_length=0.17, thrust_coefficient=_PAPER_MASS * GRAVITY * 2.5 / 4.0 / 1100.0 ** 2,
                         torque_ratio=0.016, speed_min=100.0, speed_max=1100.0, time_constant_up=0.03,
                         time_constant_down=0.03)

PAPER = VehicleProfile(
    name="paper",
    description="The paper's simulated quadrotor (Table I), PX4-like onboard loop",
    mass=_PAPER_MASS,
    inertia=_PAPER_INERTIA,
    drag_translational=_diag3(0.01, 0.01, 0.01),  # Table I: K_xi = 0.01
    drag_rotational=_diag3(0.01, 0.01, 0.01),  # Table I: K_eta = 0.01
    rotors=_PAPER_ROTORS,
    inner=_px4_gains(_PAPER_INERTIA, _X500_INERTIA, _PAPER_REFERENCE_TORQUE_PER_UNIT,
                 np.full(3, _PAPER_ROTORS.thrust_max / 6.5), attitude_p=(6.5, 6.5, 2.8)),
    thrust_map=ThrustMap(kind="px4_normalised", hover_command=1.0 / 2.5, hover_newtons=_PAPER_MASS * GRAVITY),
    battery=BatteryModel(cells=3, capacity_ah=2.2, internal_resistance=0.05, idle_current=0.3,
                         current_per_newton=1.2),  # ASSUMED 3S 2200 mAh
    # noise ASSUMED as px4_x500's; no latency, as in the paper's simulation (Section V), whose figures this
    # profile reproduces. Flown with px4_x500's 12 ms (and designed for it), the robustness study on
    # paper_sil, 500 runs, seed 0, lost 18 successes of 410 (a target's dwell missed), RMS +4 %, no crash;
    # `flightops montecarlo latency` measures that effect.
    sensor=SensorNoise(position_sigma=0.02, velocity_sigma=0.05, latency=0.0),
    crash_speed=2.0,
    tip_angle=math.radians(60.0),
    tumble_angle=math.radians(80.0),
    tumble_time=0.5,
    body_radius=0.17 + 0.127,  # arm + 10 in propeller radius
    sources={"mass, inertia, drag": "the paper, Table I", "rotors, battery, sensor": "ASSUMED (see comments)",
             "sensor latency": "the paper: none in its simulation (Section V)"},
)

PROFILES: dict[str, VehicleProfile] = {p.name: p for p in (PAPER, CRAZYFLIE21, PX4_X500)}
assert tuple(PROFILES) == PROFILE_NAMES, "flightops.vehicle.PROFILE_NAMES must list exactly the profiles defined here"


def is_profile_file(name: str) -> bool:
    """Whether ``name`` names a profile file (``*.yaml``/``*.yml``) rather than a shipped profile."""
    return str(name).lower().endswith((".yaml", ".yml"))


def get_profile(name: str, source: str = "--vehicle") -> VehicleProfile:
    """The shipped profile called ``name``, or the profile in the YAML file ``name``
    (:func:`~flightops.vehicle.profile_files.load_profile`); an :class:`InputError` naming ``source``
    (or the file and its field) if there is none."""
    if isinstance(name, str) and name in PROFILES:
        return PROFILES[name]
    if isinstance(name, (str, os.PathLike)) and is_profile_file(str(name)):
        from flightops.vehicle.profile_files import load_profile

        return load_profile(name)
    raise InputError(source, "", f"a vehicle profile ({', '.join(PROFILE_NAMES)}) or a profile file (.yaml)",
                     name)
