"""Analysis of recordings: spectrum, the DTE per window against speed, order tracking, comparison.

Recordings are read by :mod:`gear_dynamics.bag.reader`; their layout is
:mod:`gear_dynamics.bag.layout`'s.
"""

from __future__ import annotations

import bisect
from collections.abc import Callable, Iterable, Iterator
import math
from typing import Any

import numpy as np

from gear_dynamics.bag.layout import accelerometers_from_metadata
from gear_dynamics.bag.reader import Recording
from gear_dynamics.bag.recording import BLOCK, SAMPLE_LAYOUT
from gear_dynamics.dsp.orders import hermite_at, order_cuts, OrderTracker
from gear_dynamics.dsp.rates import CentralRates
from gear_dynamics.dsp.spectrum import StreamingSpectrum
from gear_dynamics.model.geometry import mesh_hz
from gear_dynamics.model.steady_state import classify_regime, speed_varies, STEADY_SPEED_CHANGE
from gear_dynamics.offline import steadiness
from gear_dynamics.offline.condition import condition, SteadyCondition, without_tsa
from gear_dynamics.offline.rig_signals import not_analysed

#: The topics :func:`analyze` and :func:`gear_dynamics.offline.plots.plot_analysis` have
#: decoded when a recording is read (name suffixes for :func:`gear_dynamics.bag.read`); the
#: full-rate samples and the joint states are streamed from the files (an hour's recording in
#: bounded memory), the others only counted.
ANALYZED_TOPICS = frozenset({'events'})
#: Bytes of full-rate sample blocks (DTE, accelerometer channels) :func:`analyze` keeps from
#: its pass over the files for what may read them again: the time spectra after a speed
#: change that settled back, and the condition section where it could not be built in the
#: pass (:class:`gear_dynamics.offline.condition.SteadyCondition` gave up: the joint states
#: far behind the samples in file order; or a recording without the DTE). Both are rare, so
#: the budget is small: about 30 s at the defaults (1.1 MB/s); past it the blocks are let go
#: and such a reading reads the files again (measured on a 120 s node recording: the same
#: time with 0 or 128 MB, the peak 401 against 495 MB).
KEPT_BLOCK_BYTES = 32 << 20


def analyze(rec: Recording, window_s: float = 0.1,
            steady_change: float | None = None, tsa: bool = False) -> dict[str, Any]:
    """Summarise a recording.

    Duration, per-topic counts and rates, A and regime per window of ``window_s`` seconds (each
    flagged ``steady`` unless its speed or its load changes by more than ``steady_change`` of
    its mean, default :data:`STEADY_SPEED_CHANGE`, or an event of
    :data:`gear_dynamics.offline.steadiness.BREAKING_EVENTS` falls in it), the DTE spectrum
    with the mesh
    orders at a steady speed (:class:`StreamingSpectrum`), the order cuts
    (:func:`order_tracking`), speed and torque, and each shaft's condition indicators where
    the speed is steady (:func:`gear_dynamics.offline.condition.condition`; ``tsa``: with the
    TSAs, arrays, under ``_tsa``). The samples and the joint states are read in one pass, a
    block at a time (:meth:`Recording.stream_topics`): memory does not grow with the samples.
    The condition's longest steady stretch is built in that pass, each window decided once the
    joint states past its end are read (:class:`gear_dynamics.offline.steadiness.Steadiness`,
    :class:`gear_dynamics.offline.condition.SteadyCondition`).
    """
    out: dict[str, Any] = {'file': rec.path, 'damage': rec.damage, 'complete': rec.summary}
    # Every topic's count and rate, decoded or not (a reader asked for ANALYZED_TOPICS only).
    present = {topic: c for topic, c in rec.counts.items() if c.count}
    out['topics'] = {topic: {'type': rec.topics.get(topic, '?'), 'count': c.count,
                             'rate_hz': c.rate_hz} for topic, c in present.items()}
    out['duration_s'] = ((max(c.last_ns for c in present.values())
                          - min(c.first_ns for c in present.values())) * 1e-9
                         if present else 0.0)
    gear = rec.gear_set()
    b, z1 = gear.backlash_half, gear.geometry.z1
    joints = _JointColumns()
    tracking = _OrderTracking(z1)
    windows = _Windows(window_s)
    spec: StreamingSpectrum | None = StreamingSpectrum()
    accel = _Accelerometers(rec, z1) if rec.topic_of('accel_samples') is not None else None
    pulses: list[dict[str, np.ndarray]] = []
    kept = _KeptBlocks(KEPT_BLOCK_BYTES)
    threshold = STEADY_SPEED_CHANGE if steady_change is None else steady_change
    breaks = steadiness.breaks(rec)
    # The condition's longest steady stretch, built in the pass (a second reading only where
    # the joint states lag the samples in file order beyond its budget).
    stream = SteadyCondition(rec) if rec.topic_of('dte_samples') is not None else None
    deciding = steadiness.Steadiness(breaks, threshold)
    first_ns: int | None = None
    last_ns = 0

    def samples(block: dict[str, np.ndarray]) -> None:
        nonlocal first_ns, last_ns, spec
        first_ns = int(block['t_ns'][0]) if first_ns is None else first_ns
        last_ns = int(block['t_ns'][-1])
        windows.feed(block)
        if stream is not None:
            stream.origin_ns = first_ns
            for t_s, window_s, steady in deciding.decide(windows, joints, first_ns):
                stream.window(t_s, window_s, steady)
            stream.block('dte_samples', block, joints.knots)
        if spec is not None and joints.speed_varies():
            spec = None             # a changing speed: no time spectrum (see the end)
        if spec is not None:
            spec.feed(block['t_ns'], block['dte'])
        tracking.feed(block, joints)

    # One pass over the files for every topic read here (each chunk decompressed once).
    for suffix, log, item in rec.stream_blocks(
            {'dte_samples': BLOCK, 'accel_samples': BLOCK, 'tachometer': 1 << 62},
            ['joint_states'], layouts=SAMPLE_LAYOUT):
        if suffix == 'joint_states':
            joints.add(log, item)
        elif suffix == 'dte_samples':
            kept.add(suffix, item)
            samples(item)
        elif suffix == 'accel_samples':
            kept.add(suffix, item)
            accel.feed(item, joints)
            if stream is not None:
                stream.block(suffix, item, joints.knots)
        else:
            pulses.append(item)
    out['samples'] = windows.total
    speed_t, speed = joints.present('velocity')
    torque_t, torque = joints.present('effort')
    varies = speed.size > 1 and speed_varies(float(speed.min()), float(speed.max()),
                                             float(np.mean(np.abs(speed))))
    window_list = windows.result(b, speed_t, speed, torque_t, torque)
    sp = value_at(speed_t, speed, last_ns if windows.total else (
        int(speed_t[-1]) if speed_t.size else 0))
    f_mesh = mesh_hz(z1, sp) if sp is not None else None
    # A speed change dropped the time spectra, and the speed settled back: one second reading.
    again: dict[str, Callable[[dict[str, np.ndarray]], None]] = {}
    if windows.total and not varies and spec is None:
        spec = StreamingSpectrum()
        again['dte_samples'] = lambda block, s=spec: s.feed(block['t_ns'], block['dte'])
    if accel is not None and joints.knots[0] and not varies and f_mesh and accel.dropped(joints):
        again['accel_samples'] = accel.respectrum()
    for suffix, block in _blocks(rec, kept, again):
        again[suffix](block)
    if accel is not None and joints.knots[0]:
        # The accelerometers stand on the shaft angle (joint_states) alone, DTE or not.
        out['accelerometers'] = accel.result(joints, None if varies else f_mesh,
                                             first_ns or joints.knots[0][0])
    if windows.total:
        f, amp = spec.result() if spec is not None and not varies else (np.empty(0),
                                                                          np.empty(0))
        # At a changing speed a time spectrum smears the orders: see the order cuts instead.
        out['spectrum'] = ({'mesh_hz': None, 'orders': [], 'note': 'speed varies: see orders'}
                           if varies else {'mesh_hz': f_mesh,
                                           'orders': _mesh_orders(f, amp, f_mesh)})
        out['orders'] = tracking.result(joints, first_ns or 0)
        steadiness.mark_steady(window_list, breaks, first_ns or 0, speed_t, speed, threshold,
                               torque_t, torque)
        for t_s, window_s, steady in deciding.decide(windows, joints, first_ns or 0,
                                                     final=True):
            if stream is not None:
                stream.window(t_s, window_s, steady)
        if (stream is not None and stream.valid and joints.ordered
                and deciding.flags == [w['steady'] for w in window_list]):
            section = stream.finish(joints.knots)
        else:
            section = condition(rec, window_list, first_ns or 0, joints.knots,
                                _blocks(rec, kept, ('dte_samples', 'accel_samples')))
        out['condition'] = section if tsa else without_tsa(section)
    elif 'accelerometers' in out and len(joints.knots[0]) > 1:
        # No DTE: the accelerometers' condition on windows of the joint states alone.
        kt = joints.knots[0]
        step = int(window_s * 1e9)
        origin = kt[0]
        spans = [{'t_s': (a - origin) * 1e-9, 'window_s': window_s}
                 for a in range(origin, kt[-1] - step + 1, step)]
        steadiness.mark_steady(spans, breaks, origin, speed_t, speed, threshold, torque_t,
                               torque)
        section = condition(rec, spans, origin, joints.knots,
                            _blocks(rec, kept, ('dte_samples', 'accel_samples')))
        out['condition'] = section if tsa else without_tsa(section)
    if rec.topic_of('tachometer') is not None:
        out['tachometer'] = tachometer_summary(rec, pulses)
    out['windows'] = window_list
    steady = [w for w in window_list if w['steady']]
    out['regime_fractions_steady'] = {
        r: sum(w['regime'] == r for w in steady) / len(steady) for r in
        ('none', 'single', 'double')} if steady else {}
    out['not_analysed'] = not_analysed(rec)
    out['damage'] = rec.damage            # streaming the samples may have found more
    return out


class _KeptBlocks:
    """Blocks of full-rate samples as read, ``(suffix, block)`` in file order, up to a budget.

    ``blocks`` is None once they would pass ``budget`` bytes (then they are let go).
    """

    def __init__(self, budget: int) -> None:
        self.budget, self.held = budget, 0
        self.blocks: list[tuple[str, dict[str, np.ndarray]]] | None = []

    def add(self, suffix: str, block: dict[str, np.ndarray]) -> None:
        if self.blocks is None:
            return
        self.held += sum(v.nbytes for v in block.values())
        if self.held > self.budget:
            self.blocks = None
        else:
            self.blocks.append((suffix, block))


def _blocks(rec: Recording, kept: _KeptBlocks,
            suffixes: Iterable[str]) -> Iterator[tuple[str, dict[str, np.ndarray]]]:
    """``(suffix, block)`` of these batch topics again: the kept blocks, or read once more."""
    wanted = set(suffixes)
    if kept.blocks is not None:
        return ((s, b) for s, b in kept.blocks if s in wanted)
    return ((s, b) for s, _, b in rec.stream_blocks(dict.fromkeys(wanted, BLOCK),
                                                    layouts=SAMPLE_LAYOUT))


def _mesh_orders(f: np.ndarray, amp: np.ndarray, f_mesh: float | None,
                 key: str = 'amplitude_m') -> list[dict[str, Any]]:
    """The spectrum's peak within 3 % of each mesh order 1-5: order, Hz and amplitude."""
    orders = []
    if f.size and f_mesh:
        for k in range(1, 6):
            band = (f > k * f_mesh * 0.97) & (f < k * f_mesh * 1.03)
            if band.any():
                i = np.flatnonzero(band)[np.argmax(amp[band])]
                orders.append({'order': k, 'hz': float(f[i]), key: float(amp[i])})
    return orders


class _Accelerometers:
    """Per accelerometer channel: its unit, RMS, spectrum orders and order cuts, block by block.

    As for the DTE, in the channel's unit (m/s^2 or V): the spectrum's mesh orders at a steady
    speed, the order cuts against speed from the same mesh phase. The rate the resampling
    needs comes from central differences of the samples (:class:`CentralRates`). Fed the
    blocks of ``accel_samples`` in :func:`analyze`'s pass; the spectra are dropped once the
    speed varies (a second reading if it settles back).
    """

    def __init__(self, rec: Recording, z1: int) -> None:
        try:
            self.units = {c.name: c.unit for c in accelerometers_from_metadata(rec.metadata)[0]}
        except ValueError:
            self.units = {}
        self.z1 = z1
        self.names: list[str] = []
        self.tracks: _OrderTracking | None = None
        self.spectra: dict[str, StreamingSpectrum] | None = {}
        self.squares: dict[str, float] = {}
        self.count = 0
        self._rates = CentralRates()

    def feed(self, block: dict[str, np.ndarray], joints: _JointColumns) -> None:
        """The next block of ``accel_samples`` (``t_ns`` and a channel each)."""
        for rated in self._rates.feed(block):
            self._take(rated, joints)

    def _take(self, block: dict[str, np.ndarray], joints: _JointColumns) -> None:
        if not self.names:
            self.names = [k for k in block if k != 't_ns' and not k.endswith('_rate')]
            self.tracks = _OrderTracking(self.z1, signals=tuple(self.names), unit_suffix='')
            self.squares = dict.fromkeys(self.names, 0.0)
        if self.spectra is not None and joints.speed_varies():
            self.spectra = None         # a changing speed: no time spectrum (see result)
        self.count += block['t_ns'].size
        self.tracks.feed(block, joints)
        for n in self.names:
            x = block[n]
            self.squares[n] += float(np.sum(x * x))
            if self.spectra is not None:
                self.spectra.setdefault(n, StreamingSpectrum()).feed(block['t_ns'], x)

    def dropped(self, joints: _JointColumns) -> bool:
        """Whether the spectra were dropped, once every block was fed (the last one taken)."""
        for rated in self._rates.flush():
            self._take(rated, joints)
        return self.spectra is None

    def respectrum(self) -> Callable[[dict[str, np.ndarray]], None]:
        """Fresh spectra, and what feeds them a block of ``accel_samples`` (a second reading)."""
        spectra = self.spectra = {n: StreamingSpectrum() for n in self.names}

        def feed(block: dict[str, np.ndarray]) -> None:
            for n, spectrum in spectra.items():
                spectrum.feed(block['t_ns'], block[n])
        return feed

    def result(self, joints: _JointColumns, f_mesh: float | None,
               first_ns: int) -> dict[str, Any]:
        """Per channel, once every block was fed: ``f_mesh`` (Hz) None where the speed varies.

        ``first_ns``: the recording's first sample (the order cuts' time origin), ns.
        """
        self.dropped(joints)
        out = {}
        for n in self.names:
            f, amp = (self.spectra[n].result() if f_mesh and n in self.spectra
                      else (np.empty(0), np.empty(0)))
            out[n] = {'unit': self.units.get(n, 'm/s^2'),
                      'rms': math.sqrt(self.squares[n] / max(self.count, 1)),
                      'spectrum': {'mesh_hz': f_mesh,
                                   'orders': _mesh_orders(f, amp, f_mesh, 'amplitude')}
                      if f_mesh else {'mesh_hz': None, 'orders': [],
                                      'note': 'speed varies: see orders'},
                      'orders': self.tracks.result(joints, first_ns, n)}
        return out


def tachometer_summary(rec: Recording,
                       blocks: list[dict[str, np.ndarray]] | None = None) -> dict[str, Any]:
    """The recorded tachometer: its shaft, pulses, missing pulses and the speed they give.

    The speed between consecutive pulses k and k + 1 is 2 pi / (N dt) (rad/s, N pulses per
    revolution, from the metadata's ``tachometer``; 10 if it is not there): its mean, least
    and largest, and the pulse numbers that are missing (a gap in k).
    """
    spec = rec.metadata.get('tachometer') if isinstance(rec.metadata.get('tachometer'),
                                                         dict) else {}
    n = int(spec.get('pulses_per_rev', 10))
    if blocks is None:                  # else: read in the caller's pass
        blocks = list(rec.point_samples('tachometer'))
    t_ns = np.concatenate([b['t_ns'] for b in blocks]) if blocks else np.empty(0, np.int64)
    k = np.concatenate([b['pulse'] for b in blocks]) if blocks else np.empty(0)
    out: dict[str, Any] = {'shaft': spec.get('shaft'), 'pulses_per_rev': n,
                           'pulses': int(t_ns.size), 'missing': 0, 'speed_rad_s': None}
    if t_ns.size > 1:
        dk, dt = np.diff(k), np.diff(t_ns) * 1e-9
        out['missing'] = int(np.sum(np.abs(dk[np.abs(dk) > 1]) - 1))
        speed = 2.0 * np.pi * np.abs(dk) / (n * dt)
        out['speed_rad_s'] = {'mean': float(speed.mean()), 'min': float(speed.min()),
                              'max': float(speed.max())}
    return out


class _Windows:
    """A and the DTE's extremes per window of whole samples, fed block by block."""

    def __init__(self, window_s: float) -> None:
        self.window_s = window_s
        self.total = 0
        self.per = 0
        self.step_ns = 0.0
        self._held_t, self._held_x = np.empty(0, np.int64), np.empty(0)
        self._rows: list[tuple[int, int, int, float, float]] = []   # i0, a, c, lo, hi

    def feed(self, block: dict[str, np.ndarray]) -> None:
        t, lam = block['t_ns'], block['dte']
        if self.total == 0:
            # Windows of whole samples in recorded order (a clock that jumped back cannot fold
            # them); the sample step from the first block.
            self.step_ns = float(np.median(np.diff(t))) if t.size > 1 else 0.0
            self.per = (int(round(self.window_s * 1e9 / self.step_ns)) if self.step_ns > 0
                        else 0)
        per = self.per
        if per >= 4:
            held_t = np.concatenate([self._held_t, t])
            held_x = np.concatenate([self._held_x, lam])
            whole = held_x.size // per * per
            if whole:
                start = self.total + t.size - held_x.size     # index of held_x[0]
                lw = held_x[:whole].reshape(-1, per)
                ends = held_t[:whole].reshape(-1, per)
                self._rows += zip(range(start, start + whole, per), ends[:, 0].tolist(),
                                  ends[:, -1].tolist(), lw.min(axis=1).tolist(),
                                  lw.max(axis=1).tolist())
            self._held_t, self._held_x = held_t[whole:], held_x[whole:]
        self.total += t.size

    def __len__(self) -> int:
        return len(self._rows)

    def span(self, i: int) -> tuple[float, float]:
        """Window ``i``'s start (s from the first sample) and length (s)."""
        return self._rows[i][0] * self.step_ns * 1e-9, self.per * self.step_ns * 1e-9

    def result(self, b: float, speed_t: np.ndarray, speed: np.ndarray, torque_t: np.ndarray,
               torque: np.ndarray) -> list[dict[str, Any]]:
        """The windows with their regime, speed and torque (at their middle), JSON-ready."""
        out = []
        for i, (_, a, c, lo, hi) in enumerate(self._rows):
            tq = value_at(torque_t, torque, (a + c) // 2, default=1.0)
            t_s, window_s = self.span(i)
            out.append({'t_s': t_s, 'window_s': window_s, 'A_m': hi - lo,
                        'regime': classify_regime(lo, hi, b, tq).label,
                        'speed_rad_s': value_at(speed_t, speed, (a + c) // 2),
                        'torque_nm': tq})
        return out


class _JointColumns:
    """The pinion's entries of ``joint_states`` gathered message by message.

    Also the knots of the mesh phase (finite angle and speed, log times strictly increasing)
    and a running check of whether the speed varies.
    """

    def __init__(self) -> None:
        self.t: list[int] = []
        self.cols: dict[str, list[float]] = {'position': [], 'velocity': [], 'effort': []}
        self.knots: tuple[list[int], list[float], list[float]] = ([], [], [])
        self.ordered = True             # log times never decrease
        self._lo, self._hi, self._sum, self._n = np.inf, -np.inf, 0.0, 0

    def add(self, log_ns: int, msg: Any) -> None:
        nan = float('nan')
        if self.t and log_ns < self.t[-1]:
            self.ordered = False
        self.t.append(log_ns)
        for name, values in self.cols.items():
            v = getattr(msg, name)
            values.append(float(v[0]) if len(v) else nan)
        theta, omega = self.cols['position'][-1], self.cols['velocity'][-1]
        kt, kth, kom = self.knots
        if math.isfinite(theta) and math.isfinite(omega) and (not kt or log_ns > kt[-1]):
            kt.append(log_ns)
            kth.append(theta)
            kom.append(omega)
        if omega == omega:
            self._lo, self._hi = min(self._lo, omega), max(self._hi, omega)
            self._sum += abs(omega)
            self._n += 1

    def speed_varies(self) -> bool:
        """Whether the speed seen so far changes by more than 1 % of its mean."""
        return self._n > 1 and speed_varies(self._lo, self._hi, self._sum / self._n)

    def arrays(self) -> dict[str, np.ndarray]:
        return {'t_ns': np.array(self.t, dtype=np.int64),
                **{name: np.array(v, dtype=float) for name, v in self.cols.items()}}

    def present(self, name: str, i: int = 0,
                j: int | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(t_ns, values) of the messages ``i:j`` that hold a ``name`` entry, in time order."""
        return _present({'t_ns': np.array(self.t[i:j], dtype=np.int64),
                         name: np.array(self.cols[name][i:j], dtype=float)}, name)


def joint_columns(rec: Recording) -> dict[str, np.ndarray]:
    """The pinion's entries of ``joint_states`` as columns, in recorded order.

    ``t_ns`` (log time), ``position`` (rad), ``velocity`` (rad/s) and ``effort`` (N*m): each
    message's first entry, NaN where a message has none. Streamed (one message in memory).
    """
    joints = _JointColumns()
    for log, _, m in rec.stream('joint_states'):
        joints.add(log, m)
    return joints.arrays()


def _present(joints: dict[str, np.ndarray], name: str) -> tuple[np.ndarray, np.ndarray]:
    """(t_ns, values) of the messages that hold a ``name`` entry, in time order."""
    keep = ~np.isnan(joints[name])
    t, v = joints['t_ns'][keep], joints[name][keep]
    order = np.argsort(t, kind='stable')
    return t[order], v[order]


class _OrderTracking:
    """:func:`order_tracking` of the DTE (or of ``signals`` sampled together), block by block.

    A sample is tracked once a mesh-phase knot (``joint_states``) at or after it has been read;
    until then it waits (in a recording both arrive together, tick by tick). Signals of one
    topic (an accelerometer's channels) share the mesh phase of their samples, computed once.
    """

    def __init__(self, z1: int, window_periods: int = 16, signals: tuple[str, ...] = ('dte',),
                 unit_suffix: str = '_m') -> None:
        self.z1, self.window_periods = z1, window_periods
        self.signals, self.unit_suffix = signals, unit_suffix
        self.trackers = {s: OrderTracker(z1, window_periods=window_periods) for s in signals}
        self.inside = 0
        self._waiting: list[dict[str, np.ndarray]] = []

    def feed(self, block: dict[str, np.ndarray] | None, joints: _JointColumns) -> None:
        """The next block of samples (None: the end; nothing waits any longer).

        ``block`` holds ``t_ns``, and each signal and its ``<signal>_rate``.
        """
        if block is not None:
            self._waiting.append({'t_ns': block['t_ns'],
                                  **{f'{k}{r}': block[f'{k}{r}'] for k in self.signals
                                     for r in ('', '_rate')}})
        kt, kth, kom = joints.knots
        if len(kt) < 2 or not self._waiting:
            return
        t0, last = kt[0], kt[-1]
        waiting = ({k: np.concatenate([w[k] for w in self._waiting]) for k in self._waiting[0]}
                   if len(self._waiting) > 1 else self._waiting[0])
        ts = waiting['t_ns']
        # Before the last knot read (a later one may still come for a sample at it).
        ready = int(np.searchsorted(ts, last, 'left')) if block is not None else ts.size
        if ts.size > 1 and np.any(np.diff(ts) < 0):
            ready = ts.size                          # stamps out of order: no waiting on them
        now = {k: v[:ready] for k, v in waiting.items()}
        rest = {k: v[ready:] for k, v in waiting.items()}
        self._waiting = [rest] if rest['t_ns'].size else []
        inside = (now['t_ns'] >= t0) & (now['t_ns'] <= last)
        if not inside.any():
            return
        self.inside += int(inside.sum())
        t_ns = now['t_ns'][inside]
        # The knots around these samples (the same interval as among all of them).
        k0 = max(0, bisect.bisect_right(kt, int(t_ns.min())) - 1)
        k1 = min(len(kt), bisect.bisect_left(kt, int(t_ns.max())) + 1)
        knots = (np.array(kt[k0:k1], dtype=np.int64) - t0) * 1e-9
        t = (t_ns - t0) * 1e-9
        with np.errstate(all='ignore'):         # damaged stamps give non-finite phases: cut out
            phi = self.z1 * hermite_at(t, knots, np.array(kth[k0:k1]), np.array(kom[k0:k1]))
        for k, tracker in self.trackers.items():
            tracker.feed(t, now[k][inside], now[f'{k}_rate'][inside], phi)

    def result(self, joints: _JointColumns, first_ns: int,
               signal: str | None = None) -> dict[str, Any]:
        """A signal's order cuts (the first's by default), once every block was fed.

        Their times from ``first_ns`` (ns).
        """
        self.feed(None, joints)                        # what waited for a later knot
        u = self.unit_suffix
        if self.inside < 8:
            return {'window_periods': self.window_periods, 'speed_rad_s': [], 'mesh_hz': [],
                    't_s': [], f'A{u}': [], f'orders{u}': {}}
        t_first = (joints.knots[0][0] - first_ns) * 1e-9    # the tracker's times: from the knots
        cuts = self.trackers[signal or self.signals[0]].result
        return _tracked_result(cuts, self.window_periods, t_first, u)


def order_tracking(rec: Recording, z1: int, window_periods: int = 16) -> dict[str, Any]:
    """Order cuts of the DTE: mesh orders 1-5 against speed (m), from the mesh phase.

    The mesh phase at every sample comes from the recorded pinion angle and speed
    (``joint_states``, cubic Hermite between their stamps) times Z1. Read in one pass.
    """
    joints = _JointColumns()
    tracking = _OrderTracking(z1, window_periods)
    first_ns = None
    for block in _joints_and_samples(rec, joints):
        first_ns = int(block['t_ns'][0]) if first_ns is None else first_ns
        tracking.feed(block, joints)
    return tracking.result(joints, first_ns or 0)


def _joints_and_samples(rec: Recording,
                        joints: _JointColumns) -> Iterator[dict[str, np.ndarray]]:
    """Blocks of ``dte_samples``, read in one pass with ``joint_states`` (added to ``joints``)."""
    for suffix, log, item in rec.stream_blocks({'dte_samples': BLOCK}, ['joint_states'],
                                               layouts=SAMPLE_LAYOUT):
        if suffix == 'dte_samples':
            yield item
        else:
            joints.add(log, item)


def tracked(t: np.ndarray, x: np.ndarray, x_rate: np.ndarray | None, phi: np.ndarray,
            z1: int, t_first: float = 0.0, window_periods: int = 16) -> dict[str, Any]:
    """Order cuts of a signal x (m) at uniform times t (s) with its mesh phase phi (rad).

    In :func:`order_tracking`'s form (JSON-ready, what :func:`compare_orders` takes), the
    window times shifted by ``t_first`` (s). ``x_rate`` (m/s): central differences if None.
    """
    if x_rate is None:
        x_rate = np.gradient(x, t) if t.size > 1 else np.zeros_like(x)
    return _tracked_result(order_cuts(t, x, x_rate, phi, z1, window_periods=window_periods),
                           window_periods, t_first)


def _tracked_result(cuts: dict[str, Any], window_periods: int, t_first: float,
                    unit_suffix: str = '_m') -> dict[str, Any]:
    u = unit_suffix
    return {'window_periods': window_periods, 'speed_rad_s': cuts['speed_rad_s'],
            'mesh_hz': cuts['mesh_hz'], 't_s': [v + t_first for v in cuts['t_s']],
            f'A{u}': cuts['A'],
            f'orders{u}': {str(k): [None if v != v else v for v in vals]
                           for k, vals in cuts['orders'].items()}}


def compare_orders(a: dict[str, Any], b: dict[str, Any], bins: int = 40) -> dict[str, Any]:
    """Order cuts of two recordings side by side, on the speeds both cover.

    Parameters
    ----------
    a, b : dict
        :func:`order_tracking` results (``analyze(...)['orders']``): the reference (e.g. the
        rig run, or the twin beside it) and the one compared with it (e.g. an offline run-up).
    bins : int
        Speed bins over the common range; each order's amplitude is the median of its windows
        in a bin.

    Returns
    -------
    dict
        ``overlap_rad_s`` ([lo, hi] or None), ``speed_rad_s`` (bin centres) and per order
        (``'1'`` .. ``'5'`` and ``'A'``): ``a_m`` and ``b_m`` per bin (m, None where empty),
        ``bins`` compared, ``rms_db`` and ``max_abs_db`` of 20 log10(b / a), and the speed of
        each one's peak (``peak_a_rad_s``, ``peak_b_rad_s``) with its amplitude, m.
    """
    sa, sb = np.array(a.get('speed_rad_s', []), float), np.array(b.get('speed_rad_s', []), float)
    out: dict[str, Any] = {'overlap_rad_s': None, 'speed_rad_s': [], 'orders': {}}
    if sa.size == 0 or sb.size == 0:
        return out
    lo, hi = max(sa.min(), sb.min()), min(sa.max(), sb.max())
    if not lo < hi:
        return out
    edges = np.linspace(lo, hi, bins + 1)
    centres = 0.5 * (edges[1:] + edges[:-1])
    out['overlap_rad_s'] = [float(lo), float(hi)]
    out['speed_rad_s'] = centres.tolist()

    def binned(speed: np.ndarray, values: list) -> np.ndarray:
        v = np.array([np.nan if x is None else x for x in values], float)
        idx = np.digitize(speed, edges) - 1
        med = np.full(bins, np.nan)
        for j in range(bins):
            sel = v[(idx == j) & np.isfinite(v)]
            if sel.size:
                med[j] = np.median(sel)
        return med

    series = {k: (a['orders_m'].get(k, []), b['orders_m'].get(k, []))
              for k in a.get('orders_m', {})}
    series['A'] = (a.get('A_m', []), b.get('A_m', []))
    for k, (va, vb) in series.items():
        ma, mb = binned(sa, va), binned(sb, vb)
        both = np.isfinite(ma) & np.isfinite(mb) & (ma > 0) & (mb > 0)
        db = 20.0 * np.log10(mb[both] / ma[both])
        entry: dict[str, Any] = {
            'a_m': [None if x != x else float(x) for x in ma],
            'b_m': [None if x != x else float(x) for x in mb],
            'bins': int(both.sum()),
            'rms_db': float(np.sqrt(np.mean(db ** 2))) if db.size else None,
            'max_abs_db': float(np.abs(db).max()) if db.size else None}
        for name, m in (('a', ma), ('b', mb)):
            ok = np.isfinite(m)
            j = int(np.nanargmax(np.where(ok, m, -np.inf))) if ok.any() else -1
            entry[f'peak_{name}_rad_s'] = float(centres[j]) if j >= 0 else None
            entry[f'peak_{name}_m'] = float(m[j]) if j >= 0 else None
        out['orders'][k] = entry
    return out


def joint_speed(rec: Recording) -> tuple[np.ndarray, np.ndarray]:
    """The pinion speed of ``joint_states``: (log time ns, rad/s)."""
    return _present(joint_columns(rec), 'velocity')


def joint_effort(rec: Recording) -> tuple[np.ndarray, np.ndarray]:
    """The pinion torque of ``joint_states``: (log time ns, N*m)."""
    return _present(joint_columns(rec), 'effort')


def value_at(t: np.ndarray, v: np.ndarray, when: int,
             default: float | None = None) -> float | None:
    """The value of series (t ns, v) at the first stamp at or after ``when`` (ns), or the last."""
    if t.size == 0:
        return default
    i = int(np.clip(np.searchsorted(t, when), 0, t.size - 1))
    return float(v[i])
