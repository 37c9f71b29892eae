"""The sliding window of the last mesh periods: impact state, A and the live order amplitudes."""

from __future__ import annotations

from dataclasses import dataclass, field
import math

import numpy as np

from gear_dynamics.model.jit import kernel

#: Columns of a window row: lambda's refined minimum and maximum over the sample's steps, the
#: sample time (s since t0), lambda, d(lambda)/dtau and the mesh phase (rad), all dimensionless
#: except the time.
COLUMNS = ('lo', 'hi', 't', 'lam', 'lam_rate', 'phase')


@dataclass
class ImpactWindow:
    """Ring buffer of the last ``size`` samples (rows of :data:`COLUMNS`).

    The per-sample extremes come refined between grid points from the kernel; the window's
    overall extremes give the impact state and A, its signal the order amplitudes.

    Attributes
    ----------
    size : int
        Samples in the window.
    """

    size: int
    rows: np.ndarray = field(init=False)
    count: int = 0
    pos: int = 0

    def __post_init__(self) -> None:
        self.rows = np.empty((self.size, len(COLUMNS)))

    def push_trace(self, trace: np.ndarray, cols: np.ndarray, index: np.ndarray,
                   sample_rate: float) -> None:
        """Add trace rows: their ``cols`` as the window's columns, the time index / rate (s).

        The rows of ``trace[:, cols]`` with the time column set, the oldest dropped, in one
        compiled pass without the copy (a 1 ms call of 20 samples paid 10 us for the copy and
        the ring).
        """
        self.pos = ring_push(self.rows, self.pos, trace, cols, index, sample_rate)
        self.count = min(self.size, self.count + trace.shape[0])

    def last(self, n: int) -> np.ndarray:
        """The newest ``n`` samples (at most ``count``), oldest first."""
        n = min(n, self.count)
        start = (self.pos - n) % self.size
        if start + n <= self.size:
            return self.rows[start:start + n]
        return np.concatenate((self.rows[start:], self.rows[:self.pos]))

    def extremes(self, n: int) -> tuple[float, float]:
        """Smallest ``lo`` and largest ``hi`` of the newest ``n`` samples (NaN if one is).

        One compiled pass over the ring (numpy's min and max of the stretch cost 9 us a call).
        """
        return ring_extremes(self.rows, self.pos, min(n, self.count))

    def clear(self) -> None:
        """Forget every sample (after a reset)."""
        self.count = 0
        self.pos = 0


@kernel
def ring_push(ring: np.ndarray, pos: int, trace: np.ndarray, cols: np.ndarray,
              index: np.ndarray, sample_rate: float) -> int:  # pragma: no cover - compiled
    """Write ``trace[i, cols]`` into the ring from ``pos``; returns the next position.

    The newest ``size`` rows where there are more; column 2 the time ``index[i] / sample_rate``.
    """
    size = ring.shape[0]
    n = trace.shape[0]
    first = 0
    if n >= size:
        first = n - size
        pos = 0
    for i in range(first, n):
        for c in range(cols.size):
            ring[pos, c] = trace[i, cols[c]]
        ring[pos, 2] = index[i] / sample_rate
        pos += 1
        if pos == size:
            pos = 0
    return pos


@kernel
def ring_extremes(ring: np.ndarray, pos: int, n: int) -> tuple:  # pragma: no cover - compiled
    """The least of column 0 and the largest of column 1 over the newest ``n`` rows (NaN: any)."""
    size = ring.shape[0]
    r = (pos - n) % size
    lo = math.inf
    hi = -math.inf
    lo_nan = False
    hi_nan = False
    for _ in range(n):
        a = ring[r, 0]
        b = ring[r, 1]
        if a != a:
            lo_nan = True
        elif a < lo:
            lo = a
        if b != b:
            hi_nan = True
        elif b > hi:
            hi = b
        r += 1
        if r == size:
            r = 0
    return (math.nan if lo_nan else lo), (math.nan if hi_nan else hi)
