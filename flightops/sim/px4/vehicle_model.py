"""What the simulated PX4 reads off the physics core: its estimate, and its thrust map.

The MAVLink peer never integrates anything itself. It drives the simulator's
:class:`~flightops.sim.quadrotor.SimulatedQuadrotor` (built with
:func:`~flightops.sim.quadrotor.build_quadrotor`, as the simulated Crazyflie's is): the same physics
core, with the PX4 profile and its PX4-like inner loop, serves the in-process runs, the Monte Carlo
batch and this peer.

Frames and units are ours (world ENU, body FLU, SI): the peer converts from PX4's NED/FRD with
:mod:`flightops.sim.px4.frames` (its own conversions, not the links') before it calls the model.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
import numpy as np

from flightops.errors import FlightopsError
from flightops.sim.px4.estimator import Ekf2Error


@dataclass(frozen=True)
class Estimate:
    """What the simulated PX4 publishes as its estimate: the true position and velocity (ENU) plus
    EKF2's error (:mod:`flightops.sim.px4.estimator`), with the true attitude and body rates (no
    attitude-estimation error: PX4's EKF attitude was 0.1 deg from the truth on real PX4 SITL)."""

    position: np.ndarray
    velocity: np.ndarray
    quaternion: np.ndarray
    body_rates: np.ndarray


def estimate_of(state, error: Ekf2Error) -> Estimate:
    """The estimate of the physics core's true ``state`` (``SimulatedQuadrotor.state``, taken once per tick)."""
    return Estimate(np.asarray(state.position, dtype=float) + error.position,
                    np.asarray(state.velocity, dtype=float) + error.velocity,
                    np.asarray(state.quaternion, dtype=float), np.asarray(state.body_rates, dtype=float))


def normalised_thrust_of(profile) -> tuple[float, float]:
    """(hover command, hover newtons) of the profile's PX4 thrust map: command u means
    ``u * hover_newtons / hover_command`` newtons, and MPC_THR_HOVER is ``hover_command``."""
    thrust_map = getattr(profile, "thrust_map", None)
    if thrust_map is None or getattr(thrust_map, "kind", "") != "px4_normalised":
        raise FlightopsError(f"the vehicle profile {getattr(profile, 'name', profile)!r} has no PX4 normalised "
                             "thrust map (thrust_map.kind 'px4_normalised'); pick a PX4 profile such as px4_x500")
    hover, newtons = float(thrust_map.hover_command), float(thrust_map.hover_newtons)
    if not (0.0 < hover < 1.0 and newtons > 0 and math.isfinite(newtons)):
        raise FlightopsError(f"the vehicle profile's thrust map cannot hover (hover command {hover:g})")
    return hover, newtons
