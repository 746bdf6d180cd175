"""Confidence intervals by a moving-block bootstrap over the flight's time blocks, seeded.

Why not the least-squares covariance: the fits' residuals are strongly correlated in time (the
translational equation is low-pass filtered; the gusts of a real flight last seconds), so
``sigma^2 (X'X)^-1`` takes thousands of correlated samples for independent ones and gives
intervals several times too narrow. Resampling whole blocks of ``BLOCK_S`` seconds keeps each
block's correlation inside it (Künsch 1989, "The jackknife and the bootstrap for general
stationary observations"); the intervals are the 2.5 and 97.5 percentiles over the draws.

Both fits use the same blocks and the same draws, so a figure made of both (the latency) gets its
interval from the joint draws. A draw is a count per block (how often it was picked), and a fit
takes it as a weight on that block's rows.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: s: the length of one bootstrap block (longer than the filtered residual's correlation, ~0.3 s)
BLOCK_S = 2.0
#: bootstrap draws
DRAWS = 400


@dataclass(frozen=True)
class Blocks:
    """Which block each sample of each segment belongs to: ids[s] (N_s,) ints, 0..count-1."""

    ids: tuple[np.ndarray, ...]
    count: int


def time_blocks(segments, block_s: float = BLOCK_S) -> Blocks:
    """Cut every segment into blocks of ``block_s`` seconds (a short last block joins the one before)."""
    ids, offset = [], 0
    for segment in segments:
        n_blocks = max(int(np.floor(segment.duration / block_s)), 1)
        local = np.minimum(((segment.t - segment.t[0]) / block_s).astype(int), n_blocks - 1)
        ids.append(local + offset)
        offset += n_blocks
    return Blocks(tuple(ids), offset)


def draw_weights(count: int, draws: int, rng: np.random.Generator) -> np.ndarray:
    """(draws, count) block weights: each draw picks ``count`` blocks with replacement."""
    return rng.multinomial(count, np.full(count, 1.0 / count), size=draws).astype(float)


def interval(values: np.ndarray, level: float = 0.95) -> tuple[float, float]:
    """The central ``level`` percentile interval of bootstrap ``values`` (finite ones)."""
    values = np.asarray(values, dtype=float)
    values = values[np.isfinite(values)]
    tail = 50.0 * (1.0 - level)
    return float(np.percentile(values, tail)), float(np.percentile(values, 100.0 - tail))
