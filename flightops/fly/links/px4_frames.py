"""Every frame conversion between flightops (world ENU, body FLU) and PX4 (world NED, body FRD).

This module is the one place where PX4's frames meet ours; the MAVSDK and pymavlink adapters and
the simulated PX4 all convert through it, and ``tests/test_px4_frames.py`` pins each function
with values worked out by hand and against scipy's rotations.

Conventions
-----------
- ENU: x east, y north, z up. NED: x north, y east, z down. ``p_ned = (p_e[1], p_e[0], -p_e[2])``;
  the map is its own inverse.
- FLU: x forward, y left, z up. FRD: x forward, y right, z down. ``v_frd = (v[0], -v[1], -v[2])``;
  also its own inverse. Body rates convert the same way.
- Quaternions are (w, x, y, z), Hamilton, active, rotating body vectors into the world:
  ``v_world = q v_body q*``. Returned quaternions have w >= 0 (for a half turn, the first non-zero axis component > 0).
- Euler angles are the aerospace Z-Y-X (yaw, then pitch, then roll) sequence in each pair of
  frames. Between the two pairs: roll is unchanged, pitch changes sign, yaw_ned = pi/2 - yaw_enu.
"""

from __future__ import annotations

import math

import numpy as np

from flightops.angles import wrap_angle

#: ENU -> NED as a rotation (a half turn about (x + y)/sqrt(2)): R = [[0,1,0],[1,0,0],[0,0,-1]].
_Q_ENU_TO_NED = np.array([0.0, math.sqrt(0.5), math.sqrt(0.5), 0.0])
#: FLU -> FRD as a rotation (a half turn about body x).
_Q_FLU_TO_FRD = np.array([0.0, 1.0, 0.0, 0.0])


def enu_to_ned(vector) -> np.ndarray:
    """A world vector (position m, velocity m/s, acceleration m/s^2), shape (..., 3), ENU -> NED."""
    v = np.asarray(vector, dtype=float)
    return np.stack([v[..., 1], v[..., 0], -v[..., 2]], axis=-1)


def ned_to_enu(vector) -> np.ndarray:
    """A world vector, shape (..., 3), NED -> ENU (the same swap as :func:`enu_to_ned`)."""
    return enu_to_ned(vector)


def flu_to_frd(vector) -> np.ndarray:
    """A body vector (velocity, body rates rad/s, force), shape (..., 3), FLU -> FRD."""
    v = np.asarray(vector, dtype=float)
    return np.stack([v[..., 0], -v[..., 1], -v[..., 2]], axis=-1)


def frd_to_flu(vector) -> np.ndarray:
    """A body vector, shape (..., 3), FRD -> FLU."""
    return flu_to_frd(vector)


def quaternion_multiply(a, b) -> np.ndarray:
    """Hamilton product ``a b`` of (w, x, y, z) quaternions, shape (4,).

    Hand-written (eight lines) because it runs at every setpoint and state: scipy's Rotation
    costs tens of microseconds per object; the tests check it against scipy.
    """
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return np.array([
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    ])


def _canonical(q: np.ndarray) -> np.ndarray:
    norm = float(np.linalg.norm(q))
    if not math.isfinite(norm) or norm == 0.0:
        raise ValueError(f"not a rotation quaternion: {q!r}")
    q = q / norm
    if abs(q[0]) < 1e-12:  # a half turn: make the first non-zero axis component positive
        lead = next((v for v in q[1:] if abs(v) > 1e-12), 1.0)
        return -q if lead < 0 else q
    return -q if q[0] < 0 else q


def quaternion_enu_flu_to_ned_frd(q_enu) -> np.ndarray:
    """Attitude (w, x, y, z) of body FLU in world ENU -> attitude of body FRD in world NED.

    ``R_ned_frd = T R_enu_flu F`` with T the ENU->NED and F the FRD->FLU maps, so the
    quaternion is ``q_T q q_F`` (both half turns, their own inverses up to sign).
    """
    q = quaternion_multiply(quaternion_multiply(_Q_ENU_TO_NED, np.asarray(q_enu, dtype=float)), _Q_FLU_TO_FRD)
    return _canonical(q)


def quaternion_ned_frd_to_enu_flu(q_ned) -> np.ndarray:
    """Attitude (w, x, y, z) of body FRD in world NED -> attitude of body FLU in world ENU."""
    q = quaternion_multiply(quaternion_multiply(_Q_ENU_TO_NED, np.asarray(q_ned, dtype=float)), _Q_FLU_TO_FRD)
    return _canonical(q)


def _multiply_rows(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton products of (..., 4) quaternion arrays, row by row (broadcasting)."""
    aw, ax, ay, az = np.moveaxis(a, -1, 0)
    bw, bx, by, bz = np.moveaxis(b, -1, 0)
    return np.stack([aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw], axis=-1)


def quaternions_ned_frd_to_enu_flu(q_ned) -> np.ndarray:
    """:func:`quaternion_ned_frd_to_enu_flu` of every row of an (N, 4) array (a logged attitude series).

    Rows are normalised and given w >= 0; a row of zeros or NaN stays NaN.
    """
    q = _multiply_rows(_multiply_rows(_Q_ENU_TO_NED, np.asarray(q_ned, dtype=float)), _Q_FLU_TO_FRD)
    with np.errstate(invalid="ignore", divide="ignore"):
        q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    return np.where(q[..., :1] < 0, -q, q)


def euler_to_quaternion(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """Z-Y-X Euler angles (rad) -> (w, x, y, z), in whichever frame pair the angles are given."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    q = np.array([
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    ])
    return _canonical(q)


def quaternion_to_euler(q) -> tuple[float, float, float]:
    """(w, x, y, z) -> Z-Y-X Euler angles (roll, pitch, yaw) in rad; pitch in [-pi/2, pi/2]."""
    w, x, y, z = _canonical(np.asarray(q, dtype=float))
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return roll, pitch, yaw


def yaw_enu_to_ned(yaw: float) -> float:
    """Heading (rad): ENU yaw (from east, counter-clockwise) -> NED yaw (from north, clockwise)."""
    return wrap_angle(math.pi / 2 - yaw)


def yaw_ned_to_enu(yaw: float) -> float:
    """Heading (rad): NED yaw -> ENU yaw (the same reflection as :func:`yaw_enu_to_ned`)."""
    return wrap_angle(math.pi / 2 - yaw)


def euler_enu_flu_to_ned_frd(roll: float, pitch: float, yaw: float) -> tuple[float, float, float]:
    """Z-Y-X Euler angles (rad) of FLU in ENU -> those of FRD in NED: (roll, -pitch, pi/2 - yaw)."""
    return roll, -pitch, yaw_enu_to_ned(yaw)


def euler_ned_frd_to_enu_flu(roll: float, pitch: float, yaw: float) -> tuple[float, float, float]:
    """Z-Y-X Euler angles (rad) of FRD in NED -> those of FLU in ENU."""
    return roll, -pitch, yaw_ned_to_enu(yaw)
