"""One physics world for several simulated vehicles: collisions between them and downwash.

Each vehicle keeps its own physics core (:class:`~flightops.sim.quadrotor.SimulatedQuadrotor`); the
world is what couples them. Before every physics step its owner (a fleet of simulated Crazyflies or PX4s,
:mod:`flightops.sim.fleet_stepping`) calls :meth:`FleetWorld.interact` with every vehicle's true state,
applies the downwash forces it returns and crashes the vehicles it names.

- **Collisions.** Two vehicles whose centres are closer than the sum of their body radii
  (``VehicleProfile.body_radius``: arm plus propeller) both crash (:attr:`CrashReason.COLLISION`:
  motors off, they fall), and the world records a :class:`Collision`. Two vehicles both resting on the
  ground (below :data:`GROUND_HEIGHT`) do not collide: they stand where they were put.
- **Downwash** (:func:`downwash_forces`). A vehicle below another, within a cylinder of radius
  ``DOWNWASH_RADIUS_FACTOR`` body radii of the upper one's axis and up to :data:`DOWNWASH_DEPTH` m below
  it, gets a downward force ``DOWNWASH_GAIN * T_upper * (1 - (r / R)^2) / (1 + dz / DOWNWASH_Z0)^2``
  (``T_upper`` the upper vehicle's total rotor thrust, N; ``r`` the horizontal offset; ``dz`` the height
  below). The cylinder's size follows the downwash region Crazyswarm keeps clear between Crazyflies
  (Preiss et al., "Crazyswarm: A large nano-quadcopter swarm", ICRA 2017: an ellipsoid of 0.12 m
  horizontal and 0.3 m vertical radius; here ~0.14 m and 1 m, as the brief asks). The shape is
  ASSUMED: a parabolic jet profile across the cylinder, and a force decaying as the inverse square of
  the distance below (a round jet's centreline speed falls as 1/distance, its dynamic pressure as
  its square), with ``DOWNWASH_GAIN`` and ``DOWNWASH_Z0`` picked so that a Crazyflie 0.3 m below
  another feels ~6 % of its weight and one touching its rotor wake about half the upper one's thrust
  (Jain et al., "Modeling of aerodynamic disturbances for proximity flight of multirotors", ICUAS
  2019, measure effects of this order; their model is not what is written here).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: the downwash cylinder's radius, in the upper vehicle's body radii (ASSUMED from Preiss et al. 2017)
DOWNWASH_RADIUS_FACTOR = 2.0
#: m below the upper vehicle where its downwash stops (ASSUMED)
DOWNWASH_DEPTH = 1.0
#: the fraction of the upper vehicle's thrust felt right below it (ASSUMED)
DOWNWASH_GAIN = 0.5
#: m: the distance over which the downwash falls to a quarter (ASSUMED)
DOWNWASH_Z0 = 0.15
#: m: below this both vehicles stand on the ground (no collision between them)
GROUND_HEIGHT = 0.02


@dataclass(frozen=True)
class Body:
    """One vehicle at one instant, as the world sees it (SI, world ENU)."""

    position: np.ndarray
    thrust: float  # N, total rotor thrust (0 with the motors off)
    radius: float  # m, body radius
    crashed: bool = False


@dataclass(frozen=True)
class Collision:
    t: float  # s, the world's clock
    vehicles: tuple[int, int]  # 0-based indices
    distance: float  # m between the centres
    position: tuple[tuple[float, ...], tuple[float, ...]]


def downwash_forces(bodies: list[Body]) -> np.ndarray:
    """(N, 3) downwash force (N, world) on every body from every other above it (module docstring)."""
    forces = np.zeros((len(bodies), 3))
    for i, upper in enumerate(bodies):
        if upper.crashed or upper.thrust <= 0:
            continue
        radius = DOWNWASH_RADIUS_FACTOR * upper.radius
        for j, lower in enumerate(bodies):
            if j == i:
                continue
            d = np.asarray(upper.position, float) - np.asarray(lower.position, float)
            dz, r = float(d[2]), float(np.hypot(d[0], d[1]))
            if not (0.0 < dz <= DOWNWASH_DEPTH and r < radius):
                continue
            forces[j, 2] -= DOWNWASH_GAIN * upper.thrust * (1.0 - (r / radius) ** 2) / (1.0 + dz / DOWNWASH_Z0) ** 2
    return forces


def collisions(bodies: list[Body]) -> list[tuple[int, int, float]]:
    """The pairs (i, j, distance) closer than the sum of their radii, not both crashed nor both on the ground."""
    found = []
    for i in range(len(bodies)):
        for j in range(i + 1, len(bodies)):
            a, b = bodies[i], bodies[j]
            if a.crashed and b.crashed:
                continue
            pa, pb = np.asarray(a.position, float), np.asarray(b.position, float)
            if pa[2] < GROUND_HEIGHT and pb[2] < GROUND_HEIGHT:
                continue
            distance = float(np.linalg.norm(pa - pb))
            if distance < a.radius + b.radius:
                found.append((i, j, distance))
    return found


class FleetWorld:
    """Couples the physics cores of several vehicles (see the module docstring)."""

    def __init__(self, physics: list, radii: list[float]):
        if len(physics) != len(radii):
            raise ValueError("one radius per vehicle")
        self.physics = list(physics)
        self.radii = [float(r) for r in radii]
        self.collisions: list[Collision] = []
        self.forces = np.zeros((len(physics), 3))

    def bodies(self, states=None) -> list[Body]:
        """Every vehicle as a :class:`Body`, from ``states`` (each core's state, already taken) or the cores'
        :meth:`~flightops.sim.quadrotor.SimulatedQuadrotor.body_summary`."""
        if states is None:
            out = []
            for core, radius in zip(self.physics, self.radii):
                position, thrust, crashed = core.body_summary()
                out.append(Body(position, thrust, radius, crashed))
            return out
        out = []
        for s, radius in zip(states, self.radii):
            out.append(Body(np.array(s.position, float), float(np.sum(s.motor_thrusts)) if s.armed else 0.0,
                            radius, bool(s.crashed)))
        return out

    def interact(self, t: float, states=None) -> np.ndarray:
        """Find the collisions now (crash both, record them) and return the downwash forces (N, 3);
        ``states``: every core's state now, if the caller has them (saves taking them again)."""
        bodies = self.bodies(states)
        for i, j, distance in collisions(bodies):
            for k in (i, j):
                self.physics[k].crash()
            self.collisions.append(Collision(float(t), (i, j), distance,
                                             (tuple(bodies[i].position.tolist()), tuple(bodies[j].position.tolist()))))
        self.forces = downwash_forces(bodies)
        return self.forces

    def collision_records(self) -> list[dict]:
        """The collisions so far as plain records (1-based vehicles), for a command's summary."""
        return [{"t": c.t, "vehicles": [c.vehicles[0] + 1, c.vehicles[1] + 1], "distance_m": c.distance}
                for c in self.collisions]

    def step(self, dt: float, t: float) -> None:
        """Interact, then advance every core ``dt`` with its downwash as its disturbance (the world alone;
        a fleet of protocol peers applies the forces itself through each peer's step)."""
        forces = self.interact(t)
        for core, force in zip(self.physics, forces):
            core.set_disturbance(force)
            core.advance(dt)
