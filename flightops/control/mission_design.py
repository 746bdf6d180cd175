"""The NLH∞ design a mission flies with: one function, one set of inputs, for real flights and simulations.

``flightops fly``, ``flightops sim``, the in-process simulator's :func:`~flightops.sim.closed_loop.fly`,
the batch runner of the Monte Carlo studies and ``flightops control --setpoints`` all design the
outer loop here, from what the mission fixes and the setpoint file carries:

- ``max_acceleration``: the mission's acceleration limit (``vehicle.max_acceleration``; the setpoint
  file's ``max_acceleration``). The feed-forward of a plan spends up to this much of the tilt budget,
  and every plan of the mission respects it; so a design made for it serves every plan of the
  mission, one run of a study or a real flight alike. (Before, the simulator designed for the largest
  acceleration of the table it flew, the studies for the limit, and ``fly`` for half the budget: three
  controllers for one mission.)
- ``arrival_distance``: the mission's d_arv (eq. 4); the design tolerates a third of it, ``e_max =
  d_arv / 3``: eq. 4 asks the vehicle to stay within d_arv of a target for delta t_DA, and a third
  leaves room for the noise and the transients of the approach; but never less than
  :data:`MIN_POSITION_TOLERANCE` (0.1 m). The tolerance sets the loop's bandwidth (``w = sqrt(u_max /
  e_max)``), and a tighter one asks for more than the real loop allows: the Crazyflie lab mission
  (d_arv 0.1 m) designed for e_max 0.033 m tracked 0.09 m RMS on the real firmware (CrazySim SITL,
  the firmware's Kalman estimate 11-12 ms late), and one flight fell at 1.2 m/s, against 0.010 m RMS
  designed for 0.1 m; the in-process simulator, without the estimator's lag, flew both. Designed for
  the 16 ms the crazyflie21 profile now carries (``sensor.latency``), the 0.033 m design fell too
  (1.2 m/s): the delay is not all of it (the linearised loop keeps a 72 ms delay margin there), so
  the floor stays.

A file without these lines (written before they existed, or by hand) is designed for the paper's
d_arv of 0.3 m (``e_max`` 0.1 m, what ``fly`` used before) and, without a limit, for the largest
acceleration its samples hold.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from flightops.control.nlhinf import NLHinfDesign
from flightops.vehicle.profiles import VehicleProfile

#: d_arv (m) of a setpoint file that does not give one: the paper's (Section V).
DEFAULT_ARRIVAL_DISTANCE = 0.3
#: The smallest tracking error (m) a design is made to tolerate (module docstring: the loop's delay).
MIN_POSITION_TOLERANCE = 0.1


@dataclass(frozen=True)
class MissionDesignInputs:
    """What a mission gives the NLH∞ design: its acceleration limit (m/s^2) and its d_arv (m)."""

    max_acceleration: float
    arrival_distance: float

    @property
    def position_tolerance(self) -> float:
        """e_max, m: a third of d_arv, and at least :data:`MIN_POSITION_TOLERANCE`."""
        return max(self.arrival_distance / 3.0, MIN_POSITION_TOLERANCE)

    @classmethod
    def of_table(cls, table, arrival_distance: float | None = None) -> "MissionDesignInputs":
        """The inputs a setpoint table carries: its ``max_acceleration`` and ``arrival_distance`` lines.

        ``arrival_distance`` stands in where the file has none (the simulator passes the mission spec's);
        without either, :data:`DEFAULT_ARRIVAL_DISTANCE`. Without a ``max_acceleration`` line, the
        largest horizontal acceleration of the samples.
        """
        meta = table.meta
        limit = meta.max_acceleration
        if limit is None:
            limit = float(np.max(np.linalg.norm(table.acceleration[:, :2], axis=1))) if len(table.t) else 0.0
        arrival = meta.arrival_distance if meta.arrival_distance is not None else arrival_distance
        return cls(max_acceleration=float(limit),
                   arrival_distance=float(DEFAULT_ARRIVAL_DISTANCE if arrival is None else arrival))

    @classmethod
    def of_spec(cls, spec) -> "MissionDesignInputs":
        """The inputs of a mission spec (:class:`~flightops.world.MissionSpec`): what its plans' files carry."""
        return cls(max_acceleration=float(spec.vehicle.max_acceleration), arrival_distance=float(spec.arrival_distance))


def mission_design(profile: VehicleProfile, rate_hz: float, inputs: MissionDesignInputs) -> NLHinfDesign:
    """The NLH∞ design of ``profile`` at the outer-loop rate ``rate_hz`` (Hz) for a mission's ``inputs``."""
    return NLHinfDesign.for_profile(profile, rate_hz, max_acceleration=inputs.max_acceleration,
                                    position_tolerance=inputs.position_tolerance)
