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

TWO_PI = 2.0 * np.pi
#: Orders are reported up to this fraction of the sampling rate: with at least 4 samples per
#: cycle the cubic Hermite resampling (value and rate) keeps amplitudes within 1 % (tested);
#: above it they are NaN. At the default 20 kHz that is 5 kHz: orders 1-2 at 3750 rpm.
MAX_ORDER_FRACTION = 0.25
#: Windows resampled and transformed together by :func:`order_cuts` (a few MB per batch).
WINDOW_BATCH = 256


def _hermite(t: np.ndarray, t0: np.ndarray, t1: np.ndarray, y0: np.ndarray, y1: np.ndarray,
             d0: np.ndarray, d1: np.ndarray) -> np.ndarray:
    """Cubic Hermite through (t0, y0, d0), (t1, y1, d1) evaluated at t (arrays, s)."""
    h = t1 - t0
    s = (t - t0) / h
    s2, s3 = s * s, s * s * s
    return ((2 * s3 - 3 * s2 + 1) * y0 + (s3 - 2 * s2 + s) * h * d0
            + (-2 * s3 + 3 * s2) * y1 + (s3 - s2) * h * d1)


def hermite_at(t: np.ndarray, knots_t: np.ndarray, values: np.ndarray,
               rates: np.ndarray) -> np.ndarray:
    """Interpolate samples with their time derivatives (cubic Hermite) at times t.

    Parameters
    ----------
    t : array
        Where, s (within the knots).
    knots_t, values, rates : array
        The samples: times (s, increasing), values and d(value)/dt.
    """
    i = np.clip(np.searchsorted(knots_t, t, side='right') - 1, 0, knots_t.size - 2)
    return _hermite(t, knots_t[i], knots_t[i + 1], values[i], values[i + 1], rates[i],
                    rates[i + 1])


def _resolvable(t: np.ndarray, x: np.ndarray, x_rate: np.ndarray,
                phi: np.ndarray) -> tuple[np.ndarray, ...]:
    """The longest run of finite samples whose time and mesh phase both increase.

    The phase may advance by at most half a mesh period per sample (what the sampling can
    resolve); damaged data is cut out.
    """
    ok = np.isfinite(t) & np.isfinite(x) & np.isfinite(x_rate) & np.isfinite(phi)
    step_ok = np.zeros(t.size, bool)
    if t.size > 1:
        dt, dphi = np.diff(t), np.diff(phi)
        step_ok[1:] = ok[1:] & ok[:-1] & (dt > 0) & (dphi > 0) & (dphi < np.pi)
    # Runs of consecutive good steps (step s joins samples s and s + 1): the first longest.
    edges = np.diff(np.concatenate([[0], step_ok[1:].astype(np.int8), [0]]))
    starts, ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    if not starts.size:
        sl = slice(0, 0)
    else:
        k = int(np.argmax(ends - starts))
        sl = slice(int(starts[k]), int(ends[k]) + 1)
    return t[sl], x[sl], x_rate[sl], phi[sl]


def whole_periods(phi: np.ndarray) -> tuple[float, int]:
    """The first mesh-period boundary in ``phi`` (rad) and how many whole periods follow it."""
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


def phase_orders(x: np.ndarray, phi: np.ndarray, windows: np.ndarray,
                 orders: int) -> np.ndarray:
    """Amplitudes of mesh orders 1..``orders`` of ``x`` per window, by the mesh-phase integral.

    a_k = 2 |sum x e^(-i k phi) dphi| / sum dphi over each window of :func:`period_windows`:
    no resampling, so it is fast enough for an optimiser's thousands of candidates on one
    fixed phase; on whole periods it agrees with :func:`order_cuts` (tested). Returns an
    array (windows, orders), in the unit of ``x``.
    """
    end = int(windows[-1])
    phase, values = phi[:end], x[:end]
    dphi = np.gradient(phi)[:end]
    span = np.add.reduceat(dphi, windows[:-1])
    return np.stack([2.0 * np.abs(np.add.reduceat(values * np.exp(-1j * k * phase) * dphi,
                                                  windows[:-1])) / span
                     for k in range(1, orders + 1)], axis=1)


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
    """
    out: dict[str, Any] = {'t_s': [], 'speed_rad_s': [], 'mesh_hz': [], 'A': [],
                           'orders': {k: [] for k in range(1, orders + 1)},
                           'phases': {k: [] for k in range(1, orders + 1)}}
    t, x, x_rate, phi = _resolvable(t, x, x_rate, phi)
    if t.size < 4:
        return out
    fs = 1.0 / float(np.median(np.diff(t)))
    first, n_periods = whole_periods(phi)
    n_windows = n_periods // window_periods
    m = points_per_period
    base = np.arange(window_periods * m) / m
    # Windows a batch at a time, each step one array operation over the batch (the same
    # arithmetic per window as one at a time; an hour's run-up holds 10^5 windows).
    for w0 in range(0, n_windows, WINDOW_BATCH):
        ws = np.arange(w0, min(n_windows, w0 + WINDOW_BATCH))
        grid = first + TWO_PI * (ws[:, None] * window_periods + base)
        tg = np.interp(grid, phi, t)              # when the mesh reached each grid phase
        spectra = np.fft.rfft(hermite_at(tg, t, x, x_rate), axis=1) / grid.shape[1]
        durations = np.interp(grid[:, -1] + TWO_PI / m, phi, t) - tg[:, 0]
        per_period = np.diff(tg[:, ::m], axis=1)  # the fastest mesh period in each window
        if per_period.shape[1] == 0:
            continue
        fastest = per_period.min(axis=1)
        starts = np.searchsorted(t, tg[:, 0], 'left')
        ends = np.searchsorted(t, tg[:, -1], 'right')
        for j in np.flatnonzero((durations > 0) & (fastest > 0)).tolist():
            duration = float(durations[j])
            mesh_hz = window_periods / duration
            out['t_s'].append(float(tg[j, 0] + 0.5 * duration))
            out['speed_rad_s'].append(TWO_PI * mesh_hz / z1)
            out['mesh_hz'].append(mesh_hz)
            # The samples in [tg[0], tg[-1]] of the window (t increases): a slice.
            i0, i1 = starts[j], ends[j]
            out['A'].append(float(np.ptp(x[i0:i1])) if i1 > i0 else float('nan'))
            f_max = 1.0 / float(fastest[j])
            for k in range(1, orders + 1):
                aliased = k * max(f_max, mesh_hz) > MAX_ORDER_FRACTION * fs
                bin_k = spectra[j, k * window_periods]
                out['orders'][k].append(float('nan') if aliased else float(2.0 * np.abs(bin_k)))
                out['phases'][k].append(float('nan') if aliased else float(np.angle(bin_k)))
    return out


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
