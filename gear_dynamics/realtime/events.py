"""What a real-time run produces and records: sample batches, run events, health counters."""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping, Sequence
import copy
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from gear_dynamics.realtime import kernels as RK


@dataclass
class Batch:
    """The full-rate samples of one :meth:`VirtualGearPair.advance_to` call, in SI units.

    Attributes
    ----------
    index : numpy.ndarray
        Sample indices since the start (int64); sample k is at ``t0 + k / sample_rate``.
    t_ns : numpy.ndarray
        Exact sample times, integer ns on the caller's clock (int64); ``t`` gives them in s.
    dte : numpy.ndarray
        Dynamic transmission error lambda_n, m.
    dte_rate : numpy.ndarray
        Its time derivative, m/s.
    mesh_force : numpy.ndarray
        Normal mesh force F_n = k_h f(lambda_n) + c_h d(lambda_n)/dt, N (positive: drive flank).
    mesh_phase : numpy.ndarray
        Mesh phase phi, rad (pinion rotation angle times Z1).
    rotation_te : numpy.ndarray
        The transmission error two encoders measure, rm1 theta_1x - rm2 theta_2y, m: the
        DTE without the bearings' translations and the static TE (vibratory rotations: the
        encoder zero is arbitrary).
    bearing_force : numpy.ndarray
        Shape (n, 6): the force each bearing transmits to the housing, F = K x + C dx/dt, N:
        pinion X, Y, Z, then gear X, Y, Z (:meth:`PhysicalParams.bearing_forces`).
    state : numpy.ndarray
        Shape (n, 14): the dimensionless states at the samples (x1 .. z2, lambda in units of
        the backlash b, then their rates d/dtau), what the sensors are computed from.
    pinion_speed : float
        Pinion speed at the end, rad/s.
    torque : float
        Pinion torque applied at the end, N*m.
    lag : float
        How far the end of the batch is behind the requested time, s.
    steps : int
        Integrator steps taken.
    reset : bool
        The state was non-finite or runaway and was reset to equilibrium.
    """

    index: np.ndarray
    t_ns: np.ndarray
    dte: np.ndarray
    dte_rate: np.ndarray
    mesh_force: np.ndarray
    mesh_phase: np.ndarray
    rotation_te: np.ndarray
    bearing_force: np.ndarray
    state: np.ndarray
    pinion_speed: float
    torque: float
    lag: float
    steps: int
    reset: bool = False

    @property
    def t(self) -> np.ndarray:
        """Sample times, s (float; derived from the exact ``t_ns``)."""
        return self.t_ns * 1e-9

    @classmethod
    def concat(cls, batches: Sequence[Batch]) -> Batch:
        """One batch of several consecutive ones (end values from the last)."""
        if len(batches) == 1:
            return batches[0]
        arrays = {f: np.concatenate([getattr(b, f) for b in batches]) for f in _BATCH_ARRAYS}
        last = batches[-1]
        return cls(**arrays, pinion_speed=last.pinion_speed, torque=last.torque, lag=last.lag,
                   steps=sum(b.steps for b in batches), reset=any(b.reset for b in batches))


_BATCH_ARRAYS = ('index', 't_ns', 'dte', 'dte_rate', 'mesh_force', 'mesh_phase',
                 'rotation_te', 'bearing_force', 'state')


@dataclass(frozen=True)
class TickOutputs:
    """What one tick publishes besides its full-rate samples (the node and ``runup`` alike).

    Attributes
    ----------
    t_ns : int
        Stamp: the tick's last sample, ns.
    dte, dte_peak_to_peak : float
        The tick's DTE (mean, or last sample, as ``publish.reduction`` says) and its
        peak-to-peak, m.
    mesh_force : float
        The tick's normal mesh force, same reduction, N.
    force_xyz : tuple of float
        Its components on the pinion in the paper's frame, N.
    moment_x : float
        Its moment about the pinion axis, N*m.
    regime : int
        The impact regime over the impact window (:class:`Regime`).
    joints : tuple
        ((pinion, gear) angle rad, speed rad/s, torque N*m): rigid kinematics.
    bearings : tuple
        (pinion, gear) bearing forces on the housing (X, Y, Z) N, same reduction.
    """

    t_ns: int
    dte: float
    dte_peak_to_peak: float
    mesh_force: float
    force_xyz: tuple[float, float, float]
    moment_x: float
    regime: int
    joints: tuple[tuple[float, float], ...]
    bearings: tuple[tuple[float, float, float], tuple[float, float, float]]


@dataclass(frozen=True)
class RunEvent:
    """Something a run received or did between two samples: what :meth:`replay` needs.

    Attributes
    ----------
    sample_index : int
        The sample after which it took effect (for a skip: the last sample before the gap).
    kind : {'torque', 'speed', 'speed_ramp', 'reset', 'skip', 'origin', 'fault', 'gear', \
'config'}
        ``torque`` / ``speed``: an accepted command or a measured torque (``value`` in N*m or
        rad/s); ``speed_ramp``: a measured speed, reached by a linear ramp of ``samples``
        samples (``value`` in rad/s); ``reset``: back
        to equilibrium on request; ``skip``: the grid jumped ``samples`` ahead without
        integrating (the caller lagged); ``origin``: the clock jumped, the grid was re-anchored;
        ``fault``: back to equilibrium after a non-finite or runaway state (``reason``);
        ``gear`` / ``config``: the gear set or the real-time settings changed on the fly
        (``settings``: ``PhysicalParams.as_dict()`` or ``RealtimeConfig.to_dict()``, SI).
    t0_ns : int
        The grid origin (time of sample 0, integer ns) from then on.
    value : float
        The command's value (``torque`` and ``speed`` only).
    samples : int
        Samples skipped (``skip``), or the length of a ``speed_ramp``.
    reason : str
        Why (``fault`` only).
    settings : dict
        The new gear set or settings (``gear`` and ``config`` only).
    """

    sample_index: int
    kind: str
    t0_ns: int
    value: float = 0.0
    samples: int = 0
    reason: str = ''
    settings: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict:
        """A JSON-friendly dict (the ``events`` channel of a recording).

        What ``dataclasses.asdict`` gives, field for field, without its recursion: a rig's
        measured inputs are two events a millisecond.
        """
        return {'sample_index': self.sample_index, 'kind': self.kind, 't0_ns': self.t0_ns,
                'value': self.value, 'samples': self.samples, 'reason': self.reason,
                'settings': copy.deepcopy(self.settings) if self.settings else {}}

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> RunEvent:
        """Inverse of :meth:`to_dict` (raises KeyError, TypeError or ValueError if it is not)."""
        return cls(int(d['sample_index']), str(d['kind']), int(d['t0_ns']),
                   float(d.get('value', 0.0)), int(d.get('samples', 0)), str(d.get('reason', '')),
                   dict(d.get('settings') or {}))


@dataclass
class Health:
    """Counters of the integrator's health.

    Attributes
    ----------
    resets : int
        Resets after a non-finite or runaway state.
    last_reset_reason : str
        Why the last reset happened ('' if none).
    """

    resets: int = 0
    last_reset_reason: str = ''


#: Event kinds the compiled loop applies itself (``RK.EV_*``; a fault needs nothing): the
#: rest change the time grid, the gear set or the state, each its own step.
FOLLOWED_KINDS = {'torque': RK.EV_TORQUE, 'speed': RK.EV_SPEED, 'speed_ramp': RK.EV_RAMP,
                  'fault': RK.EV_NONE}


@dataclass(frozen=True)
class FollowedEvents:
    """Consecutive events of :data:`FOLLOWED_KINDS`, as the compiled loop takes them.

    Attributes
    ----------
    events : tuple of RunEvent
        The events, sorted by sample.
    kinds, index, values, ends : numpy.ndarray
        Their ``RK.EV_*`` kind, sample, value as recorded (N*m, rad/s; 0 for a fault) and a
        ramp's end sample (0 otherwise).
    """

    events: tuple[RunEvent, ...]
    kinds: np.ndarray
    index: np.ndarray
    values: np.ndarray
    ends: np.ndarray

    @classmethod
    def of(cls, events: Sequence[RunEvent]) -> FollowedEvents:
        """The arrays of ``events`` (all of :data:`FOLLOWED_KINDS`, sorted)."""
        values = np.array([e.value if e.kind != 'fault' else 0.0 for e in events], float)
        ends = np.array([e.sample_index + e.samples if e.kind == 'speed_ramp' else 0
                         for e in events], dtype=np.int64)
        return cls(tuple(events), np.array([FOLLOWED_KINDS[e.kind] for e in events], np.int64),
                   np.array([e.sample_index for e in events], dtype=np.int64), values, ends)

    def split(self, sample: int) -> tuple[FollowedEvents | None, FollowedEvents | None]:
        """(the events before ``sample``, those at or after it); None for an empty side."""
        k = int(np.searchsorted(self.index, sample, side='left'))
        return (FollowedEvents(self.events[:k], self.kinds[:k], self.index[:k],
                               self.values[:k], self.ends[:k]) if k else None,
                FollowedEvents(self.events[k:], self.kinds[k:], self.index[k:],
                               self.values[k:], self.ends[k:]) if k < len(self.events) else None)

    def rest(self) -> FollowedEvents | None:
        """The events after the first (None if it is the only one)."""
        if len(self.events) == 1:
            return None
        return FollowedEvents(self.events[1:], self.kinds[1:], self.index[1:],
                              self.values[1:], self.ends[1:])


@dataclass(frozen=True)
class Mark:
    """A place in a :class:`ReplayScript` where the replay keeps its snapshot (sample index)."""

    index: int


@dataclass(frozen=True)
class ReplayScript:
    """A recorded history, sorted and grouped once for :meth:`VirtualGearPair.replay`.

    ``items``: single events, and runs of consecutive followed ones with their arrays. A fit
    replays the same history for every candidate: a rig's 1 kHz inputs are tens of thousands
    of events, prepared once instead of once per run. A stop (:meth:`cut`) is a sample index:
    the replay advances to it and restarts what it carries beside the state (its
    sensitivities) there.
    """

    items: tuple[RunEvent | FollowedEvents | int | Mark, ...]

    @classmethod
    def of(cls, events: Iterable[RunEvent]) -> ReplayScript:
        """The script of ``events`` (in any order; stable by sample index)."""
        evs = sorted(events, key=lambda e: e.sample_index)     # stable: keeps their order
        items: list[RunEvent | FollowedEvents] = []
        i = 0
        while i < len(evs):
            j = i
            while j < len(evs) and evs[j].kind in FOLLOWED_KINDS:
                j += 1
            if j > i:
                items.append(FollowedEvents.of(evs[i:j]))
                i = j
            else:
                items.append(evs[i])
                i += 1
        return cls(tuple(items))

    def cut(self, samples: Iterable[int]) -> ReplayScript:
        """The script with a stop at each of ``samples`` (before the events at that sample).

        The same run, bit for bit: a stop only ends a compiled stretch there.
        """
        return self._placed(sorted(int(k) for k in samples), lambda k: k)

    def marked(self, sample: int) -> ReplayScript:
        """The script with a :class:`Mark` at ``sample``, after the events at that sample.

        Where the replay passes it, it keeps its run's snapshot there (a tracker's follower
        resumes from it). The same run, bit for bit.
        """
        return self._placed([int(sample) + 1], lambda k: Mark(k - 1))

    def _placed(self, stops: list[int], item_at: Callable[[int], Any]) -> ReplayScript:
        """The script with ``item_at(k)`` before the events at each sample k of ``stops``."""
        items: list[RunEvent | FollowedEvents | int | Mark] = []
        i = 0
        for item in self.items:
            if isinstance(item, Mark):
                at = item.index + 1                      # after the events at its sample
            else:
                at = item if isinstance(item, int) else (
                    int(item.index[0]) if isinstance(item, FollowedEvents)
                    else item.sample_index)
            while i < len(stops) and stops[i] <= at:
                items.append(item_at(stops[i]))
                i += 1
            while isinstance(item, FollowedEvents) and i < len(stops) and \
                    stops[i] <= int(item.index[-1]):
                before, item = item.split(stops[i])
                if before is not None:
                    items.append(before)
                items.append(item_at(stops[i]))
                i += 1
            items.append(item)
        items.extend(item_at(k) for k in stops[i:])
        return ReplayScript(tuple(items))


class EventLog:
    """A run's events as they come (sorted by sample), each turned into its arrays once.

    What a consumer of a long run takes stretch by stretch (a tracker's windows: a rig's 1 kHz
    inputs are two thousand events a second, and each window replays the last second's):
    :meth:`script` of any stretch slices the arrays :class:`FollowedEvents` holds instead of
    building them again; :meth:`take` lets the oldest go (memory stays bounded).
    """

    def __init__(self) -> None:
        self._events: list[RunEvent] = []
        self._new: list[RunEvent] = []       # added, not yet in the arrays
        self._start = 0                      # the events before it are let go
        self._index = np.zeros(0, np.int64)
        self._kinds = np.zeros(0, np.int64)  # RK.EV_* of a followed kind, -1 otherwise
        self._values = np.zeros(0)
        self._ends = np.zeros(0, np.int64)

    def extend(self, events: Sequence[RunEvent]) -> None:
        """Add ``events`` (at or after the last one's sample, in the order they happened).

        Turned into arrays when next asked for (a node adds a tick's few at a time): events
        out of sample order are refused then (ValueError), and not kept.
        """
        self._new += events

    def _settle(self) -> None:
        """The events added since the last call into the arrays (the taken half let go)."""
        events, self._new = self._new, []
        if not events:
            return
        index = np.array([e.sample_index for e in events], dtype=np.int64)
        if (self._index.size and index[0] < self._index[-1]) or \
                np.any(index[1:] < index[:-1]):
            raise ValueError('events out of sample order')
        kinds = np.array([FOLLOWED_KINDS.get(e.kind, -1) for e in events], np.int64)
        values = np.array([e.value if e.kind != 'fault' else 0.0 for e in events], float)
        ends = np.array([e.sample_index + e.samples if e.kind == 'speed_ramp' else 0
                         for e in events], dtype=np.int64)
        s = self._start
        if s > len(self._events) // 2:      # the taken half let go: copies stay short
            del self._events[:s]
            self._index, self._kinds = self._index[s:], self._kinds[s:]
            self._values, self._ends = self._values[s:], self._ends[s:]
            self._start = s = 0
        self._events += events
        self._index = np.concatenate([self._index, index])
        self._kinds = np.concatenate([self._kinds, kinds])
        self._values = np.concatenate([self._values, values])
        self._ends = np.concatenate([self._ends, ends])

    def __len__(self) -> int:
        return len(self._events) + len(self._new) - self._start

    @property
    def last_index(self) -> int | None:
        """The newest event's sample (None when there is none)."""
        self._settle()
        return int(self._index[-1]) if len(self) else None

    def count_upto(self, index: int) -> int:
        """How many of the events held are at samples up to ``index``."""
        self._settle()
        s = self._start
        return int(np.searchsorted(self._index[s:], index, side='right'))

    def events(self, lo: int = 0, hi: int | None = None) -> list[RunEvent]:
        """The events held from position ``lo`` to ``hi`` (oldest first; positions as held)."""
        self._settle()
        s = self._start
        return self._events[s + lo:s + (len(self) if hi is None else hi)]

    def script(self, lo: int, hi: int) -> ReplayScript:
        """The :class:`ReplayScript` of :meth:`events` ``(lo, hi)``: what ReplayScript.of gives."""
        self._settle()
        s = self._start
        a, b = s + lo, s + hi
        kinds = self._kinds[a:b]
        if b > a and kinds.min() >= 0:       # followed kinds only: one compiled stretch
            return ReplayScript((FollowedEvents(tuple(self._events[a:b]), kinds,
                                                self._index[a:b], self._values[a:b],
                                                self._ends[a:b]),))
        return ReplayScript.of(self._events[a:b])

    def take(self, n: int) -> list[RunEvent]:
        """The ``n`` oldest events, let go."""
        out = self.events(0, n)
        self._start += len(out)
        return out
