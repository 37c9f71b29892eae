"""Order analysis of run-ups and coast-downs: the DTE resampled to the mesh phase.

At a changing speed a time-domain spectrum smears every mesh order over the frequencies the run
passed through. Resampled to the mesh phase phi (pinion angle times Z1), the signal is periodic
per mesh period at any speed: order k (k times per mesh period) is one bin of the angle-domain
FFT of a window of whole mesh periods, exactly, whatever the speed does inside it. That is order
tracking as NVH practice does it; the order cuts (amplitude of orders 1-5 against speed) and the
Campbell diagram (frequency against speed, amplitude as colour, order lines k f_mesh) follow.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from gear_dynamics.dsp.kernels import hermite_indexed, hermite_sorted, phase_resample

TWO_PI = 2.0 * np.pi
#: Orders are reported up to this fraction of the sampling rate: with at least 4 samples per
#: cycle the cubic Hermite resampling (value and rate) keeps amplitudes within 1 % (tested);
#: above it they are NaN. At the default 20 kHz that is 5 kHz: orders 1-2 at 3750 rpm.
MAX_ORDER_FRACTION = 0.25
#: Windows resampled and transformed together by :func:`order_cuts` (a few MB per batch).
WINDOW_BATCH = 256


def hermite_at(t: np.ndarray, knots_t: np.ndarray, values: np.ndarray,
               rates: np.ndarray) -> np.ndarray:
    """Interpolate samples with their time derivatives (cubic Hermite) at times t.

    Parameters
    ----------
    t : array
        Where, s (within the knots). Increasing times are resampled in one merging pass
        (:func:`gear_dynamics.dsp.kernels.hermite_sorted`), others by a search per point.
    knots_t, values, rates : array
        The samples: times (s, increasing), values and d(value)/dt.
    """
    t = np.ascontiguousarray(t, float)
    with np.errstate(invalid='ignore'):
        increasing = t.size < 2 or bool(np.all(np.diff(t) >= 0.0))
    if increasing and knots_t.size >= 2:
        out = np.empty(t.size)
        hermite_sorted(t, np.ascontiguousarray(knots_t, float),
                       np.ascontiguousarray(values, float), np.ascontiguousarray(rates, float),
                       out)
        return out
    knots_t = np.ascontiguousarray(knots_t, float)
    i = np.clip(np.searchsorted(knots_t, t, side='right') - 1, 0, knots_t.size - 2)
    out = np.empty(t.size)
    hermite_indexed(t, knots_t, np.ascontiguousarray(values, float),
                    np.ascontiguousarray(rates, float), i.astype(np.int64), out)
    return out


def _good_steps(t: np.ndarray, x: np.ndarray, x_rate: np.ndarray,
                phi: np.ndarray) -> np.ndarray:
    """Whether each step (sample i to i + 1) can be resolved: finite, time and phase increase.

    The phase may advance by at most half a mesh period per sample (what the sampling can
    resolve); damaged data breaks the signal into runs.
    """
    ok = np.isfinite(t) & np.isfinite(x) & np.isfinite(x_rate) & np.isfinite(phi)
    if t.size < 2:
        return np.zeros(0, bool)
    with np.errstate(invalid='ignore'):
        dt, dphi = np.diff(t), np.diff(phi)
        return ok[1:] & ok[:-1] & (dt > 0) & (dphi > 0) & (dphi < np.pi)


def whole_periods(phi: np.ndarray, first: float | None = None) -> tuple[float, int]:
    """The first mesh-period boundary in ``phi`` (rad) and how many whole periods follow it.

    ``first``: a boundary already chosen (rad; a stream's, fed in blocks): the whole periods
    from it to the end of ``phi``.
    """
    if first is None:
        first = float(np.ceil(phi[0] / TWO_PI) * TWO_PI)
    return first, int(np.floor((phi[-1] - first) / TWO_PI))


def period_windows(phi: np.ndarray, window_periods: int) -> np.ndarray:
    """Sample index where each window of ``window_periods`` whole mesh periods starts.

    Windows run from ``phi[0]`` on; the last entry is where the last whole window ends, so
    window i is ``[w[i], w[i + 1])``. Fewer than two entries: not one whole window.
    """
    periods = (phi - phi[0]) / TWO_PI
    whole = np.floor(periods[-1] / window_periods) * window_periods
    return np.searchsorted(periods, np.arange(0.0, whole + 0.5, window_periods))


def phase_orders(x: np.ndarray, phi: np.ndarray, windows: np.ndarray, orders: int,
                 basis: np.ndarray | None = None) -> np.ndarray:
    """Amplitudes of mesh orders 1..``orders`` of ``x`` per window, by the mesh-phase integral.

    a_k = 2 |sum x e^(-i k phi) dphi| / sum dphi over each window of :func:`period_windows`:
    no resampling, so it is fast enough for an optimiser's thousands of candidates on one
    fixed phase; on whole periods it agrees with :func:`order_cuts` (tested). ``basis``: the
    :func:`order_basis` of that phase, computed once for many signals (the same result, bit
    for bit, 5x faster). Returns an array (windows, orders), in the unit of ``x``.
    """
    end = int(windows[-1])
    values = x[:end]
    dphi = np.gradient(phi)[:end]
    span = np.add.reduceat(dphi, windows[:-1])
    if basis is None:
        basis = order_basis(phi[:end], orders)
    return np.stack([2.0 * np.abs(np.add.reduceat(values * basis[k] * dphi,
                                                  windows[:-1])) / span
                     for k in range(orders)], axis=1)


def order_basis(phi: np.ndarray, orders: int) -> np.ndarray:
    """e^(-i k phi) for k = 1..``orders``: shape (orders, samples), complex."""
    return np.stack([np.exp(-1j * k * phi) for k in range(1, orders + 1)])


class OrderTracker:
    """Order cuts of a signal fed in consecutive blocks: memory is one window, not the run.

    What :func:`order_cuts` returns for the whole signal, accumulated block by block (the same
    windows, the same arithmetic per window, whatever the blocks): an hour's recording is
    analysed a few seconds at a time. Windows of ``window_periods`` whole mesh periods follow
    each other from the first period boundary of each run of resolvable samples; damaged
    samples (non-finite, time or phase not increasing, more than half a mesh period per
    sample) end a run and the next good ones start another.

    Parameters
    ----------
    z1 : int
        Pinion teeth (speed = dphi/dt / Z1).
    orders, window_periods, points_per_period : int
        As for :func:`order_cuts`.
    """

    def __init__(self, z1: int, *, orders: int = 5, window_periods: int = 16,
                 points_per_period: int = 64) -> None:
        self.z1, self.orders, self.window_periods = z1, orders, window_periods
        self.points_per_period = points_per_period
        self.result: dict[str, Any] = {
            't_s': [], 'speed_rad_s': [], 'mesh_hz': [], 'A': [],
            'orders': {k: [] for k in range(1, orders + 1)},
            'phases': {k: [] for k in range(1, orders + 1)}}
        self._run: tuple[np.ndarray, ...] | None = None   # the unused tail of the current run
        self._first = 0.0                                 # where its windows start, rad
        self._next = 0                                    # its next window
        self._started = False                             # its windows begun (_first set)
        self._fs: float | None = None
        # Orders 1..orders of a window are the DFT bins k P of its P m grid values, whose
        # twiddles repeat every period: the bins of the window's periods summed point by point
        # (m values), their cosines and sines the columns of one (m, 2 orders) matrix. einsum's
        # own loops, not BLAS's matrix product: each window's arithmetic is the same whatever
        # the batch it is in (BLAS's blocking depends on the batch's size).
        q = TWO_PI * np.arange(points_per_period)[:, None] * np.arange(1, orders + 1) / \
            points_per_period
        self._dft = np.concatenate([np.cos(q), -np.sin(q)], axis=1)
        self._base = np.arange(window_periods * points_per_period) / points_per_period

    def feed(self, t: np.ndarray, x: np.ndarray, x_rate: np.ndarray, phi: np.ndarray) -> None:
        """The next samples: times (s), the signal and its rate, the mesh phase (rad)."""
        new = tuple(np.ascontiguousarray(a, float) for a in (t, x, x_rate, phi))
        joined = self._run is not None
        arrays = (tuple(np.concatenate([a, b]) for a, b in zip(self._run, new))
                  if joined else new)
        # A kept tail continues its run's windows only if they began: a lone sample kept
        # after a bad step (no windows yet) starts its run afresh, as the whole signal does.
        continues = joined and self._started
        good = _good_steps(*arrays)
        # Runs of consecutive good steps: each ends at a bad step (or goes on at the end).
        bad = np.flatnonzero(~good)
        start = 0
        for b in bad.tolist():
            if b + 1 - start >= 2:
                self._windows(tuple(a[start:b + 1] for a in arrays), continues=continues)
            self._run, continues, start = None, False, b + 1
        tail = tuple(a[start:] for a in arrays)
        if tail[0].size >= 2 or (continues and tail[0].size):
            self._run = self._windows(tail, continues=continues)
            self._started = True
        else:
            self._run = tail if tail[0].size else None      # the junction is checked next
            self._started = False

    def _windows(self, run: tuple[np.ndarray, ...], continues: bool) -> tuple[np.ndarray, ...]:
        """Add the whole windows ``run`` holds; return what the next window needs of it."""
        t, x, x_rate, phi = run
        if not continues:
            self._first, _ = whole_periods(phi)
            self._next = 0
        if self._fs is None and t.size >= 2:
            self._fs = 1.0 / float(np.median(np.diff(t)))
        n_windows = whole_periods(phi, self._first)[1] // self.window_periods
        for w0 in range(self._next, n_windows, WINDOW_BATCH):
            self._add(t, x, x_rate, phi, w0, min(n_windows, w0 + WINDOW_BATCH) - w0)
        self._next = max(self._next, n_windows)
        # Keep from the sample at or before the next window's first phase.
        keep = int(np.searchsorted(phi, self._first + TWO_PI * self._next * self.window_periods,
                                   'right')) - 1
        return tuple(a[max(keep, 0):] for a in run)

    def _add(self, t: np.ndarray, x: np.ndarray, x_rate: np.ndarray, phi: np.ndarray,
             w0: int, count: int) -> None:
        """Windows ``w0`` .. ``w0 + count - 1`` of the run: resampled and transformed at once."""
        out, m, P = self.result, self.points_per_period, self.window_periods
        n = self._base.size
        tg, xg = np.empty(count * n), np.empty(count * n)
        # The grid's phases in the kernel, as numpy would compute them (the same bits).
        phase_resample(phi, t, x, x_rate, self._first, w0, count, P, self._base, tg, xg)
        tg = tg.reshape(count, n)
        folded = np.einsum('wpq->wq', xg.reshape(count, P, m))
        parts = np.einsum('wq,qk->wk', folded, self._dft) / n
        spectra = parts[:, :self.orders] + 1j * parts[:, self.orders:]    # orders 1..orders
        last = self._first + TWO_PI * (np.arange(w0, w0 + count) * P + self._base[-1])
        durations = np.interp(last + TWO_PI / m, phi, t) - tg[:, 0]
        per_period = np.diff(tg[:, ::m], axis=1)  # the fastest mesh period in each window
        if per_period.shape[1] == 0:
            return
        fastest = per_period.min(axis=1)
        ok = np.flatnonzero((durations > 0) & (fastest > 0))
        if not ok.size:
            return
        duration, fastest, tg = durations[ok], fastest[ok], tg[ok]
        mesh_hz = P / duration
        out['t_s'] += (tg[:, 0] + 0.5 * duration).tolist()
        out['speed_rad_s'] += (TWO_PI * mesh_hz / self.z1).tolist()
        out['mesh_hz'] += mesh_hz.tolist()
        # The samples in [tg[0], tg[-1]] of each window (t increases): a slice.
        starts = np.searchsorted(t, tg[:, 0], 'left')
        ends = np.searchsorted(t, tg[:, -1], 'right')
        out['A'] += _peak_to_peak(x, starts, ends).tolist()
        fs = self._fs or 0.0
        top = np.maximum(1.0 / fastest, mesh_hz)
        for k in range(1, self.orders + 1):
            aliased = k * top > MAX_ORDER_FRACTION * fs
            bins = spectra[ok, k - 1]
            out['orders'][k] += np.where(aliased, np.nan, 2.0 * np.abs(bins)).tolist()
            out['phases'][k] += np.where(aliased, np.nan, np.angle(bins)).tolist()


def _peak_to_peak(x: np.ndarray, starts: np.ndarray, ends: np.ndarray) -> np.ndarray:
    """Peak-to-peak of x over increasing, non-overlapping slices [start, end) (NaN: empty)."""
    edges = np.empty(2 * starts.size, np.intp)
    edges[0::2], edges[1::2] = starts, ends
    padded = np.append(x, x[-1:])                # reduceat takes no index == len(x)
    with np.errstate(invalid='ignore'):
        spread = (np.maximum.reduceat(padded, edges)[0::2]
                  - np.minimum.reduceat(padded, edges)[0::2])
    return np.where(ends > starts, spread, np.nan)


def order_cuts(t: np.ndarray, x: np.ndarray, x_rate: np.ndarray, phi: np.ndarray, z1: int, *,
               orders: int = 5, window_periods: int = 16,
               points_per_period: int = 64) -> dict[str, Any]:
    """Amplitudes of mesh orders 1..``orders`` per window of whole mesh periods.

    Parameters
    ----------
    t : array
        Sample times, s (uniform sampling).
    x, x_rate : array
        The signal (e.g. DTE, m) and its time derivative at the samples.
    phi : array
        Mesh phase at the samples, rad (increasing: positive speed).
    z1 : int
        Pinion teeth (speed = dphi/dt / Z1).
    orders : int
        Highest mesh order.
    window_periods : int
        Mesh periods per window (the order resolution is 1 / window_periods).
    points_per_period : int
        Angle-domain samples per mesh period.

    Returns
    -------
    dict
        ``t_s`` (window centre), ``speed_rad_s`` (mean over the window), ``mesh_hz``,
        ``A`` (peak-to-peak of x over the window), ``orders``: {k: amplitudes}, NaN where
        order k lies above ``MAX_ORDER_FRACTION`` of the sampling rate (too few samples per
        cycle to resample it within 1 %), and ``phases``: {k: theta_k, rad} with order k
        ``a_k cos(k phi + theta_k)`` in the mesh phase phi (NaN where the amplitude is).
        Damaged samples split the signal into runs, each windowed on its own
        (:class:`OrderTracker`, which gives the same block by block).
    """
    tracker = OrderTracker(z1, orders=orders, window_periods=window_periods,
                           points_per_period=points_per_period)
    tracker.feed(t, x, x_rate, phi)
    return tracker.result


def campbell(t: np.ndarray, x: np.ndarray, speed: np.ndarray, *,
             window_s: float = 0.05) -> dict[str, np.ndarray]:
    """Time-domain short spectra against speed: the waterfall / Campbell diagram's data.

    Returns ``speed_rad_s`` per window (its mean) and ``speed_spread`` (its range, rad/s),
    ``hz`` and ``amplitude`` (windows x frequencies; Hann windows, one-sided amplitude, no
    overlap).
    """
    fs = 1.0 / float(np.median(np.diff(t)))
    n = max(8, int(round(window_s * fs)))
    count = x.size // n
    if count == 0:
        return {'speed_rad_s': np.empty(0), 'speed_spread': np.empty(0), 'hz': np.empty(0),
                'amplitude': np.empty((0, 0))}
    w = np.hanning(n)
    frames = x[:count * n].reshape(count, n)
    frames = (frames - frames.mean(axis=1, keepdims=True)) * w
    amp = 2.0 * np.abs(np.fft.rfft(frames, axis=1)) / w.sum()
    frames_speed = speed[:count * n].reshape(count, n)
    return {'speed_rad_s': frames_speed.mean(axis=1),
            'speed_spread': np.ptp(frames_speed, axis=1),
            'hz': np.fft.rfftfreq(n, 1.0 / fs), 'amplitude': amp}
