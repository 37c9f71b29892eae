"""The tracker: the twin fitted to the rig's encoders window after window, while it runs.

Fed what the twin takes (its run's events: the measured speed and torque as they act, resets,
changes of the settings; the sample up to which they are known) and what the rig's encoders
measure (their transmission error, :class:`EncoderTE`), it estimates the tracked gear
parameters every ``every`` seconds from the last ``window`` seconds:

1. a follower (the twin's gear set, the same events) carries the commands to the start of the
   window's run, ``skip`` before the window; it costs a plain run;
2. the current estimate's run from the follower's state there, with the exact forward
   sensitivities of its rotation TE (:meth:`VirtualGearPair.replay_sensitivity`) from the
   static equilibrium's, against the measured TE at its stamps (the encoders' zero removed
   over the window). Where the last window's run passed this window's start on the same gear
   set (windows that touch, no change found), this run goes on from there instead, state and
   sensitivities: no ``skip`` to simulate again, and no start transient in the sensitivities;
3. the window's Gauss-Newton step and the tracked estimate's update
   (:mod:`gear_dynamics.tracking.estimator`), the change detector
   (:mod:`gear_dynamics.tracking.detector`), one :class:`TrackRecord`.

A window is the same computation whoever feeds it and in what pieces (the node live, ``track``
on a finished bag): it is computed once everything it needs has come (the events up to its end,
the signal past it), from those alone. Memory is bounded: events and samples older than the
next window's run are let go.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
import math

import numpy as np

from gear_dynamics.model.params import PhysicalParams
from gear_dynamics.model.sensitivity import parameter_direction
from gear_dynamics.model.validation import ParameterError
from gear_dynamics.realtime import RealtimeConfig, RunEvent, VirtualGearPair
from gear_dynamics.realtime.events import EventLog, ReplayScript
from gear_dynamics.realtime.replay import SensitivityError
from gear_dynamics.realtime.rig_condition import ALARM_LEVELS
from gear_dynamics.settings.fit_keys import value_of, with_values
from gear_dynamics.tracking.ahead import window_run, WindowRun, WindowsAhead
from gear_dynamics.tracking.detector import ChangeDetector, ParameterAlarm
from gear_dynamics.tracking.estimator import track_update, window_fit, WindowFit
from gear_dynamics.tracking.settings import TrackSettings

#: The tracked estimate's prior at the start, relative standard error: the parameter file is a
#: start (a calibrated set is within a few per cent), not a certainty.
PRIOR_REL_SE = 0.3
#: Windows one call computes at most; a caller that falls further behind skips to the newest.
MAX_BACKLOG = 64
#: Gauss-Newton iterations of a window at most: one where the estimate is near (a drift, the
#: steady state), more after a step, until what is left is the sensors' noise.
MAX_ITERATIONS = 4
#: The largest step a window's iteration takes a parameter, in log-parameters (35 %).
MAX_STEP = 0.3


@dataclass
class TrackRecord:
    """One window's estimates (SI), their uncertainty, the detector's state and the alarms.

    Attributes
    ----------
    start_ns, end_ns : int
        The compared span of the window, ns (the twin's clock).
    names : tuple of str
        The tracked parameters (``gear.khm1``).
    value, se : numpy.ndarray
        The tracked estimates and their standard errors, SI.
    change, change_se : numpy.ndarray
        Their relative change from the reference (the parameter file's values) and its
        standard error.
    determined : numpy.ndarray of bool
        Which the window determined (the others held).
    window_value, window_se : numpy.ndarray
        The window's own estimates and standard errors, SI (NaN / inf where not determined).
    z : numpy.ndarray
        The window's estimates against the reference, in their standard errors (NaN where
        not determined).
    found : numpy.ndarray of bool
        Where the detector holds a change.
    residual : float
        The window's residual rms after its step, relative to the signal's rms.
    signal_rms : float
        The measured TE's rms over the window (its mean removed), m.
    points : int
        Samples compared.
    correlation : float
        The lag-1 autocorrelation of the window's residual (near 0: white, the model follows).
    note : str
        Why the window gave no estimate, or what it held ('' when all was determined).
    alarms : list of ParameterAlarm
        The alarms after this window.
    """

    start_ns: int
    end_ns: int
    names: tuple[str, ...]
    value: np.ndarray
    se: np.ndarray
    change: np.ndarray
    change_se: np.ndarray
    determined: np.ndarray
    window_value: np.ndarray
    window_se: np.ndarray
    z: np.ndarray
    found: np.ndarray
    residual: float
    signal_rms: float
    points: int
    correlation: float = float('nan')
    note: str = ''
    alarms: list[ParameterAlarm] = field(default_factory=list)

    @property
    def level(self) -> int:
        """0 OK, 1 WARN, 2 ERROR: the highest alarm."""
        return max((a.level for a in self.alarms), default=0)

    @property
    def accepted(self) -> bool:
        """Whether the window gave an estimate of any parameter."""
        return bool(self.determined.any())

    def key_values(self, prefix: str = 'track.') -> dict[str, float | str]:
        """Flat key values for ``/diagnostics``: each parameter's estimate and change (SI)."""
        out: dict[str, float | str] = {}
        for j, name in enumerate(self.names):
            out[f'{prefix}{name}'] = float(self.value[j])
            out[f'{prefix}{name}.se'] = float(self.se[j])
            out[f'{prefix}{name}.change'] = float(self.change[j])
            out[f'{prefix}{name}.determined'] = bool(self.determined[j])
        out[f'{prefix}residual'] = self.residual
        out[f'{prefix}window_end_ns'] = self.end_ns
        if self.note:
            out[f'{prefix}note'] = self.note
        return out


class EncoderTE:
    """The transmission error of two shaft encoders, sample by sample, as they come.

    ``TE = rm1 (theta_1 - theta_2 Z2 / Z1)`` (m, at the pinion's mean radius, positive when the
    pinion leads) of the angles unwrapped in whole turns: each angle is its raw value plus an
    integer number of turns, so the result does not depend on how the samples are cut into
    messages (a node's callbacks, a bag's reading). The encoders' zero stays in: the tracker
    compares with the mean removed.

    Parameters
    ----------
    phys : PhysicalParams
        The gear set (radius, tooth numbers).
    """

    def __init__(self, phys: PhysicalParams) -> None:
        self.rm1 = phys.rm1
        self.ratio = phys.geometry.z2 / phys.geometry.z1
        self._last = None
        self._turns = np.zeros(2)

    def convert(self, angles: np.ndarray) -> np.ndarray:
        """TE (m) of (n, 2) angles (rad: pinion, gear; each increasing forward)."""
        a = np.asarray(angles, dtype=float).reshape(-1, 2)
        if a.shape[0] == 0:
            return np.zeros(0)
        prev = a[:1] if self._last is None else self._last[None, :]
        d = np.diff(np.concatenate([prev, a]), axis=0)
        turns = self._turns + np.cumsum(-np.round(d / (2 * math.pi)), axis=0)
        self._last, self._turns = a[-1].copy(), turns[-1].copy()
        theta = a + 2 * math.pi * turns
        return self.rm1 * (theta[:, 0] - theta[:, 1] * self.ratio)


class Tracker:
    """The tracked parameters of a running twin, from the rig's measured TE.

    Parameters
    ----------
    settings : TrackSettings
        What is tracked and how.
    phys : PhysicalParams
        The twin's gear set (SI): the start of the estimates and their reference.
    config : RealtimeConfig
        The twin's real-time settings.
    snapshot : dict
        The twin's run at its start (:meth:`VirtualGearPair.snapshot`): its time grid and
        commands; the events fed go on from there.

    Raises ParameterError (one line, naming ``track.*``) for a parameter without a sensitivity
    direction or a window shorter than one mesh period at the operating speed.
    """

    #: Whether a window's first run goes on from the last one's where it can (state and
    #: sensitivities) rather than from the follower's state ``skip`` before the window with
    #: the equilibrium's sensitivities: the same run, cheaper by the skip, its sensitivities
    #: without the start's transient (the estimates agree to 1e-11 standard errors).
    carry = True

    def __init__(self, settings: TrackSettings, phys: PhysicalParams, config: RealtimeConfig,
                 snapshot: dict) -> None:
        self.settings = settings
        self._follower = VirtualGearPair.from_snapshot(phys, snapshot, config)
        fs = config.sample_rate
        self._every = max(1, int(round(settings.every * fs)))
        self._window = max(2, int(round(settings.window * fs)))
        self._skip = int(round(settings.skip * fs))
        self._timeout = int(round(settings.signal_timeout * fs))
        speed = abs(float(snapshot['speed_target']))
        if speed > 0:
            mesh_period = 2 * math.pi / (phys.geometry.z1 * speed)
            if settings.window < mesh_period:
                raise ParameterError('track.window', settings.window,
                                     f'at least one mesh period ({mesh_period:.3g} s at '
                                     f'{speed:g} rad/s)')
        self._base(phys)
        start = self._follower.sample_index
        steps = math.ceil((self._window + self._skip) / self._every)
        self._next_end = start + steps * self._every
        self.known = start
        self._complete = start
        #: The follower's run is the reference set's model run from the start while it has
        #: not left that set (a change found, a ``gear`` event): its last sample and state so
        #: (what a check of the events' model run goes on from, :func:`track_bag`), and
        #: whether that run faulted.
        self.reference_run: tuple[int, dict] = (start, snapshot)
        self.reference_left = False
        self.reference_faulted = False
        #: Called with :attr:`reference_run` when the follower leaves that run.
        self.on_leave: Callable[[int, dict], None] | None = None
        #: The windows' first runs ahead in a thread of their own (a finished bag: all its
        #: inputs there before the window is fitted); None: each window runs its own.
        self.ahead: WindowsAhead | None = None
        self._events = EventLog()
        self._t: list[np.ndarray] = []
        self._v: list[np.ndarray] = []
        self._signal_end = -1
        #: (sample, snapshot, gear set): the last window's run where the next window's run
        #: starts, which the follower takes instead of running there itself.
        self._kept: tuple[int, dict, PhysicalParams] | None = None
        #: (sample, snapshot, sensitivities, gear set): the last window's run where the next
        #: window begins, which that window's first run goes on from (:attr:`carry`).
        self._carried: tuple[int, dict, np.ndarray, PhysicalParams] | None = None
        #: The twin the windows' runs are made on (kept while their gear set is the same).
        self._runner: VirtualGearPair | None = None
        self.windows = 0
        self.skipped = 0
        #: Windows :meth:`step` computes at most before it skips to the newest (live); None:
        #: every window (a finished bag).
        self.max_backlog: int | None = MAX_BACKLOG

    def _base(self, phys: PhysicalParams) -> None:
        s = self.settings
        self.phys = phys
        values = [value_of(phys, k) for k in s.keys]
        for key, name, v in zip(s.keys, s.names, values):
            if not v > 0:
                raise ParameterError('track.parameters', name, f'a parameter with a positive '
                                     f'value (it is {v:g} in the gear set)')
            if parameter_direction(phys, lambda f, k=key, v=v: with_values(
                    phys, [k], [v * f])) is None:
                raise ParameterError('track.parameters', name, 'a stiffness, a damping, the '
                                     'backlash or a harmonic (a mass, an inertia or a radius '
                                     'moves the time scale: not tracked)')
        self.reference = np.log(np.array(values))
        self._last_set: tuple[bytes, PhysicalParams, np.ndarray] | None = None
        self.x = self.reference.copy()
        self.cov = np.eye(len(values)) * PRIOR_REL_SE ** 2
        self.detector = ChangeDetector(s.names, s.cusum_k, s.threshold, s.warn, s.error,
                                       s.hysteresis)
        #: Found changes whose estimate starts again at the first window after the change.
        self._restart = np.zeros(len(values), bool)
        #: Where the follower runs and a window's iteration starts (log-parameters): the
        #: tracked estimate, or while converging on a change the last window's own.
        self._run_x = self.x.copy()
        self.latest: TrackRecord | None = None

    # ------------------------------------------------------------------ feeding

    def add_events(self, events: Iterable[RunEvent], known: int,
                   complete: int | None = None) -> None:
        """The twin's new events, and the sample up to which it has run (all events known).

        ``complete``: over a finished bag, the sample up to which the events given are all
        there, past ``known`` (the windows' signal's): what :attr:`ahead` runs ahead to. A
        window waits for ``known``, as live.
        """
        self._events.extend([e for e in events if e.kind != 'fault'])
        self.known = max(self.known, int(known))
        self._complete = max(self._complete, self.known,
                             int(complete) if complete is not None else -1)

    def add_signal(self, t_ns: np.ndarray, te: np.ndarray) -> None:
        """Measured TE (m) at its stamps (ns, on the twin's clock, increasing)."""
        t_ns = np.asarray(t_ns, dtype=np.int64)
        if t_ns.size:
            self._t.append(t_ns)
            self._v.append(np.asarray(te, dtype=float))
            self._signal_end = max(self._signal_end, int(t_ns[-1]))

    @property
    def grid(self):  # noqa: ANN201 - a TimeGrid
        """The twin's time grid where the tracker's follower is (sample stamps, ns)."""
        return self._follower.grid

    @property
    def pending_s(self) -> float:
        """Seconds of the twin's run not yet estimated from (how far behind the tracker is)."""
        behind = max(0, self.known - self._next_end + self._every)
        return behind / self._follower.config.sample_rate

    # ------------------------------------------------------------------ estimating

    def ready(self) -> bool:
        """Whether the next window has all it needs (or has waited past the signal's timeout)."""
        end = self._next_end
        if self.known < end:
            return False
        return self._signal_end >= self._follower.sample_ns(end) or \
            self.known >= end + self._timeout

    def step(self) -> list[TrackRecord]:
        """Every window that is ready, in order; their records."""
        out = []
        behind = (self.known - self._next_end) // self._every
        limit = self.max_backlog
        if limit is not None and behind > limit:    # fallen behind: on to the newest windows
            self.skipped += int(behind - limit)
            self._next_end += int(behind - limit) * self._every
        while self.ready():
            out.append(self._window_record(self._next_end))
            self._next_end += self._every
            self.windows += 1
        return out

    def _leave_reference(self) -> None:
        """The follower leaves the reference set's model run: :attr:`on_leave` told where."""
        if not self.reference_left:
            self.reference_left = True
            if self.on_leave is not None:
                self.on_leave(*self.reference_run)

    def _follow_to(self, index: int) -> bool:
        """The follower to sample ``index`` through the events up to it; those let go.

        Returns whether the twin's gear set changed on the way (a ``gear`` event: the
        reference is the new set from then on).
        """
        f, log = self._follower, self._events
        n = log.count_upto(index)
        script = log.script(0, n)
        log.take(n)
        gear = any(e.kind == 'gear' for e in script.items if isinstance(e, RunEvent))
        kept, self._kept = self._kept, None
        if kept is not None and kept[0] == index and not gear and f.phys == kept[2]:
            # The last window's run passed here with the follower's gear set, from its state,
            # through the same events: its state here is the follower's own, bit for bit.
            f.restore(kept[1])
        elif index > f.sample_index:
            f.replay_to(script, index)
        return gear

    def _signal_in(self, lo_ns: int, hi_ns: int) -> tuple[np.ndarray, np.ndarray]:
        """The measured samples in [lo_ns, hi_ns]; those before lo_ns let go (views, no copy)."""
        if not self._t:
            return np.zeros(0, np.int64), np.zeros(0)
        if len(self._t) > 1:
            self._t, self._v = [np.concatenate(self._t)], [np.concatenate(self._v)]
        t, v = self._t[0], self._v[0]
        lo, hi = np.searchsorted(t, lo_ns), np.searchsorted(t, hi_ns, side='right')
        self._t, self._v = [t[lo:]], [v[lo:]]        # older than the window: not needed again
        return t[lo:hi], v[lo:hi]

    def _window_record(self, end: int) -> TrackRecord:
        s = self.settings
        run_start = end - self._window - self._skip
        if self._follow_to(run_start):              # the twin's gear set changed: start over
            self._leave_reference()
            self._base(self._follower.phys)
        snap = self._follower.snapshot()
        if not self.reference_left:
            if self._follower.health.resets:
                self.reference_faulted = self.reference_left = True
            else:
                self.reference_run = (run_start, snap)
        # Up to the window's end, the events at it too: they act after its last sample, and a
        # run that passes them is where the next window can go on from.
        log = self._events
        n_end = log.count_upto(end)
        start_ns = int(self._follower.sample_ns(run_start + self._skip))
        end_ns = int(self._follower.sample_ns(end))
        t_meas, y = self._signal_in(start_ns, end_ns)
        n = len(s.keys)
        if t_meas.size < max(n + 2, 8):
            return self._held(start_ns, end_ns, 'no measured signal over the window: held',
                              t_meas.size)
        y = y - y.mean()
        rms = float(np.sqrt(np.mean(y * y)))
        if not rms > 0:
            return self._held(start_ns, end_ns, 'the measured TE is constant: held',
                              t_meas.size)
        carried, self._carried = self._carried, None
        begin = end - self._window
        if not (self.carry and carried is not None and carried[0] == begin and
                carried[3] == self._follower.phys == self._set_at(self._run_x)[0]):
            carried = None
        # The window's Gauss-Newton iteration from where the follower runs: once, where the
        # estimate is near (the steady state, a drift); again from where a step led while
        # what it leaves is structure (a change): the window is then one of converging.
        x, iterations, script = self._run_x, 0, None
        while True:
            try:
                # The first run is on the follower's set from its state (or from the last
                # window's run at this window's start): where it passes the next window's run
                # start, the follower's own state there (_follow_to), and the next window's
                # start, what that window goes on from.
                if iterations == 0 and carried is not None:
                    fit = self._fit_at(x, carried[1], log.script(log.count_upto(begin), n_end),
                                       end, t_meas, y, rms, True, carried[2],
                                       self._run_ahead(begin, end, carried))
                else:
                    if iterations == 0 and self.ahead is not None:
                        self.ahead.clear()      # a run of its own: the pieces ahead are not
                    script = script or log.script(0, n_end)
                    fit = self._fit_at(x, snap, script, end, t_meas, y, rms, iterations == 0)
            except (SensitivityError, ParameterError, ValueError) as e:
                return self._held(start_ns, end_ns, f'the run could not be followed ({e}): '
                                  'held', t_meas.size)
            iterations += 1
            if fit.chaotic or not fit.determined.any() or self._follows(fit) or \
                    iterations == MAX_ITERATIONS:
                break
            # On from where the step led, by at most MAX_STEP a parameter (a trust region: a
            # first linearisation far from the rig's set can point anywhere, even to a set the
            # core refuses).
            x = x + np.clip(fit.estimate - x, -MAX_STEP, MAX_STEP)
        note = ''
        if fit.chaotic:
            note = 'the response is chaotic here (a rattle, a jump): held'
            # Sensitivities that grew past the limit would grow on in the windows after: they
            # start fresh again, from the follower's state and the equilibrium's.
            self._carried = None
        elif not self._follows(fit):
            note = (f'the model does not follow the rig here (residual {100 * fit.residual:.0f}'
                    f' % of the signal, correlation {fit.correlation:.2f}): held')
        if note:
            fit = WindowFit(np.zeros(n, bool), self.x.copy(), np.zeros((0, 0)),
                            np.full(n, np.inf), fit.residual, fit.residual_before, fit.points,
                            fit.correlation, fit.chaotic)
        elif iterations > 1:
            note = (f'converging on a change ({iterations} iterations; the state the window '
                    'starts from is of the estimate before it): held')
        elif not fit.determined.all():
            note = ('not determined here, held: '
                    + ', '.join(nm for nm, d in zip(s.names, fit.determined) if not d))
        return self._update(start_ns, end_ns, fit, rms, note, iterations == 1)

    def _run_ahead(self, begin: int, end: int, carried: tuple) -> WindowRun | None:
        """The window's first run from :attr:`ahead` (None without it), the next one queued.

        The piece queued for this window where it is of this very run (the same start, end
        and gear set: it went on from the last window's first run, which this one goes on
        from), else this window's own queued now; then the next window's, going on from
        this one's, where all its events are known (the gear set assumed to stay: a window
        that changes it drops it). The worker runs while this window is fitted.
        """
        ahead = self.ahead
        if ahead is None:
            return None
        phys, directions = self._set_at(self._run_x)
        config, log = self._follower.config, self._events
        job = ahead.take((begin, end, phys))
        if job is None:
            job = ahead.submit((begin, end, phys), config, (carried[1], carried[2]),
                               log.script(log.count_upto(begin), log.count_upto(end)),
                               directions, self._keep(end))
        nxt_begin, nxt_end = self._keep(end)[1], end + self._every
        if self._complete >= nxt_end:
            ahead.submit((nxt_begin, nxt_end, phys), config, job,
                         log.script(log.count_upto(nxt_begin), log.count_upto(nxt_end)),
                         directions, self._keep(nxt_end))
        return job.result()

    def _follows(self, fit: WindowFit) -> bool:
        """Whether what the window's fit leaves is the sensors' noise (small and white)."""
        s = self.settings
        return fit.residual <= s.max_residual and fit.correlation <= s.max_correlation

    def _keep(self, end: int) -> tuple[int, int]:
        """Where the run of the window ending at ``end`` keeps its state (two samples).

        The next window's run start (for the follower) and its start (:attr:`_carried`).
        """
        follow_on = end + self._every - self._window
        return follow_on - self._skip, follow_on

    def _fit_at(self, x: np.ndarray, snap: dict, script: ReplayScript, end: int,
                t_meas: np.ndarray, y: np.ndarray, rms: float, first: bool = False,
                tangents: np.ndarray | None = None, run: WindowRun | None = None) -> WindowFit:
        """The window's Gauss-Newton step from log-parameters ``x``: one run with slopes.

        From ``snap`` with the equilibrium's sensitivities, or with ``tangents`` (the last
        window's run's, kept where ``snap`` was); ``run``: that run, made already
        (:class:`WindowsAhead`). ``first``: the window's first run, which keeps its state
        where the next window's run starts (for the follower) and where the next window
        begins (:attr:`_carried`).
        """
        s = self.settings
        phys, directions = self._set_at(x)
        keep, follow_on = self._keep(end)
        if run is None:
            # From the follower's state: on the orbit the rig's history chose, where a run
            # from the equilibrium may settle on another (a jump, a subharmonic's other
            # phase). The last window's twin where the set is the same: its state anew.
            run, self._runner = window_run(self._runner, phys, self._follower.config, snap,
                                           tangents, script, end, directions,
                                           (keep, follow_on) if first else ())
        if first and keep in run.marks:
            self._kept = (keep, run.marks[keep][0], phys)
        if first and follow_on in run.marks:
            self._carried = (follow_on, *run.marks[follow_on], phys)
        t_ns, series, slopes = run.t_ns, run.series, run.slopes
        ref = int(t_ns[0])
        at = (t_meas - ref).astype(float)
        grid = (t_ns - ref).astype(float)
        h = np.interp(at, grid, series)
        sl = np.stack([np.interp(at, grid, row) for row in slopes])
        h = h - h.mean()
        sl = sl - sl.mean(axis=1, keepdims=True)
        return window_fit(x, (y - h) / rms, sl / rms, s.max_se)

    def _set_at(self, x: np.ndarray) -> tuple[PhysicalParams, np.ndarray]:
        """The gear set at log-parameters ``x`` and its sensitivity directions.

        The last one is kept: a window's run is on the same set as the last one's while no
        change is found (the reference), and the directions cost a gear set's scaling each.
        """
        key = x.tobytes()
        if self._last_set is None or self._last_set[0] != key:
            values = np.exp(x)
            phys = with_values(self.phys, self.settings.keys, values)
            directions = np.array([parameter_direction(phys, lambda f, k=k, v=v: with_values(
                phys, [k], [v * f])) for k, v in zip(self.settings.keys, values)])
            self._last_set = (key, phys, directions)
        return self._last_set[1], self._last_set[2]

    def _held(self, start_ns: int, end_ns: int, note: str, points: int) -> TrackRecord:
        n = len(self.settings.keys)
        fit = WindowFit(np.zeros(n, bool), self.x.copy(), np.zeros((0, 0)), np.full(n, np.inf),
                        math.nan, math.nan, points)
        return self._update(start_ns, end_ns, fit, math.nan, note)

    def _update(self, start_ns: int, end_ns: int, fit: WindowFit, rms: float,
                note: str, taken: bool = False) -> TrackRecord:
        """The detector's step, the tracked estimate's update where the window is ``taken``."""
        s = self.settings
        det = fit.determined
        z = np.full(det.size, np.nan)
        z[det] = (fit.estimate[det] - self.reference[det]) / fit.se[det]
        new = self.detector.step(start_ns, np.nan_to_num(z), det)
        if det.any() and not taken:
            # Converging on a change: its estimate is not the tracked one's yet, but the
            # follower goes on with it, so that the next window starts on the changed
            # pair's orbit.
            self.cov = self.cov + s.drift ** 2 * s.every * np.eye(det.size)
            self._run_x = np.where(det, fit.estimate, self._run_x)
        elif new.any():
            # The window a change is found in is the one it falls into: it fits a blend of
            # before and after, and lends the other parameters a share of the change. Its
            # estimates are not taken; each found parameter starts again from the first
            # window after the change's start, free of the old prior that would pull it back
            # for many windows.
            self.cov = self.cov + s.drift ** 2 * s.every * np.eye(det.size)
            self._restart |= new
        else:
            self.x, self.cov = track_update(self.x, self.cov, fit, s.drift ** 2 * s.every)
            for j in np.flatnonzero(self._restart & det):
                if start_ns > self.detector.since_ns[j]:
                    self.x[j] = fit.estimate[j]
                    self.cov[j, :] = self.cov[:, j] = 0.0
                    self.cov[j, j] = fit.se[j] ** 2
                    self._restart[j] = False
        if taken:
            # The follower runs with the reference but where the detector holds a change: a
            # follower on the tracked estimate would start every window from a state of that
            # estimate, and the window would lean to it (ch wandered by 2 to 3 % so, its
            # windows' z's a mean of +-2); on a change, with the estimate, on the changed orbit.
            self._run_x = np.where(self.detector.found, self.x, self.reference)
        self._restart &= self.detector.found
        if det.any():
            # The follower goes on with the estimate: its state stays on the rig's orbit.
            try:
                phys = self._set_at(self._run_x)[0]
                if phys != self._follower.phys:      # the same set: nothing to change
                    if phys != self.phys:
                        self._leave_reference()
                    self._follower.set_physical(phys)
            except ParameterError:
                pass                  # an estimate the core refuses: the follower keeps its own
        ratio = np.exp(self.x - self.reference)
        se_x = np.sqrt(np.diag(self.cov))
        value = np.exp(self.x)
        window_value = np.where(det, np.exp(fit.estimate), np.nan)
        record = TrackRecord(
            start_ns, end_ns, s.names, value, value * se_x, ratio - 1.0, ratio * se_x, det,
            window_value, np.where(det, window_value * fit.se, np.inf), z,
            self.detector.found.copy(), fit.residual, rms, fit.points, fit.correlation, note,
            self.detector.alarms(ratio - 1.0, ratio * se_x))
        self.latest = record
        return record


def alarm_lines(record: TrackRecord, t0_ns: int = 0) -> list[str]:
    """The record's alarms, one line each (``ERROR gear.khm1 -10.4 % +- 1.2 % since 31.2 s``)."""
    return [f'{ALARM_LEVELS[a.level]} {a.text(t0_ns)}' for a in record.alarms]


def run_tracker(tracker: Tracker, events: Sequence[RunEvent], last_index: int,
                t_ns: np.ndarray, te: np.ndarray) -> list[TrackRecord]:
    """A whole finished run through ``tracker`` at once: every window's record."""
    tracker.max_backlog = None
    tracker.add_signal(t_ns, te)
    tracker.add_events(events, last_index)
    return tracker.step()
