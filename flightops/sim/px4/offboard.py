"""Offboard setpoints: SET_ATTITUDE_TARGET and SET_POSITION_TARGET_LOCAL_NED.

Each setpoint is converted to world ENU / body FLU once, here, and kept as the latest one; it
also counts as PX4's offboard "proof of life". The signal is present while setpoints arrive at
2 Hz or faster (PX4's 0.5 s freshness), and OFFBOARD is granted only after it has been present
for ``proof_time`` s (PX4's documentation says about a second; set 0 to accept a switch on the
first setpoint, as PX4's commander code does). The commander watches :meth:`age` against
COM_OF_LOSS_T for the offboard-loss failsafe.

SET_ATTITUDE_TARGET carries q (body FRD to NED, w first) and a normalised thrust. pymavlink
2.4.50's common dialect stops before the ``thrust_body`` extension that MAVSDK also fills; when
the type mask says THRUST_BODY_SET the extension is read from the raw payload, otherwise the
``thrust`` field is used.
"""

from __future__ import annotations

import collections
import math
import struct
import threading
from dataclasses import dataclass

import numpy as np

from flightops.sim.px4.frames import attitude_to_enu_flu, euler_zyx, heading_to_enu, world_to_enu

SIGNAL_FRESH = 0.5  # s: PX4's offboard signal timeout (2 Hz proof of life)

# SET_ATTITUDE_TARGET type_mask bits (ATTITUDE_TARGET_TYPEMASK_*)
ATT_IGNORE_ROLL_RATE, ATT_IGNORE_PITCH_RATE, ATT_IGNORE_YAW_RATE = 1, 2, 4
ATT_THRUST_BODY_SET, ATT_IGNORE_THROTTLE, ATT_IGNORE_ATTITUDE = 32, 64, 128
# SET_POSITION_TARGET_LOCAL_NED type_mask bits (POSITION_TARGET_TYPEMASK_*)
POS_IGNORE = (1 | 2 | 4)
VEL_IGNORE = (8 | 16 | 32)
ACC_IGNORE = (64 | 128 | 256)
FORCE_SET, YAW_IGNORE, YAW_RATE_IGNORE = 512, 1024, 2048
MAV_FRAME_LOCAL_NED = 1


@dataclass(frozen=True)
class AttitudeTarget:
    """A decoded SET_ATTITUDE_TARGET: roll, pitch, yaw (rad, ENU/FLU) and thrust (0..1)."""

    roll: float
    pitch: float
    yaw: float
    thrust: float
    yaw_rate: float | None  # rad/s about world up, when the sender gave one


@dataclass(frozen=True)
class PositionTarget:
    """A decoded SET_POSITION_TARGET_LOCAL_NED, world ENU; None where the mask ignores it."""

    position: np.ndarray | None
    velocity: np.ndarray | None
    acceleration: np.ndarray | None
    yaw: float | None


@dataclass(frozen=True)
class DecodedSetpoint:
    """What the benchmark reads back: when a setpoint was decoded (monotonic s) and its tag."""

    decoded: float
    kind: str
    tag: float  # thrust for attitude targets, x (north) for position targets


def _thrust_body_z(msg) -> float | None:
    """thrust_body[2] from the raw payload (extension after the 39-byte base), or None."""
    try:
        buf = msg.get_msgbuf()
        payload = bytes(buf[10:-2]) if buf[0] == 0xFD else bytes(buf[6:-2])
        if buf[0] == 0xFD and buf[2] & 0x01:  # signed: strip the 13-byte signature too
            payload = bytes(buf[10:-15])
        if len(payload) < 51:
            payload = payload + bytes(51 - len(payload))  # MAVLink 2 trims trailing zeros
        return struct.unpack_from("<3f", payload, 39)[2]
    except (struct.error, IndexError, TypeError):
        return None


def decode_attitude_target(msg) -> AttitudeTarget | None:
    """SET_ATTITUDE_TARGET -> :class:`AttitudeTarget` (None for rate-only setpoints)."""
    mask = msg.type_mask
    if mask & ATT_IGNORE_ATTITUDE:
        return None
    q_ned = np.array(msg.q, dtype=float)
    if not np.all(np.isfinite(q_ned)) or np.linalg.norm(q_ned) < 1e-6:
        return None
    roll, pitch, yaw = euler_zyx(attitude_to_enu_flu(q_ned))
    thrust = msg.thrust
    if mask & ATT_THRUST_BODY_SET:
        body_z = _thrust_body_z(msg)
        if body_z is not None and math.isfinite(body_z):
            thrust = -body_z
    if not math.isfinite(thrust):
        thrust = 0.0
    yaw_rate = None
    if not mask & ATT_IGNORE_YAW_RATE and math.isfinite(msg.body_yaw_rate):
        yaw_rate = -float(msg.body_yaw_rate)  # FRD z is down: a positive NED yaw rate turns clockwise
    return AttitudeTarget(roll, pitch, yaw, min(1.0, max(0.0, float(thrust))), yaw_rate)


def decode_position_target(msg, local_origin=(0.0, 0.0, 0.0)) -> PositionTarget | None:
    """SET_POSITION_TARGET_LOCAL_NED in MAV_FRAME_LOCAL_NED -> :class:`PositionTarget` (world ENU: the
    local position plus ``local_origin``, where the local frame starts in the world)."""
    if msg.coordinate_frame != MAV_FRAME_LOCAL_NED:
        return None
    mask = msg.type_mask

    def vector(bits, values):
        if mask & bits == bits:
            return None
        v = np.array(values, dtype=float)
        return world_to_enu(v) if np.all(np.isfinite(v)) else None

    position = vector(POS_IGNORE, (msg.x, msg.y, msg.z))
    if position is not None:
        position = position + np.asarray(local_origin, dtype=float)
    velocity = vector(VEL_IGNORE, (msg.vx, msg.vy, msg.vz))
    acceleration = None if mask & FORCE_SET else vector(ACC_IGNORE, (msg.afx, msg.afy, msg.afz))
    yaw = None if mask & YAW_IGNORE or not math.isfinite(msg.yaw) else heading_to_enu(float(msg.yaw))
    if position is None and velocity is None and acceleration is None:
        return None
    return PositionTarget(position, velocity, acceleration, yaw)


class OffboardInput:
    """The offboard setpoint stream as the vehicle sees it. Thread-safe."""

    handles = ("SET_ATTITUDE_TARGET", "SET_POSITION_TARGET_LOCAL_NED")

    def __init__(self, proof_time: float = 1.0, record: bool = False):
        self.proof_time = proof_time
        self._lock = threading.Lock()
        self._last: float | None = None
        self._stream_since: float | None = None
        self.latest: AttitudeTarget | PositionTarget | None = None
        self.count = 0
        self.rejected = 0
        self.decoded = collections.deque(maxlen=200_000) if record else None

    def on_message(self, msg, peer) -> None:
        if not peer.addressed_to_me(msg):
            return
        now = peer.now()
        if msg.get_type() == "SET_ATTITUDE_TARGET":
            target = decode_attitude_target(msg)
            tag = msg.thrust
        else:
            target = decode_position_target(msg, peer.local_origin)
            tag = msg.x
        if target is None:
            self.rejected += 1
            return
        with self._lock:
            if self._last is None or now - self._last > SIGNAL_FRESH:
                self._stream_since = now
            self._last = now
            self.latest = target
            self.count += 1
            if self.decoded is not None:
                self.decoded.append(DecodedSetpoint(now, msg.get_type(), float(tag)))

    def age(self, now: float) -> float:
        """Seconds since the last setpoint (inf if none ever came)."""
        with self._lock:
            return math.inf if self._last is None else now - self._last

    def signal_present(self, now: float) -> bool:
        """PX4's offboard signal: a setpoint within the last 0.5 s."""
        return self.age(now) < SIGNAL_FRESH

    def streamed_for(self, now: float) -> float:
        """How long (s) the current unbroken setpoint stream has lasted (0 if none)."""
        with self._lock:
            if self._last is None or now - self._last >= SIGNAL_FRESH:
                return 0.0
            return now - self._stream_since

    def ready_for_offboard(self, now: float) -> bool:
        """Whether a DO_SET_MODE OFFBOARD would be granted now."""
        with self._lock:
            if self._last is None or now - self._last >= SIGNAL_FRESH:
                return False
            return now - self._stream_since >= self.proof_time


class OffboardTask:
    """Fly the latest offboard setpoint (the commander's task while in OFFBOARD).

    Attitude targets go to the model's attitude loop with the thrust mapped to newtons by the
    vehicle's motors (``thrust_newtons``: PX4's mixer and the rotors' curve). Position targets go to
    the model's position controller; a velocity-only target moves a position reference that
    starts where the vehicle was, an acceleration-only one holds position and velocity at the
    estimate and feeds the acceleration forward. A missing yaw keeps the yaw of the moment the
    setpoint type began, as PX4 holds the heading.
    """

    def __init__(self, offboard: OffboardInput, thrust_newtons):
        self.offboard = offboard
        self.thrust_newtons = thrust_newtons  # normalised thrust setpoint -> N (the vehicle's motors)
        self._reference: np.ndarray | None = None
        self._yaw = 0.0
        self._last_time: float | None = None

    def reset(self, estimate, yaw: float) -> None:
        self._reference = np.array(estimate.position, dtype=float)
        self._yaw = yaw
        self._last_time = None

    def command(self, now: float, estimate, landed: bool):
        from flightops.sim.px4.flight_tasks import AttitudeCommand, PositionCommand, ZERO

        dt = 0.0 if self._last_time is None else max(0.0, now - self._last_time)
        self._last_time = now
        target = self.offboard.latest
        if isinstance(target, AttitudeTarget):
            self._reference = np.array(estimate.position, dtype=float)
            self._yaw = target.yaw
            return AttitudeCommand(target.roll, target.pitch, target.yaw, self.thrust_newtons(target.thrust))
        if isinstance(target, PositionTarget):
            yaw = target.yaw if target.yaw is not None else self._yaw
            velocity = target.velocity if target.velocity is not None else ZERO
            acceleration = target.acceleration if target.acceleration is not None else ZERO
            if target.position is not None:
                position = target.position
                self._reference = np.array(position, dtype=float)
            elif target.velocity is not None:
                self._reference = self._reference + velocity * dt
                position = self._reference
            else:
                position = np.array(estimate.position, dtype=float)
                velocity = np.array(estimate.velocity, dtype=float)
                self._reference = position
            return PositionCommand(np.array(position), np.array(velocity), np.array(acceleration), yaw)
        return AttitudeCommand(0.0, 0.0, self._yaw, 0.0)
