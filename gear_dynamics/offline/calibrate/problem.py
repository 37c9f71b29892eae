"""The fit problem: a run's inputs, the measurement, and the residuals of both stages.

With the compared windows and time points, and a time-compressed proxy for the global stage.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
import dataclasses
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from gear_dynamics.bag.layout import accelerometers_from_metadata
from gear_dynamics.bag.reader import Recording, RecordingError
from gear_dynamics.dsp.orders import order_basis, period_windows, phase_orders
from gear_dynamics.model.params import PhysicalParams
from gear_dynamics.model.sensitivity import parameter_direction
from gear_dynamics.model.steady_state import speed_varies
from gear_dynamics.model.validation import ParameterError
from gear_dynamics.offline.calibrate.tuning import (
    DEFAULT_SKIP,
    NOISE_FLOOR,
    ORDERS,
    PROXY_SECONDS,
    WINDOW_PERIODS,
)
from gear_dynamics.offline.measurement import Measurement
from gear_dynamics.offline.twin import recorded_events, rig_run
from gear_dynamics.realtime import RealtimeConfig, RunEvent, VirtualGearPair
from gear_dynamics.realtime.events import ReplayScript
from gear_dynamics.realtime.replay import SensitivityError
from gear_dynamics.realtime.time_grid import grid_after, TimeGrid
from gear_dynamics.sensors import Accelerometer, AccelerometerBank
from gear_dynamics.settings.fit_keys import HOUSING_PREFIX, sensor_with, value_of, with_values
from gear_dynamics.settings.params_file import accelerometer_channels


@dataclass
class Problem:
    """Everything a candidate's simulation needs: picklable, sent once to every worker.

    Attributes
    ----------
    base : PhysicalParams
        The recorded gear set (what is not fitted).
    config : RealtimeConfig
        The recorded real-time settings.
    snapshot : dict
        The recorded start (time grid, commands); the state starts at the candidate's static
        equilibrium.
    events : list of RunEvent
        The run's inputs, without gear-set changes.
    last_index : int
        The last sample to simulate.
    keys : list of str
        The fitted keys.
    t_ns : numpy.ndarray
        Stamps compared (after the skipped start), ns.
    measured : numpy.ndarray
        The measured signal at them, m.
    windows : numpy.ndarray
        Start index (into ``t_ns``) of every order window, and the end of the last.
    phase : numpy.ndarray
        Mesh phase at ``t_ns``, rad (the same for every candidate).
    time_points : numpy.ndarray
        Indices (into ``t_ns``) the time-domain stage compares; :func:`calibrate` chooses them.
    """

    base: PhysicalParams
    config: RealtimeConfig
    snapshot: dict
    events: list[RunEvent]
    last_index: int
    keys: list[str]
    t_ns: np.ndarray = field(repr=False)
    measured: np.ndarray = field(repr=False)
    windows: np.ndarray = field(repr=False, default_factory=lambda: np.zeros(0, int))
    phase: np.ndarray = field(repr=False, default_factory=lambda: np.zeros(0))
    time_points: np.ndarray = field(repr=False, default_factory=lambda: np.zeros(0, int))
    #: Samples where the sensitivities restart (:meth:`slopes`): the first time point on the
    #: other flank after a change of the loaded flank (a torque reversal's rattle);
    #: :func:`calibrate` chooses them with the points.
    restarts: np.ndarray = field(repr=False, default_factory=lambda: np.zeros(0, np.int64))
    #: The model output compared (:attr:`Measurement.quantity`); ``rotation_te`` has an
    #: arbitrary zero: the time domain compares it with its mean over the time points removed
    #: from both, the features with the median window mean.
    quantity: str = 'dte'
    #: For a proxy (see :func:`proxy_of`): the features it is compared with, per window (rows
    #: of NaN where the measurement has none), and the measured signal's rms, m.
    target_features: np.ndarray | None = field(repr=False, default=None)
    signal_rms: float = 0.0
    #: The accelerometer channel compared (``quantity`` ``accel:NAME``), whose housing modes
    #: may be fitted too. The model runs it without its noise; the fitted channel keeps it.
    sensor: Accelerometer | None = None
    _script: ReplayScript | None = field(default=None, init=False, repr=False, compare=False)
    _basis: tuple | None = field(default=None, init=False, repr=False, compare=False)

    def __getstate__(self) -> dict[str, Any]:
        # The order basis is rebuilt where it is used: 80 bytes a sample, not worth sending.
        return {**self.__dict__, '_basis': None}

    @property
    def script(self) -> ReplayScript:
        """``events`` sorted and grouped once, for the fit's many replays."""
        if self._script is None:
            self._script = ReplayScript.of(self.events)
        return self._script

    def value_of(self, key: str) -> float:
        """A fit key's value in the problem's gear set or channel (SI)."""
        return value_of(self.base, key, self.sensor)

    @property
    def rms(self) -> float:
        """RMS of the measured signal, m."""
        return self.signal_rms or max(float(np.sqrt(np.mean(self.measured ** 2))), 1e-30)

    def run(self, phys: PhysicalParams, quantity: str | None = None,
            sensor: Accelerometer | None = None) -> tuple[np.ndarray, np.ndarray]:
        """The candidate's signal and mesh phase (rad) at ``t_ns``.

        The signal (m; an accelerometer's m/s^2 or V) is ``quantity`` (default: the compared
        one), as the model has it: the comparisons remove an arbitrary zero themselves, over
        what they compare (a mean over the whole run would move with the chaotic windows in
        it). ``sensor``: the channel of an ``accel:NAME`` quantity (default the problem's).
        """
        v = VirtualGearPair.from_snapshot(phys, self.snapshot, self.config)
        v.reset()
        quantity = quantity or self.quantity
        if quantity.startswith('accel:'):
            out = v.replay(self.script, self.last_index)
            channel = dataclasses.replace(sensor or self.sensor, noise=0.0)    # the model's
            bank = AccelerometerBank((channel,), phys, self.config.sample_rate)
            t_ns, series, phase = out.t_ns, bank.respond(out)[:, 0], out.mesh_phase
        else:      # the one output compared: no bearing forces, states, window
            t_ns, series, phase = v.replay_series(self.script, self.last_index, quantity)
        # Relative to the first stamp: epoch nanoseconds (~1.8e18) as float64 would be
        # rounded to 256 ns, a quarter of a percent of a sample.
        ref = int(self.t_ns[0])
        t, at = (t_ns - ref).astype(float), (self.t_ns - ref).astype(float)
        return np.interp(at, t, series), np.interp(at, t, phase)

    def signal(self, x: np.ndarray) -> np.ndarray:
        """The candidate's DTE at ``t_ns`` for log-parameters x (NaN if the set is invalid)."""
        try:
            # A set the core refuses (too stiff for its step, too) is a far-away candidate.
            with np.errstate(over='ignore'):     # an unbounded step: inf is refused below
                values = np.exp(x)
            return self.run(with_values(self.base, self.keys, values),
                            sensor=sensor_with(self.sensor, self.keys, values))[0]
        except ParameterError:
            return np.full(self.t_ns.size, np.nan)

    def exact_columns(self, x: np.ndarray) -> list[int]:
        """The fitted keys whose sensitivities the model carries at log-parameters x.

        A gear parameter that keeps the scales' m_e (a stiffness, a damping, the backlash, a
        harmonic: :func:`gear_dynamics.model.sensitivity.parameter_direction`) of an output
        that is linear in the state (dte, dte_rate, rotation_te); not a housing mode, an
        accelerometer signal or a mass. The others are differenced.
        """
        return [j for j, d in enumerate(self._directions(x)) if d is not None]

    def _directions(self, x: np.ndarray) -> list[np.ndarray | None]:
        if self.quantity not in VirtualGearPair.SENSITIVE_SERIES:
            return [None] * len(self.keys)
        try:
            phys = with_values(self.base, self.keys, np.exp(x))
        except ParameterError:
            return [None] * len(self.keys)
        return [None if key.startswith(HOUSING_PREFIX) else parameter_direction(
            phys, lambda f, key=key, v=v: with_values(phys, [key], [v * f]))
            for key, v in zip(self.keys, np.exp(x))]

    def slopes(self, x: np.ndarray, which: Sequence[int],
               restarts: Sequence[int] | None = None) -> tuple[np.ndarray, np.ndarray] | None:
        """The candidate's signal at ``t_ns`` and its derivatives along ``which`` keys.

        Returns (signal, slopes) with ``slopes[i]`` = d signal / d x_which[i] (the signal's
        unit per unit log-parameter), from the forward sensitivities of one run
        (:meth:`VirtualGearPair.replay_sensitivity`); None where they cannot be carried (a
        key without a direction, an invalid set, a fault in the run). After each of
        ``restarts`` (default :attr:`restarts`) they are those of the stretch given its
        dynamic state at its start (restarted at the static equilibrium's,
        :meth:`VirtualGearPair.replay_sensitivity`): a torque reversal's rattle through the
        backlash, left out, carries into the first windows after it a linearisation that
        grows chaotically, by orders of magnitude over a change of 1e-4 (measured on a 1 s rig
        run), and would lead the steps astray.
        """
        directions = self._directions(x)
        if any(directions[j] is None for j in which):
            return None
        phys = with_values(self.base, self.keys, np.exp(x))
        v = VirtualGearPair.from_snapshot(phys, self.snapshot, self.config)
        v.reset()
        try:
            t_ns, series, phase, d = v.replay_sensitivity(
                self.script, self.last_index, self.quantity,
                np.array([directions[j] for j in which]),
                self.restarts if restarts is None else restarts)
        except SensitivityError:
            return None
        ref = int(self.t_ns[0])
        t, at = (t_ns - ref).astype(float), (self.t_ns - ref).astype(float)
        return np.interp(at, t, series), np.stack([np.interp(at, t, row) for row in d])

    @property
    def duration(self) -> float:
        """The span of the fitted samples, s."""
        return signal_duration(self)

    def target(self, stage: str) -> np.ndarray:
        """What a stage fits to.

        The measured order features ('features'), or the measured samples over the signal's
        rms ('time').
        """
        return stage_target(self, stage)

    def residual(self, signal: np.ndarray, stage: str, target: np.ndarray) -> np.ndarray:
        """A candidate's signal (m) against a stage's ``target``: the residual vector.

        A non-finite (runaway) candidate gets a far-away constant.
        """
        return stage_residual(self, signal, stage, target)

    def features(self, values: np.ndarray) -> np.ndarray:
        """The order features of a signal: one row per window.

        Columns: log of the order amplitudes 1..ORDERS and of A (m, plus a floor), and the
        window mean relative to the signal's rms.
        """
        w = self.windows
        x = values[:int(w[-1])]
        end = int(w[-1])
        if self._basis is None or self._basis[0] is not self.phase or self._basis[1] != end:
            # The phase is the same for every candidate: its basis once per process.
            self._basis = (self.phase, end, order_basis(self.phase[:end], ORDERS))
        amplitudes = phase_orders(values, self.phase, w, ORDERS, self._basis[2])
        a_pp = np.maximum.reduceat(x, w[:-1]) - np.minimum.reduceat(x, w[:-1])
        rms = self.rms
        feats = np.log(np.column_stack([amplitudes, a_pp]) + NOISE_FLOOR * 10 * rms)
        # The window mean (the static deflection and the backlash offset), relative to the rms.
        mean = np.add.reduceat(x, w[:-1]) / np.diff(w)
        if self.quantity == 'rotation_te':
            # Its zero is arbitrary: relative to the median window, which a few chaotic
            # windows (a torque reversal's rattle) cannot move as they move the overall mean.
            mean = mean - np.median(mean)
        return np.column_stack([feats, mean / rms])

    def window_speeds(self) -> np.ndarray:
        """Mean mesh angular speed of every window, rad/s (the same for every candidate)."""
        w = self.windows
        return np.diff(self.phase[w]) / (np.diff(self.t_ns[w]) * 1e-9)


def problem_from(rec: Recording, meas: Measurement, keys: Sequence[str], *,
                 skip: float = DEFAULT_SKIP) -> Problem:
    """The fit of ``keys`` to ``meas``, driven by the recording's inputs.

    Parameters
    ----------
    rec : Recording
        A recording by sim_node or ``runup`` (its metadata and events fix the inputs).
    meas : Measurement
        The measured signal (:func:`measurement`), m.
    keys : sequence of str
        Core keys to fit (:func:`fit_keys`).
    skip : float
        Seconds at the start left out (the start transient), s.

    Raises RecordingError (one line) for a recording that cannot be fitted: no metadata or
    events, gear-set changes during the run, a signal shorter than two order windows, or no
    speed variation (a fit needs a run-up, a coast-down or speed steps).
    """
    twin = rec.twin("not recorded by sim_node or runup: the inputs are unknown; for a rig's "
                    'own bag give --params-file and -r speed_measured:=TOPIC')
    if rec.topic_of('events') is None:
        raise RecordingError(f'{rec.path}: no events channel: the inputs are unknown')
    events = recorded_events(rec)
    changed = [e for e in events if e.kind == 'gear']
    if changed:
        raise RecordingError(f'{rec.path}: the gear set changed during the recording (sample '
                             f'{changed[0].sample_index}); calibrate a recording without changes')
    sensor = None
    if meas.quantity.startswith('accel:'):
        try:
            channels = accelerometers_from_metadata(rec.metadata)[0]
        except ValueError as e:
            raise RecordingError(f'{rec.path}: damaged accelerometer channels ({e})') from None
        sensor = model_channel(channels, meas.quantity, rec.path)
    return problem_for(twin.phys, twin.config, rec.metadata['snapshot'], events, meas, keys,
                       skip=skip, source=rec.path, sensor=sensor)


def model_channel(channels: Sequence[Accelerometer], quantity: str,
             source: str) -> Accelerometer:
    """The channel an ``accel:NAME`` quantity names (the fit runs it without its noise)."""
    name = quantity[len('accel:'):]
    for c in channels:
        if c.name == name:
            return c
    raise RecordingError(f'{source}: no accelerometer channel {name!r} to compare with '
                         f'(channels: {", ".join(c.name for c in channels) or "none"})')


def rig_problem(rec: Recording, values: Mapping[str, Any], meas: Measurement,
                keys: Sequence[str], *, remaps: Mapping[str, str] | None = None,
                skip: float = DEFAULT_SKIP) -> Problem:
    """The fit of ``keys`` to a rig bag's own sensor, driven by its measured speed and torque.

    The twin follows the bag's measurements as sim_node with the parameter file ``values``
    would (:func:`twin.rig_run`: same delay, speed filter, start at the operating point's
    equilibrium); the parameter file's gear set is the start of the fit. ``remaps`` maps the
    node's ``speed_measured`` / ``torque_measured`` to the bag's topics. Raises RecordingError
    as :func:`problem_from` does.
    """
    run = rig_run(rec, values, remaps)
    sensor = None
    if meas.quantity.startswith('accel:'):
        sensor = model_channel(accelerometer_channels(values)[0], meas.quantity,
                          'the parameter file')
    return problem_for(run.phys, run.config, run.snapshot, run.events, meas, keys, skip=skip,
                       source=rec.path, sensor=sensor)


def problem_for(base: PhysicalParams, cfg: RealtimeConfig, snap: dict, events: list[RunEvent],
                meas: Measurement, keys: Sequence[str], *, skip: float = DEFAULT_SKIP,
                source: str = 'the recording',
                sensor: Accelerometer | None = None) -> Problem:
    """The fit of ``keys`` to ``meas`` for a run that starts at ``snap`` and takes ``events``.

    ``base`` (SI) is the start of the fit and holds what is not fitted; ``source`` names the
    data in the errors (RecordingError, one line: too short, no speed variation); ``sensor``
    is the model's channel of an accelerometer measurement (``accel:NAME``), whose modes
    ``housing.*`` keys fit.
    """
    for key in keys:
        if key.startswith(HOUSING_PREFIX):
            if not meas.quantity.startswith('accel:'):
                raise ParameterError('--fit', key, 'housing.* keys with an accelerometer '
                                     'signal (--signal accel:NAME)')
            value_of(base, key, sensor)              # a mode the channel has
    grid = TimeGrid(int(snap['t0_ns']), cfg.sample_rate)
    start_ns = int(grid.sample_ns(int(snap['n']) // cfg.substeps))     # the first sample
    keep = meas.t_ns >= start_ns + int(skip * 1e9)
    t_ns, values = meas.t_ns[keep], meas.values[keep]
    if t_ns.size < 16:
        raise RecordingError(f'{source}: too short: {t_ns.size} samples of {meas.name} after '
                             f'the first {skip:g} s')
    # One sample past the last measured stamp, so that the replay covers it.
    last = grid_after(events, grid.t0_ns, cfg.sample_rate).first_at_or_after(int(t_ns[-1])) + 1
    if meas.offset_free:
        values = values - values.mean()
    prob = Problem(base, cfg, snap, events, last, list(keys), t_ns, values,
                   quantity=meas.quantity, sensor=sensor)
    _, phase = prob.run(base)
    idx = period_windows(phase, WINDOW_PERIODS)
    if idx.size < 2:
        raise RecordingError(f'{source}: too short: {(phase[-1] - phase[0]) / (2 * np.pi):.1f}'
                             f' mesh periods of {meas.name}, at least {2 * WINDOW_PERIODS} '
                             'needed')
    speeds = np.diff(phase[idx]) / (np.diff(t_ns[idx]) * 1e-9)
    if not speed_varies(speeds.min(), speeds.max(), abs(speeds.mean())):
        raise RecordingError(f'{source}: no speed variation (mesh frequency '
                             f'{speeds.mean() / (2 * np.pi):.1f} Hz throughout): a fit needs '
                             'a run-up, a coast-down or speed steps')
    prob.windows = idx
    prob.phase = phase
    return prob


def stage_residual(problem: Problem, signal: np.ndarray, stage: str,
                   target: np.ndarray) -> np.ndarray:
    """The residual of a stage ('features' or 'time') of a model run's ``signal``, scaled."""
    if stage == 'features':
        return feature_residual(problem.features(signal) if np.all(np.isfinite(signal))
                                 else None, target)
    if not np.all(np.isfinite(signal)):      # an invalid or runaway candidate: far away
        return np.full(int(np.isfinite(target).sum()), 1e3)
    return time_signal(problem, signal) - target


def feature_residual(features: np.ndarray | None, target: np.ndarray) -> np.ndarray:
    """Features (None: a non-finite candidate, far away) against the target's finite ones."""
    if features is None:
        return np.full(int(np.isfinite(target).sum()), 1e3)
    d = features - target
    return d[np.isfinite(target)].ravel()


def time_signal(problem: Problem, values: np.ndarray) -> np.ndarray:
    """A signal at the time-domain points, over the scale.

    An arbitrary zero (encoders) is removed over those points alone, so that the chaotic
    windows left out cannot shift it.
    """
    x = values[problem.time_points]
    if problem.quantity == 'rotation_te' and x.size:
        x = x - x.mean()
    return x / signal_scale(problem)


def signal_scale(problem: Problem) -> float:
    """The rms of the measured signal (its unit): what the residuals are scaled by."""
    return problem.rms


def stage_target(problem: Problem, stage: str) -> np.ndarray:
    """What a stage compares with: the measured order features, or the measured samples."""
    if stage == 'features':
        if problem.target_features is not None:
            return problem.target_features
        return problem.features(problem.measured)
    return time_signal(problem, problem.measured)


def signal_duration(problem: Problem) -> float:
    """The measured signal's span, s."""
    return (int(problem.t_ns[-1]) - int(problem.t_ns[0])) * 1e-9


def proxy_of(problem: Problem, seconds: float = PROXY_SECONDS) -> Problem | None:
    """A fast stand-in for the global stage: the same inputs, ``c`` times faster.

    A long run-up costs a long simulation per candidate, and the global stage needs about a
    thousand. Its proxy runs the recorded events with their sample indices divided by
    ``c = duration / seconds`` (slew limits times c), and is compared, window by window at the
    same speed, with the measured features interpolated in speed. Only for a recording whose
    window speed is monotonic (a run-up or a coast-down) without changes of the settings
    and whose torque stays on one flank; None otherwise, or when the recording is short
    already. The proxy's faster sweep moves the resonances a little: it finds the basin, and
    the stages on the whole recording then fit.
    """
    duration = signal_duration(problem)
    c = duration / seconds
    if c < 2.0 or any(e.kind == 'config' for e in problem.events):
        return None
    # A torque that changes flank (a reversal) passes a rattle whose time scale the pair
    # sets, not the sweep: compressed, it is another transient, and the features of the
    # windows after it too (measured: a 12 s rig run's proxy led the global stage to a
    # backlash 59 % off).
    torques = [float(problem.snapshot['torque'])] + [e.value for e in problem.events
                                                      if e.kind == 'torque']
    if min(torques) < 0.0 < max(torques):
        return None
    speeds = problem.window_speeds()
    step = np.diff(speeds)
    wobble = 1e-3 * float(np.abs(speeds).max())        # a window's phase rounding, a dwell
    if not (np.all(step >= -wobble) or np.all(step <= wobble)) or speeds.size < 4:
        return None
    cfg = problem.config
    i0 = int(problem.snapshot['n']) // cfg.substeps

    def squeeze(i: int) -> int:
        return i0 + int(round((i - i0) / c))

    events = [dataclasses.replace(e, sample_index=squeeze(e.sample_index),
                                  samples=max(1, int(round(e.samples / c)))
                                  if e.kind == 'speed_ramp' else e.samples)
              for e in problem.events]
    # Squeezed, a rig's 1 kHz measurements land several on a sample: the last command of a
    # kind there is the one that acts (a ramp starts from where the speed is), so only it
    # is kept -- the same run, without an engine call per dropped event.
    last = {(e.sample_index, e.kind): i for i, e in enumerate(events)
            if e.kind in ('torque', 'speed', 'speed_ramp')}
    events = [e for i, e in enumerate(events)
              if last.get((e.sample_index, e.kind), i) == i]
    fast = dataclasses.replace(cfg, speed_slew=cfg.speed_slew * c,
                               torque_slew=cfg.torque_slew * c)
    last = squeeze(problem.last_index)
    grid = TimeGrid(int(problem.snapshot['t0_ns']), cfg.sample_rate)
    start = squeeze(grid.nearest(int(problem.t_ns[0])))
    t_ns = grid.sample_ns(np.arange(start, last))
    proxy = Problem(problem.base, fast, problem.snapshot, events, last, problem.keys, t_ns,
                    np.zeros(t_ns.size), quantity=problem.quantity, signal_rms=problem.rms,
                    sensor=problem.sensor)
    _, phase = proxy.run(problem.base)
    proxy.windows = period_windows(phase, WINDOW_PERIODS)
    proxy.phase = phase
    if proxy.windows.size < 4:
        return None
    measured = problem.features(problem.measured)
    order = np.argsort(speeds)
    at = proxy.window_speeds()
    target = np.stack([np.interp(at, speeds[order], col[order]) for col in measured.T],
                      axis=1)
    target[(at < speeds.min()) | (at > speeds.max())] = np.nan
    proxy.target_features = target
    return proxy
