"""The Crazyflie's trajectory memory: uploads, and the sequencer that flies a trajectory longer than it.

A trajectory longer than the memory is flown double-buffered (:func:`~flightops.fly.pieces.
split_for_memory`): its first two chunks are written at upload, one per half of the memory, and
:meth:`TrajectoryMemory.start` starts a sequencer thread that switches to the next chunk when one ends
and writes the chunk after it into the half just flown. Any other command to the vehicle cancels the
sequencer first (:meth:`TrajectoryMemory.cancel`), so it never starts a chunk after a command took the
vehicle over.
"""

from __future__ import annotations

import math
import threading
import time
from typing import Callable, Sequence

import numpy as np

from flightops.fly.link import LinkError, TrajectoryPiece

TRAJECTORY_ID = 1
POLY4D_BYTES = 132


class TrajectoryMemory:
    """The trajectory memory of one vehicle; ``report(message)`` hears a sequencer's failure.

    ``vehicle_clock()`` is the vehicle's clock (s): the sequencer switches chunks on it, because the
    vehicle flies each chunk on its own clock (the SITL firmware's runs a few per cent slow on a busy
    host; a real one's drifts by parts per million).
    """

    def __init__(self, name: str, guarded: Callable, report: Callable[[str], None],
                 vehicle_clock: Callable[[], float] = time.monotonic):
        self.name = name
        self._vehicle_clock = vehicle_clock
        self._guarded = guarded
        self._report = report
        self._chunks: list = []  # flightops.fly.pieces.UploadChunk
        self._buffer_pieces = 0
        self.uploaded_pieces = 0
        self.chunks_started = 0
        self._cancel: threading.Event | None = None
        self._lock = threading.Lock()

    @property
    def chunks(self) -> int:
        return len(self._chunks)

    def _memory(self, cf):
        from cflib.crazyflie.mem import MemoryElement

        memories = cf.mem.get_mems(MemoryElement.TYPE_TRAJ)
        if not memories:
            raise LinkError(f"{self.name}: the vehicle has no trajectory memory")
        return memories[0]

    def capacity(self, cf) -> int:
        """How many poly4d pieces the memory holds (31 on a Crazyflie 2.1)."""
        return self._memory(cf).size // POLY4D_BYTES

    def upload(self, cf, pieces: Sequence[TrajectoryPiece], timeout: float) -> None:
        """Write the trajectory; split it when it does not fit (LinkError when it cannot be split: a
        stretch between two holds longer than half the memory)."""
        from flightops.fly.pieces import SplitRefused, split_for_memory

        memory = self._memory(cf)
        capacity = memory.size // POLY4D_BYTES
        if not pieces:
            raise LinkError(f"{self.name}: an empty trajectory cannot be uploaded")
        for index, piece in enumerate(pieces):
            coefficients = np.asarray(piece.coefficients, dtype=float)
            if coefficients.shape != (4, 8) or not np.all(np.isfinite(coefficients)):
                raise LinkError(f"{self.name}: trajectory piece {index} needs finite coefficients of shape (4, 8)")
            if not (math.isfinite(piece.duration) and piece.duration > 0):
                raise LinkError(f"{self.name}: trajectory piece {index} has duration {piece.duration}, expected > 0 s")
        try:
            chunks = split_for_memory(list(pieces), capacity)
        except SplitRefused as exc:
            raise LinkError(f"{self.name}: the trajectory has {len(pieces)} poly4d pieces but the Crazyflie's "
                            f"{memory.size}-byte trajectory memory holds {capacity} ({POLY4D_BYTES} bytes each), and "
                            f"it cannot be split into uploads in flight: {exc}; fly it with --control onboard") from None
        self.cancel()
        self._chunks = chunks
        self._buffer_pieces = capacity if len(chunks) == 1 else capacity // 2
        for k in range(min(2, len(chunks))):
            self._write_chunk(cf, memory, k, timeout)
        self.uploaded_pieces = len(pieces)

    def _write_chunk(self, cf, memory, k: int, timeout: float) -> None:
        """Write chunk ``k`` into buffer ``k % 2`` and define it as trajectory ``TRAJECTORY_ID + k % 2``."""
        from cflib.crazyflie.mem import Poly4D

        pieces = self._chunks[k].pieces
        poly = [Poly4D(float(piece.duration), *(Poly4D.Poly(list(map(float, row)))
                                                for row in np.asarray(piece.coefficients, dtype=float)))
                for piece in pieces]
        done = threading.Event()
        outcome: list[bool] = []

        def finished(*_args) -> None:
            outcome.append(True)
            done.set()

        def failed(*_args) -> None:
            outcome.append(False)
            done.set()

        offset = (k % 2) * self._buffer_pieces * POLY4D_BYTES
        memory.trajectory = poly
        memory.write_data(self._guarded("trajectory upload", finished), self._guarded("trajectory upload", failed),
                          start_addr=offset)
        if not done.wait(timeout):
            raise LinkError(f"{self.name}: the trajectory upload did not finish within {timeout:g} s (a lost "
                            "acknowledgement stalls cflib's memory writes; reconnect before retrying)")
        if not outcome[0]:
            raise LinkError(f"{self.name}: the vehicle refused the trajectory upload")
        cf.high_level_commander.define_trajectory(TRAJECTORY_ID + k % 2, offset, len(poly))

    def start(self, cf) -> None:
        """Start the uploaded trajectory (world coordinates); a split one goes on in a sequencer thread."""
        if not self.uploaded_pieces:
            raise LinkError(f"{self.name}: no trajectory uploaded")
        self.cancel()
        cf.high_level_commander.start_trajectory(TRAJECTORY_ID, 1.0, relative_position=False)
        self.chunks_started = 1
        if len(self._chunks) > 1:
            cancel = threading.Event()
            self._cancel = cancel
            threading.Thread(target=self._run, args=(cf, self._vehicle_clock(), cancel),
                             name="cflib-trajectory-sequencer", daemon=True).start()

    def _run(self, cf, started: float, cancel: threading.Event) -> None:
        """Start chunk k at its time, then write chunk k + 1 into the half chunk k - 1 was flown from."""
        memory = self._memory(cf)
        chunks = self._chunks
        for k in range(1, len(chunks)):
            chunk = chunks[k]
            while (wait := started + chunk.t0 - self._vehicle_clock()) > 0:
                if cancel.wait(min(wait, 0.01)):
                    return
            if cancel.is_set():
                return
            try:
                with self._lock:  # never after a command that took the vehicle over
                    if cancel.is_set():
                        return
                    cf.high_level_commander.start_trajectory(TRAJECTORY_ID + k % 2, 1.0, relative_position=False)
                self.chunks_started = k + 1
                if k + 1 < len(chunks):
                    self._write_chunk(cf, memory, k + 1, timeout=max(0.5, 0.8 * chunk.duration))
            except Exception as exc:  # the vehicle holds the end of the chunk it flies; the executor sees it
                self._report(f"trajectory chunk {k + 1} of {len(chunks)}: {exc}; the vehicle will hold the "
                             "end of the chunk it is flying")
                return

    def cancel(self) -> None:
        """Stop switching chunks (any other command takes the vehicle over)."""
        with self._lock:
            if self._cancel is not None:
                self._cancel.set()
                self._cancel = None
