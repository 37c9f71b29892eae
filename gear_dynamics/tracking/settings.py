"""What the tracker is told: the parameters it follows, its windows, its detector's levels.

One frozen, validated set (:class:`TrackSettings`) for the node's ``track.*`` parameters and
the offline ``track`` command alike; every error names the key, the value and the range.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
import math
from typing import Any

from gear_dynamics.model.validation import check_real, ParameterError
from gear_dynamics.settings.fit_keys import display_key, fit_keys, HOUSING_PREFIX
from gear_dynamics.tracking.estimator import WHITE_CORRELATION

#: Seconds of a day.
DAY_S = 86400.0


@dataclass(frozen=True)
class TrackSettings:
    """The tracker's settings (SI; relative quantities are fractions).

    Attributes
    ----------
    keys : tuple of str
        Core keys of the tracked gear parameters (``khm1``, ``ch``, ``backlash_half``,
        ``e_r[0]``; given as ``gear.khm1``): each must have a sensitivity direction (a
        stiffness, a damping, the backlash, a harmonic; not a mass or a radius).
    window : float
        Seconds of measured signal each estimate is fitted to, s.
    every : float
        Seconds between estimates (the windows' ends are ``every`` apart on the twin's sample
        grid), s.
    skip : float
        Seconds simulated before each window and not compared: the window's run starts at the
        follower's state there, with the sensitivities of the static equilibrium: their
        transient dies out in it, s. The mesh damping's is the slowest: after 0.1 s the
        windows' estimates of ch were still biased by 0.4 % (1.3 standard errors, z's mean
        0.66), after 0.2 s not (-0.05 %, z's mean -0.09, spread 1.05; seed 5 of the bench's
        bags).
    drift : float
        The random walk each parameter is allowed between estimates, relative per sqrt(s):
        the tracked estimate's prior widens by ``drift**2 * every`` a step, which is what lets
        it follow a slow drift (too small: it lags; too large: it is noisier).
    max_se : float
        A parameter whose relative standard error from one window exceeds this is **not
        determined** by the window (no back contact, no excitation): held, flagged.
    max_residual : float
        A window whose residual rms after the fit exceeds this fraction of the signal's rms
        is one the model does not follow (a rattle, a response on another orbit): no estimate
        comes from it, it is flagged.
    max_correlation : float
        A window whose residual's lag-1 autocorrelation exceeds this is one the model does not
        follow either: what is left is structure, not the sensors' noise (and the standard
        errors of a residual that is not white are too small).
    cusum_k : float
        The CUSUM's reference value, in standard errors of a window's estimate (half the
        smallest shift, in those units, it is tuned to find quickest).
    false_alarm_days : float
        Days of healthy running per false detection the CUSUM threshold is set for (all
        tracked parameters, both directions), d.
    warn, error : float
        Relative change from the reference (the parameter file's value) that raises a WARN /
        an ERROR once the detector has found a change.
    hysteresis : float
        An alarm clears once the change falls below its level times ``1 - hysteresis``.
    signal_timeout : float
        Seconds of the twin's run past a window's end without the measured signal covering
        it, after which the window is given up (the signal stopped), s.
    """

    keys: tuple[str, ...] = ('khm1',)
    window: float = 0.5
    every: float = 0.5
    skip: float = 0.2
    drift: float = 0.003
    max_se: float = 0.05
    max_residual: float = 0.3
    max_correlation: float = WHITE_CORRELATION
    cusum_k: float = 0.5
    false_alarm_days: float = 30.0
    warn: float = 0.05
    error: float = 0.10
    hysteresis: float = 0.2
    signal_timeout: float = 2.0
    #: The detector's threshold in standard errors, from ``false_alarm_days`` (derived).
    threshold: float = field(init=False)

    def __post_init__(self) -> None:
        if isinstance(self.keys, str):
            object.__setattr__(self, 'keys', (self.keys,))
        try:
            keys = tuple(fit_keys(list(self.keys)))
        except ParameterError as e:
            raise ParameterError('track.parameters', e.value, e.allowed) from None
        for key in keys:
            if key.startswith(HOUSING_PREFIX):
                raise ParameterError('track.parameters', key, 'gear parameters (gear.khm1, '
                                     'gear.ch, ...): the tracker compares encoders')
        object.__setattr__(self, 'keys', keys)
        check_real('track.window', self.window, lo=1e-4, hi=600.0)
        check_real('track.every', self.every, lo=1e-3, hi=600.0)
        check_real('track.skip', self.skip, lo=0.0, hi=10.0)
        check_real('track.drift', self.drift, lo=0.0, hi=1.0)
        check_real('track.max_se', self.max_se, lo=1e-6, hi=1.0)
        check_real('track.max_residual', self.max_residual, lo=1e-6, hi=10.0)
        check_real('track.max_correlation', self.max_correlation, lo=-1.0, hi=1.0)
        check_real('track.cusum_k', self.cusum_k, lo=0.0, hi=10.0)
        check_real('track.false_alarm_days', self.false_alarm_days, lo=1e-3, hi=1e5)
        check_real('track.alarm.warn', self.warn, lo=1e-4, hi=10.0)
        check_real('track.alarm.error', self.error, lo=1e-4, hi=10.0)
        if self.error < self.warn:
            raise ParameterError('track.alarm.error', self.error,
                                 f'at least track.alarm.warn ({self.warn:g})')
        check_real('track.alarm.hysteresis', self.hysteresis, lo=0.0, hi=0.99)
        check_real('track.signal_timeout', self.signal_timeout, lo=0.0, hi=3600.0)
        object.__setattr__(self, 'threshold', cusum_threshold(
            self.false_alarm_windows * 2 * len(keys), self.cusum_k))

    @classmethod
    def from_values(cls, values: Mapping[str, Any]) -> TrackSettings:
        """The settings of flat ``track.*`` parameter values (a parameter file, the node's).

        A key not given takes its default; ParameterError names the key of a bad value.
        """
        given = {name: values[key] for key, name in VALUE_KEYS.items() if key in values}
        if 'keys' in given:
            raw = given['keys']
            given['keys'] = tuple(raw.split(',') if isinstance(raw, str) else raw)
        return cls(**given)

    @property
    def false_alarm_windows(self) -> float:
        """Estimates per false detection the threshold is set for (all parameters)."""
        return self.false_alarm_days * DAY_S / self.every

    @property
    def names(self) -> tuple[str, ...]:
        """The tracked parameters as the user writes them (``gear.khm1``)."""
        return tuple(display_key(k) for k in self.keys)


#: The node's ``track.*`` parameter of each field (a parameter file's keys too).
VALUE_KEYS = {'track.parameters': 'keys', 'track.window': 'window', 'track.every': 'every',
              'track.skip': 'skip', 'track.drift': 'drift', 'track.max_se': 'max_se',
              'track.max_residual': 'max_residual', 'track.max_correlation': 'max_correlation',
              'track.cusum_k': 'cusum_k',
              'track.false_alarm_days': 'false_alarm_days', 'track.alarm.warn': 'warn',
              'track.alarm.error': 'error', 'track.alarm.hysteresis': 'hysteresis',
              'track.signal_timeout': 'signal_timeout'}


def cusum_arl(h: float, k: float) -> float:
    """Siegmund's average run length of a one-sided CUSUM of N(0, 1) steps, in steps.

    ``S = max(0, S + z - k)`` signalling at ``S >= h``: ``ARL = (exp(2 k b) - 2 k b - 1) /
    (2 k^2)`` with ``b = h + 1.166`` (Siegmund 1985; for k = 0, ``b^2``).
    """
    b = h + 1.166
    if k == 0:
        return b * b
    a = 2.0 * k * b
    return (math.expm1(a) - a) / (2.0 * k * k)


def cusum_threshold(arl: float, k: float) -> float:
    """The threshold h whose one-sided in-control run length (:func:`cusum_arl`) is ``arl``."""
    lo, hi = 0.0, 1.0
    while cusum_arl(hi, k) < arl:
        hi *= 2.0
    for _ in range(80):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if cusum_arl(mid, k) < arl else (lo, mid)
    return hi


#: The encoders' joints when a spec names none (the node's own encoder joints).
DEFAULT_JOINTS = ('pinion', 'gear')


@dataclass(frozen=True)
class EncoderSpec:
    """``encoders:TOPIC[:PINION,GEAR]``: the rig's two shaft encoders the tracker compares.

    The topic carries ``sensor_msgs/JointState`` messages naming both joints (one sample a
    message, at ``header.stamp``) or ``sensor_msgs/PointCloud2`` batches with a float64 field
    per joint (and ``t``); the calibrate command's ``--signal encoders:...``.
    """

    topic: str
    joints: tuple[str, str] = DEFAULT_JOINTS

    @classmethod
    def parse(cls, text: str) -> EncoderSpec:
        """The spec of ``text``; ParameterError (``track.signal``) if it is not one."""
        kind, _, rest = text.strip().partition(':')
        topic, _, joints = rest.partition(':')
        names = tuple(j.strip() for j in joints.split(',')) if joints else DEFAULT_JOINTS
        if kind != 'encoders' or not topic.strip() or len(names) != 2 or not all(names):
            raise ParameterError('track.signal', text, 'encoders:TOPIC[:PINION,GEAR] (two '
                                 "shaft encoders: the rig's transmission error)")
        return cls(topic.strip(), (names[0], names[1]))
