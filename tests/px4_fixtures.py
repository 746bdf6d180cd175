"""Shared set-up for the PX4 tests: a simulated PX4 on a free loopback port, and its links."""

from __future__ import annotations

import math
import time

import numpy as np

from flightops.fly.links.px4_frames import quaternion_to_euler
from flightops.sim.faults import FaultPlan
from flightops.sim.px4.server import Px4PeerConfig, SimulatedPx4, find_free_port
from flightops.sim.quadrotor import build_quadrotor

#: Parameters that make landings quick in tests (PX4's defaults: 0.7 m/s, 1 s, 2 s).
#: Faster landings than PX4's defaults, and the offboard-loss action the executor requires (Land; PX4's
#: default, Position, is refused: see flightops.fly.links.px4_failsafes)
QUICK = (("MPC_LAND_SPEED", 1.5), ("LNDMC_TRIG_TIME", 0.3), ("COM_DISARM_LAND", 0.3), ("COM_OBL_RC_ACT", 4))
START = (1.0, -2.0, 0.0)
LINKS = ("mavsdk", "pymavlink")


def start_vehicle(params=(), faults: FaultPlan | None = None, start=START, seed: int = 3, **config) -> SimulatedPx4:
    model = build_quadrotor("px4_x500", seed, start=start)
    profile = model.profile
    port = find_free_port()
    peer = SimulatedPx4(model, profile, Px4PeerConfig(port=port, params=QUICK + tuple(params), seed=seed, **config),
                        faults or FaultPlan(seed=seed))
    return peer.start()


def open_link(kind: str, peer: SimulatedPx4):
    if kind == "mavsdk":
        from flightops.fly.links.mavsdk_link import open_px4_link

        return open_px4_link(f"udpin://127.0.0.1:{peer.config.port}", peer.profile)
    from flightops.fly.links.pymavlink_link import open_mavlink_link

    return open_mavlink_link(f"udpin:127.0.0.1:{peer.config.port}", peer.profile)


def wait_for(condition, timeout: float, step: float = 0.05) -> bool:
    """Poll ``condition`` until it holds or ``timeout`` s pass (a bound against hangs, not a speed test)."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if condition():
            return True
        time.sleep(step)
    return condition()


def yaw_of(quaternion) -> float:
    return quaternion_to_euler(quaternion)[2]


def angle_error(a: float, b: float) -> float:
    return abs(math.remainder(a - b, 2 * math.pi))


def hover_attitude(link, mass: float, height: float, yaw: float, duration: float):
    """A small altitude PD on the link's state -> attitude setpoints at ~100 Hz for ``duration`` s (yaw: a step)."""
    from flightops.fly.link import AttitudeSetpoint

    weight = mass * 9.80665
    end = time.monotonic() + duration
    while time.monotonic() < end:
        state = link.latest_state()
        dz, vz = height - state.position[2], state.velocity[2]
        accel = np.clip(4.0 * dz - 3.0 * vz, -4.0, 4.0)
        link.send_attitude(AttitudeSetpoint(0.0, 0.0, yaw, 0.0, mass * accel + weight))
        time.sleep(0.01)


def stream_position(link, goal, seconds: float) -> None:
    """One full-state setpoint (``goal`` m ENU, at rest, yaw 0) streamed at ~50 Hz for ``seconds``."""
    from flightops.fly.link import FullStateSetpoint

    setpoint = FullStateSetpoint(np.asarray(goal, dtype=float), np.zeros(3), np.zeros(3), 0.0)
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        link.send_full_state(setpoint)
        time.sleep(0.02)


def fly_to(link, start, goal, yaw: float, move: float, hold: float):
    """Full-state setpoints at ~100 Hz: a smooth (cubic) move from ``start`` to ``goal`` in ``move`` s, then hold."""
    from flightops.fly.link import FullStateSetpoint

    start, goal = np.asarray(start, dtype=float), np.asarray(goal, dtype=float)
    t0 = time.monotonic()
    while (t := time.monotonic() - t0) < move + hold:
        s = min(1.0, t / move)
        p = start + (goal - start) * (3 * s * s - 2 * s ** 3)
        v = (goal - start) * (6 * s - 6 * s * s) / move if s < 1 else np.zeros(3)
        a = (goal - start) * (6 - 12 * s) / move ** 2 if s < 1 else np.zeros(3)
        link.send_full_state(FullStateSetpoint(p, v, a, yaw))
        time.sleep(0.01)
