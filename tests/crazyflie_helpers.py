"""Shared set-up for the Crazyflie tests: a simulated Crazyflie on a free loopback port, its fixtures, and waiting.

A test module takes the fixtures by importing them: ``cflib_drivers`` (autouse), ``recorder``, and
``peer = peer_fixture(check_errors=...)``.
"""

from __future__ import annotations

import threading
import time
from typing import Callable

import cflib.crtp
import pytest

from flightops.sim.crazyflie import FaultPlan, SimulatedCrazyflie
from point_mass_test_double import PointMassTestDouble

_drivers = threading.Lock()


def init_cflib() -> None:
    with _drivers:
        if not cflib.crtp.CLASSES:
            cflib.crtp.init_drivers()


def start_peer(faults: FaultPlan | None = None, observer=None, auto_arming: bool = True,
               port: int = 0) -> tuple[SimulatedCrazyflie, PointMassTestDouble]:
    """A started simulated Crazyflie flying the point-mass TEST DOUBLE, on its own free port."""
    double = PointMassTestDouble()
    peer = SimulatedCrazyflie(double, port=port, physics_rate_hz=500.0, faults=faults, decode_observer=observer,
                              auto_arming=auto_arming)
    return peer.start(), double


@pytest.fixture(autouse=True)
def cflib_drivers():
    init_cflib()


@pytest.fixture
def recorder():
    return Recorder()


def peer_fixture(check_errors: bool):
    """A ``peer`` fixture: a started peer on the point-mass double (``peer.double``), observed by ``recorder``;
    with ``check_errors``, the test also fails if the peer met an error (``peer.errors()``)."""

    @pytest.fixture
    def peer(recorder):
        peer, double = start_peer(observer=recorder)
        peer.double = double
        yield peer
        peer.stop()
        if check_errors:
            assert peer.errors() == []

    return peer


def wait_until(predicate: Callable[[], bool], timeout: float = 10.0, interval: float = 0.01) -> bool:
    """Poll ``predicate`` until it holds or ``timeout`` s (generous: the machine may be loaded) pass."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(interval)
    return predicate()


def wait_vehicle_time(peer: SimulatedCrazyflie, seconds: float, timeout: float = 30.0) -> None:
    """Wait until the vehicle's own clock has advanced ``seconds``."""
    start = peer.snapshot().time
    assert wait_until(lambda: peer.snapshot().time >= start + seconds, timeout), "the vehicle clock stalled"


class Recorder:
    """Collects (monotonic time, setpoint) pairs from the peer's decode observer."""

    def __init__(self) -> None:
        self.items: list = []
        self._lock = threading.Lock()

    def __call__(self, when, setpoint) -> None:
        with self._lock:
            self.items.append((when, setpoint))

    def setpoints(self) -> list:
        with self._lock:
            return [setpoint for _, setpoint in self.items]
