"""N simulated Crazyflies in one physics world: ``flightops sim crazyflie --count N``.

Each vehicle is a whole :class:`~flightops.sim.crazyflie.server.SimulatedCrazyflie` (its own UDP port,
``port + k``: 19850, 19851, ... is cflib's scan range; its own radio, fault plan, firmware subsystems
and physics core, seeded ``seed + k``), started ``stepped_externally``: one thread here steps them all
on one clock, in real time, at the physics rate, and before every step the world
(:class:`~flightops.sim.fleet_world.FleetWorld`) finds collisions between them (both crash) and sets
each one's downwash force. The clock keeps the single vehicle's rule: after a host stall of more than
``max_catch_up`` s the physics skips ahead no further (``overruns`` counts the skipped steps).
"""

from __future__ import annotations

import logging
import threading
import time

from flightops.sim.crazyflie.server import DEFAULT_PORT, SimulatedCrazyflie
from flightops.sim.fleet_world import FleetWorld

logger = logging.getLogger(__name__)


def default_homes(count: int, spacing: float = 0.5) -> list[tuple[float, float]]:
    """``count`` homes along x, ``spacing`` m apart, centred on the origin."""
    return [((k - (count - 1) / 2.0) * spacing, 0.0) for k in range(count)]


class SimulatedCrazyflieFleet:
    """``count`` simulated Crazyflies on ports ``port``, ``port + 1``, ... in one physics world.

    ``port=0`` gives each a free port. ``faults`` maps a vehicle (0-based) to its fault plan; the other
    options are each :class:`SimulatedCrazyflie`'s.
    """

    def __init__(self, homes: list[tuple[float, float]], *, port: int = DEFAULT_PORT, host: str = "127.0.0.1",
                 physics_rate_hz: float = 500.0, seed: int = 0, uncertainty: str = "none", faults: dict | None = None,
                 max_catch_up: float = 0.1, **peer_options):
        if len(homes) < 1:
            raise ValueError("a fleet needs at least one vehicle")
        self._dt = 1.0 / physics_rate_hz
        self._max_catch_up_steps = max(1, int(round(max_catch_up / self._dt)))
        faults = faults or {}
        self.vehicles = [SimulatedCrazyflie(port=0 if port == 0 else port + k, host=host,
                                            physics_rate_hz=physics_rate_hz, faults=faults.get(k), seed=seed + k,
                                            uncertainty=uncertainty, start=tuple(home), stepped_externally=True,
                                            **peer_options)
                         for k, home in enumerate(homes)]
        from flightops.vehicle.profiles import get_profile

        radius = get_profile("crazyflie21").body_radius
        self.world = FleetWorld([v.physics for v in self.vehicles], [radius] * len(self.vehicles))
        self._stopping = threading.Event()
        self._thread: threading.Thread | None = None
        self._steps = 0
        self._origin = 0.0
        self.overruns = 0
        self.errors: list[str] = []
        self._observers: list = []  # called as f(t, fleet) after every step (tests sample the truth here)
        self._collisions_logged = 0

    def start(self) -> "SimulatedCrazyflieFleet":
        started = []
        try:
            for v in self.vehicles:
                v.start()
                started.append(v)
        except BaseException:
            for v in started:
                v.stop()
            raise
        self._stopping.clear()
        self._origin = time.monotonic() - self._steps * self._dt
        self._thread = threading.Thread(target=self._loop, name="sim-crazyflie-fleet-world", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stopping.set()
        if self._thread is not None:
            self._thread.join(timeout=3.0)
            self._thread = None
        for v in self.vehicles:
            v.stop()

    def __enter__(self) -> "SimulatedCrazyflieFleet":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    @property
    def uris(self) -> list[str]:
        return [v.uri for v in self.vehicles]

    @property
    def time(self) -> float:
        return self._steps * self._dt

    def add_observer(self, observer) -> None:
        self._observers.append(observer)

    def step(self) -> None:
        """One step of the world: interactions, then every vehicle's stabilizer and physics step."""
        t = self.time
        forces = self.world.interact(t, [v.last_state for v in self.vehicles])
        for v, force in zip(self.vehicles, forces):
            v.external_force = force
            v.step_once()
        self._steps += 1
        for c in self.world.collisions[self._collisions_logged:]:
            logger.warning("simulated Crazyflie fleet: vehicles %d and %d collided at %.2f s (%.3f m apart): both "
                           "crash", c.vehicles[0] + 1, c.vehicles[1] + 1, c.t, c.distance)
        self._collisions_logged = len(self.world.collisions)
        for observer in self._observers:
            observer(self.time, self)

    def _loop(self) -> None:
        while not self._stopping.is_set():
            due = int((time.monotonic() - self._origin) / self._dt) - self._steps
            if due <= 0:
                self._stopping.wait(max(0.0, self._origin + (self._steps + 1) * self._dt - time.monotonic()))
                continue
            if due > self._max_catch_up_steps:
                skipped = due - self._max_catch_up_steps
                self.overruns += skipped
                self._origin += skipped * self._dt
                due = self._max_catch_up_steps
            for _ in range(due):
                try:
                    self.step()
                except Exception as exc:  # never silently: kept and logged, the loop goes on
                    logger.exception("simulated Crazyflie fleet: world step failed")
                    self.errors.append(f"{type(exc).__name__}: {exc}")
                    self._stopping.wait(0.1)
                    break
