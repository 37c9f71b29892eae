"""Compiled inner loops of the order analysis: resampling sorted data by merging, not searching.

The resamplers walk two increasing sequences side by side (the query times or phases, and the
knots), so an hour of 20 kHz samples resamples in one pass instead of a binary search per
point; :func:`tsa_accumulate` averages a signal over whole revolutions the same way, and
:func:`clean_pulse_times` walks a tachometer's pulses carrying the expected interval from
pulse to pulse (a loop numpy cannot vectorise). Small and flat, no allocation: the arrays
come from :mod:`gear_dynamics.dsp.orders`, :mod:`.condition` and :mod:`.angle`, which own the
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
                   first: float, w0: int, count: int, periods: int, base: np.ndarray,
                   tg: np.ndarray, xg: np.ndarray) -> None:  # pragma: no cover - compiled
    """Windows' grid phases: the time each is reached and the signal there, into tg and xg.

    The grid: window w (``w0`` .. ``w0 + count - 1``) of ``periods`` mesh periods, its point
    j at phase ``first + 2 pi (w periods + base[j])`` (rad; ``base`` the points' offsets in
    periods, increasing, below ``periods``), written at ``(w - w0) base.size + j``: the
    phases numpy computes for the same grid, without the grid's array. tg: linear in phi
    between the samples that bracket the grid phase (as ``np.interp``); xg: the cubic Hermite
    of (t, x, x_rate) at tg on that same sample interval (phi and t increase together, so the
    phase's interval is the time's).
    """
    # Several grid points fall in one sample interval: its slope dt/dphi is computed once (the
    # same quotient as per point).
    j = -1
    t0 = h = slope = 0.0
    n = base.size
    for w in range(count):
        offset = float((w0 + w) * periods)
        for q in range(n):
            g = first + 2.0 * np.pi * (offset + base[q])
            k = _interval(phi, max(j, 0), g)
            if k != j:
                j = k
                t0 = t[j]
                h = t[j + 1] - t0
                slope = h / (phi[j + 1] - phi[j])
            ti = t0 + (g - phi[j]) * slope
            i = w * n + q
            tg[i] = ti
            xg[i] = _cubic((ti - t0) / h, h, x[j], x_rate[j], x[j + 1], x_rate[j + 1])


@kernel
def slope_along(y: np.ndarray, out: np.ndarray) -> None:  # pragma: no cover - compiled
    """dy/di of five samples or more into ``out``, as ``dsp.condition.index_slope`` defines it.

    Its stencils with the same arithmetic in the same order: the same bits as in numpy.
    """
    n = y.size
    for i in range(2, n - 2):
        if 3 <= i < n - 3:
            out[i] = (-y[i - 3] + 9.0 * y[i - 2] - 45.0 * y[i - 1] + 45.0 * y[i + 1]
                      - 9.0 * y[i + 2] + y[i + 3]) / 60.0
        else:
            out[i] = (y[i - 2] - 8.0 * y[i - 1] + 8.0 * y[i + 1] - y[i + 2]) / 12.0
    out[0] = (-25.0 * y[0] + 48.0 * y[1] - 36.0 * y[2] + 16.0 * y[3] - 3.0 * y[4]) / 12.0
    out[1] = (-3.0 * y[0] - 10.0 * y[1] + 18.0 * y[2] - 6.0 * y[3] + y[4]) / 12.0
    out[n - 1] = -(-25.0 * y[n - 1] + 48.0 * y[n - 2] - 36.0 * y[n - 3] + 16.0 * y[n - 4]
                   - 3.0 * y[n - 5]) / 12.0
    out[n - 2] = -(-3.0 * y[n - 1] - 10.0 * y[n - 2] + 18.0 * y[n - 3] - 6.0 * y[n - 4]
                   + y[n - 5]) / 12.0


@kernel
def tsa_accumulate(angle: np.ndarray, x: np.ndarray, slope: np.ndarray, first: int, n: int,
                   revolutions: int, sums: np.ndarray) -> None:  # pragma: no cover - compiled
    """Add ``revolutions`` whole revolutions of x(angle) from revolution ``first`` into ``sums``.

    Revolution r's point j is at angle 2 pi (r + j / n); the signal there is the cubic Hermite
    in angle of the samples around it (``angle`` increasing, rad; ``x``; ``slope`` dx/dangle).
    Every grid angle must lie inside the samples.
    """
    j = 0
    step = 2.0 * np.pi / n
    for r in range(revolutions):
        base = (first + r) * n
        for k in range(n):
            a = (base + k) * step
            j = _interval(angle, j, a)
            h = angle[j + 1] - angle[j]
            sums[k] += _cubic((a - angle[j]) / h, h, x[j], slope[j], x[j + 1], slope[j + 1])


@kernel
def _median(values: np.ndarray, m: int, work: np.ndarray) -> float:  # pragma: no cover
    """The median of ``values[:m]`` (insertion sort into ``work``: m is a handful)."""
    for i in range(m):
        v = values[i]
        j = i
        while j > 0 and work[j - 1] > v:
            work[j] = work[j - 1]
            j -= 1
        work[j] = v
    return work[m // 2] if m % 2 else 0.5 * (work[m // 2 - 1] + work[m // 2])


@kernel
def clean_pulse_times(t: np.ndarray, tolerance: float, ring: np.ndarray, work: np.ndarray,
                      out: np.ndarray, n0: int, state: np.ndarray) -> int:  # pragma: no cover
    """Tachometer pulse times with spurious pulses dropped and missing ones bridged.

    ``t``: the next pulse times, s, increasing. ``out[:n0]`` holds the last kept pulses (at
    most two; none at the start), ``state`` [bridged, dropped, intervals kept]: a stream is
    cleaned call by call exactly as in one. The expected interval is the median of the last
    ``ring.size`` kept intervals; ``ring`` comes filled with the interval to expect at the
    start (the caller's robust guess), ``work`` is scratch of its size. A pulse less than
    ``1 - tolerance`` expected intervals after the last kept one makes one of the two
    spurious: the one dropped is the one whose interval from the pulse before differs more
    from the expected one. A gap of more than ``1 + tolerance`` expected intervals holds
    round(gap / expected) - 1 missing pulses, put evenly in it. ``out`` takes the times.
    Returns how many times ``out`` holds (-1: too short).
    """
    history = ring.size
    kept = state[2]                           # intervals written into the ring so far
    n = n0
    for i in range(t.size):
        if n == 0:
            if out.size < 1:
                return -1
            out[0] = t[i]
            n = 1
            continue
        gap = t[i] - out[n - 1]
        expected = _median(ring, history, work)
        if gap < (1.0 - tolerance) * expected:
            state[1] += 1
            # One of the two is spurious: keep the one that follows the pulse before better.
            if n >= 2 and kept > 0 and abs(t[i] - out[n - 2] - expected) < abs(
                    out[n - 1] - out[n - 2] - expected):
                out[n - 1] = t[i]
                ring[(kept - 1) % history] = t[i] - out[n - 2]
            continue
        missing = 0
        if gap > (1.0 + tolerance) * expected:
            missing = int(gap / expected + 0.5) - 1
        if n + missing + 1 > out.size:
            return -1
        step = gap / (missing + 1)
        for _ in range(missing):
            out[n] = out[n - 1] + step
            n += 1
        state[0] += missing
        out[n] = t[i]
        n += 1
        ring[kept % history] = step
        kept += 1
    state[2] = kept
    return n


def compile_kernels() -> bool:
    """Compile the kernels, or load them from numba's disk cache; True if all came from it.

    A few points each: what a real-time caller runs before its timer starts, so that the
    first order cut or synchronous average of a window does not compile in a callback.
    """
    t = np.arange(4.0)
    out, other = np.empty(4), np.empty(4)
    hermite_sorted(t, t, t, t, out)
    hermite_indexed(t, t, t, t, np.zeros(4, np.int64), other)
    phase_resample(t, t, t, t, 0.0, 0, 1, 1, np.array([0.0, 0.25]), out[:2], other[:2])
    clean_pulse_times(t, 0.35, np.ones(2), np.empty(2), np.empty(8), 0, np.zeros(3, np.int64))
    tsa_accumulate(np.linspace(0.0, 7.0, 4), t, t, 0, 2, 1, np.zeros(2))
    slope_along(np.arange(5.0), np.empty(5))        # the live condition monitor's TSA slopes
    stats = [getattr(f, 'stats', None) for f in (hermite_sorted, hermite_indexed,
                                                 phase_resample, clean_pulse_times,
                                                 tsa_accumulate, slope_along)]
    return all(s is not None and s.cache_hits and not s.cache_misses for s in stats)
