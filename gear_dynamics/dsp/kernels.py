"""Compiled inner loops of the order analysis: resampling sorted data by merging, not searching.

Both walk two increasing sequences side by side (the query times or phases, and the knots), so
an hour of 20 kHz samples resamples in one pass instead of a binary search per point. Small
and flat, no allocation: the arrays come from :mod:`gear_dynamics.dsp.orders`, which owns the
orchestration. ``GEAR_DYNAMICS_NO_JIT=1`` runs them as plain Python
(:mod:`gear_dynamics.model.jit`, the one switch: the reason ``dsp`` imports ``model``).
"""

from __future__ import annotations

import numpy as np

from gear_dynamics.model.jit import kernel


@kernel
def _cubic(s: float, h: float, y0: float, d0: float, y1: float,
           d1: float) -> float:  # pragma: no cover - compiled
    """The cubic Hermite at s in [0, 1] of an interval h long: values y, slopes d at its ends."""
    s2 = s * s
    s3 = s2 * s
    return ((2.0 * s3 - 3.0 * s2 + 1.0) * y0 + (s3 - 2.0 * s2 + s) * h * d0
            + (-2.0 * s3 + 3.0 * s2) * y1 + (s3 - s2) * h * d1)


@kernel
def _interval(knots: np.ndarray, j: int, v: float) -> int:  # pragma: no cover - compiled
    """The knot interval holding v, searched forward from j (v never decreases)."""
    while j < knots.size - 2 and knots[j + 1] <= v:
        j += 1
    return j


@kernel
def hermite_sorted(t: np.ndarray, knots_t: np.ndarray, values: np.ndarray,
                   rates: np.ndarray, out: np.ndarray) -> None:  # pragma: no cover - compiled
    """Cubic Hermite through (knots_t, values, rates) at increasing times t, into ``out``.

    The knot interval of each t is the one ``searchsorted(knots_t, t, 'right') - 1`` gives,
    clipped to the first and last interval (extrapolating outside them).
    """
    j = 0
    for i in range(t.size):
        ti = t[i]
        j = _interval(knots_t, j, ti)
        h = knots_t[j + 1] - knots_t[j]
        out[i] = _cubic((ti - knots_t[j]) / h, h, values[j], rates[j], values[j + 1],
                        rates[j + 1])


@kernel
def hermite_indexed(t: np.ndarray, knots_t: np.ndarray, values: np.ndarray, rates: np.ndarray,
                    interval: np.ndarray, out: np.ndarray) -> None:  # pragma: no cover - compiled
    """Cubic Hermite through (knots_t, values, rates) at times t in any order, into ``out``.

    ``interval[i]`` is the knot interval of ``t[i]`` (found by the caller's search).
    """
    for i in range(t.size):
        j = interval[i]
        h = knots_t[j + 1] - knots_t[j]
        out[i] = _cubic((t[i] - knots_t[j]) / h, h, values[j], rates[j], values[j + 1],
                        rates[j + 1])


@kernel
def phase_resample(phi: np.ndarray, t: np.ndarray, x: np.ndarray, x_rate: np.ndarray,
                   grid: np.ndarray, tg: np.ndarray,
                   xg: np.ndarray) -> None:  # pragma: no cover - compiled
    """The time each increasing grid phase is reached and the signal there, into tg and xg.

    tg: linear in phi between the samples that bracket the grid phase (as ``np.interp``);
    xg: the cubic Hermite of (t, x, x_rate) at tg on that same sample interval (phi and t
    increase together, so the phase's interval is the time's).
    """
    j = 0
    for i in range(grid.size):
        g = grid[i]
        j = _interval(phi, j, g)
        t0 = t[j]
        h = t[j + 1] - t0
        ti = t0 + (g - phi[j]) * (h / (phi[j + 1] - phi[j]))
        tg[i] = ti
        xg[i] = _cubic((ti - t0) / h, h, x[j], x_rate[j], x[j + 1], x_rate[j + 1])


def compile_kernels() -> bool:
    """Compile the kernels, or load them from numba's disk cache; True if all came from it.

    Four points each: what a real-time caller runs before its timer starts, so that the first
    order cut of a window does not compile in a callback.
    """
    t = np.arange(4.0)
    out, other = np.empty(4), np.empty(4)
    hermite_sorted(t, t, t, t, out)
    hermite_indexed(t, t, t, t, np.zeros(4, np.int64), other)
    phase_resample(t, t, t, t, t[:2], out[:2], other[:2])
    stats = [getattr(f, 'stats', None) for f in (hermite_sorted, hermite_indexed,
                                                 phase_resample)]
    return all(s is not None and s.cache_hits and not s.cache_misses for s in stats)
