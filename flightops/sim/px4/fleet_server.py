"""N simulated PX4s in one physics world: ``flightops sim px4 --count N``.

Each vehicle is a whole :class:`~flightops.sim.px4.server.SimulatedPx4` (its own MAVLink socket,
commander, parameters, fault plan, EKF2 error and physics core, seeded ``seed + k``), on PX4 SITL's
multi-instance convention: instance k (0-based) has ``MAV_SYS_ID`` k + 1 and its onboard link sends
to UDP ``port + k`` (14540, 14541, ...: ``px4-rc.mavlink`` starts instance k's onboard link with
``-o $((14540+px4_instance))``), where a ground station listens with ``udpin://0.0.0.0:14540+k``. As
the single ``flightops sim px4`` does, each sends from an ephemeral port (PX4 binds ``14580+k``).

Every vehicle's local frame starts where it rests at boot (its home), as a real PX4's estimator does,
and all of them share one geodetic ``origin`` for the world, so each reports its own home as its
GPS_GLOBAL_ORIGIN. They are started ``stepped_externally``: one thread
(:class:`~flightops.sim.fleet_stepping.SteppedFleet`) ticks them all at ``tick_hz`` on one clock, in
real time, and before every tick the world (:class:`~flightops.sim.fleet_world.FleetWorld`) finds
collisions between them (both crash) and sets each one's downwash force.
"""

from __future__ import annotations

from dataclasses import replace

from flightops.sim.faults import FaultPlan
from flightops.sim.fleet_stepping import SteppedFleet
from flightops.sim.px4.server import Px4PeerConfig, SimulatedPx4, find_free_port

#: the ground station's UDP port of instance 0's onboard link (PX4 SITL); instance k's is this + k
DEFAULT_PORT = 14540
#: m between the default homes (along x): well over an x500's separation of 1.12 m
DEFAULT_SPACING = 3.0


def fleet_link_spec(ports: list[int], kind: str = "px4", host: str = "127.0.0.1") -> str:
    """The ``flightops fly --link`` value that reaches a PX4 fleet's vehicles in order: MAVSDK's (``px4``) or
    pymavlink's (``mavlink``), listening on each vehicle's port."""
    joined = ",".join(str(p) for p in ports)
    return f"px4:udpin://{host}:{joined}" if kind == "px4" else f"mavlink:udpin:{host}:{joined}"


class SimulatedPx4Fleet(SteppedFleet):
    """``homes`` (x, y m, world ENU) -> one simulated PX4 at each, sending to ``config.port`` + k.

    ``config`` is every vehicle's :class:`Px4PeerConfig` (its ``origin`` the world frame's on Earth, its
    ``params`` PX4 parameter overrides); vehicle k (0-based) takes ``port + k``, ``system_id + k`` and
    ``seed + k`` from it (``port=0``: each a free port, for tests). ``faults`` maps a vehicle (0-based)
    to its fault plan (default: none, seeded ``seed + k``). ``max_catch_up``: the longest host stall (s) the world
    integrates after it (in steps of up to :attr:`MAX_TICK`, so catching up costs a few ticks' CPU, not a burst of
    every tick missed); beyond it the vehicles fall behind the wall clock (:attr:`overruns`).
    """

    what = "simulated PX4"
    #: the single simulated PX4's longest tick (its physics thread integrates the wall time elapsed, up to 50 ms)
    MAX_TICK = 0.05

    def __init__(self, homes: list[tuple[float, float]], config: Px4PeerConfig | None = None, *,
                 profile="px4_x500", physics_rate_hz: float = 500.0, uncertainty: str = "none",
                 faults: dict | None = None, heading: float = 0.0, max_catch_up: float = 0.5):
        from flightops.sim.quadrotor import build_quadrotor
        from flightops.vehicle.profiles import get_profile

        if len(homes) < 1:
            raise ValueError("a fleet needs at least one vehicle")
        config = config or Px4PeerConfig(port=DEFAULT_PORT)
        faults = faults or {}
        self.profile = get_profile(profile) if isinstance(profile, str) else profile
        self.ports = [find_free_port(config.host) if config.port == 0 else config.port + k for k in range(len(homes))]
        vehicles = []
        for k, home in enumerate(homes):
            seed = config.seed + k
            model = build_quadrotor(self.profile, seed, physics_rate_hz, uncertainty,
                                    start=(float(home[0]), float(home[1]), 0.0), heading=heading)
            own = replace(config, port=self.ports[k], system_id=config.system_id + k, seed=seed)
            vehicles.append(SimulatedPx4(model, self.profile, own, faults.get(k) or FaultPlan(seed=seed),
                                         stepped_externally=True))
        self.homes = [(float(h[0]), float(h[1])) for h in homes]
        # the physics core's compiled step loads on its first call (0.3-0.9 s here): a throwaway core takes
        # that now, not the world's thread at the first take-off (a stall every vehicle would lag behind)
        spare = build_quadrotor(self.profile, 0, physics_rate_hz)
        spare.command_attitude(0.0, 0.0, 0.0)
        spare.advance(1.0 / physics_rate_hz)
        super().__init__(vehicles, [self.profile.body_radius] * len(vehicles), 1.0 / config.tick_hz, max_catch_up)
        self.max_merged = max(1, int(self.MAX_TICK * config.tick_hz))

    def link_spec(self, kind: str = "px4", host: str = "127.0.0.1") -> str:
        return fleet_link_spec(self.ports, kind, host)

    def _physics_of(self, vehicle: SimulatedPx4):
        return vehicle.model

    def _state_of(self, vehicle: SimulatedPx4):
        return vehicle.true_state()

    def _step_vehicle(self, vehicle: SimulatedPx4, force, dt: float) -> None:
        vehicle.external_force = force
        vehicle.step_once(dt)

