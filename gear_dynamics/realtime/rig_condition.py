"""The condition indicators of a rig's own signal, live, on the rig's own shaft angle.

What sim_node computes from a rig's accelerometer and tachometer (or encoder) while it runs,
and what ``condition --record-s`` computes from their bag: the same code, fed the same
samples, gives the same records. Records are aligned on the rig's clock (record k holds the
samples stamped in [k R, (k + 1) R), R = ``record_s``), so a live node and a bag reader cut
them alike whatever order the messages arrived in.

The angle (:mod:`gear_dynamics.dsp.angle`): a tachometer's pulses cleaned as a stream
(:class:`~gear_dynamics.dsp.angle.PulseCleaner`) and fitted over ``fit`` pulses; a sample is
taken once the pulses around it are final and its fit complete (``fit // 2`` pulses beyond it:
a latency of two revolutions by default), so every angle is the fit's interior value. An
encoder's angle is taken between its knots. Each sample's mesh phase feeds each shaft's
synchronous average (:class:`~gear_dynamics.dsp.condition.ShaftAverages`) and the response
period; a record completes when a sample of the next one is taken. A record is steady if the
measured shaft's speed stays within ``speed_band`` of its median, and needs
``MIN_REVOLUTIONS`` of both shafts; ``na4`` takes the mean residual variance of the records so
far (:func:`~gear_dynamics.realtime.condition.with_na4_trend`). Memory: the pulses of a record
and two revolutions, the samples not yet taken (at most ``held_s`` of them: a tachometer that
stops does not let them pile up; those dropped are counted).
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field
import math
from typing import Any

import numpy as np

from gear_dynamics.dsp.angle import default_fit, PulseCleaner, ShaftAngle
from gear_dynamics.dsp.condition import (
    ConditionIndicators,
    MIN_REVOLUTIONS,
    ResponsePeriod,
    ShaftAverages,
)
from gear_dynamics.dsp.sampling import SamplingCheck
from gear_dynamics.model.params import PhysicalParams
from gear_dynamics.realtime.condition import indicator_values, with_na4_trend
from gear_dynamics.sensors.encoders import SHAFTS

#: The ``--angle`` / ``condition.rig.angle`` forms.
ANGLE_USAGE = 'tach:TOPIC:N[:SHAFT] or encoder:TOPIC[:JOINT[:SHAFT]]'
#: The ``--signal`` / ``condition.rig.signal`` forms.
SIGNAL_USAGE = 'accel:TOPIC[.FIELD] or accel:NAME:TOPIC[.FIELD]'


@dataclass(frozen=True)
class AngleSpec:
    """A rig's shaft-angle reference as named on a command line or a parameter.

    ``tach:TOPIC:N[:SHAFT]`` (N pulses a revolution of SHAFT, default ``pinion``; N may be
    left out where a recording says it) or ``encoder:TOPIC[:JOINT[:SHAFT]]`` (JOINT default
    ``pinion``; SHAFT defaults to the joint's name if it is a shaft's). ROS topic names hold
    no ``:``, so the parts are unambiguous.
    """

    kind: str
    topic: str
    per_rev: int | None = None
    shaft: str | None = None
    joint: str = 'pinion'

    @classmethod
    def parse(cls, spec: str) -> AngleSpec:
        """The spec's parts; ValueError (one line naming the forms) for a malformed one."""
        kind, _, rest = spec.partition(':')
        parts = rest.split(':') if rest else []
        if kind not in ('tach', 'encoder') or not parts or not parts[0] or len(parts) > 3:
            raise ValueError(f'{spec}: {ANGLE_USAGE}')
        shaft = parts[2] if len(parts) > 2 else None
        if shaft is not None and shaft not in SHAFTS:
            raise ValueError(f'{spec}: shaft {shaft!r}: pinion or gear')
        if kind == 'encoder':
            joint = parts[1] if len(parts) > 1 and parts[1] else 'pinion'
            return cls(kind, parts[0], None, shaft or (joint if joint in SHAFTS else 'pinion'),
                       joint)
        per_rev = None
        if len(parts) > 1 and parts[1]:
            try:
                per_rev = int(parts[1])
            except ValueError:
                per_rev = 0
            if per_rev < 1:
                raise ValueError(f'{spec}: {parts[1]!r} pulses per revolution: a whole number '
                                 '>= 1')
        return cls(kind, parts[0], per_rev, shaft)


@dataclass(frozen=True)
class SignalSpec:
    """A rig's accelerometer as named: ``accel:TOPIC[.FIELD]`` or ``accel:NAME:TOPIC[.FIELD]``.

    ``where`` is the topic and its field as written (``/rig/imu.linear_acceleration.z``); a
    ROS topic name holds no ``.``, so :attr:`topic` and :attr:`field` split at the first.
    """

    name: str
    where: str

    @classmethod
    def parse(cls, spec: str) -> SignalSpec:
        """The spec's parts; ValueError (one line naming the forms) for a malformed one."""
        kind, _, rest = spec.partition(':')
        if kind != 'accel' or not rest:
            raise ValueError(f'{spec}: {SIGNAL_USAGE}')
        name, _, where = rest.partition(':')
        if not where:
            name, where = '', rest
        if not where.split('.', 1)[0]:
            raise ValueError(f'{spec}: {SIGNAL_USAGE}')
        return cls(name, where)

    @property
    def topic(self) -> str:
        """The topic (up to the first ``.``)."""
        return self.where.split('.', 1)[0]

    @property
    def field(self) -> str:
        """The field path or a batch's channel ('' if none is named)."""
        return self.where.partition('.')[2]


#: Half-width of the speed band of a record (and of what ``condition --angle`` averages),
#: relative to the median speed: a rig's drift of a few percent is averaged, as order
#: tracking allows; a run-up is not (the dynamics, not the resampling, change with speed).
SPEED_BAND = 0.05
#: Most samples taken in one :meth:`RigConditionMonitor.step` (a tick's share of work).
STEP_SAMPLES = 1 << 14


@dataclass(frozen=True)
class RigRecord:
    """The indicators of one record of a rig's signal.

    Attributes
    ----------
    start_ns, end_ns : int
        The record's span on the rig's clock, ns ([start, end)).
    response_period : int
        The response's period in mesh periods (0: none found).
    speed : float
        The measured shaft's median speed in the record, rad/s.
    shafts : dict
        ``pinion`` and ``gear`` -> ConditionIndicators (in the signal's unit).
    """

    start_ns: int
    end_ns: int
    response_period: int
    speed: float
    shafts: dict[str, ConditionIndicators]

    def key_values(self, prefix: str = '') -> dict[str, Any]:
        """Flat ``<prefix><shaft>.<indicator>`` values (what ``/diagnostics`` carries)."""
        return {f'{prefix}record_start_ns': self.start_ns,
                f'{prefix}response_period': self.response_period,
                f'{prefix}speed_rad_s': self.speed, **indicator_values(self.shafts, prefix)}


@dataclass
class RigCounts:
    """What the monitor took and left, for ``/diagnostics`` and the recording."""

    samples: int = 0                 # samples received
    taken: int = 0                   # samples averaged
    without_angle: int = 0           # samples no angle covered (before it, or it stopped)
    records: int = 0                 # records completed with indicators
    unsteady: int = 0                # records left out: the speed left the band
    short: int = 0                   # records left out: fewer than MIN_REVOLUTIONS
    reasons: deque = field(default_factory=lambda: deque(maxlen=8))   # the last few, why


class RigConditionMonitor:
    """The live condition of a rig's signal (see the module docstring).

    Parameters
    ----------
    phys : PhysicalParams
        The gear set (tooth numbers, contact ratio).
    shaft : str
        The shaft the angle is measured on: ``pinion`` or ``gear``.
    per_rev : int, optional
        Pulses per revolution of a tachometer; None: the angle comes from an encoder
        (:meth:`add_angles`).
    record_s : float
        Seconds of a record, s.
    speed_band : float
        See :data:`SPEED_BAND`.
    fit : int, optional
        Pulses of the tachometer's local fit (default
        :func:`gear_dynamics.dsp.angle.default_fit`).
    held_s : float
        Most seconds of samples held waiting for the angle, s.
    """

    def __init__(self, phys: PhysicalParams, shaft: str = 'pinion', per_rev: int | None = 10,
                 *, record_s: float = 1.0, speed_band: float = SPEED_BAND,
                 fit: int | None = None, held_s: float = 4.0) -> None:
        self.teeth = phys.geometry.teeth
        self.contact_ratio = phys.faults.contact_ratio
        self.shaft = shaft
        self.per_rev = per_rev
        self.record_ns = int(round(record_s * 1e9))
        self.speed_band = speed_band
        self.fit = default_fit(per_rev) if per_rev and fit is None else (fit or 3)
        self.held_ns = int(held_s * 1e9) if math.isfinite(held_s) else 1 << 62
        self.counts = RigCounts()
        self.latest: RigRecord | None = None
        #: The pair's period (mesh periods) where the signal's own detection finds none: the
        #: twin's, which a live node sets from its own DTE (0: none).
        self.period_hint = 0
        self.cleaner = PulseCleaner(per_rev) if per_rev else None
        self._knots_t = np.empty(0, np.int64)       # fitted pulse times / encoder stamps, ns
        self._knots_k = np.empty(0, np.int64)       # pulse numbers
        self._knots_rate = np.empty(0)              # the fit's speed at each pulse, rad/s
        self._raw = np.empty(0)                     # final pulses not yet fitted (and the
        self._raw_k = np.empty(0, np.int64)         # fit's half before them), s, numbers
        if per_rev:
            from scipy.signal import savgol_coeffs
            # The fit's interior: savgol_filter's own coefficients, as a dot product.
            self._coef = (savgol_coeffs(self.fit, 3, use='dot'),
                          savgol_coeffs(self.fit, 3, deriv=1, use='dot'))
        self._enc = (np.empty(0), np.empty(0))      # encoder angles, speeds
        self._last_position: float | None = None
        self._pending: deque[tuple[np.ndarray, np.ndarray]] = deque()
        self._pending_n = 0
        self._sampling = SamplingCheck()
        self._variances: dict[str, list] = {}
        self._open_record()
        self._record = -1

    # ------------------------------------------------------------------------------ input

    def add_pulses(self, t_ns: np.ndarray) -> None:
        """Tachometer pulse times, int ns (a message's, or a batch's)."""
        if self.cleaner is None:
            return
        self._fit_new(*self.cleaner.feed(t_ns))

    def _fit_new(self, t_ns: np.ndarray, k: np.ndarray) -> None:
        """Final pulses: fit each one whose window of ``fit`` pulses is complete.

        The local cubic of :meth:`gear_dynamics.dsp.angle.ShaftAngle.from_pulses` at its
        interior pulses: the same time and speed there as the fit of the whole train.
        """
        if t_ns.size == 0:
            return
        self._raw = np.concatenate([self._raw, (t_ns - self.cleaner.origin_ns) * 1e-9])
        self._raw_k = np.concatenate([self._raw_k, k])
        if self._raw.size < self.fit:
            return
        windows = np.lib.stride_tricks.sliding_window_view(self._raw, self.fit)
        smooth, dt_dk = windows @ self._coef[0], windows @ self._coef[1]
        half = self.fit // 2
        self._knots_t = np.concatenate([self._knots_t, self.cleaner.origin_ns + np.round(
            smooth * 1e9).astype(np.int64)])
        self._knots_k = np.concatenate([self._knots_k, self._raw_k[half:half + smooth.size]])
        self._knots_rate = np.concatenate([self._knots_rate,
                                           (2 * np.pi / self.per_rev) / dt_dk])
        self._raw = self._raw[-(self.fit - 1):]
        self._raw_k = self._raw_k[-(self.fit - 1):]

    def add_angles(self, t_ns: np.ndarray, position: np.ndarray,
                   velocity: np.ndarray | None = None) -> None:
        """Encoder angles (rad, wrapped or not) and speeds (rad/s, or None) at ``t_ns``."""
        t = np.asarray(t_ns, np.int64)
        p = np.asarray(position, float)
        if self._knots_t.size:
            keep = t > self._knots_t[-1]
            t, p = t[keep], p[keep]
            velocity = None if velocity is None else np.asarray(velocity, float)[keep]
        if t.size == 0:
            return
        theta = (np.unwrap(p) if self._last_position is None
                 else np.unwrap(np.concatenate([[self._last_position], p]))[1:])
        self._last_position = float(theta[-1])
        v = (np.full(t.size, np.nan) if velocity is None
             else np.asarray(velocity, float))
        self._knots_t = np.concatenate([self._knots_t, t])
        self._enc = (np.concatenate([self._enc[0], theta]), np.concatenate([self._enc[1], v]))

    def add_samples(self, t_ns: np.ndarray, x: np.ndarray) -> None:
        """Samples of the signal at ``t_ns`` (int ns), in its unit."""
        t = np.asarray(t_ns, np.int64)
        if t.size == 0:
            return
        self.counts.samples += t.size
        self._pending.append((t, np.asarray(x, float)))
        self._pending_n += t.size
        # A tachometer that stopped: the oldest samples cannot wait for ever.
        while self._pending and int(self._pending[-1][0][-1]) - int(
                self._pending[0][0][0]) > self.held_ns:
            old, _ = self._pending.popleft()
            self._pending_n -= old.size
            self.counts.without_angle += old.size

    # ------------------------------------------------------------------------------ work

    def _covered(self) -> tuple[int, int] | None:
        """The span (ns) inside which a sample's angle is final."""
        if self._knots_t.size < 3:
            return None
        # Fitted pulses are final; an encoder's last knot waits for the next (its slope).
        return int(self._knots_t[0]), int(self._knots_t[-1 if self.cleaner else -2])

    def _angle(self, lo_ns: int, hi_ns: int) -> ShaftAngle:
        """The measured shaft's angle over [lo, hi] from the knots around it."""
        i0 = max(0, int(np.searchsorted(self._knots_t, lo_ns, 'right')) - 3)
        i1 = min(self._knots_t.size, int(np.searchsorted(self._knots_t, hi_ns, 'left')) + 3)
        t = self._knots_t[i0:i1]
        if self.cleaner is not None:
            return ShaftAngle(t, 2 * np.pi * self._knots_k[i0:i1] / self.per_rev,
                              self._knots_rate[i0:i1])
        theta, v = self._enc[0][i0:i1], self._enc[1][i0:i1]
        return ShaftAngle.from_encoder(t, theta, None if np.isnan(v).any() else v)

    def step(self, most: int = STEP_SAMPLES) -> list[RigRecord]:
        """Take up to ``most`` samples whose angle is final; the records that completed."""
        covered = self._covered()
        if covered is None or not self._pending:
            self._trim()
            return []
        lo, hi = covered
        done: list[RigRecord] = []
        budget = most
        while self._pending and budget > 0:
            t, x = self._pending[0]
            if int(t[0]) > hi:
                break
            n = min(int(np.searchsorted(t, hi, 'right')), budget)
            if n < t.size:
                self._pending[0] = (t[n:], x[n:])
                t, x = t[:n], x[:n]
            else:
                self._pending.popleft()
            self._pending_n -= t.size
            budget -= t.size
            early = t < lo
            if early.any():
                self.counts.without_angle += int(early.sum())
                t, x = t[~early], x[~early]
            done += self._take(t, x)
        self._trim()
        return done

    def _take(self, t: np.ndarray, x: np.ndarray) -> list[RigRecord]:
        """Feed taken samples, record by record; the records completed."""
        if t.size == 0:
            return []
        breaks = self._sampling.feed(t)
        ids = t // self.record_ns
        done = []
        cuts = np.union1d(np.flatnonzero(np.diff(ids)) + 1, breaks)
        bounds = np.concatenate([[0], cuts[(cuts > 0) & (cuts < t.size)], [t.size]])
        for a, b in zip(bounds[:-1], bounds[1:]):
            rid = int(ids[a])
            if rid != self._record:
                if self._record >= 0 and (record := self._close()) is not None:
                    done.append(record)
                self._record = rid
                self._open_record()
            elif a in breaks:
                self._shafts.interrupt()
            self._feed(t[a:b], x[a:b])
        return done

    def _open_record(self) -> None:
        self._shafts = ShaftAverages(self.teeth)
        self._response = ResponsePeriod()
        self._span: list[int] = []                     # first and last sample taken, ns

    def _feed(self, t: np.ndarray, x: np.ndarray) -> None:
        angle = self._angle(int(t[0]), int(t[-1]))
        z = self.teeth[self.shaft]
        phi = z * angle.at(t)
        self._shafts.feed(phi, x)
        if t.size > 2:
            sec = (t - t[0]) * 1e-9
            self._response.feed(sec, phi, x, np.gradient(x, sec))
        self._span = [self._span[0] if self._span else int(t[0]), int(t[-1])]
        self.counts.taken += t.size

    def _close(self) -> RigRecord | None:
        """The open record's indicators (None: too short or not steady; counted)."""
        start = self._record * self.record_ns
        speeds = np.empty(0)
        if self._span:
            # The measured shaft's speed at the knots among the samples taken.
            angle = self._angle(*self._span)
            speeds = angle.rate[(angle.t_ns >= self._span[0]) & (angle.t_ns <= self._span[1])]
        if self._shafts.revolutions < MIN_REVOLUTIONS or speeds.size == 0:
            self.counts.short += 1
            self.counts.reasons.append(f'record at {start} ns: '
                                       f'{self._shafts.revolutions} revolutions')
            return None
        median = float(np.median(speeds))
        if np.max(np.abs(speeds - median)) > self.speed_band * abs(median):
            self.counts.unsteady += 1
            self.counts.reasons.append(f'record at {start} ns: the speed left the '
                                       f'{self.speed_band:.0%} band')
            return None
        # The rig's own period, or where its noise hides a subharmonic, the twin's (a period
        # of 1 changes nothing: no order is left out).
        period = self._response.period or (self.period_hint if self.period_hint > 1 else 0)
        shafts = with_na4_trend(self._shafts.indicators(self.contact_ratio, period),
                                self._variances)
        self.counts.records += 1
        # The speed of the measured shaft as the angle gives it (rad/s).
        self.latest = RigRecord(start, start + self.record_ns, period, median, shafts)
        return self.latest

    def finish(self) -> list[RigRecord]:
        """The end of the input: the pulses held, every sample they cover; the records."""
        if self.cleaner is not None:
            self._fit_new(*self.cleaner.flush())
        done: list[RigRecord] = []
        while self._steppable():
            done += self.step()
        if self._record >= 0:
            if (record := self._close()) is not None:
                done.append(record)
            self._record = -1
        self.counts.without_angle += self._pending_n
        self._pending.clear()
        self._pending_n = 0
        return done

    def _steppable(self) -> bool:
        covered = self._covered()
        return covered is not None and bool(self._pending) and int(
            self._pending[0][0][0]) <= covered[1]

    def _trim(self) -> None:
        """Forget the knots no record needs (bounded memory, samples or none)."""
        if self._knots_t.size < 4 * self.fit:
            return
        if self._record >= 0:
            keep_from = self._record * self.record_ns
        elif self._pending:
            keep_from = int(self._pending[0][0][0])
        else:
            keep_from = int(self._knots_t[-1])       # no sample yet: only the fit's tail
        i = max(0, int(np.searchsorted(self._knots_t, keep_from, 'left')) - self.fit - 2)
        if i > 0:
            self._knots_t = self._knots_t[i:]
            if self.cleaner is not None:
                self._knots_k = self._knots_k[i:]
                self._knots_rate = self._knots_rate[i:]
            else:
                self._enc = (self._enc[0][i:], self._enc[1][i:])

    @property
    def pending_s(self) -> float:
        """Seconds of samples waiting to be taken (their stamps' span), s."""
        if not self._pending:
            return 0.0
        return (int(self._pending[-1][0][-1]) - int(self._pending[0][0][0])) * 1e-9

    def status(self) -> dict[str, Any]:
        """JSON-ready counts: samples received, taken, without angle, records, left out."""
        c = self.counts
        out: dict[str, Any] = {'samples': c.samples, 'taken': c.taken,
                               'without_angle': c.without_angle, 'records': c.records,
                               'unsteady': c.unsteady, 'short': c.short}
        if self.cleaner is not None:
            out.update(bridged=self.cleaner.bridged, dropped=self.cleaner.dropped)
        s = self._sampling.summary()
        out.update(rate_hz=s['rate_hz'], jitter=s['jitter'], gaps=s['gaps'],
                   last_left_out=c.reasons[-1] if c.reasons else 'none')
        return out



#: The alarm levels of an indicator: (WARN, ERROR), each 0 for none.
#: FM4 and NA4 are 3 for a healthy gear (a Gaussian difference or residual signal: Stewart
#: 1977, Zakrajsek et al. 1993; Lebold et al. 2000 review both) and grow with a localised
#: fault; the literature gives no universal alarm level. The FM4 levels sit above the spread
#: of an as-manufactured healthy pair seen by a housing accelerometer (1 um pitch errors:
#: 3.2-4.8 at 350 rad/s drifting +-3 %, 4.8-5.1 through the period-6 stretch at 3000 rpm,
#: ``test/test_rig_condition.py``) and below a 15 % crack at 350 rad/s (7.2-8.1): WARN 5.5,
#: ERROR 7. NA4 is off by default: its trend form (over the run's mean residual variance)
#: assumes a steady operating point, and a healthy pair drifting into and out of its period-6
#: stretch read 22. SER depends on the path and the pair: set it from the rig's baseline.
DEFAULT_ALARMS: dict[str, tuple[float, float]] = {'fm4': (5.5, 7.0), 'na4': (0.0, 0.0),
                                                  'ser': (0.0, 0.0)}
#: An alarm clears below this fraction under its level (no chatter at the level).
DEFAULT_HYSTERESIS = 0.1
#: The alarm levels' names, as diagnostic_msgs/DiagnosticStatus names them.
ALARM_LEVELS = ('OK', 'WARN', 'ERROR')


class ConditionAlarm:
    """WARN and ERROR of a record's indicators, with hysteresis, per shaft and indicator.

    Parameters
    ----------
    levels : mapping
        indicator -> (warn, error); a level of 0 is none.
    hysteresis : float
        An alarm at level L clears when the value falls below L (1 - hysteresis).
    """

    def __init__(self, levels: dict[str, tuple[float, float]] | None = None,
                 hysteresis: float = DEFAULT_HYSTERESIS) -> None:
        self.levels = dict(DEFAULT_ALARMS if levels is None else levels)
        self.hysteresis = hysteresis
        self.state: dict[tuple[str, str], int] = {}

    def update(self, record: RigRecord) -> list[tuple[int, str, str, float]]:
        """The record's alarms: (level 0-2, shaft, indicator, value) of each set level."""
        out = []
        for shaft, ind in record.shafts.items():
            for key, (warn, error) in self.levels.items():
                value = float(getattr(ind, key))
                now = self.state.get((shaft, key), 0)
                level = now
                for i, bound in ((2, error), (1, warn)):
                    if bound > 0 and value >= bound:
                        level = max(level, i) if now >= i else i
                        break
                # Down only below the level's bound less the hysteresis.
                while level > 0:
                    bound = error if level == 2 else warn
                    if bound <= 0 or value < bound * (1 - self.hysteresis):
                        level -= 1
                    else:
                        break
                self.state[(shaft, key)] = level
                if level:
                    out.append((level, shaft, key, value))
        return out

    @property
    def level(self) -> int:
        """The highest level set now (0: OK)."""
        return max(self.state.values(), default=0)
