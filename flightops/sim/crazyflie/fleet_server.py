"""N simulated Crazyflies in one physics world: ``flightops sim crazyflie --count N``.

Each vehicle is a whole :class:`~flightops.sim.crazyflie.server.SimulatedCrazyflie` (its own UDP port,
``port + k``: 19850, 19851, ... is cflib's scan range; its own radio, fault plan, firmware subsystems
and physics core, seeded ``seed + k``), started ``stepped_externally``: one thread steps them all
on one clock, in real time, at the physics rate, and before every step the world
(:class:`~flightops.sim.fleet_world.FleetWorld`) finds collisions between them (both crash) and sets
each one's downwash force. The clock and the world are the fleets' shared
:class:`~flightops.sim.fleet_stepping.SteppedFleet` (after a host stall of more than ``max_catch_up`` s
the physics skips ahead no further, ``overruns`` counts the skipped steps). ``max_catch_up`` is 0.5 s, as
the PX4 fleet's, not the single vehicle's 0.1 s: stepping three vehicles, a loaded host's stalls of
0.1-0.5 s made the world skip ~3 s of a 46 s flight (1484 steps, a CI run beside other work), the
vehicles lagged their references and one tripped its tracking bound; a stall of up to 0.5 s is now
integrated afterwards (at 0.28 ms a step of three vehicles, ~70 ms of CPU for the whole 0.5 s).
"""

from __future__ import annotations

from flightops.sim.crazyflie.server import DEFAULT_PORT, SimulatedCrazyflie
from flightops.sim.fleet_stepping import SteppedFleet
from flightops.sim.fleet_stepping import default_homes as _default_homes


def default_homes(count: int, spacing: float = 0.5) -> list[tuple[float, float]]:
    """``count`` homes along x, ``spacing`` m apart, centred on the origin."""
    return _default_homes(count, spacing)


class SimulatedCrazyflieFleet(SteppedFleet):
    """``count`` simulated Crazyflies on ports ``port``, ``port + 1``, ... in one physics world.

    ``port=0`` gives each a free port. ``faults`` maps a vehicle (0-based) to its fault plan; the other
    options are each :class:`SimulatedCrazyflie`'s.
    """

    what = "simulated Crazyflie"

    def __init__(self, homes: list[tuple[float, float]], *, port: int = DEFAULT_PORT, host: str = "127.0.0.1",
                 physics_rate_hz: float = 500.0, seed: int = 0, uncertainty: str = "none", faults: dict | None = None,
                 max_catch_up: float = 0.5, **peer_options):
        if len(homes) < 1:
            raise ValueError("a fleet needs at least one vehicle")
        faults = faults or {}
        vehicles = [SimulatedCrazyflie(port=0 if port == 0 else port + k, host=host,
                                       physics_rate_hz=physics_rate_hz, faults=faults.get(k), seed=seed + k,
                                       uncertainty=uncertainty, start=tuple(home), stepped_externally=True,
                                       **peer_options)
                    for k, home in enumerate(homes)]
        from flightops.vehicle.profiles import get_profile

        radius = get_profile("crazyflie21").body_radius
        super().__init__(vehicles, [radius] * len(vehicles), 1.0 / physics_rate_hz, max_catch_up)

    @property
    def uris(self) -> list[str]:
        return [v.uri for v in self.vehicles]

    def _physics_of(self, vehicle):
        return vehicle.physics

    def _state_of(self, vehicle):
        return vehicle.last_state

    def _step_vehicle(self, vehicle, force, dt: float) -> None:  # dt: always the physics step (no merging)
        vehicle.external_force = force
        vehicle.step_once()
