"""The sliding window of lambda's extremes behind the impact state and A."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class ImpactWindow:
    """Sliding extremes of lambda: ring buffers of per-sample minima and maxima.

    The per-sample extremes come refined between grid points from the kernel; the window's
    overall extremes give the impact state and A of the last ``size`` samples.

    Attributes
    ----------
    size : int
        Samples in the window.
    """

    size: int
    lo: np.ndarray = field(init=False)
    hi: np.ndarray = field(init=False)
    count: int = 0
    pos: int = 0

    def __post_init__(self) -> None:
        self.lo = np.full(self.size, np.inf)
        self.hi = np.full(self.size, -np.inf)

    def push(self, lo: np.ndarray, hi: np.ndarray) -> None:
        """Add per-sample minima and maxima of lambda (m), dropping the oldest."""
        n = lo.size
        if n >= self.size:
            self.lo[:] = lo[-self.size:]
            self.hi[:] = hi[-self.size:]
            self.pos = 0
        else:
            idx = (self.pos + np.arange(n)) % self.size
            self.lo[idx] = lo
            self.hi[idx] = hi
            self.pos = (self.pos + n) % self.size
        self.count = min(self.size, self.count + n)

    def clear(self) -> None:
        """Forget every sample (after a reset)."""
        self.lo.fill(np.inf)
        self.hi.fill(-np.inf)
        self.count = 0
        self.pos = 0
