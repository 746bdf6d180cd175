"""Test doubles for the executor's unit tests: a point-mass vehicle behind the VehicleLink interface.

These stand in for a vehicle only to exercise the executor's state machine, failsafes and timing
logic quickly and deterministically. They are NOT the physics (that is ``flightops.vehicle``) and
NOT a protocol peer (``flightops.sim.crazyflie`` / ``flightops.sim.px4``); end-to-end tests use those.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from flightops.fly.link import (CAP_ATTITUDE, CAP_FULL_STATE, AttitudeSetpoint, FullStateSetpoint, LinkError,
                                LinkState, LinkStats)
from flightops.setpoints import Setpoint

G = 9.81


class LockstepClock:
    def __init__(self, vehicle: "PointMassVehicle"):
        self.vehicle = vehicle

    def now(self) -> float:
        return self.vehicle.t

    def sleep_until(self, deadline: float) -> None:
        self.vehicle.advance_to(deadline)


@dataclass
class Faults:
    stale_from: float = math.inf  # states stop arriving from this time ...
    stale_until: float = math.inf  # ... until this time
    cut_from: float = math.inf  # link down (connect fails, no state) ...
    cut_until: float = math.inf
    battery_sag_at: float = math.inf
    push_at: float = math.inf  # a strong push (m/s^2) along x from this time
    push: float = 0.0
    spool_up: float = 0.0  # s after arming before the rotors push (PX4's spool-up and land detector)


class PointMassVehicle:
    """Point mass + first-order attitude response; rests on the ground at z = ``ground`` (0 unless set)."""

    def __init__(self, start=(0.0, 0.0, 0.0), mass=0.75, faults: Faults | None = None):
        self.t = 0.0
        self.mass = mass
        self.p = np.array(start, dtype=float)
        self.v = np.zeros(3)
        self.att = np.zeros(3)  # roll, pitch, yaw
        self.cmd = AttitudeSetpoint(0, 0, 0, 0, 0)
        self.full_state: FullStateSetpoint | None = None
        self.landing = False
        self.armed = False
        self.motors_off = True
        self.faults = faults or Faults()
        self.battery = 4.1
        self.states: list[LinkState] = []
        self.last_state_t = -1.0
        self.ground = 0.0
        self.armed_at = 0.0

    def advance_to(self, deadline: float, dt: float = 0.002) -> None:
        while self.t < deadline - 1e-12:
            self._step(min(dt, deadline - self.t))

    def _step(self, dt: float) -> None:
        f = self.faults
        if self.full_state is not None or self.landing:
            target = self.full_state
            if self.landing:
                target = FullStateSetpoint(np.array([self.p[0], self.p[1], self.ground - 0.1]), np.array([0, 0, -0.3]),
                                           np.zeros(3))
            acc = target.acceleration + 6.0 * (target.position - self.p) + 4.0 * (target.velocity - self.v)
            acc = acc + np.array([0, 0, G])
            acc[2] = max(acc[2], 0.2 * G)  # rotors push, never pull: at least a fifth of the weight
            thrust = self.mass * np.linalg.norm(acc)
            roll = math.asin(np.clip(-acc[1] / max(np.linalg.norm(acc), 1e-6), -1, 1))
            pitch = math.atan2(acc[0], acc[2])
            cmd = AttitudeSetpoint(roll, pitch, 0.0, 0.0, thrust)
        else:
            cmd = self.cmd
        if self.motors_off or not self.armed or self.t < self.armed_at + f.spool_up:
            cmd = AttitudeSetpoint(0, 0, 0, 0, 0)
        alpha = min(1.0, dt / 0.03)
        self.att += alpha * (np.array([cmd.roll, cmd.pitch, cmd.yaw]) - self.att)
        r, p = self.att[0], self.att[1]
        body_z = np.array([math.cos(r) * math.sin(p), -math.sin(r), math.cos(r) * math.cos(p)])
        a = body_z * cmd.thrust / self.mass - np.array([0, 0, G])
        if self.t >= f.push_at:
            a[0] += f.push
        self.v += a * dt
        self.p += self.v * dt
        if self.p[2] <= self.ground:
            self.p[2] = self.ground
            self.v[:] = np.where([True, True, False], self.v * 0.5, np.maximum(self.v, 0.0))
        self.t += dt
        if self.t >= f.battery_sag_at:
            self.battery = 3.2
        if self.t - self.last_state_t >= 0.01 - 1e-9:
            self.last_state_t = self.t
            if not (f.stale_from <= self.t < f.stale_until) and not (f.cut_from <= self.t < f.cut_until):
                w = math.cos(self.att[2] / 2)
                q = np.array([1.0, 0.0, 0.0, 0.0]) if True else np.array([w, 0, 0, math.sin(self.att[2] / 2)])
                self.states.append(LinkState(self.t, self.t, self.p.copy(), self.v.copy(), q, np.zeros(3),
                                             self.battery, self.armed, self.p[2] < self.ground + 0.01))


class PointMassLink:
    name = "point-mass test double"
    capabilities = frozenset({CAP_ATTITUDE, CAP_FULL_STATE})

    def __init__(self, vehicle: PointMassVehicle):
        self.vehicle = vehicle
        self.clock = LockstepClock(vehicle)
        self.connected = False
        self.sent_attitude = 0
        self.sent_full_state = 0
        self.emergency = False
        self.closed = False

    def _cut(self) -> bool:
        f = self.vehicle.faults
        return f.cut_from <= self.vehicle.t < f.cut_until

    def connect(self, timeout: float) -> None:
        if self._cut():
            self.vehicle.advance_to(self.vehicle.t + min(timeout, 0.5))
            raise LinkError("no answer (test double: link cut)")
        self.connected = True
        self.vehicle.advance_to(self.vehicle.t + 0.05)

    def latest_state(self):
        return self.vehicle.states[-1] if self.vehicle.states else None

    def last_heard(self):
        f = self.vehicle.faults
        if self.vehicle.t >= f.cut_from:
            return min(self.vehicle.t, f.cut_from) if self.vehicle.t < f.cut_until else self.vehicle.t
        return self.vehicle.t

    def prepare(self, timeout: float, own_tracking: bool = False) -> None:
        """Nothing to ready."""

    def arm(self, timeout: float) -> None:
        self.vehicle.armed_at = self.vehicle.t
        self.vehicle.armed = True
        self.vehicle.motors_off = False

    def disarm(self, timeout: float) -> None:
        self.vehicle.armed = False

    def send_attitude(self, sp: AttitudeSetpoint) -> None:
        if self._cut():
            return
        self.sent_attitude += 1
        self.vehicle.cmd = sp
        self.vehicle.full_state = None

    def send_full_state(self, sp: FullStateSetpoint) -> None:
        if self._cut():
            return
        self.sent_full_state += 1
        self.vehicle.full_state = sp

    def takeoff(self, height, duration):
        pass

    def land(self, duration):
        if self._cut():
            return  # nothing crosses a cut link (and the sender cannot tell)
        self.vehicle.landing = True

    def upload_trajectory(self, pieces, timeout):
        raise LinkError("not supported")

    def start_trajectory(self):
        raise LinkError("not supported")

    def emergency_stop(self):
        self.emergency = True
        self.vehicle.motors_off = True

    def stats(self):
        return LinkStats(state_rate_hz=100.0, command_rate_hz=100.0, latency_s=0.0, loss=0.0)

    def health(self):
        return None

    def close(self):
        self.closed = True


@dataclass(frozen=True)
class PDCommand:
    t: float
    roll: float
    pitch: float
    yaw: float
    yaw_rate: float
    thrust: float


class PDOuterLoop:
    """A plain PD position loop for the executor's tests (the real ones are in flightops.control)."""

    def __init__(self, mass=0.75):
        self.mass = mass

    def reset(self, t, position, velocity, setpoint=None):
        pass

    def update(self, t, position, velocity, yaw, setpoint: Setpoint):
        acc = setpoint.acceleration + 6.0 * (setpoint.position - position) + 4.0 * (setpoint.velocity - velocity)
        acc = acc + np.array([0, 0, G])
        thrust = self.mass * float(np.linalg.norm(acc))
        roll = math.asin(float(np.clip(-acc[1] / max(np.linalg.norm(acc), 1e-6), -1, 1)))
        pitch = math.atan2(acc[0], acc[2])
        return PDCommand(t, roll, pitch, 0.0, 0.0, thrust)
