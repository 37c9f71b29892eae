"""The sliding window of the last mesh periods: impact state, A and the live order amplitudes."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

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

    def push(self, rows: np.ndarray) -> None:
        """Add samples (an array of shape (n, len(COLUMNS))), dropping the oldest."""
        n = rows.shape[0]
        if n >= self.size:
            self.rows[:] = rows[-self.size:]
            self.pos = 0
        else:
            end = self.pos + n
            if end <= self.size:
                self.rows[self.pos:end] = rows
            else:
                split = self.size - self.pos
                self.rows[self.pos:] = rows[:split]
                self.rows[:n - split] = rows[split:]
            self.pos = end % self.size
        self.count = min(self.size, self.count + n)

    def last(self, n: int) -> np.ndarray:
        """The newest ``n`` samples (at most ``count``), oldest first."""
        n = min(n, self.count)
        start = (self.pos - n) % self.size
        if start + n <= self.size:
            return self.rows[start:start + n]
        return np.concatenate((self.rows[start:], self.rows[:self.pos]))

    def extremes(self, n: int) -> tuple[float, float]:
        """Smallest ``lo`` and largest ``hi`` of the newest ``n`` samples (no copy of the rows)."""
        n = min(n, self.count)
        start = (self.pos - n) % self.size
        rows = self.rows
        if start + n <= self.size:               # one stretch: the common case, every tick
            part = rows[start:start + n]
            return float(part[:, 0].min()), float(part[:, 1].max())
        a, b = rows[start:], rows[:self.pos]
        return (min(float(a[:, 0].min()), float(b[:, 0].min())),
                max(float(a[:, 1].max()), float(b[:, 1].max())))

    def clear(self) -> None:
        """Forget every sample (after a reset)."""
        self.count = 0
        self.pos = 0
