"""Real PX4 SITL as a test peer: PX4-Autopilot's ``px4_sitl_default`` build flying its SIH quadrotor.

:class:`Px4Sitl` starts the build's ``bin/px4`` (folder from ``FLIGHTOPS_PX4_SITL``) as an instance of
its own in a temporary working folder, with ``PX4_SIM_MODEL=sihsim_quadx`` (PX4's simulator-in-hardware
physics, no Gazebo) and parameters through PX4's ``PX4_PARAM_<NAME>`` environment variables, and waits
for its commander's "Ready for takeoff". PX4's instance convention gives the ports: the offboard
(onboard-mode) MAVLink link sends to ``14540 + i``, where our links listen; SIH's display link sends
the simulation's true state (HIL_STATE_QUATERNION, 25 Hz) to ``19410 + i``, which :class:`SihTruth`
reads: the truth a test asserts on, never the link's report of it.

Nothing here builds PX4 or ships any of its code; the build is the user's (``docs/real-firmware.md``).
"""

from __future__ import annotations

import math
import socket
import subprocess
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

READY = "Ready for takeoff"
REPO = Path(__file__).resolve().parents[1]


def plan_paper_sil_x500(folder: Path) -> Path:
    """missions/paper_sil.yaml for the x500 profile, planned into ``folder`` with its QGC export; the folder."""
    from flightops.console import Console
    from flightops.planning.outputs import plan_to_files

    spec = folder / "paper_sil_x500.yaml"
    spec.write_text((REPO / "missions" / "paper_sil.yaml").read_text().replace("profile: paper\n",
                                                                              "profile: px4_x500\n"))
    plan_to_files(str(spec), folder, exports=("qgc",), console=Console(True))
    return folder


def fly_cli(target, link: str, log_dir, *options: str, timeout: float = 400.0):
    """``flightops fly TARGET --json`` in a subprocess: (the process, its JSON report or None). PX4's default
    offboard-loss action (Position) is refused by the preflight, so Land is set through the link, as a user
    would."""
    import json
    import sys

    process = subprocess.run([sys.executable, "-m", "flightops", "fly", str(target), "--link", link, "--log",
                              str(log_dir), "--json", "--px4-param", "COM_OBL_RC_ACT=4", *options],
                             cwd=REPO, capture_output=True, text=True, timeout=timeout)
    report = json.loads(process.stdout) if process.stdout.strip().startswith("{") else None
    return process, report
EARTH_RADIUS = 6_371_000.0


def _ports_free(instance: int) -> bool:
    for port in (14540 + instance, 14580 + instance, 18570 + instance, 19410 + instance, 19450 + instance,
                 14280 + instance, 13030 + instance):
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
            try:
                probe.bind(("127.0.0.1", port))
            except OSError:
                return False
    return True


def free_instance() -> int:
    for instance in range(1, 10):
        if _ports_free(instance):
            return instance
    raise RuntimeError("no free PX4 SITL instance (1-9): their UDP ports are all taken")


@dataclass(frozen=True)
class TruthSample:
    """SIH's true state: host monotonic s; position m ENU from where it started; velocity m/s ENU."""

    time: float
    position: np.ndarray
    velocity: np.ndarray


class SihTruth:
    """HIL_STATE_QUATERNION from SIH's display link, as ENU positions relative to the first sample."""

    def __init__(self, port: int):
        from pymavlink import mavutil

        self._conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=254)
        self.samples: list[TruthSample] = []
        self._origin = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="sih-truth", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            msg = self._conn.recv_match(type="HIL_STATE_QUATERNION", blocking=True, timeout=0.2)
            if msg is None:
                continue
            lat, lon, alt = math.radians(msg.lat * 1e-7), math.radians(msg.lon * 1e-7), msg.alt * 1e-3
            if self._origin is None:
                self._origin = (lat, lon, alt)
            lat0, lon0, alt0 = self._origin
            east = (lon - lon0) * math.cos(lat0) * EARTH_RADIUS
            north = (lat - lat0) * EARTH_RADIUS
            self.samples.append(TruthSample(time.monotonic(), np.array([east, north, alt - alt0]),
                                            np.array([msg.vy, msg.vx, -msg.vz]) * 0.01))

    def latest(self) -> TruthSample | None:
        return self.samples[-1] if self.samples else None

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=1.0)
        self._conn.close()


class Px4Sitl:
    """One PX4 SITL instance flying SIH. ``params``: {NAME: value} set at boot. The process is flightops' own
    :class:`~flightops.sim.px4_firmware.process.Px4Process` (the build found as ``--firmware`` finds it)."""

    def __init__(self, build: str, params: dict | None = None, model: str = "sihsim_quadx",
                 boot_timeout: float = 90.0):
        from flightops.sim.px4_firmware.process import find_build

        self.build = find_build(build, "FLIGHTOPS_PX4_SITL")
        self.params = dict(params or {})
        self.model = model
        self.boot_timeout = boot_timeout
        self.instance = free_instance()
        self.process = None
        self.truth: SihTruth | None = None

    @property
    def offboard_port(self) -> int:
        return 14540 + self.instance

    def link(self, kind: str) -> str:
        """The ``--link`` spec of our link ``kind`` (``px4``: MAVSDK, ``mavlink``: pymavlink) to it."""
        if kind == "px4":
            return f"px4:udpin://0.0.0.0:{self.offboard_port}"
        return f"mavlink:udpin:0.0.0.0:{self.offboard_port}"

    def start(self) -> "Px4Sitl":
        from flightops.sim.px4_firmware.process import Px4Process

        self.process = Px4Process(self.build, self.instance, {"PX4_SIM_MODEL": self.model}, self.params)
        self.truth = SihTruth(19410 + self.instance)
        try:
            self.process.wait_ready(self.boot_timeout)
            deadline = time.monotonic() + 10.0
            while self.truth.latest() is None:
                if time.monotonic() > deadline:
                    raise RuntimeError(f"no true state from SIH on port {19410 + self.instance}:\n{self.tail()}")
                time.sleep(0.1)
        except BaseException:
            self.stop()
            raise
        return self

    def tail(self, lines: int = 25) -> str:
        return "" if self.process is None else self.process.console_tail(lines)

    def stop(self) -> None:
        if self.truth is not None:
            self.truth.close()
        if self.process is not None:
            self.process.stop()

    def __enter__(self) -> "Px4Sitl":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()
