"""A shaft's angle as a rig measures it: from a tachometer's pulses or from an encoder.

What the condition indicators average over (a revolution of the shaft) comes from here when the
signal is the rig's own, not the twin's. Two references:

* a **tachometer**: N pulses per revolution of one shaft, pulse k at angle 2 pi k / N. Between
  pulses the angle is interpolated as computed order tracking does (Fyfe & Munck 1997: a
  quadratic in time through three consecutive pulses, ``fit=3``). An exact fit through three
  pulses passes into the angle what the pulses carry besides the rotation: timing jitter, and the
  shaft's torsional vibration at the mesh, sampled N times a revolution and so aliased to low
  orders (order Z1 seen at 10 pulses a revolution is order abs(Z1 - 40) = 4 for Z1 = 36): the
  resampled signal is then phase-modulated at that order, which puts sidebands around every mesh
  order, where SER looks (an as-manufactured healthy pair's SER read 2.1x too high, 3.3x with 2
  us of jitter: ``bench/bench_rig_condition.py --fit``). So the default fits t(k) by least
  squares: a cubic in k over ``fit`` pulses around each pulse (a Savitzky-Golay filter, Savitzky
  & Golay 1964), by default four revolutions (4 N + 1 pulses), which passes the speed's slow
  changes and stops what varies within a revolution; it gives each pulse's time and dt/dk, hence
  the angular speed (2 pi / N) / (dt/dk) there. The angle between two pulses is the cubic Hermite
  of their angles and speeds: C1, so that the resampled signal has no kink at a pulse. Speed
  changes slower than the fit's span are followed; a speed fluctuation within a revolution is not
  (a tachometer of N pulses cannot resolve it; an encoder can). Before that the pulse train is
  cleaned (:func:`clean_pulses`): a pulse that comes too soon after the last makes one of the two
  spurious (the one that fits worse is dropped), a gap of about m intervals holds m - 1 missing
  pulses, bridged evenly; each counted.
* an **encoder**: the joint's ``position`` (rad) at its stamps, unwrapped, with its
  ``velocity`` as the Hermite slopes where the messages carry one, else the same three-point
  slopes.

Angles are rad of the measured shaft, increasing in its direction of rotation; the other
shaft's angle is this one times Z_measured / Z_other (a rigid mesh, the gear ratio only: the
mesh phase is Z times either shaft's angle). Times are integer ns on the recording's clock.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from gear_dynamics.dsp.kernels import clean_pulse_times
from gear_dynamics.dsp.orders import hermite_at, TWO_PI

#: A pulse sooner than (1 - this) expected intervals after the last is spurious; a gap longer
#: than (1 + this) holds missing pulses. 0.35: a tooth fault or a +-3 % speed drift moves an
#: interval by well under 1 %, a missing pulse doubles it, a spurious one at least halves one.
PULSE_TOLERANCE = 0.35
#: Kept intervals whose median is the expected one (a robust local speed).
PULSE_HISTORY = 8
#: Pulses a stream holds before cleaning starts: the median of their intervals seeds the
#: expected one.
SEED_PULSES = 17


@dataclass(frozen=True)
class Pulses:
    """A tachometer's pulses after cleaning.

    Attributes
    ----------
    t_ns : numpy.ndarray
        Pulse times, int ns, increasing (bridged pulses included).
    number : numpy.ndarray
        Each pulse's number k (int): the shaft's angle there is 2 pi k / ``per_rev``.
    per_rev : int
        Pulses per revolution N.
    bridged : int
        Missing pulses put in (a gap in the intervals, or a gap in the numbers given).
    dropped : int
        Spurious pulses left out.
    """

    t_ns: np.ndarray
    number: np.ndarray
    per_rev: int
    bridged: int = 0
    dropped: int = 0

    def summary(self) -> dict[str, Any]:
        """JSON-ready: pulses, per_rev, bridged, dropped."""
        return {'pulses': int(self.t_ns.size), 'per_rev': self.per_rev,
                'bridged': self.bridged, 'dropped': self.dropped}


class PulseCleaner:
    """:func:`clean_pulses` of a pulse stream, fed a block at a time.

    The same pulses, numbers and counts as one call on the whole train: a live node's and a
    bag's alike.

    The first :data:`SEED_PULSES` pulses are held to seed the expected interval; after that
    every pulse is final once the next one is kept (a spurious pulse can replace the last
    kept one), so :meth:`feed` returns all but the newest, :meth:`flush` that one.
    """

    def __init__(self, per_rev: int, tolerance: float = PULSE_TOLERANCE) -> None:
        self.per_rev = per_rev
        self.tolerance = tolerance
        self.origin_ns: int | None = None
        self.bridged = self.dropped = 0
        self._state = np.zeros(3, np.int64)            # bridged, dropped, intervals kept
        self._ring: np.ndarray | None = None
        self._seed: list[int] = []
        self._tail = np.empty(0)                        # the last kept pulses, s (<= 2)
        self._number = 0                                # the next pulse's number
        self._last_ns: int | None = None

    def feed(self, t_ns: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """New pulse times (int ns, increasing; a repeat or one out of order is left out).

        Returns the pulses that became final: their times (int ns) and numbers.
        """
        t = np.asarray(t_ns, np.int64)
        if self._last_ns is not None:
            t = t[t > self._last_ns]
        if t.size > 1:
            t = t[np.concatenate([[True], np.diff(t) > 0])]
        if t.size == 0:
            return np.empty(0, np.int64), np.empty(0, np.int64)
        self._last_ns = int(t[-1])
        if self._ring is None:
            self._seed += t.tolist()
            if len(self._seed) < SEED_PULSES:
                return np.empty(0, np.int64), np.empty(0, np.int64)
            t = np.array(self._seed, np.int64)
            self._seed = []
            self.origin_ns = int(t[0])
            sec = (t - self.origin_ns) * 1e-9
            self._ring = np.full(PULSE_HISTORY, float(np.median(np.diff(sec[:16]))))
        sec = (t - self.origin_ns) * 1e-9
        room = self._tail.size + 2 * sec.size + 16
        while True:
            out = np.empty(room)
            out[:self._tail.size] = self._tail
            ring, state = self._ring.copy(), self._state.copy()
            n = clean_pulse_times(sec, self.tolerance, ring, np.empty(PULSE_HISTORY), out,
                                  self._tail.size, state)
            if n >= 0:
                break
            room *= 2
        self._ring, self._state = ring, state
        self.bridged, self.dropped = int(state[0]), int(state[1])
        # out[:tail] were kept before; all of them but the newest were given out then.
        done = max(0, self._tail.size - 1)
        final = out[done:n - 1]
        self._tail = out[max(0, n - 2):n].copy()
        return self._given(final)

    def flush(self) -> tuple[np.ndarray, np.ndarray]:
        """The pulses still held (the end of the train): times (int ns) and numbers."""
        if self._ring is None and self._seed:          # fewer than SEED_PULSES in all
            t = np.array(self._seed, np.int64)
            self._seed = []
            self.origin_ns = int(t[0])
            numbers = np.arange(self._number, self._number + t.size, dtype=np.int64)
            self._number += t.size
            return t, numbers
        last = self._tail[-1:] if self._tail.size else np.empty(0)
        self._tail = self._tail[:0]
        return self._given(last)

    def _given(self, sec: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        numbers = np.arange(self._number, self._number + sec.size, dtype=np.int64)
        self._number += sec.size
        return self.origin_ns + np.round(sec * 1e9).astype(np.int64), numbers


def clean_pulses(t_ns: np.ndarray, per_rev: int, number: np.ndarray | None = None,
                 tolerance: float = PULSE_TOLERANCE) -> Pulses:
    """A tachometer's pulse train with its spurious pulses dropped and its missing ones bridged.

    Parameters
    ----------
    t_ns : numpy.ndarray
        Pulse times, int ns (any order; repeats are one pulse).
    per_rev : int
        Pulses per revolution N of the shaft.
    number : numpy.ndarray, optional
        Each pulse's number k, where the tachometer counts them (the twin's ``tachometer``
        batches): a gap in k is a missing pulse, known exactly, and nothing is guessed.
    tolerance : float
        See :data:`PULSE_TOLERANCE`.

    The expected interval follows the speed: the median of the last :data:`PULSE_HISTORY`
    kept intervals, seeded with the median of the first few raw ones. The first pulse is
    taken as good; the numbers start at 0 there (angle 0: tooth 1 of the TSA is at the first
    pulse). The same as :class:`PulseCleaner` fed the train in any blocks.
    """
    if number is not None:
        order = np.argsort(t_ns, kind='stable')
        t = np.asarray(t_ns, np.int64)[order]
        k = np.asarray(number, float)[order].round().astype(np.int64)
        if k.size == 0:
            return Pulses(t, k, per_rev)
        keep = np.concatenate([[True], np.diff(k) > 0])      # a repeated number: once
        t, k = t[keep], k[keep] - k[0]
        every = np.arange(int(k[-1]) + 1)
        filled = np.round(np.interp(every, k, t.astype(float))).astype(np.int64)
        filled[k] = t                                          # the measured ones exactly
        return Pulses(filled, every, per_rev, bridged=int(every.size - k.size))
    cleaner = PulseCleaner(per_rev, tolerance)
    parts = [cleaner.feed(np.unique(np.asarray(t_ns, np.int64))), cleaner.flush()]
    return Pulses(np.concatenate([p[0] for p in parts]), np.concatenate([p[1] for p in parts]),
                  per_rev, cleaner.bridged, cleaner.dropped)


def default_fit(per_rev: int) -> int:
    """Pulses of the default local fit: four revolutions, 4 N + 1 (at least 5)."""
    return max(5, 4 * per_rev + 1)


def three_point_slopes(t: np.ndarray, y: np.ndarray) -> np.ndarray:
    """dy/dt at each knot: that of the quadratic through it and its neighbours (s, any unit).

    The ends take the quadratic through the first (last) three knots; two knots, the chord.
    """
    t = np.asarray(t, float)
    y = np.asarray(y, float)
    if t.size < 3:
        slope = (y[-1] - y[0]) / (t[-1] - t[0]) if t.size == 2 else 0.0
        return np.full(t.size, slope)
    return np.gradient(y, t, edge_order=2)


class ShaftAngle:
    """A shaft's angle at any time inside its knots: cubic Hermite through angles and slopes.

    Parameters
    ----------
    t_ns : numpy.ndarray
        Knot times, int ns, increasing.
    angle : numpy.ndarray
        The angle at each, rad, increasing.
    rate : numpy.ndarray
        d(angle)/dt at each, rad/s.
    source : str
        What it came from (``tach:/rig/tach:10``), for messages.
    """

    def __init__(self, t_ns: np.ndarray, angle: np.ndarray, rate: np.ndarray,
                 source: str = '') -> None:
        self.t_ns = np.asarray(t_ns, np.int64)
        self.angle = np.asarray(angle, float)
        self.rate = np.asarray(rate, float)
        self.source = source
        self._t = (self.t_ns - self.t_ns[0]) * 1e-9 if self.t_ns.size else np.empty(0)

    @classmethod
    def from_pulses(cls, pulses: Pulses, source: str = '', fit: int | None = None
                    ) -> ShaftAngle:
        """The angle through cleaned pulses: 2 pi k / N at pulse k (see the module docstring).

        ``fit``: pulses of each local least-squares cubic of t(k) (odd, >= 3; default
        :func:`default_fit`); 3 is the exact three-pulse quadratic of Fyfe & Munck.
        """
        fit = default_fit(pulses.per_rev) if fit is None else int(fit)
        if fit < 3 or fit % 2 == 0:
            raise ValueError(f'fit {fit}: an odd number of pulses, at least 3')
        angle = TWO_PI * pulses.number / pulses.per_rev
        t = (pulses.t_ns - pulses.t_ns[0]) * 1e-9 if pulses.t_ns.size else np.empty(0)
        if fit == 3 or t.size < fit:
            return cls(pulses.t_ns, angle, three_point_slopes(t, angle), source)
        from scipy.signal import savgol_filter
        smooth = savgol_filter(t, fit, 3, mode='interp')
        dt_dk = savgol_filter(t, fit, 3, deriv=1, mode='interp')
        t_ns = pulses.t_ns[0] + np.round(smooth * 1e9).astype(np.int64)
        return cls(t_ns, angle, (TWO_PI / pulses.per_rev) / dt_dk, source)

    @classmethod
    def from_encoder(cls, t_ns: np.ndarray, position: np.ndarray,
                     velocity: np.ndarray | None = None, source: str = '') -> ShaftAngle:
        """An encoder's angle: ``position`` (rad, wrapped or not) at ``t_ns`` (int ns).

        Unwrapped (the encoder's samples must come at least twice a revolution); turned so
        that it increases (a shaft that runs backwards is read in its own direction of
        rotation). ``velocity`` (rad/s, as the messages carry it) gives the slopes if it is
        finite and not all zero, else :func:`three_point_slopes`.
        """
        order = np.argsort(t_ns, kind='stable')
        t_ns = np.asarray(t_ns, np.int64)[order]
        keep = np.concatenate([[True], np.diff(t_ns) > 0]) if t_ns.size else np.empty(0, bool)
        t_ns = t_ns[keep]
        theta = np.unwrap(np.asarray(position, float)[order][keep])
        sign = -1.0 if theta.size > 1 and theta[-1] < theta[0] else 1.0
        theta = sign * theta
        t = (t_ns - t_ns[0]) * 1e-9 if t_ns.size else np.empty(0)
        rate = None
        if velocity is not None:
            v = sign * np.asarray(velocity, float)[order][keep]
            if v.size == theta.size and np.all(np.isfinite(v)) and np.any(v != 0.0):
                rate = v
        return cls(t_ns, theta, three_point_slopes(t, theta) if rate is None else rate, source)

    @property
    def span_ns(self) -> tuple[int, int]:
        """(first, last) knot time, ns."""
        return int(self.t_ns[0]), int(self.t_ns[-1])

    def at(self, t_ns: np.ndarray) -> np.ndarray:
        """The angle at ``t_ns`` (int ns, inside the knots; outside: extrapolated), rad."""
        if self.t_ns.size < 2:
            return np.full(np.shape(t_ns), np.nan)
        t = (np.asarray(t_ns, np.int64) - self.t_ns[0]) * 1e-9
        return hermite_at(t, self._t, self.angle, self.rate)

    def speeds(self) -> tuple[np.ndarray, np.ndarray]:
        """(midpoint times ns, mean speed rad/s) of each knot interval: what the shaft did."""
        if self.t_ns.size < 2:
            return np.empty(0, np.int64), np.empty(0)
        dt = np.diff(self._t)
        return (self.t_ns[:-1] + np.diff(self.t_ns) // 2), np.diff(self.angle) / dt
