"""Find and run the Crazyflie SITL firmware binary (``cf2``) as a child process.

The binary is built outside this repository from public source (the CrazySim project's fork of
crazyflie-firmware, branch ``sitl-release``, CMake project ``sitl_make``, target ``cf2``); flightops
only runs it. ``--firmware PATH`` and ``FLIGHTOPS_CF_FIRMWARE`` name either the binary or a folder
holding it (``sitl_make/build/cf2`` below a firmware checkout, or the build folder itself).

The firmware writes nothing to disk; it prints its console (``DEBUG_PRINT``) to stdout, which is kept
in a file beside the run so that a failure can say what the firmware said last.
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import tempfile
import threading
from collections import deque
from pathlib import Path

from flightops.errors import InputError

ENVIRONMENT_VARIABLE = "FLIGHTOPS_CF_FIRMWARE"
_CANDIDATES = ("cf2", "build/cf2", "sitl_make/build/cf2")


def find_firmware(path: str | os.PathLike | None, source: str = "--firmware") -> Path:
    """The ``cf2`` binary at ``path`` (a file, or a folder holding it); InputError naming ``source`` if none."""
    if path is None or not str(path).strip():
        raise InputError(source, "", f"the Crazyflie SITL binary cf2 (or its build folder; also {ENVIRONMENT_VARIABLE})",
                         path)
    base = Path(path).expanduser()
    candidates = [base] if base.is_file() else [base / name for name in _CANDIDATES]
    for candidate in candidates:
        if candidate.is_file() and os.access(candidate, os.X_OK):
            return candidate.resolve()
    raise InputError(source, "", "an executable Crazyflie SITL binary cf2, or a folder holding it "
                     "(sitl_make/build/cf2 of the CrazySim firmware fork)", str(path))


def _die_with_parent() -> None:
    """In the child, before the firmware runs: its scheduler's tick is SIGALRM and its task switch SIGUSR1
    (FreeRTOS's POSIX port), so both get their default action and no signal stays blocked from the
    thread that started it (a child inherits the mask); and Linux is asked to kill it when the process
    that started it dies (a killed bridge must not leave a firmware spinning)."""
    signal.pthread_sigmask(signal.SIG_SETMASK, [])
    for number in (signal.SIGALRM, signal.SIGUSR1):
        signal.signal(number, signal.SIG_DFL)
    try:
        import ctypes

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass


class FirmwareProcess:
    """One running ``cf2``: it sends to ``127.0.0.1:simulator_port``. Its console goes to :attr:`console_path`."""

    def __init__(self, binary: Path, simulator_port: int, workdir: str | None = None):
        self.binary = Path(binary)
        self._workdir = tempfile.mkdtemp(prefix="flightops-cf2-") if workdir is None else workdir
        self.console_path = Path(self._workdir) / "cf2-console.txt"
        self._tail: deque[str] = deque(maxlen=40)
        self._console = open(self.console_path, "w", encoding="utf-8", errors="replace")
        command = [str(self.binary), str(int(simulator_port)), "127.0.0.1"]
        unbuffered = shutil.which("stdbuf")  # the firmware's printf is block-buffered into a pipe
        if unbuffered:
            command = [unbuffered, "-oL", *command]
        self._process = subprocess.Popen(command, cwd=self._workdir,
                                         stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                         start_new_session=True, preexec_fn=_die_with_parent)
        self._reader = threading.Thread(target=self._read_console, name="cf2-console", daemon=True)
        self._reader.start()

    def _read_console(self) -> None:
        stream = self._process.stdout
        for raw in iter(stream.readline, b""):
            line = raw.decode("utf-8", "replace").rstrip()
            self._tail.append(line)
            try:
                self._console.write(line + "\n")
                self._console.flush()
            except ValueError:  # closed at stop
                return

    def alive(self) -> bool:
        return self._process.poll() is None

    @property
    def returncode(self) -> int | None:
        return self._process.poll()

    def console_tail(self, lines: int = 8) -> str:
        """The firmware's last console lines, for an error message."""
        return " | ".join(list(self._tail)[-lines:])

    def stop(self, timeout: float = 2.0) -> None:
        """Stop the firmware (SIGTERM, then SIGKILL); idempotent."""
        if self._process.poll() is None:
            try:
                os.killpg(self._process.pid, signal.SIGTERM)
            except ProcessLookupError:
                pass
            try:
                self._process.wait(timeout)
            except subprocess.TimeoutExpired:
                try:
                    os.killpg(self._process.pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
                self._process.wait(timeout)
        self._reader.join(timeout=1.0)
        try:
            self._console.close()
        except OSError:
            pass
