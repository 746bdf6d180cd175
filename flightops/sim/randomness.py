"""Per-vehicle random streams, so that a batch and a single run draw the same numbers.

Vehicle ``i`` of a run seeded with ``seed`` owns the generator ``vehicle_rng(seed, i)`` (the
i-th child of ``SeedSequence(seed)``), whatever the batch size. Its draws are split into
independent child streams by purpose (parameters, gusts, measurement noise), so changing, say,
the control rate does not change the gusts. Per-step draws are taken in chunks of many steps
from each vehicle's stream, which costs one generator call per vehicle per chunk instead of
one per step, and gives the same numbers as drawing step by step.
"""

from __future__ import annotations

import numpy as np

#: Steps drawn per generator call.
CHUNK = 512


def vehicle_rng(seed: int, index: int) -> np.random.Generator:
    """The generator of vehicle ``index`` in a run seeded with ``seed``."""
    return np.random.Generator(np.random.PCG64(np.random.SeedSequence(seed, spawn_key=(index,))))


def vehicle_rngs(seed: int, n: int) -> list[np.random.Generator]:
    """The generators of vehicles 0..n-1 of a run seeded with ``seed``."""
    return [vehicle_rng(seed, i) for i in range(n)]


def split_streams(rng: np.random.Generator, names: tuple[str, ...]) -> dict[str, np.random.Generator]:
    """Independent child generators of ``rng``, one per purpose, in a fixed order."""
    return dict(zip(names, rng.spawn(len(names))))


class ChunkedNormal:
    """Standard normal draws of width ``k`` per step for N vehicles, each from its own generator.

    ``next()`` returns an (N, k) array; vehicle i's rows are the consecutive rows of
    ``generators[i].standard_normal((CHUNK, k))`` calls. The buffer is vehicle-major, (N, CHUNK, k):
    each call fills its own contiguous block in place, and a compiled loop over one vehicle's steps
    reads its draws in order (:meth:`take`).
    """

    def __init__(self, generators: list[np.random.Generator], k: int, chunk: int = CHUNK):
        self.generators = generators
        self.k = k
        self.chunk = chunk
        self.buffer = np.empty((len(generators), chunk, k))
        self.index = chunk

    def _refill(self) -> None:
        for i, g in enumerate(self.generators):
            g.standard_normal((self.chunk, self.k), out=self.buffer[i])
        self.index = 0

    def next(self) -> np.ndarray:
        if self.index >= self.chunk:
            self._refill()
        out = self.buffer[:, self.index]
        self.index += 1
        return out

    def take(self, k: int) -> np.ndarray:
        """The next ``m`` steps' draws at once, (N, m, k) with 1 <= m <= ``k``: what ``m`` calls of
        :meth:`next` return (``take(m)[:, j]`` is the j-th), up to the end of the drawn chunk (call
        again for the rest)."""
        if self.index >= self.chunk:
            self._refill()
        m = min(int(k), self.chunk - self.index)
        out = self.buffer[:, self.index:self.index + m]
        self.index += m
        return out

    def take_exactly(self, m: int) -> np.ndarray:
        """The next ``m`` steps' draws, (N, m, k): what :meth:`take` gives in as many calls as it needs (a
        view of the buffer when they lie in one chunk, else a copy joined across the refill, laid out as
        a view is: a compiled function then sees one array type, not two)."""
        first = self.take(m)
        if first.shape[1] == m:
            return first
        parts = [first.copy()]  # the next refill overwrites the buffer
        got = first.shape[1]
        while got < m:
            parts.append(self.take(m - got).copy())
            got += parts[-1].shape[1]
        return np.concatenate(parts + [parts[0][:, :1]], axis=1)[:, :m]
