"""Amplitude spectra of uniformly sampled signals: one-shot, and streamed in bounded memory.

:func:`spectrum` of a whole signal (Hann window, zero-padded to a fast length);
:class:`StreamingSpectrum` of a signal fed in blocks: the same up to a segment, the Welch
average of segments beyond (an hour of 20 kHz samples costs segments, not one transform).
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
from scipy.fft import next_fast_len, rfft

__all__ = ['SPECTRUM_SEGMENT', 'spectrum', 'StreamingSpectrum']


def spectrum(t_ns: np.ndarray, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """One-sided amplitude spectrum of uniformly sampled x (Hann window): (Hz, amplitude).

    The windowed samples are zero-padded to the next length with small prime factors
    (:func:`scipy.fft.next_fast_len`): a length with a large prime factor costs 25 times as
    much (measured at 660 000 samples); the padding only interpolates between the bins.
    """
    if x.size < 8:
        return np.empty(0), np.empty(0)
    dt = float(np.median(np.diff(t_ns))) * 1e-9
    if not dt > 0.0:                # stamps that do not advance (a damaged file)
        return np.empty(0), np.empty(0)
    n_fft = next_fast_len(x.size, real=True)
    return np.fft.rfftfreq(n_fft, dt), _hann_amplitude(x, hann(x.size), n_fft)


@lru_cache(maxsize=2)
def hann(n: int) -> np.ndarray:
    """``np.hanning(n)``, computed once per length (read-only): a recording's signals share it."""
    w = np.hanning(n)
    w.flags.writeable = False
    return w


def _hann_amplitude(x: np.ndarray, w: np.ndarray, n_fft: int | None = None) -> np.ndarray:
    """One-sided amplitude of x's Hann-windowed (``w``) transform, mean removed.

    ``n_fft``: the transform's length, x zero-padded to it (default: x's own).
    """
    return 2.0 * np.abs(rfft((x - x.mean()) * w, n=n_fft)) / w.sum()


#: Samples of one spectrum segment: a recording up to this long gets one spectrum of all its
#: samples (52 s at 20 kHz), a longer one the average of such segments (Welch: Hann, half
#: overlapping, power averaged), so that an hour costs segments, not one 72-million-point FFT.
SPECTRUM_SEGMENT = 1 << 20


class StreamingSpectrum:
    """:func:`spectrum` of a signal fed in blocks, in memory of two segments at most.

    Up to :data:`SPECTRUM_SEGMENT` samples in all, exactly :func:`spectrum` of them; beyond,
    the Welch average of segments of that length (the amplitude of a steady sinusoid is the
    same either way).
    """

    def __init__(self, segment: int = SPECTRUM_SEGMENT) -> None:
        self.segment = segment
        self._t: list[np.ndarray] = []
        self._x: list[np.ndarray] = []
        self._held = 0
        self._power: np.ndarray | None = None
        self._count = 0
        self._dt_ns: float | None = None

    def feed(self, t_ns: np.ndarray, x: np.ndarray) -> None:
        """The next samples: times (ns) and values."""
        self._x.append(x)
        self._held += x.size
        if self._dt_ns is None:
            # The times only until the first segment's sample step is known (what a longer
            # signal's spectrum takes from them); a shorter signal's spectrum takes all.
            self._t.append(t_ns)
            if self._held > self.segment:
                t = np.concatenate(self._t)
                self._dt_ns = float(np.median(np.diff(t[:self.segment])))
                self._t = []
        while self._held >= 2 * self.segment:
            self._welch(keep=self.segment // 2)

    def _welch(self, keep: int) -> None:
        x = np.concatenate(self._x)
        n = self.segment
        w = hann(n)
        hop = n // 2
        start = 0
        while start + n <= x.size - keep:
            amp = _hann_amplitude(x[start:start + n], w)
            self._power = amp ** 2 if self._power is None else self._power + amp ** 2
            self._count += 1
            start += hop
        self._x, self._held = [x[start:]], x.size - start

    def result(self) -> tuple[np.ndarray, np.ndarray]:
        """(Hz, amplitude): :func:`spectrum` of all samples, or the segments' Welch average."""
        if self._power is None and self._held <= self.segment:
            if not self._x:
                return np.empty(0), np.empty(0)
            return spectrum(np.concatenate(self._t), np.concatenate(self._x))
        self._welch(keep=0)
        if not (self._dt_ns and self._dt_ns > 0.0) or self._power is None:
            return np.empty(0), np.empty(0)
        return (np.fft.rfftfreq(self.segment, self._dt_ns * 1e-9),
                np.sqrt(self._power / self._count))
