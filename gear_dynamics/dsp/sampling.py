"""The sampling of a measured signal, from its stamps: rate, jitter, gaps.

What a rig's accelerometer is checked against before its samples are averaged (offline and
live alike): the nominal interval, how much the stamps jitter about it, where the samples stop
(each gap a break no revolution of a TSA spans), and whether the rate resolves the mesh.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

#: Fewest samples per mesh period a signal must have (the mesh order and its sidebands).
MIN_SAMPLES_PER_MESH = 4
#: An interval longer than this many nominal intervals is a gap in the samples.
GAP_INTERVALS = 1.5


class SamplingCheck:
    """The sampling of a signal from its stamps, fed block by block (bounded memory).

    The nominal interval is the median of the first block's; the jitter the RMS deviation of
    the intervals from it (gaps left out), relative; a gap an interval over
    :data:`GAP_INTERVALS` nominal ones.
    """

    def __init__(self) -> None:
        self.samples = 0
        self.first_ns: int | None = None
        self.last_ns: int | None = None
        self.nominal_s: float | None = None
        self.gaps = 0
        self.gap_s = 0.0
        self.backwards = 0
        self._dev = [0, 0.0]                              # intervals, sum of squared deviation

    def feed(self, t_ns: np.ndarray) -> np.ndarray:
        """Stamps of the next block; returns the indices in it where a gap ends (a new stretch).

        A stamp not after the one before it (a repeat, a step back) also ends a stretch.
        """
        if t_ns.size == 0:
            return np.empty(0, np.int64)
        after = 0 if self.last_ns is None else 1     # dt[j] ends at t_ns[j + 1 - after]
        joined = t_ns if not after else np.concatenate([[self.last_ns], t_ns])
        dt = np.diff(joined) * 1e-9
        if self.nominal_s is None:
            ahead = dt[dt > 0]
            self.nominal_s = float(np.median(ahead)) if ahead.size else None
            self.first_ns = int(t_ns[0])
        self.samples += t_ns.size
        self.last_ns = int(t_ns[-1])
        if self.nominal_s is None or dt.size == 0:
            return np.empty(0, np.int64)
        gap = dt > GAP_INTERVALS * self.nominal_s
        back = dt <= 0
        self.gaps += int(gap.sum())
        self.gap_s += float(np.sum(dt[gap] - self.nominal_s))
        self.backwards += int(back.sum())
        ok = ~gap & ~back
        self._dev[0] += int(ok.sum())
        self._dev[1] += float(np.sum((dt[ok] - self.nominal_s) ** 2))
        return np.flatnonzero(gap | back) + 1 - after

    @property
    def rate_hz(self) -> float | None:
        """The nominal sample rate, Hz."""
        return 1.0 / self.nominal_s if self.nominal_s else None

    def summary(self) -> dict[str, Any]:
        """JSON-ready: samples, rate_hz, jitter (relative RMS), gaps, gap_s, out_of_order."""
        n, sq = self._dev
        return {'samples': self.samples, 'rate_hz': self.rate_hz,
                'jitter': math.sqrt(sq / n) / self.nominal_s if n and self.nominal_s else 0.0,
                'gaps': self.gaps, 'gap_s': self.gap_s, 'out_of_order': self.backwards}
