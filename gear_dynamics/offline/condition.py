"""The ``condition`` section of ``analyze``: each shaft's indicators where the speed is steady.

The longest stretch of steady windows (``analyze``'s), built while the recording is read
(:class:`SteadyCondition`) or from its blocks afterwards (:func:`condition`, the same bits):
each sample's mesh phase phi comes from the recorded pinion angle and speed
(``joint_states``, cubic Hermite between their stamps, times Z1), the pinion's angle is
phi / Z1 and the gear's phi / Z2, and the DTE (and each accelerometer channel) is averaged
over each shaft's whole revolutions (:class:`gear_dynamics.dsp.condition.ShaftAverages`).
The pair's own period comes from the DTE once per mesh period (phi = 2 pi k): a period-n
response's whole orders kZ/n are left out of the indicators (see
:mod:`gear_dynamics.dsp.condition`).
"""

from __future__ import annotations

import bisect
import collections
from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np

from gear_dynamics.bag.layout import accelerometers_from_metadata
from gear_dynamics.bag.reader import Recording
from gear_dynamics.dsp.condition import MIN_REVOLUTIONS, ResponsePeriod, ShaftAverages
from gear_dynamics.dsp.orders import hermite_at
from gear_dynamics.model.params import PhysicalParams

#: The once-per-mesh samples kept to find the response's period.
POINCARE_KEPT = 2048


#: Bytes of sample blocks :class:`SteadyCondition` holds while their windows are undecided
#: (the joint states behind the samples in file order); past them it gives up (``valid``
#: False) and the caller reads the stretch again. A node recording holds about one block.
PENDING_BYTES = 32 << 20


def _shafts(gear: PhysicalParams) -> ShaftAverages:
    """The two shafts' averages of one signal."""
    return ShaftAverages(gear.geometry.teeth)


def _result(shafts: ShaftAverages, contact_ratio: float, period: int) -> dict[str, Any] | None:
    """Each shaft's indicators, and under ``_tsa`` their TSAs (not JSON: for plots)."""
    if shafts.revolutions < MIN_REVOLUTIONS:
        return None
    out: dict[str, Any] = {m: ind.to_dict() for m, ind in
                           shafts.indicators(contact_ratio, period).items()}
    out['_tsa'] = {m: a.tsa for m, a in shafts.averages.items()}
    return out


def _phase(knots: tuple[list, list, list], z1: int, t_ns: np.ndarray) -> np.ndarray:
    """The mesh phase (rad) at sample stamps ``t_ns`` (ns, inside the knots).

    Cubic Hermite of the pinion angle knots (log times, ns; angles, rad; speeds, rad/s)
    times Z1, on the knots around the samples only: their times from the first knot as among
    all of them, so the same bits whatever knots follow.
    """
    kt = knots[0]
    k0 = max(0, bisect.bisect_right(kt, int(t_ns.min())) - 1)
    k1 = min(len(kt), bisect.bisect_left(kt, int(t_ns.max())) + 1)
    k1 = max(k1, k0 + 2)
    t_knots = (np.array(kt[k0:k1], dtype=np.int64) - kt[0]) * 1e-9
    return z1 * hermite_at((t_ns - kt[0]) * 1e-9, t_knots, np.array(knots[1][k0:k1]),
                           np.array(knots[2][k0:k1]))


class _Stretch:
    """One steady stretch's averages: the DTE's and each accelerometer channel's.

    ``start_s`` and ``end_s``: its first window's start and its last window's end, s from the
    recording's first sample (``end_s`` grows while windows join it).
    """

    def __init__(self, gear: PhysicalParams, start_s: float, end_s: float,
                 has_dte: bool) -> None:
        self.gear, self.start_s, self.end_s = gear, start_s, end_s
        self.dte, self.dte_response = _shafts(gear), ResponsePeriod(POINCARE_KEPT)
        self.channels: dict[str, ShaftAverages] = {}
        # Without the DTE the pair's period comes from the first channel itself.
        self.response = None if has_dte else ResponsePeriod(POINCARE_KEPT)
        self.first: str | None = None

    @property
    def length_s(self) -> float:
        return self.end_s - self.start_s

    def feed(self, suffix: str, raw: dict[str, np.ndarray], origin_ns: int,
             knots: tuple[list, list, list]) -> None:
        """The samples of a block (``dte_samples`` or ``accel_samples``) inside the stretch."""
        kt = knots[0]
        lo = max(origin_ns + int(self.start_s * 1e9), kt[0])
        hi = min(origin_ns + int(self.end_s * 1e9), kt[-1])
        t_ns = raw['t_ns']
        keep = (t_ns >= lo) & (t_ns <= hi)
        if not keep.any():
            return
        block = {k: v[keep] for k, v in raw.items()}
        phi = _phase(knots, self.gear.geometry.z1, block['t_ns'])
        if suffix == 'dte_samples':
            self.dte.feed(phi, block['dte'])
            self.dte_response.feed((block['t_ns'] - block['t_ns'][0]) * 1e-9, phi,
                                   block['dte'], block['dte_rate'])
            return
        for name in block:
            if name != 't_ns':
                self.channels.setdefault(name, _shafts(self.gear)).feed(phi, block[name])
                self.first = self.first or name
        if self.response is not None and self.first is not None and block['t_ns'].size > 2:
            t = (block['t_ns'] - block['t_ns'][0]) * 1e-9
            self.response.feed(t, phi, block[self.first], np.gradient(block[self.first], t))

    def result(self, rec: Recording, has_dte: bool, has_accel: bool) -> dict[str, Any] | None:
        """The section (None: too few revolutions of a shaft)."""
        eps = self.gear.faults.contact_ratio
        out: dict[str, Any] = {'t_s': [self.start_s, self.end_s], 'contact_ratio': eps}
        period = 0
        if has_dte:
            period = self.dte_response.period
            shafts = _result(self.dte, eps, period)
            if shafts is None:
                return None
            out.update({'signal': 'dte', 'unit': 'm', 'response_period': period, **shafts})
        if has_accel:
            if self.response is not None:
                period = self.response.period
            out['accelerometers'] = {name: _result(s, eps, period)
                                     for name, s in self.channels.items()}
            if 'signal' in out:
                # The path to a housing delays and reshapes the fault's signature: the
                # channel's peak tooth is where the signal points; the DTE's is the tooth at
                # the mesh.
                for section in out['accelerometers'].values():
                    for member in ('pinion', 'gear') if section else ():
                        section[member]['mesh_tooth'] = out[member]['tsa_peak_tooth']
            if 'signal' not in out:                 # the first channel stands for the section
                section = out['accelerometers'].get(self.first) if self.first else None
                if section is None:
                    return None
                try:
                    units = {c.name: c.unit
                             for c in accelerometers_from_metadata(rec.metadata)[0]}
                except ValueError:
                    units = {}
                out.update({'signal': self.first, 'unit': units.get(self.first, 'm/s^2'),
                            'response_period': period, **section})
        return out if 'signal' in out else None


class SteadyCondition:
    """The condition section of the longest steady stretch, built while a recording is read.

    Fed, in any interleaving, the windows in order with their steady flag (:meth:`window`)
    and the ``dte_samples`` / ``accel_samples`` blocks as read (:meth:`block`). A block waits
    until its samples' windows are decided (with one window to spare: a stretch's ends are
    rounded to ns) and a knot of the mesh phase follows it; then it feeds the stretches it
    reaches. A stretch is compared with the longest so far once it ends (the first of equal
    ones is kept) and let go if it is not longer: at most the
    longest and the one growing are fed. The result is the same bits as reading the longest
    stretch afterwards.

    Parameters
    ----------
    rec : Recording
        The recording (its gear set, topics and metadata).
    origin_ns : int, optional
        The windows' origin: the first sample's stamp, ns (set before the first window).
    final : bool
        The windows and knots given are all there are (nothing waits for more).
    """

    def __init__(self, rec: Recording, origin_ns: int | None = None,
                 final: bool = False) -> None:
        self.rec, self.origin_ns, self.final = rec, origin_ns, final
        self.gear = rec.gear_set()
        self.has_dte = rec.topic_of('dte_samples') is not None
        self.has_accel = rec.topic_of('accel_samples') is not None
        self.valid = True
        self._decided_ns = -1          # the end of the last decided window, ns
        self._spare_ns = 0
        self._growing: _Stretch | None = None
        self._best: _Stretch | None = None
        self._pending: collections.deque[tuple[str, dict[str, np.ndarray]]] = \
            collections.deque()
        self._pending_bytes = 0

    def window(self, t_s: float, window_s: float, steady: bool) -> None:
        """The next window's start (s from the origin), length (s) and whether it is steady."""
        self._decided_ns = self.origin_ns + int((t_s + window_s) * 1e9)
        self._spare_ns = max(self._spare_ns, int(window_s * 1e9) + 1)
        if steady:
            if self._growing is None:
                self._growing = _Stretch(self.gear, t_s, t_s + window_s, self.has_dte)
            else:
                self._growing.end_s = t_s + window_s
        else:
            self.end_windows()

    def end_windows(self) -> None:
        """The stretch growing ends here (no more windows, or one not steady)."""
        grown, self._growing = self._growing, None
        if grown is not None and (self._best is None or grown.length_s > self._best.length_s):
            self._best = grown

    @property
    def stretch(self) -> tuple[float, float] | None:
        """The longest steady stretch ended so far, (start, end) in s from the origin."""
        best = self._best
        return None if best is None else (best.start_s, best.end_s)

    def block(self, suffix: str, raw: dict[str, np.ndarray],
              knots: tuple[list, list, list]) -> None:
        """A block as read; ``knots``: the mesh phase's knots read so far."""
        if not self.valid:
            return
        self._pending.append((suffix, raw))
        self._pending_bytes += sum(v.nbytes for v in raw.values())
        self.drain(knots)
        if self._pending_bytes > PENDING_BYTES:
            # The joint states lag the samples by more than a budget in file order.
            self.valid = False
            self._pending.clear()
            self._growing = self._best = None

    def drain(self, knots: tuple[list, list, list]) -> None:
        """Feed the waiting blocks whose windows are decided, oldest first."""
        kt = knots[0]
        while self._pending and len(kt) >= 2:
            suffix, raw = self._pending[0]
            last = int(raw['t_ns'].max()) if raw['t_ns'].size else -1
            if not self.final and (last + self._spare_ns >= self._decided_ns
                                   or last >= kt[-1]):
                return
            self._pending.popleft()
            self._pending_bytes -= sum(v.nbytes for v in raw.values())
            for stretch in (self._best, self._growing):
                if stretch is not None:
                    stretch.feed(suffix, raw, self.origin_ns, knots)

    def finish(self, knots: tuple[list, list, list]) -> dict[str, Any] | None:
        """The section, once every window and block was given.

        None: no steady stretch of ``MIN_REVOLUTIONS`` of both shafts, or fewer than two knots.
        """
        self.end_windows()
        self.final = True
        if len(knots[0]) >= 2:
            self.drain(knots)
        best = self._best
        if best is None or len(knots[0]) < 2:
            return None
        return best.result(self.rec, self.has_dte, self.has_accel)


def condition(rec: Recording, windows: Sequence[dict[str, Any]], first_ns: int,
              knots: tuple[list, list, list],
              blocks: Iterable[tuple[str, dict[str, np.ndarray]]]) -> dict[str, Any] | None:
    """The ``condition`` section: indicators per shaft of the DTE and of each accelerometer.

    Parameters
    ----------
    rec : Recording
        The recording (its gear set, topics and metadata).
    windows : sequence of dict
        ``analyze``'s windows (``t_s``, ``window_s``, ``steady``).
    first_ns : int
        The first sample's stamp, ns (the windows' origin).
    knots : tuple of lists
        Pinion angle knots: log times (ns), angles (rad), speeds (rad/s).
    blocks : iterable of (suffix, block)
        The recording's ``dte_samples`` and ``accel_samples`` blocks as
        :meth:`Recording.stream_blocks` gives them (``SAMPLE_LAYOUT``).

    Returns None where no steady stretch holds ``MIN_REVOLUTIONS`` of both shafts. Each
    signal's ``_tsa`` holds its TSA per shaft (arrays: :func:`without_tsa` for JSON). A
    recording without the DTE (``dte_samples``) but with accelerometer channels gives their
    section alone: its top level is the first channel's, the pair's period found in it.
    :class:`SteadyCondition` builds the same section while the recording is read.
    """
    if len(knots[0]) < 2:
        return None
    stream = SteadyCondition(rec, first_ns, final=True)
    for w in windows:
        stream.window(w['t_s'], w['window_s'], bool(w.get('steady')))
    stream.end_windows()
    if stream.stretch is None:
        return None                     # no steady window: the blocks are not read
    for suffix, raw in blocks:
        stream.block(suffix, raw, knots)
    return stream.finish(knots)


def without_tsa(section: dict[str, Any] | None) -> dict[str, Any] | None:
    """The condition section as JSON takes it: the TSAs (``_tsa``) left out."""
    if section is None:
        return None
    out = {k: v for k, v in section.items() if k != '_tsa'}
    if 'accelerometers' in out:
        out['accelerometers'] = {n: without_tsa(c) for n, c in out['accelerometers'].items()}
    return out
