"""N real Crazyflie firmwares in one physics world: ``flightops sim crazyflie --count N --firmware PATH``.

Each vehicle is a whole :class:`~.bridge.FirmwareCrazyflie` (its own ``cf2`` process, its own cflib UDP
port ``port + k``, its own fault plan and physics core seeded ``seed + k``), started
``stepped_externally``: one thread here runs every bridge's loop on one clock, in real time at the
firmware's IMU rate (1 kHz). Each wake-up it hears every firmware, then for each step due lets the
world (:class:`~flightops.sim.fleet_world.FleetWorld`: collisions, downwash) act on the vehicles'
true states and steps every vehicle's physics, then feeds every firmware its readings and its
client's packets, as the single bridge's loop does for one (:meth:`FirmwareCrazyflie._bridge_loop`).

The firmwares boot one after the other (each waits for its stabilizer, :meth:`FirmwareCrazyflie.start`)
while the world already steps them all: a booted firmware keeps getting its IMU readings while the
next one boots.
"""

from __future__ import annotations

import logging
import threading
import time

from flightops.sim.crazyflie_firmware.bridge import DEFAULT_PORT, IMU_RATE_HZ, FirmwareCrazyflie
from flightops.sim.fleet_world import FleetWorld
from flightops.sim.gc_pauses import freeze_for_real_time

logger = logging.getLogger(__name__)


class FirmwareCrazyflieFleet:
    """``len(homes)`` real Crazyflie firmwares on ports ``port``, ``port + 1``, ... in one physics world.

    ``port=0`` gives each a free port; ``faults`` maps a vehicle (0-based) to its fault plan; the other
    options are each :class:`FirmwareCrazyflie`'s.
    """

    def __init__(self, firmware, homes: list[tuple[float, float]], *, port: int = DEFAULT_PORT,
                 host: str = "127.0.0.1", seed: int = 0, uncertainty: str = "none", faults: dict | None = None,
                 max_catch_up: float = 0.05, **bridge_options):
        if len(homes) < 1:
            raise ValueError("a fleet needs at least one vehicle")
        self._dt = 1.0 / IMU_RATE_HZ
        self._max_catch_up_steps = max(1, int(round(max_catch_up / self._dt)))
        faults = faults or {}
        self.vehicles = [FirmwareCrazyflie(firmware, port=0 if port == 0 else port + k, host=host,
                                           faults=faults.get(k), seed=seed + k, uncertainty=uncertainty,
                                           start=tuple(home), stepped_externally=True, **bridge_options)
                         for k, home in enumerate(homes)]
        self.binary = self.vehicles[0].binary
        self.world = FleetWorld([v.physics for v in self.vehicles], [v.physics.profile.body_radius
                                                                     for v in self.vehicles])
        self._stopping = threading.Event()
        self._thread: threading.Thread | None = None
        self._steps = 0
        self._origin = 0.0
        self.overruns = 0
        self.errors: list[str] = []
        self._observers: list = []  # called as f(t, fleet) after every step (tests sample the truth here)
        self._collisions_logged = 0

    # --- lifecycle ---------------------------------------------------------------------------------
    def start(self) -> "FirmwareCrazyflieFleet":
        """Start the world's clock, then boot every firmware in turn (a failure stops them all)."""
        freeze_for_real_time()
        self._stopping.clear()
        self._origin = time.monotonic() - self._steps * self._dt
        self._thread = threading.Thread(target=self._loop, name="firmware-crazyflie-fleet-world", daemon=True)
        self._thread.start()
        try:
            for v in self.vehicles:
                v.start()
        except BaseException:
            self.stop()
            raise
        return self

    def stop(self) -> None:
        for v in self.vehicles:
            v.stop()
        self._stopping.set()
        if self._thread is not None:
            self._thread.join(timeout=3.0)
            self._thread = None

    def __enter__(self) -> "FirmwareCrazyflieFleet":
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

    # --- the world's clock -------------------------------------------------------------------------
    def step(self) -> list[tuple[bytes, bytes | None]]:
        """One step of the world: the interactions, then every vehicle's physics step; each one's readings."""
        forces = self.world.interact(self.time)  # from each core's body summary (cheaper than its state)
        readings = []
        for v, force in zip(self.vehicles, forces):
            v.external_force = force
            readings.append(v.step_once())
        self._steps += 1
        for c in self.world.collisions[self._collisions_logged:]:
            logger.warning("firmware Crazyflie fleet: vehicles %d and %d collided at %.2f s (%.3f m apart): both "
                           "crash", c.vehicles[0] + 1, c.vehicles[1] + 1, c.t, c.distance)
        self._collisions_logged = len(self.world.collisions)
        for observer in self._observers:
            observer(self.time, self)
        return readings

    def _loop(self) -> None:
        while not self._stopping.is_set():
            for v in self.vehicles:
                v.drain()
            due = int((time.monotonic() - self._origin) / self._dt) - self._steps
            if due <= 0:
                time.sleep(max(0.0, self._origin + (self._steps + 1) * self._dt - time.monotonic()))
                continue
            if due > self._max_catch_up_steps:
                skipped = due - self._max_catch_up_steps
                self.overruns += skipped
                self._origin += skipped * self._dt
                due = self._max_catch_up_steps
            imu = [[] for _ in self.vehicles]
            extras = [[] for _ in self.vehicles]
            try:
                for _ in range(due):
                    for k, (reading, extra) in enumerate(self.step()):
                        imu[k].append(reading)
                        if extra is not None:
                            extras[k].append(extra)
            except Exception as exc:  # never silently: kept and logged, the loop goes on
                logger.exception("firmware Crazyflie fleet: world step failed")
                self.errors.append(f"{type(exc).__name__}: {exc}")
                self._stopping.wait(0.1)
                continue
            for v, readings, extra in zip(self.vehicles, imu, extras):
                v.feed(readings, extra)
