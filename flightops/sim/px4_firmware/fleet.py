"""N real PX4s in one physics world: ``flightops sim px4 --count N --firmware BUILD``.

Each vehicle is a whole :class:`~.bridge.FirmwarePx4` (its own ``bin/px4 -i`` process and working folder,
its own relay to the ground on ``port + k``, fault plan and physics core seeded ``seed + k``), started
``stepped_externally``: one thread (:class:`~flightops.sim.fleet_stepping.SteppedFleet`) runs every
bridge's lockstep on one clock, in real time at the sensor rate (250 Hz). Each step the world
(:class:`~flightops.sim.fleet_world.FleetWorld`: collisions, downwash) acts on the vehicles' true states,
every vehicle's physics advances 4 ms and its PX4 gets that instant's sensors, and then the world waits
for every PX4's motor outputs (up to ``LOCKSTEP_PATIENCE`` each), as the single bridge's loop does for one.
The PX4s compute their steps side by side (sensors go to all before any answer is awaited), and the
slowest sets the pace: a world behind the wall clock runs its steps back to back, and more than ``max_catch_up``
behind gives the difference up (:attr:`~SteppedFleet.overruns`, in steps); every PX4, its clock the sensors'
timestamps, then lags real time with it (and never misses a step).

The ports. PX4 instance ``i`` sends its onboard link to UDP ``14540 + i``, which the vehicle's relay
(:class:`~.ground_link.GroundLink`: the fault plan's loss, cuts and stalls) takes, so the ground station
listens elsewhere: vehicle k's relay sends to ``port + k`` (14540, 14541, ... as the imitation fleet,
``--link px4:udpin://0.0.0.0:14540,14541``), and the instances are the first free ones of 1-9 whose
onboard port is none of those (for two vehicles on 14540-14541: instances 2 and 3, MAVLink systems 3
and 4). All of them must be free before anything starts (:func:`check_instances`).

The frame. Every physics core shares one geodetic ``origin`` and rests at its home; each PX4's EKF2 sets
its local origin where it boots, so each reports its own home as its GPS_GLOBAL_ORIGIN, as the
imitation fleet's vehicles do (``flightops fly`` anchors each plan there and checks it against the plan's
home on Earth).

The PX4s boot side by side while the world already steps them (a booting PX4 needs its sensors); a
PX4 is fed from the step it connects on, its clock starting there.
"""

from __future__ import annotations

import logging

from flightops.errors import InputError
from flightops.sim.fleet_stepping import SteppedFleet
from flightops.sim.px4.fleet_server import fleet_link_spec
from flightops.sim.px4.geo import GeoOrigin
from flightops.sim.px4_firmware.bridge import SENSOR_RATE_HZ, FirmwarePx4
from flightops.sim.px4_firmware.process import find_build, free_instances

logger = logging.getLogger(__name__)

#: the ground station's UDP port of vehicle 0 (PX4 SITL's first onboard port); vehicle k's is this + k
DEFAULT_PORT = 14540


def check_instances(count: int, ground_ports, option: str = "--count") -> list[int]:
    """The ``count`` PX4 instances a fleet would take (free, onboard ports clear of ``ground_ports``), or an
    InputError naming ``option`` and what is taken."""
    found = free_instances(ground_ports)
    if len(found) < count:
        raise InputError(option, "", f"{count} free PX4 SITL instances of 1-9 (each its TCP 4560+i and UDP 14540+i, "
                                     f"14580+i, 18570+i, with 14540+i none of the ground ports "
                                     f"{min(ground_ports)}-{max(ground_ports)})",
                         f"{len(found)} free ({', '.join(map(str, found)) or 'none'})")
    return found[:count]


class FirmwarePx4Fleet(SteppedFleet):
    """``len(homes)`` real PX4s sending to ``port``, ``port + 1``, ... in one physics world.

    ``homes``: (x, y m, world ENU about ``origin``); ``faults`` maps a vehicle (0-based) to its fault plan
    (its clock that PX4's first arming); ``params``: PX4 parameters every vehicle boots with. The other
    options are each :class:`FirmwarePx4`'s. InputError (nothing started) for a missing build or too few
    free instances.
    """

    what = "PX4 SITL"

    def __init__(self, build, homes: list[tuple[float, float]], *, port: int = DEFAULT_PORT, host: str = "127.0.0.1",
                 listen: bool = False, profile="px4_x500", seed: int = 0, uncertainty: str = "none",
                 origin: GeoOrigin = GeoOrigin(), faults: dict | None = None, params: dict | None = None,
                 heading: float = 0.0, max_catch_up: float = 0.5, **bridge_options):
        if len(homes) < 1:
            raise ValueError("a fleet needs at least one vehicle")
        self.build = find_build(build)
        self.ports = [int(port) + k for k in range(len(homes))]
        self.instances = check_instances(len(homes), self.ports)
        faults = faults or {}
        vehicles = [FirmwarePx4(self.build, port=p, host=host, listen=listen, profile=profile, seed=seed + k,
                                uncertainty=uncertainty, start=tuple(home), heading=heading, origin=origin,
                                faults=faults.get(k), params=params, stepped_externally=True, avoid_ports=self.ports,
                                **bridge_options)
                    for k, (p, home) in enumerate(zip(self.ports, homes))]
        self.homes = [(float(h[0]), float(h[1])) for h in homes]
        self.profile = vehicles[0].profile
        super().__init__(vehicles, [v.profile.body_radius for v in vehicles], 1.0 / SENSOR_RATE_HZ, max_catch_up)
        self.boot_overruns = 0

    # ---------------------------------------------------------------- lifecycle
    def start(self) -> "FirmwarePx4Fleet":
        """Start the world's clock, boot every PX4 side by side and wait until each is ready for take-off (a
        failure stops them all). :attr:`boot_overruns`: the steps the world skipped while they booted."""
        self.step()  # the first step loads the compiled physics: not on the world's real-time clock
        self._start_clock()
        try:
            for v in self.vehicles:
                v.launch()
            self.instances = [v.instance for v in self.vehicles]  # as they were free now (checked when built)
            for v in self.vehicles:
                v.wait_ready()
            self.boot_overruns = self.overruns
        except BaseException:
            self.stop()
            raise
        return self

    def link_spec(self, kind: str = "px4", host: str = "127.0.0.1") -> str:
        return fleet_link_spec(self.ports, kind, host)

    def errors_of_vehicles(self) -> list[str]:
        return [f"vehicle {k + 1}: {e}" for k, v in enumerate(self.vehicles) for e in v.errors()]

    # ---------------------------------------------------------------- the world's step
    def step(self, steps: int = 1) -> None:
        """The world's step (every vehicle's physics and sensors), then every PX4's motor outputs for it."""
        super().step(steps)
        for v in self.vehicles:
            v.await_outputs()

    def _physics_of(self, vehicle: FirmwarePx4):
        return vehicle.physics

    def _state_of(self, vehicle: FirmwarePx4):
        return vehicle.physics.state

    def _step_vehicle(self, vehicle: FirmwarePx4, force, dt: float) -> None:
        vehicle.external_force = force
        vehicle.step_once()
