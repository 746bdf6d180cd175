"""Find and run a PX4 SITL build (``bin/px4`` of ``px4_sitl_default``) as a child process.

The build is the user's, made outside this repository from PX4-Autopilot's public source
(``docs/real-firmware.md``); flightops only runs it. ``--firmware PATH`` and ``FLIGHTOPS_PX4_SITL`` name
the build folder (``PX4-Autopilot/build/px4_sitl_default``) or a PX4-Autopilot checkout holding it.

Each run is one PX4 *instance* ``i`` (``bin/px4 -i i``) in a fresh working folder (PX4 keeps its
parameters, logs and mission storage there), so two runs never share state. PX4's instance convention
gives its ports: the simulator link on TCP ``4560 + i`` (PX4 connects; the simulator listens), the
onboard MAVLink link sending to UDP ``14540 + i`` from ``14580 + i``, the ground-station link from
``18570 + i`` to 14550. Parameters are given at boot through PX4's ``PX4_PARAM_<NAME>`` environment
variables, which its start-up script applies after the airframe's defaults.
"""

from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import tempfile
import time
from pathlib import Path

from flightops.errors import InputError

ENVIRONMENT_VARIABLE = "FLIGHTOPS_PX4_SITL"
#: what PX4's commander prints once every pre-flight check passes
READY = "Ready for takeoff"
_CANDIDATES = (".", "build/px4_sitl_default")


def find_build(path: str | os.PathLike | None, source: str = "--firmware") -> Path:
    """The PX4 SITL build folder at ``path`` (holding ``bin/px4`` and ``etc/init.d-posix/rcS``); an
    InputError naming ``source`` if there is none."""
    expected = ("a PX4 SITL build folder holding bin/px4 and etc/ (PX4-Autopilot/build/px4_sitl_default; "
                f"also {ENVIRONMENT_VARIABLE})")
    if path is None or not str(path).strip():
        raise InputError(source, "", expected, path)
    base = Path(path).expanduser()
    for candidate in (base / name for name in _CANDIDATES):
        binary = candidate / "bin" / "px4"
        if binary.is_file() and os.access(binary, os.X_OK) and (candidate / "etc" / "init.d-posix" / "rcS").is_file():
            return candidate.resolve()
    raise InputError(source, "", expected, str(path))


def instance_ports(instance: int) -> dict[str, int]:
    """PX4 SITL's ports for instance ``instance`` (its start-up scripts' convention)."""
    return {"simulator_tcp": 4560 + instance, "onboard_remote": 14540 + instance, "onboard_local": 14580 + instance,
            "gcs_local": 18570 + instance}


def _free(instance: int) -> bool:
    ports = instance_ports(instance)
    checks = [(socket.SOCK_STREAM, ports["simulator_tcp"])]
    checks += [(socket.SOCK_DGRAM, ports[name]) for name in ("onboard_remote", "onboard_local", "gcs_local")]
    for kind, port in checks:
        with socket.socket(socket.AF_INET, kind) as probe:
            try:
                probe.bind(("127.0.0.1", port))
            except OSError:
                return False
    return True


#: the instances whose onboard ports are their own (from 10 on PX4 sends every instance's to 14549)
INSTANCES = range(0, 10)


def free_instances(avoid_ports=(), first: int = 1) -> list[int]:
    """The PX4 instances ``first``-9 whose ports are all free and whose onboard port (``14540 + i``, which our
    relay to the ground takes) is none of ``avoid_ports`` (the ground station's)."""
    avoid = set(avoid_ports)
    return [i for i in INSTANCES if i >= first and instance_ports(i)["onboard_remote"] not in avoid and _free(i)]


def free_instance(avoid_port: int | None = None, avoid_ports=()) -> int:
    """The first PX4 instance 1-9 whose ports are all free (and whose onboard port is not ``avoid_port`` nor
    one of ``avoid_ports``)."""
    found = free_instances({avoid_port, *avoid_ports})
    if not found:
        raise InputError("PX4 instance", "", "a free PX4 SITL instance 1-9 (their TCP 4560+i and UDP 14540+i ports)",
                         "all taken")
    return found[0]


class Px4Process:
    """``bin/px4 -i INSTANCE`` of a build in its own working folder; its console goes to ``console.log`` there.

    ``environment``: PX4's start-up variables (``PX4_SIM_MODEL``, ``PX4_SIMULATOR``, ...); ``params``:
    {NAME: value} given as ``PX4_PARAM_<NAME>``. ``keep_log``: keep PX4's own flight logs (``log/``, its ULogs:
    tens of MB a flight) when it stops; otherwise they are deleted then and only the small rest of the folder
    (the console, parameters, mission storage) is left (a test suite started hundreds of PX4s, 1.2 GB in the
    temporary folder).
    """

    def __init__(self, build: Path, instance: int, environment: dict[str, str], params: dict[str, float],
                 keep_log: bool = False):
        self.keep_log = bool(keep_log)
        self.build = Path(build)
        self.instance = int(instance)
        self.workdir = Path(tempfile.mkdtemp(prefix=f"flightops-px4-{self.instance}-"))
        self.console_path = self.workdir / "console.log"
        env = dict(os.environ, **environment)
        env.update({f"PX4_PARAM_{name}": _param_text(value) for name, value in params.items()})
        rcs = self.build / "etc" / "init.d-posix" / "rcS"
        with open(self.console_path, "w") as out:
            self._process = subprocess.Popen(
                [str(self.build / "bin" / "px4"), "-i", str(self.instance), "-d", "-s", str(rcs), "-w",
                 str(self.workdir), str(self.build / "etc")], cwd=self.workdir, env=env, stdout=out,
                stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, start_new_session=True)

    def alive(self) -> bool:
        return self._process.poll() is None

    @property
    def returncode(self) -> int | None:
        return self._process.poll()

    def console(self) -> str:
        try:
            return self.console_path.read_text(errors="replace")
        except OSError:
            return ""

    def console_tail(self, lines: int = 12) -> str:
        return "\n".join(self.console().splitlines()[-lines:])

    def ready(self) -> bool:
        """Whether PX4 said it is ready for take-off (every pre-flight check passed)."""
        return READY in self.console()

    @property
    def log_folder(self) -> Path:
        """Where PX4 writes its ULogs (kept after :meth:`stop` only with ``keep_log``)."""
        return self.workdir / "log"

    def stop(self, timeout: float = 10.0) -> None:
        """SIGTERM to PX4's process group, SIGKILL if it lingers (idempotent); then its ULogs are deleted
        unless ``keep_log``."""
        if self._process.poll() is None:
            try:
                os.killpg(self._process.pid, signal.SIGTERM)
                self._process.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                os.killpg(self._process.pid, signal.SIGKILL)
                self._process.wait(timeout=5.0)
            except ProcessLookupError:
                pass
        if not self.keep_log:
            shutil.rmtree(self.log_folder, ignore_errors=True)

    def wait_ready(self, timeout: float, alive_check=lambda: None) -> None:
        """Block until :meth:`ready`; RuntimeError with PX4's last words if it exits or ``timeout`` passes.
        ``alive_check()`` is called while waiting and may raise (a simulator that failed)."""
        deadline = time.monotonic() + timeout
        while not self.ready():
            if not self.alive():
                raise RuntimeError(f"PX4 exited with code {self.returncode} while booting; it printed:\n"
                                   f"{self.console_tail()}")
            alive_check()
            if time.monotonic() > deadline:
                raise RuntimeError(f"PX4 was not ready for take-off within {timeout:g} s; it printed:\n"
                                   f"{self.console_tail()}")
            time.sleep(0.2)


def _param_text(value: float) -> str:
    number = float(value)
    return str(int(number)) if number.is_integer() else repr(number)
