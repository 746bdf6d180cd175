"""Set-up for the flights against the real Crazyflie firmware (``test_fly_crazyflie_firmware.py``).

The same chain as the imitation's flights (``crazyflie_flights.py``): ``python -m flightops fly`` in a
subprocess with stock cflib inside it, UDP over loopback; but the vehicle is the real firmware's SITL
build (``FLIGHTOPS_CF_FIRMWARE``) on our physics (:class:`~flightops.sim.crazyflie_firmware.bridge.
FirmwareCrazyflie`), here in the test's process. The test reads the vehicle's TRUE state from the
physics (never the link's report of it), and arms faults on the radio link once the vehicle is up.
"""

from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass

import numpy as np

from flightops.sim.crazyflie_firmware.bridge import FirmwareCrazyflie
from flightops.sim.faults import FaultPlan


@dataclass(frozen=True)
class Truth:
    """The physics' true state at one instant (host monotonic s and wall clock s; m, m/s world ENU; yaw rad)."""

    time: float
    wall: float
    position: np.ndarray
    velocity: np.ndarray
    yaw: float
    motors: tuple[int, int, int, int]
    crashed: bool


def _yaw(q) -> float:
    w, x, y, z = q
    return math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


class FirmwareVehicle:
    """The real firmware on our physics on a free port, its truth sampled at 50 Hz, faults armed when up.

    ``faults`` apply (their times counting from then) once the true height first exceeds
    ``arm_height`` m. Other keywords go to :class:`FirmwareCrazyflie` (``heading``, ``seed``, ...).
    """

    def __init__(self, firmware: str, first_setpoint, faults: FaultPlan | None = None, arm_height: float = 0.5,
                 **options):
        self.vehicle = FirmwareCrazyflie(firmware, port=0, start=(float(first_setpoint[0]), float(first_setpoint[1])),
                                         **options)
        self.faults = faults
        self.arm_height = arm_height
        self.faults_armed_at: float | None = None
        self.samples: list[Truth] = []
        self._stop = threading.Event()
        self._sampler = threading.Thread(target=self._sample, name="truth-sampler", daemon=True)

    def __enter__(self) -> "FirmwareVehicle":
        self.vehicle.start()
        self._sampler.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._sampler.join(timeout=5.0)
        self.vehicle.stop()

    @property
    def uri(self) -> str:
        return self.vehicle.uri

    def _sample(self) -> None:
        while not self._stop.is_set():
            snapshot = self.vehicle.snapshot()
            sample = Truth(time.monotonic(), time.time(), np.array(snapshot.position), np.array(snapshot.velocity),
                           _yaw(snapshot.quaternion), snapshot.motor_commands, snapshot.crashed)
            self.samples.append(sample)
            if self.faults is not None and self.faults_armed_at is None and sample.position[2] > self.arm_height:
                self.vehicle.set_faults(self.faults)
                self.faults_armed_at = sample.time
            self._stop.wait(0.02)

    def max_height(self) -> float:
        return max((s.position[2] for s in self.samples), default=0.0)

    def peak_descent_rate(self, since: float | None = None) -> float:
        """The fastest true descent (m/s, >= 0) seen, from ``since`` (host s) on."""
        rates = [-s.velocity[2] for s in self.samples if since is None or s.time >= since]
        return max([0.0, *rates])

    def wait_at_rest_on_ground(self, timeout: float = 20.0) -> Truth:
        """Wait until the truth is on the floor, still, motors at rest; return it (AssertionError if not)."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if self.samples:
                s = self.samples[-1]
                if s.position[2] < 0.02 and np.linalg.norm(s.velocity) < 0.05 and max(s.motors) < 1000:
                    return s
            time.sleep(0.05)
        raise AssertionError(f"the vehicle is not at rest on the ground: {self.samples[-1] if self.samples else None}")
