"""Condition indicators of a gear from the time-synchronous average (TSA) of a signal.

The TSA of one shaft is the signal resampled by that shaft's angle, ``points_per_tooth`` Z
points a revolution, and averaged over whole revolutions: what is not synchronous with the
shaft averages out. Its spectrum has a bin at every shaft order k; the mesh orders are the
multiples of Z. From it (definitions in the README, Condition indicators):

* ``rms``, ``kurtosis``, ``crest_factor`` of the TSA (its mean removed);
* ``fm0`` (Stewart 1977): peak-to-peak of the TSA over the sum of the mesh harmonics'
  amplitudes;
* ``fm4`` (Stewart 1977): kurtosis of the difference signal d, the TSA without its mean, the
  mesh harmonics and their first sidebands (k = hZ, hZ +- 1);
* ``na4`` (Zakrajsek 1993): kurtosis of the residual signal r (the TSA without its mean and the
  mesh harmonics) over the square of the mean variance of the residuals of the run so far;
* ``m6a`` (Martin 1989): the sixth moment of d over the cube of its variance;
* ``ser``, the sideband energy ratio: the amplitudes of the first six sidebands on each side
  of mesh order 1 (k = Z +- 1..6) over the amplitude of mesh order 1;
* ``tsa_peak_tooth``: the tooth whose engagement holds the largest |r|.

A pair that answers with period n > 1 (a subharmonic of its mesh) puts energy at shaft orders
kZ/n: locked to the mesh, not to a tooth. Given that period (``subharmonic_period``), those
orders are taken out of r and d like the mesh harmonics and left out of ``ser``: a fault's
sidebands are at every shaft order, a subharmonic's only at multiples of Z/n.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import asdict, dataclass
import math
from typing import Any

import numpy as np

from gear_dynamics.dsp.kernels import slope_along, tsa_accumulate
from gear_dynamics.dsp.orders import hermite_at
from gear_dynamics.model.periodicity import detect_period

#: Sidebands on each side of mesh order 1 in ``ser``.
SER_SIDEBANDS = 6
#: TSA points per tooth pitch (the TSA of a Z-tooth member has this times Z points).
POINTS_PER_TOOTH = 16
#: Samples kept beyond both ends of what the resampling averages.
SPLINE_MARGIN = 16
#: Revolutions of the slower shaft a TSA needs before its indicators are reported.
MIN_REVOLUTIONS = 4


def once_per_mesh(t: np.ndarray, phi: np.ndarray, x: np.ndarray,
                  x_rate: np.ndarray) -> np.ndarray:
    """The signal at every whole mesh cycle (phi = 2 pi k) inside the samples.

    ``t`` in s, ``phi`` the mesh phase in rad (increasing), ``x`` and its rate ``x_rate``
    (per s): the time of each crossing from phi, the value there by cubic Hermite in time.
    """
    if phi.size < 2 or not np.all(np.diff(phi) > 0):
        return np.empty(0)
    k = np.arange(math.ceil(phi[0] / (2 * math.pi)), math.floor(phi[-1] / (2 * math.pi)) + 1)
    return hermite_at(np.interp(2 * math.pi * k, phi, t), t, x, x_rate) if k.size else \
        np.empty(0)


def response_period(poincare: np.ndarray, scale: float, rtol: float = 0.02,
                    max_period: int = 16) -> int:
    """Period n (mesh periods) of a response from its once-per-mesh-period samples (0: none).

    The smallest n whose samples n apart differ by at most ``rtol`` times ``scale`` (the
    signal's standard deviation) in RMS: sensor noise below that does not hide a period, and
    a tooth fault (once per revolution, more mesh periods than ``max_period``) shows none.
    """
    return detect_period(poincare, max_period, tol=rtol * scale, rms=True, repeats=4)


class ResponsePeriod:
    """:func:`response_period` of a signal fed a block at a time, in bounded memory.

    Keeps the last ``kept`` once-per-mesh samples and the signal's running moments.
    """

    def __init__(self, kept: int = 2048) -> None:
        self.kept = kept
        self._seen: list[np.ndarray] = []
        self._sums = np.zeros(3)                     # count, sum, sum of squares

    def feed(self, t: np.ndarray, phi: np.ndarray, x: np.ndarray, x_rate: np.ndarray) -> None:
        """Samples: times (s), mesh phase (rad), the signal and its rate (per s)."""
        self._sums += (x.size, float(np.sum(x)), float(np.sum(x * x)))
        self._seen.append(once_per_mesh(t, phi, x, x_rate))
        if len(self._seen) > 64:
            self._seen = [np.concatenate(self._seen)[-self.kept:]]

    @property
    def period(self) -> int:
        """The response's period in mesh periods (0: none found, or too few samples)."""
        seen = np.concatenate(self._seen)[-self.kept:] if self._seen else np.empty(0)
        n, total, squares = self._sums
        if seen.size <= 32 or n < 2:
            return 0
        std = math.sqrt(max(0.0, squares / n - (total / n) ** 2))
        return response_period(seen, std)


def index_slope(y: np.ndarray, breaks: np.ndarray | None = None) -> np.ndarray:
    """dy/di along the samples, to sixth order.

    Central differences of seven samples inside, fourth order (five-sample stencils, one-sided
    at an end) within three samples of an end.

    ``breaks``: indices where a new run starts (a sample left out before it): each run's
    slopes are its own, as at an end.
    """
    y = np.asarray(y, dtype=float)
    if breaks is not None and breaks.size:
        edges = np.concatenate([[0], breaks, [y.size]])
        return np.concatenate([index_slope(y[i:j]) for i, j in zip(edges[:-1], edges[1:])])
    n = y.size
    if n < 5:
        return np.gradient(y, edge_order=1) if n > 1 else np.zeros_like(y)
    out = np.empty(n)
    slope_along(np.ascontiguousarray(y), out)      # compiled: one pass, no temporaries
    return out


def kurtosis(x: np.ndarray) -> float:
    """Normalised fourth moment N sum (x - mean)^4 / (sum (x - mean)^2)^2 (3 for a Gaussian)."""
    d = np.asarray(x, dtype=float) - np.mean(x)
    s2 = float(np.sum(d * d))
    return float(d.size * np.sum(d**4) / (s2 * s2)) if s2 > 0 else 0.0


def order_amplitudes(tsa: np.ndarray) -> np.ndarray:
    """Amplitude of every shaft order k = 0 .. N/2 of a TSA of N points (one revolution)."""
    x = np.asarray(tsa, dtype=float)
    amp = np.abs(np.fft.rfft(x)) * (2.0 / x.size)
    amp[0] *= 0.5
    if x.size % 2 == 0:
        amp[-1] *= 0.5
    return amp


def without_orders(tsa: np.ndarray, orders: np.ndarray) -> np.ndarray:
    """The TSA with its mean and the given shaft orders taken out (exactly, in the FFT)."""
    spec = np.fft.rfft(np.asarray(tsa, dtype=float))
    spec[0] = 0.0
    keep = orders[(orders >= 0) & (orders < spec.size)]
    spec[keep] = 0.0
    return np.fft.irfft(spec, n=len(tsa))


def mesh_orders(z: int, n_points: int) -> np.ndarray:
    """Shaft orders of the mesh harmonics hZ (h >= 1) a TSA of ``n_points`` holds."""
    return np.arange(z, n_points // 2 + 1, z)


def subharmonic_orders(z: int, period: int, n_points: int) -> np.ndarray:
    """Shaft orders kZ/n of a period-n response that are whole (n <= 1: none)."""
    if period <= 1:
        return np.empty(0, dtype=int)
    step = z // math.gcd(z, period)          # the smallest whole multiple of Z/n
    return np.array([k for k in range(step, n_points // 2 + 1, step) if k % z], dtype=int)


@dataclass(frozen=True)
class ConditionIndicators:
    """The condition indicators of one shaft's TSA (see the module docstring).

    Attributes
    ----------
    rms : float
        RMS of the TSA without its mean, in the signal's unit.
    kurtosis, crest_factor, fm0, fm4, na4, m6a, ser : float
        Dimensionless indicators.
    tsa_peak_tooth : int
        The tooth (1..Z) whose engagement holds the largest absolute residual.
    revolutions : int
        Revolutions averaged.
    excluded_orders : tuple of int
        Shaft orders of a subharmonic left out of r, d and ser.
    residual_variance : float
        Variance of the residual r, in the signal's unit squared (``na4``'s trend takes it).
    """

    rms: float
    kurtosis: float
    crest_factor: float
    fm0: float
    fm4: float
    na4: float
    m6a: float
    ser: float
    tsa_peak_tooth: int
    revolutions: int = 0
    excluded_orders: tuple[int, ...] = ()
    residual_variance: float = 0.0

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready."""
        d = asdict(self)
        d['excluded_orders'] = list(self.excluded_orders)
        return d


def indicators(tsa: np.ndarray, z: int, *, contact_ratio: float = 2.5,
               subharmonic_period: int = 0, residual_variance: float | None = None,
               revolutions: int = 0) -> ConditionIndicators:
    """The condition indicators of a TSA of one revolution of a Z-tooth member.

    Parameters
    ----------
    tsa : numpy.ndarray
        The TSA, N points over one revolution from the angle of tooth 1's entry (N >= 4Z).
    z : int
        Teeth of the member.
    contact_ratio : float
        Mesh cycles a tooth is in mesh: ``tsa_peak_tooth`` is the tooth whose load share peaks
        nearest the largest |residual| (its engagement's middle).
    subharmonic_period : int
        Period n (mesh periods) of the pair's own response; its whole orders kZ/n are left out.
    residual_variance : float, optional
        Mean variance of the residuals of the run's earlier records, for ``na4``; None: this
        record's own (``na4`` is then the residual's kurtosis).
    revolutions : int
        Revolutions the TSA averaged (reported).
    """
    x = np.asarray(tsa, dtype=float)
    n = x.size
    if n < 4 * z:
        raise ValueError(f'a TSA of {n} points cannot resolve {z} teeth (at least {4 * z})')
    amp = order_amplitudes(x)
    mesh = mesh_orders(z, n)
    sub = subharmonic_orders(z, subharmonic_period, n)
    centred = x - x.mean()
    rms = float(np.sqrt(np.mean(centred**2)))
    r = without_orders(x, np.concatenate([mesh, sub]))
    d = without_orders(x, np.concatenate([mesh, mesh - 1, mesh + 1, sub]))
    var_r = float(np.mean(r**2))
    ref = var_r if residual_variance is None else residual_variance
    d2 = float(np.sum(d**2))
    sidebands = [k for k in range(z - SER_SIDEBANDS, z + SER_SIDEBANDS + 1)
                 if k != z and k not in set(sub.tolist())]
    peak = int(np.argmax(np.abs(r)))
    # The tooth whose load share peaks nearest: tooth j's engagement is [j - 1, j - 1 + eps).
    x_peak = peak * z / n
    tooth = int(math.floor(x_peak - 0.5 * contact_ratio + 0.5)) % z + 1
    harmonics = float(np.sum(amp[mesh]))
    return ConditionIndicators(
        rms=rms,
        kurtosis=kurtosis(x),
        crest_factor=float(np.max(np.abs(centred)) / rms) if rms > 0 else 0.0,
        fm0=float(np.ptp(x)) / harmonics if harmonics > 0 else 0.0,
        fm4=kurtosis(d),
        na4=float(np.mean(r**4) / (ref * ref)) if ref > 0 else 0.0,
        m6a=float(n * n * np.sum(d**6) / d2**3) if d2 > 0 else 0.0,
        ser=float(np.sum(amp[sidebands]) / amp[z]) if amp[z] > 0 else 0.0,
        tsa_peak_tooth=tooth, revolutions=revolutions,
        excluded_orders=tuple(int(k) for k in sub), residual_variance=var_r)


class SynchronousAverage:
    """The TSA of a signal over one shaft's whole revolutions, fed a block at a time.

    Parameters
    ----------
    z : int
        Teeth of the member (the TSA has ``points_per_tooth`` z points a revolution).
    points_per_tooth : int
        TSA points per tooth pitch.

    A revolution starts where the shaft angle is a whole multiple of 2 pi (tooth 1 entering);
    between samples the signal is the cubic Hermite in the angle whose slopes dx/dangle are
    the ratio of the sixth-order central differences of x and of the angle along the samples
    (:func:`index_slope`: the samples parametrise both smoothly, whatever the speed does), and
    no revolution averaged comes nearer than ``SPLINE_MARGIN`` samples to the ends of what is
    held. One compiled pass (:func:`gear_dynamics.dsp.kernels.tsa_accumulate`). It replaced
    a not-a-knot cubic spline (scipy's) and is as accurate: the largest error of a TSA against
    the exact signal is 3.2e-3 against the spline's 2.8e-3 at 10 samples a mesh period,
    7.7e-6 against 7.9e-6 at 40, and 4.2-4.4x faster (``bench/bench_rig_condition.py --tsa``
    measures both side by side). :meth:`interrupt` starts a new stretch (a gap in the samples, a
    stretch left out): what is held is dropped, the sums kept. Memory: one revolution's sums
    and the samples of the revolution in progress.
    """

    def __init__(self, z: int, points_per_tooth: int = POINTS_PER_TOOTH) -> None:
        self.z = z
        self.n = points_per_tooth * z
        self.sum = np.zeros(self.n)
        self.revolutions = 0
        self._angle = np.empty(0)
        self._x = np.empty(0)

    def feed(self, angle: np.ndarray, x: np.ndarray) -> None:
        """Samples of the signal ``x`` at shaft angles ``angle`` (rad, increasing).

        A sample whose angle is not beyond all before it (a standstill, a NaN) is left out.
        """
        a = np.concatenate([self._angle, np.asarray(angle, dtype=float)])
        v = np.concatenate([self._x, np.asarray(x, dtype=float)])
        # Only angles beyond every earlier one (a standstill holds the angle; NaN is dropped).
        with np.errstate(invalid='ignore'):
            ahead = a > np.concatenate([[-np.inf], np.fmax.accumulate(a)[:-1]])
        breaks = None
        if not ahead.all():
            # A run of samples starts after each one left out: its slopes are its own.
            kept = np.cumsum(ahead) - 1
            starts = kept[1:][ahead[1:] & ~ahead[:-1]]
            a, v = a[ahead], v[ahead]
            breaks = starts[starts > 0]
        margin = SPLINE_MARGIN
        if a.size < 2 * margin:
            self._angle, self._x = a, v
            return
        first = math.ceil(a[margin - 1] / (2 * math.pi))
        # Whole revolutions that end ``margin`` samples before the buffer does: the slopes'
        # stencils at the ends of what is held are one-sided, and no point averaged is near
        # them, so where the blocks are cut does not show (a healthy TSA's difference signal
        # is ~1e-13 of the signal, and a kurtosis sees any seam in it).
        last = math.floor(a[-margin] / (2 * math.pi))
        if last > first:
            tsa_accumulate(a, v, index_slope(v, breaks) / index_slope(a, breaks), first,
                           self.n, last - first, self.sum)
            self.revolutions += last - first
        # Keep what the next revolution needs, and ``margin`` samples before it.
        keep = max(0, int(np.searchsorted(a, 2 * math.pi * max(first, last))) - margin)
        self._angle, self._x = a[keep:], v[keep:]

    def interrupt(self) -> None:
        """The samples stop here: the revolution in progress is dropped, the sums are kept."""
        self._angle, self._x = np.empty(0), np.empty(0)

    def reset(self) -> None:
        """Forget every revolution (a new record)."""
        self.sum[:] = 0.0
        self.revolutions = 0
        self._angle, self._x = np.empty(0), np.empty(0)

    @property
    def tsa(self) -> np.ndarray | None:
        """The average revolution (None before the first whole one)."""
        return self.sum / self.revolutions if self.revolutions else None


class ShaftAverages:
    """One signal's synchronous averages on every shaft of a pair, and their indicators.

    Parameters
    ----------
    teeth : mapping of str to int
        Each shaft's name and tooth number (``{'pinion': Z1, 'gear': Z2}``); the mesh phase
        is Z times a shaft's angle.
    """

    def __init__(self, teeth: Mapping[str, int]) -> None:
        self.teeth = dict(teeth)
        self.averages = {name: SynchronousAverage(z) for name, z in self.teeth.items()}

    def feed(self, mesh_phase: np.ndarray, x: np.ndarray) -> None:
        """Samples of ``x`` at mesh phases ``mesh_phase`` (rad, increasing)."""
        for name, z in self.teeth.items():
            self.averages[name].feed(mesh_phase / z, x)

    def interrupt(self) -> None:
        """The samples stop here (:meth:`SynchronousAverage.interrupt` on every shaft)."""
        for a in self.averages.values():
            a.interrupt()

    @property
    def revolutions(self) -> int:
        """Whole revolutions averaged on the shaft with the fewest."""
        return min(a.revolutions for a in self.averages.values())

    def indicators(self, contact_ratio: float,
                   subharmonic_period: int = 0) -> dict[str, ConditionIndicators]:
        """Each shaft's :func:`indicators` (at least one whole revolution on every shaft)."""
        return {name: indicators(a.tsa, self.teeth[name], contact_ratio=contact_ratio,
                                 subharmonic_period=subharmonic_period,
                                 revolutions=a.revolutions)
                for name, a in self.averages.items()}


def synchronous_average(angle: np.ndarray, x: np.ndarray, z: int,
                        points_per_tooth: int = POINTS_PER_TOOTH) -> tuple[np.ndarray, int]:
    """The TSA of ``x`` sampled at shaft angles ``angle`` (rad): (TSA, revolutions)."""
    avg = SynchronousAverage(z, points_per_tooth)
    avg.feed(angle, x)
    if avg.tsa is None:
        raise ValueError('less than one whole revolution of the shaft')
    return avg.tsa, avg.revolutions
