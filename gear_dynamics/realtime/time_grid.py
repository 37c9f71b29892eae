"""The full-rate sample grid on a physical clock: sample index <-> integer nanoseconds.

Sample k lies at ``t0_ns + round(k * 1e9 / sample_rate)`` ns. The one owner of that rule and
of its inverses, for the real-time core, the node, and the offline tools that line recordings
up with a replay (``resimulate``, ``calibrate``).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
import math

import numpy as np

from gear_dynamics.realtime.events import RunEvent

#: Event kinds that move the grid's origin: a skip forward, a clock that jumped back.
ORIGIN_EVENTS = ('skip', 'origin')


@dataclass(frozen=True)
class TimeGrid:
    """Sample k at ``t0_ns + round(k * 1e9 / sample_rate)`` ns on the caller's clock.

    Parameters
    ----------
    t0_ns : int
        Time of sample 0, integer ns.
    sample_rate : float
        Full-rate samples per second, Hz.
    """

    t0_ns: int
    sample_rate: float

    def sample_ns(self, index: int | np.ndarray) -> int | np.ndarray:
        """Exact time of sample ``index``, integer ns (an int for an int, else an array)."""
        if isinstance(index, (int, np.integer)):
            # The scalar path rounds as numpy does (half to even), on the same float product.
            return self.t0_ns + int(round(int(index) * (1e9 / self.sample_rate)))
        ns = np.round(np.asarray(index, dtype=np.int64) * (1e9 / self.sample_rate))
        out = self.t0_ns + ns.astype(np.int64)
        return int(out) if np.ndim(out) == 0 else out

    def span_ns(self, samples: int) -> int:
        """The time ``samples`` samples take, integer ns."""
        return int(round(samples * 1e9 / self.sample_rate))

    def first_at_or_after(self, t_ns: int) -> int:
        """The first sample whose time (:meth:`sample_ns`) is at or after ``t_ns``, integer ns.

        Exact: a sample time rounded up to whole ns (a rate that does not divide 1e9, such as
        44.1 kHz) is found from its own stamp, not as the next sample.
        """
        t_ns = int(t_ns)
        step = 1e9 / self.sample_rate
        if step.is_integer() and step < 2 ** 31:
            # A rate that divides 1e9 (20 kHz: 50 000 ns): every sample time is t0 + k step
            # exactly (k step is exact in float64 for any k below 2^53 / step), so the first
            # at or after t_ns is the integer ceiling; the hot path of every measured input.
            return -((self.t0_ns - t_ns) // int(step))
        if float(self.sample_rate).is_integer():
            k = -((self.t0_ns - t_ns) * int(self.sample_rate) // 1_000_000_000)
        else:
            k = int(math.ceil((t_ns - self.t0_ns) * 1e-9 * self.sample_rate))
        while self.sample_ns(k - 1) >= t_ns:
            k -= 1
        while self.sample_ns(k) < t_ns:
            k += 1
        return k

    def last_at_or_before_ns(self, t_ns: int) -> int:
        """The last sample whose time (:meth:`sample_ns`) is at or before ``t_ns``, integer ns.

        Exact, as :meth:`first_at_or_after` (no float seconds: an epoch stamp in float seconds
        is a quarter of a microsecond coarse, a twentieth of a 20 kHz sample).
        """
        return self.first_at_or_after(int(t_ns) + 1) - 1

    def last_at_or_before(self, t: float) -> int:
        """The last whole sample at or before time ``t``, s (float seconds on the clock)."""
        return int(math.floor((t - self.t0_ns * 1e-9) * self.sample_rate + 1e-6))

    def nearest(self, t_ns: int) -> int:
        """The sample nearest to ``t_ns`` (integer ns): the index of a recorded stamp."""
        return int(round((int(t_ns) - self.t0_ns) * self.sample_rate * 1e-9))


def grid_after(events: Sequence[RunEvent], t0_ns: int, sample_rate: float) -> TimeGrid:
    """The grid a run ends on: its start ``t0_ns`` moved by the last skip or clock jump."""
    origin = next((e.t0_ns for e in reversed(events) if e.kind in ORIGIN_EVENTS), int(t0_ns))
    return TimeGrid(int(origin), sample_rate)
