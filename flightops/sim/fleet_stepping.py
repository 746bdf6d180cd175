"""N protocol peers in one physics world, stepped by one thread on one clock, in real time.

What the simulated fleets share: the Crazyflies of ``flightops sim crazyflie --count N``
(:mod:`flightops.sim.crazyflie.fleet_server`) and the PX4s of ``flightops sim px4 --count N``
(:mod:`flightops.sim.px4.fleet_server`). Each vehicle is a whole protocol peer (its own socket, fault
plan, firmware imitation and physics core) started without a physics thread of its own; the
:class:`SteppedFleet` here owns the one thread that steps them all at a fixed step ``dt``, and before
every step the world (:class:`~flightops.sim.fleet_world.FleetWorld`) finds the collisions between
them (both crash) and hands each its downwash force.

The clock keeps the single peer's rule: it steps as many steps as the wall clock says are due, and
after a host stall of more than ``max_catch_up`` s it skips ahead rather than integrate the whole
stall at once (:attr:`SteppedFleet.overruns` counts the skipped steps: on a loaded host the simulated
vehicles then lag real time). A fleet whose vehicles take a step of any length (the PX4's tick, like the
single simulated PX4's, integrates the wall time elapsed, up to 50 ms) merges up to
:attr:`SteppedFleet.max_merged` due steps into one instead of running them one after another
(:attr:`~SteppedFleet.merged` counts the steps so merged): behind the wall clock after a short stall, it
catches up in one step rather than in a burst that costs as many steps' CPU time and so falls further
behind on a loaded host. A subclass says what a vehicle's physics core and state are and how one vehicle
steps (:meth:`SteppedFleet._physics_of`, :meth:`~SteppedFleet._state_of`, :meth:`~SteppedFleet._step_vehicle`).
"""

from __future__ import annotations

import logging
import threading
import time

from flightops.sim.fleet_world import FleetWorld
from flightops.sim.gc_pauses import freeze_for_real_time

logger = logging.getLogger(__name__)


def default_homes(count: int, spacing: float) -> list[tuple[float, float]]:
    """``count`` homes along x, ``spacing`` m apart, centred on the origin (m, world ENU)."""
    return [((k - (count - 1) / 2.0) * spacing, 0.0) for k in range(count)]


class SteppedFleet:
    """The vehicles ``vehicles`` (already built, not started) in one world stepped every ``dt`` s.

    ``radii``: each vehicle's body radius (m, the world's collision test). ``observers`` added with
    :meth:`add_observer` are called as ``f(t, fleet)`` after every step, on the stepping thread (tests
    sample the TRUE positions there).
    """

    #: the kind of vehicle, for the log's lines and the thread's name
    what = "simulated vehicle"
    #: the most due steps merged into one (1: every step is ``dt``; the vehicles' step must take any length)
    max_merged = 1

    def __init__(self, vehicles: list, radii: list[float], dt: float, max_catch_up: float = 0.1):
        if len(vehicles) < 1:
            raise ValueError("a fleet needs at least one vehicle")
        if not dt > 0:
            raise ValueError(f"the fleet's step must be > 0 s, got {dt}")
        self.vehicles = list(vehicles)
        self._dt = float(dt)
        self._max_catch_up_steps = max(1, int(round(max_catch_up / self._dt)))
        self.world = FleetWorld([self._physics_of(v) for v in self.vehicles], radii)
        self._stopping = threading.Event()
        self._thread: threading.Thread | None = None
        self._steps = 0
        self._origin = 0.0
        self.overruns = 0
        self.merged = 0
        self.errors: list[str] = []
        self._observers: list = []
        self._collisions_logged = 0

    # ---------------------------------------------------------------- what a subclass says
    def _physics_of(self, vehicle):
        """The vehicle's physics core (:class:`~flightops.sim.quadrotor.SimulatedQuadrotor`)."""
        raise NotImplementedError

    def _state_of(self, vehicle):
        """The vehicle's true state after its last step (no copy: read between steps)."""
        raise NotImplementedError

    def _step_vehicle(self, vehicle, force, dt: float) -> None:
        """One step of ``dt`` s (the fleet's :attr:`dt`, or several merged) of the vehicle with ``force`` (N,
        world ENU) from the world added."""
        raise NotImplementedError

    # ---------------------------------------------------------------- lifecycle
    def start(self):
        started = []
        try:
            for v in self.vehicles:
                v.start()
                started.append(v)
        except BaseException:
            for v in started:
                v.stop()
            raise
        freeze_for_real_time()
        self._start_clock()
        return self

    def _start_clock(self) -> None:
        """Start the world's thread (stepping from now on, in real time)."""
        self._stopping.clear()
        self._origin = time.monotonic() - self._steps * self._dt
        name = self.what.replace(" ", "-")
        self._thread = threading.Thread(target=self._loop, name=f"{name}-fleet-world", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self._stopping.set()
        if self._thread is not None:
            self._thread.join(timeout=3.0)
            self._thread = None
        for v in self.vehicles:
            v.stop()

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    # ---------------------------------------------------------------- the clock
    @property
    def time(self) -> float:
        """s of simulated time stepped so far."""
        return self._steps * self._dt

    @property
    def dt(self) -> float:
        return self._dt

    def add_observer(self, observer) -> None:
        self._observers.append(observer)

    def true_positions(self) -> list:
        """Every vehicle's TRUE position (m, world ENU, (3,)) after the last step (read between steps: an observer)."""
        return [self._state_of(v).position for v in self.vehicles]

    def step(self, steps: int = 1) -> None:
        """One step of the world (``steps`` of :attr:`dt` merged): the interactions, then every vehicle's step."""
        forces = self.world.interact(self.time, [self._state_of(v) for v in self.vehicles])
        for v, force in zip(self.vehicles, forces):
            self._step_vehicle(v, force, steps * self._dt)
        self._steps += steps
        for c in self.world.collisions[self._collisions_logged:]:
            logger.warning("%s fleet: vehicles %d and %d collided at %.2f s (%.3f m apart): both crash", self.what,
                           c.vehicles[0] + 1, c.vehicles[1] + 1, c.t, c.distance)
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
            while due > 0:
                steps = min(due, self.max_merged)
                try:
                    self.step(steps)
                except Exception as exc:  # never silently: kept and logged, the loop goes on
                    logger.exception("%s fleet: world step failed", self.what)
                    self.errors.append(f"{type(exc).__name__}: {exc}")
                    self._stopping.wait(0.1)
                    break
                self.merged += steps - 1
                due -= steps
