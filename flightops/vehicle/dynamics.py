"""The quadrotor as a 6-DOF rigid body (eq. 3), batch-first, integrated by RK4.

Eq. 3 of the paper writes the rotational dynamics with Euler angles and an inertial-frame
``J(eta)``; we integrate the equivalent Newton-Euler form in the body frame with a unit
quaternion, which has no gimbal lock::

    m dv/dt   = R(q) e_z T - K_xi v - m g e_z + d_xi           (world ENU; eq. 3, first line)
    J dw/dt   = tau + d_eta - K_eta w - w x (J w)             (body FLU; C_m of eq. 3 = w x J + K_eta)
    dq/dt     = q (x) (0, w) / 2
    dOmega/dt = (Omega_cmd - Omega) / tau_m                    (each rotor's speed, first-order lag)

with ``T = k_f sum Omega_i^2`` and ``tau = A[1:] k_f Omega^2`` from the X mixer. ``J`` is the full
inertia matrix (products of inertia included), so the gyroscopic/Coriolis term ``w x J w`` couples
the axes as Table I's ``Ixy`` demands. The disturbance force ``d_xi`` is in the world frame, the
torque ``d_eta`` in the body frame.

The state of N vehicles is one array of shape (N, 17): position (0:3, m), velocity (3:6, m/s),
quaternion w, x, y, z (6:10, body to world), body rates (10:13, rad/s), rotor speeds (13:17,
rad/s). Every function here is pure: arrays in, arrays out.

Ground contact (z = 0) is handled in two places: inside the derivative a vehicle on the ground
gets a normal force cancelling any downward acceleration (it cannot sink during a step), and
after each step :func:`ground_contact` clamps it to the plane, detects touch-down speed (crash),
rests it (zero velocity and rates, attitude levelled keeping yaw) while thrust cannot lift it,
and reports tipping (resting tilt beyond the profile's ``tip_angle``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from flightops.vehicle.profiles import GRAVITY, ROTOR_DIRECTIONS, VehicleProfile

STATE_SIZE = 17
POS = slice(0, 3)
VEL = slice(3, 6)
QUAT = slice(6, 10)
RATES = slice(10, 13)
ROTORS = slice(13, 17)


@dataclass(frozen=True)
class BatchParameters:
    """Physical parameters of N vehicles of one profile, each with its own mass, inertia, drag.

    mass kg (N,); inertia kg·m^2 (N, 3, 3) and its inverse; drag_translational N/(m/s) (N, 3);
    drag_rotational N·m/(rad/s) (N, 3). The rotors (geometry, coefficients, limits, time
    constants) are the profile's and shared.
    """

    mass: np.ndarray
    inertia: np.ndarray
    inertia_inv: np.ndarray
    drag_translational: np.ndarray
    drag_rotational: np.ndarray
    thrust_coefficient: float
    torque_matrix: np.ndarray  # (3, 4): body torque per newton of each rotor's thrust
    speed_min: float
    speed_max: float
    time_constant_up: float
    time_constant_down: float
    spin_reaction: np.ndarray = field(default_factory=lambda: np.zeros(4))  # (4,): RotorSet.spin_reaction

    @property
    def n(self) -> int:
        return int(self.mass.shape[0])

    @classmethod
    def from_profile(cls, profile: VehicleProfile, n: int = 1, mass=None, inertia=None, drag_translational=None,
                     drag_rotational=None) -> "BatchParameters":
        """N copies of ``profile``'s nominal parameters, or the given per-vehicle arrays."""
        mass = np.full(n, profile.mass) if mass is None else np.asarray(mass, dtype=float).reshape(n)
        inertia = (np.broadcast_to(profile.inertia, (n, 3, 3)).copy() if inertia is None
                   else np.asarray(inertia, dtype=float).reshape(n, 3, 3))
        drag_t = (np.broadcast_to(profile.drag_translational, (n, 3)).copy() if drag_translational is None
                  else np.asarray(drag_translational, dtype=float).reshape(n, 3))
        drag_r = (np.broadcast_to(profile.drag_rotational, (n, 3)).copy() if drag_rotational is None
                  else np.asarray(drag_rotational, dtype=float).reshape(n, 3))
        rotors = profile.rotors
        return cls(mass=mass, inertia=inertia, inertia_inv=np.linalg.inv(inertia), drag_translational=drag_t,
                   drag_rotational=drag_r, thrust_coefficient=rotors.thrust_coefficient,
                   torque_matrix=rotors.allocation()[1:], speed_min=rotors.speed_min, speed_max=rotors.speed_max,
                   time_constant_up=rotors.time_constant_up, time_constant_down=rotors.time_constant_down,
                   spin_reaction=rotors.spin_reaction())


def hover_state(profile: VehicleProfile, position, n: int = 1, yaw: float = 0.0, mass=None) -> np.ndarray:
    """States (N, 17) at rest at ``position`` (m, (3,) or (N, 3)), rotors spinning at hover speed."""
    x = np.zeros((n, STATE_SIZE))
    x[:, POS] = position
    x[:, 6] = np.cos(yaw / 2.0)
    x[:, 9] = np.sin(yaw / 2.0)
    m = np.full(n, profile.mass) if mass is None else np.asarray(mass, dtype=float)
    x[:, ROTORS] = np.sqrt(m * GRAVITY / 4.0 / profile.rotors.thrust_coefficient)[:, None]
    return x


def ground_state(profile: VehicleProfile, position, n: int = 1, yaw: float = 0.0) -> np.ndarray:
    """States (N, 17) resting on the ground below ``position`` with the rotors stopped."""
    x = hover_state(profile, position, n, yaw)
    x[:, 2] = 0.0
    x[:, ROTORS] = 0.0
    return x


def row_times_matrix(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a @ b`` for a (N, k) and b (k, m), summed in a fixed order.

    BLAS chooses kernels by the batch size, so ``a @ b`` may round differently for N = 1 and N =
    500; a batch run must give exactly the single run's numbers, hence the explicit sum.
    """
    out = a[:, 0:1] * b[0]
    for j in range(1, b.shape[0]):
        out = out + a[:, j:j + 1] * b[j]
    return out


def batch_matrix_vector(m: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``m[n] @ v[n]`` for m (N, i, j) and v (N, j), summed in a fixed order (see :func:`row_times_matrix`)."""
    out = m[:, :, 0] * v[:, 0:1]
    for j in range(1, m.shape[2]):
        out = out + m[:, :, j] * v[:, j:j + 1]
    return out


def rotation_matrices(q: np.ndarray) -> np.ndarray:
    """Rotation matrices body -> world (N, 3, 3) of unit quaternions w, x, y, z (N, 4)."""
    w, x, y, z = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    r = np.empty((q.shape[0], 3, 3))
    r[:, 0, 0] = 1 - 2 * (y * y + z * z)
    r[:, 0, 1] = 2 * (x * y - w * z)
    r[:, 0, 2] = 2 * (x * z + w * y)
    r[:, 1, 0] = 2 * (x * y + w * z)
    r[:, 1, 1] = 1 - 2 * (x * x + z * z)
    r[:, 1, 2] = 2 * (y * z - w * x)
    r[:, 2, 0] = 2 * (x * z - w * y)
    r[:, 2, 1] = 2 * (y * z + w * x)
    r[:, 2, 2] = 1 - 2 * (x * x + y * y)
    return r


def world_to_body(q, v) -> tuple[float, float, float]:
    """``R(q)^T v`` for ONE unit quaternion w, x, y, z (body -> world) and one vector: the vector in the
    body frame, in plain floats (a simulated IMU's per-step rotation; :func:`rotation_matrices` is for
    batches)."""
    w, x, y, z = (float(c) for c in q)
    a, b, c = (float(c) for c in v)
    return ((1 - 2 * (y * y + z * z)) * a + 2 * (x * y + w * z) * b + 2 * (x * z - w * y) * c,
            2 * (x * y - w * z) * a + (1 - 2 * (x * x + z * z)) * b + 2 * (y * z + w * x) * c,
            2 * (x * z + w * y) * a + 2 * (y * z - w * x) * b + (1 - 2 * (x * x + y * y)) * c)


def euler_from_quaternion(q: np.ndarray) -> np.ndarray:
    """Roll, pitch, yaw (rad, ZYX convention: R = Rz(yaw) Ry(pitch) Rx(roll)) of quaternions (N, 4)."""
    w, x, y, z = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    roll = np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2 * (w * y - z * x), -1.0, 1.0))
    yaw = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return np.column_stack([roll, pitch, yaw])


def quaternion_from_euler(roll, pitch, yaw) -> np.ndarray:
    """Unit quaternions w, x, y, z (N, 4) of ZYX Euler angles (rad, arrays (N,))."""
    cr, sr = np.cos(np.asarray(roll) / 2), np.sin(np.asarray(roll) / 2)
    cp, sp = np.cos(np.asarray(pitch) / 2), np.sin(np.asarray(pitch) / 2)
    cy, sy = np.cos(np.asarray(yaw) / 2), np.sin(np.asarray(yaw) / 2)
    return np.column_stack([cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy, cr * sp * cy + sr * cp * sy,
                            cr * cp * sy - sr * sp * cy])


def tilt_angle(q: np.ndarray) -> np.ndarray:
    """Angle (rad, (N,)) between the body z axis and the world vertical."""
    x, y = q[:, 1], q[:, 2]
    return np.arccos(np.clip(1 - 2 * (x * x + y * y), -1.0, 1.0))


def rotor_thrusts(x: np.ndarray, params: BatchParameters) -> np.ndarray:
    """Each rotor's thrust, N, shape (N, 4)."""
    return params.thrust_coefficient * x[:, ROTORS] ** 2


def derivative(x: np.ndarray, speed_cmd: np.ndarray, params: BatchParameters, force: np.ndarray,
               torque: np.ndarray) -> np.ndarray:
    """The time derivative of the states (eq. 3 in Newton-Euler form; see the module docstring).

    Parameters
    ----------
    x : (N, 17) states.
    speed_cmd : (N, 4) commanded rotor speeds, rad/s (already within the rotor's limits).
    params : the vehicles' parameters.
    force : (N, 3) disturbance force d_xi, N, world frame.
    torque : (N, 3) disturbance torque d_eta, N·m, body frame.
    """
    v = x[:, VEL]
    qw, qx, qy, qz = x[:, 6], x[:, 7], x[:, 8], x[:, 9]
    w = x[:, RATES]
    speeds = x[:, ROTORS]
    f = params.thrust_coefficient * speeds * speeds  # (N, 4)
    thrust = f.sum(axis=1)
    m = params.mass
    dx = np.empty_like(x)
    dx[:, POS] = v
    # body z axis in the world: third column of R(q)
    bz_x = 2 * (qx * qz + qw * qy)
    bz_y = 2 * (qy * qz - qw * qx)
    bz_z = 1 - 2 * (qx * qx + qy * qy)
    kv = params.drag_translational * v
    ax = (bz_x * thrust - kv[:, 0] + force[:, 0]) / m
    ay = (bz_y * thrust - kv[:, 1] + force[:, 1]) / m
    az = (bz_z * thrust - kv[:, 2] + force[:, 2]) / m - GRAVITY
    # the ground pushes back: a vehicle at or below z = 0 cannot accelerate downwards
    np.maximum(az, 0.0, out=az, where=x[:, 2] <= 0.0)
    dx[:, 3] = ax
    dx[:, 4] = ay
    dx[:, 5] = az
    # quaternion kinematics: q_dot = q (x) (0, w) / 2
    wx, wy, wz = w[:, 0], w[:, 1], w[:, 2]
    dx[:, 6] = 0.5 * (-qx * wx - qy * wy - qz * wz)
    dx[:, 7] = 0.5 * (qw * wx + qy * wz - qz * wy)
    dx[:, 8] = 0.5 * (qw * wy - qx * wz + qz * wx)
    dx[:, 9] = 0.5 * (qw * wz + qx * wy - qy * wx)
    # rigid body: J w_dot = tau + d_eta - K_eta w - w x (J w)
    # rotor speed lag, faster up than down where the profile says so
    err = speed_cmd - speeds
    if params.time_constant_up == params.time_constant_down:
        dx[:, ROTORS] = err / params.time_constant_up
    else:
        dx[:, ROTORS] = err / np.where(err > 0, params.time_constant_up, params.time_constant_down)
    jw = batch_matrix_vector(params.inertia, w)
    tau = row_times_matrix(f, params.torque_matrix.T) + torque - params.drag_rotational * w
    tau[:, 2] += dx[:, ROTORS] @ params.spin_reaction  # spinning a rotor up turns the body the other way
    tau[:, 0] -= wy * jw[:, 2] - wz * jw[:, 1]
    tau[:, 1] -= wz * jw[:, 0] - wx * jw[:, 2]
    tau[:, 2] -= wx * jw[:, 1] - wy * jw[:, 0]
    dx[:, RATES] = batch_matrix_vector(params.inertia_inv, tau)
    return dx


def rk4_step(x: np.ndarray, speed_cmd: np.ndarray, params: BatchParameters, force: np.ndarray, torque: np.ndarray,
             dt: float) -> np.ndarray:
    """One classical Runge-Kutta step of ``dt`` seconds with the inputs held (zero-order hold).

    The quaternion is renormalised after the step. Ground contact beyond the derivative's normal
    force is :func:`ground_contact`'s job.
    """
    k1 = derivative(x, speed_cmd, params, force, torque)
    k2 = derivative(x + (0.5 * dt) * k1, speed_cmd, params, force, torque)
    k3 = derivative(x + (0.5 * dt) * k2, speed_cmd, params, force, torque)
    k4 = derivative(x + dt * k3, speed_cmd, params, force, torque)
    out = x + (dt / 6.0) * (k1 + 2.0 * (k2 + k3) + k4)
    q = out[:, QUAT]
    q /= np.sqrt(q[:, 0] * q[:, 0] + q[:, 1] * q[:, 1] + q[:, 2] * q[:, 2] + q[:, 3] * q[:, 3])[:, None]
    return out


@dataclass(frozen=True)
class ContactResult:
    """What :func:`ground_contact` found, per vehicle (N,) booleans."""

    on_ground: np.ndarray  # touching z = 0 after the step
    touchdown: np.ndarray  # came into contact during this step
    hard_landing: np.ndarray  # touch-down faster than the crash speed
    tipped: np.ndarray  # resting on the ground tilted beyond the tip angle


def ground_contact(x: np.ndarray, previous_on_ground: np.ndarray, crash_speed: float, tip_angle: float) -> ContactResult:
    """Apply the ground plane z = 0 to the states ``x`` (N, 17) in place and report contacts.

    A vehicle at or below z = 0 is put on the plane; one that arrives faster than
    ``crash_speed`` (m/s, downward) has a hard landing. On the ground the vehicle rests: its
    velocity is zeroed unless it is climbing, and when it is not climbing its body rates are
    zeroed and its attitude levelled to its yaw (the legs settle it) - unless it rests tilted
    more than ``tip_angle`` (rad), which reports ``tipped``.
    """
    contact = x[:, 2] <= 0.0
    if not contact.any():
        return ContactResult(contact, contact, contact, contact)
    vz = x[:, 5]
    touchdown = contact & ~previous_on_ground
    hard = touchdown & (vz < -crash_speed)
    tilt = tilt_angle(x[:, QUAT])
    tipped = contact & (tilt > tip_angle)
    idx = np.flatnonzero(contact)
    x[idx, 2] = 0.0
    resting = idx[x[idx, 5] <= 0.0]
    if resting.size:
        x[resting, 3:6] = 0.0
        level = resting[~tipped[resting]]
        if level.size:
            q = x[level, QUAT]
            yaw = np.arctan2(2 * (q[:, 0] * q[:, 3] + q[:, 1] * q[:, 2]), 1 - 2 * (q[:, 2] ** 2 + q[:, 3] ** 2))
            x[level, 6] = np.cos(yaw / 2)
            x[level, 7] = 0.0
            x[level, 8] = 0.0
            x[level, 9] = np.sin(yaw / 2)
            x[level, 10:13] = 0.0
    return ContactResult(contact, touchdown, hard, tipped)


def speeds_for_thrusts(thrusts: np.ndarray, params: BatchParameters, armed: np.ndarray | None = None) -> np.ndarray:
    """Rotor speed commands (rad/s, (N, 4)) for per-rotor thrust commands (N, (N, 4)).

    Thrusts are saturated per rotor between the idle thrust (armed) or zero (disarmed) and the
    rotor's largest thrust.
    """
    speeds = np.sqrt(np.maximum(thrusts, 0.0) / params.thrust_coefficient)
    low = params.speed_min if armed is None else np.where(armed, params.speed_min, 0.0)[:, None]
    return np.clip(speeds, low, params.speed_max)


__all__ = ["BatchParameters", "ContactResult", "STATE_SIZE", "derivative", "euler_from_quaternion", "ground_contact",
           "ground_state", "hover_state", "quaternion_from_euler", "rk4_step", "rotation_matrices", "rotor_thrusts",
           "speeds_for_thrusts", "tilt_angle", "ROTOR_DIRECTIONS"]
