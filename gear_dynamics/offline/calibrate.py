"""Calibration: fit the twin's gear set to a recording, with honest uncertainty.

The recording fixes the inputs: its events (commands, measured speed ramps, resets) drive the
model exactly as they drove the run, whatever the gear set, so the mesh phase of every sample is
known before any fit. For a rig's own bag the twin first follows its measured speed and torque
as sim_node would (:func:`rig_problem`), which gives the same events. A candidate gear set is
run through those events (:meth:`VirtualGearPair.replay`) and compared with the measured signal
in two stages:

1. **Global, on order features** (robust, wide basin): per window of ``WINDOW_PERIODS`` whole
   mesh periods, the amplitudes of mesh orders 1..``ORDERS`` (angle-domain projections on the
   known phase) and the peak-to-peak A on a log scale, and the window mean. Differential
   evolution over ``[p / SPREAD, p * SPREAD]`` of every parameter (the recorded set is one
   candidate), each generation's candidates on all workers, ranked without their worst
   ``TRIM`` of the windows (where a candidate is chaotic, its features are noise); then least
   squares on the same features from the best, without the windows that do not respond
   smoothly there.
2. **Time domain** (precise): the model's signal at the measured stamps minus the measurement,
   in the windows that stay in contact and respond smoothly and linearly to the parameters
   (where the response is chaotic, on a jump or in the amplifying transient after a rattle, a
   finite difference says nothing of the slope: those windows are left out and said).

Encoders measure the rotation TE with an unknown zero: it is removed over what is compared
(the time points; the median window for the features), never over the whole run, whose
chaotic windows would move it. Their zero also takes any common shift of lambda and b: the
half backlash is determined only by contact on both flanks (a torque reversal, back-side
impacts), and flagged otherwise.

The least squares are :func:`scipy.optimize.least_squares` in log-parameters (every fitted
quantity is positive; a step is relative). The order features' Jacobian is forward differences
whose columns run in parallel; the time domain's is exact along every key that has a
direction (:func:`gear_dynamics.model.sensitivity.parameter_direction`): the model's forward
sensitivities, carried beside the state through one run per worker
(:meth:`Problem.slopes`), restarted after a torque reversal or a chaotic stretch left out
(:attr:`Problem.restarts`); differenced along the others (``jacobian='differences'``: all).

Uncertainty: with J the Jacobian of the time-domain residual in log-parameters at the optimum,
``cov = s^2 (J^T J)^+`` with ``s^2 = max(RSS / (m - n), (NOISE_FLOOR * rms(signal))^2)``; the
standard error of a parameter is ``p sqrt(cov_jj)`` and the correlation matrix is cov scaled to
a unit diagonal. A parameter whose relative standard error exceeds ``IDENTIFIABLE_REL_SE`` is
**not identified**: the data does not determine it (the coast-flank stiffness without back
contact is the paper's own example). It is reported as such, held at its starting value, and
the others are fitted again without it. Samples are correlated in time, so the standard errors
are a lower bound when the residual is not white.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import Executor, ProcessPoolExecutor
import dataclasses
from dataclasses import dataclass, field
import math
import multiprocessing
import re
from typing import Any

import numpy as np

from gear_dynamics.bag.layout import accelerometers_from_metadata
from gear_dynamics.bag.reader import Recording, RecordingError
from gear_dynamics.dsp.orders import order_basis, period_windows, phase_orders
from gear_dynamics.model.params import PHYSICAL_SPEC, PhysicalParams
from gear_dynamics.model.sensitivity import parameter_direction
from gear_dynamics.model.validation import ParameterError
from gear_dynamics.offline.measurement import Measurement
from gear_dynamics.offline.twin import recorded_events, rig_run
from gear_dynamics.realtime import RealtimeConfig, RunEvent, VirtualGearPair
from gear_dynamics.realtime.events import ReplayScript
from gear_dynamics.realtime.gear_pair import SensitivityError
from gear_dynamics.realtime.time_grid import grid_after, TimeGrid
from gear_dynamics.sensors import Accelerometer, AccelerometerBank, HousingMode
from gear_dynamics.settings.params_file import accelerometer_channels, GEAR_PREFIX

#: Mesh periods per order-feature window, and the orders compared.
WINDOW_PERIODS = 16
ORDERS = 5
#: The global stage searches [p / SPREAD, p * SPREAD] of every starting value p.
SPREAD = 2.0
#: Standard errors are computed at least at this fraction of the signal's rms (a noise-free fit
#: would otherwise call every parameter determined).
NOISE_FLOOR = 1e-3
#: Relative standard error beyond which a parameter counts as not identified.
IDENTIFIABLE_REL_SE = 0.1
#: Beyond this relative standard error the data says next to nothing: the value stays at the
#: start (a weakly determined one keeps its best fit in the file, flagged all the same).
NO_INFORMATION_REL_SE = 1.0
#: Seconds at the start of a recording left out of the comparison (the start transient, when a
#: candidate's equilibrium differs from the recorded start state).
DEFAULT_SKIP = 0.05
#: A window is in contact when the measured signal stays beyond b (1 + CONTACT_MARGIN).
CONTACT_MARGIN = 0.02
#: Windows left out after one that is not in contact or not smooth (its transient).
GUARD_WINDOWS = 2
#: A window responds smoothly when d(signal)/d(log p) stays below this times its largest value.
SENSITIVITY_LIMIT = 100.0
#: Parameters that set the model's time scale omega_n (the mean mesh stiffness).
TIME_SCALE_KEYS = ('khm1', 'khm2', 'khm_ref')
#: Sensitivities carried into a window after windows left out beyond this many times the
#: slopes a difference sees there grew through chaos: they restart there.
CHAOS_GROWTH = 10.0
#: Largest relative difference of a window's slopes over h and 10 h to count as smooth.
LINEARITY = 0.01
#: The global stage ranks candidates without their worst TRIM of the windows.
TRIM = 0.1
#: Most residuals of the time-domain stage (longer signals are decimated evenly).
MAX_TIME_POINTS = 200_000

_SERIES_KEY = re.compile(r'^([A-Za-z_0-9]+)\[(\d+)\]$')
#: Fit keys of the compared accelerometer channel's housing modes: ``housing.gain[0]`` is the
#: modal gain of its first mode ((m/s^2)/N), ``housing.frequency[k]`` (Hz) and
#: ``housing.damping[k]`` the others (``--signal accel:NAME`` only).
HOUSING_PREFIX = 'housing.'
_HOUSING_KEY = re.compile(r'^housing\.(frequency|damping|gain)\[(\d+)\]$')
#: The unit of each housing field.
HOUSING_UNITS = {'frequency': 'Hz', 'damping': '1', 'gain': '(m/s^2)/N'}


def display_key(key: str) -> str:
    """A fit key as the user writes it: ``gear.khm1``, ``housing.frequency[0]``."""
    return key if key.startswith(HOUSING_PREFIX) else GEAR_PREFIX + key


def key_unit(key: str) -> str:
    """The SI unit of a fit key's value."""
    m = _HOUSING_KEY.match(key)
    if m:
        return HOUSING_UNITS[m.group(1)]
    return PHYSICAL_SPEC[key.split('[')[0]].unit


def fit_keys(text: str | Sequence[str]) -> list[str]:
    """Core keys of the parameters to fit, from ``gear.khm1,gear.ch,e_r[0]`` (``gear.`` optional).

    A scalar key of :class:`PhysicalParams` or one harmonic of a series (``khr1[0]``); raises
    ParameterError naming the key otherwise. Phases and the geometry are not fitted.
    """
    items = text.split(',') if isinstance(text, str) else list(text)
    out = []
    for raw in items:
        key = raw.strip().removeprefix(GEAR_PREFIX)
        if key.startswith(HOUSING_PREFIX):
            if not _HOUSING_KEY.match(key):
                raise ParameterError('--fit', raw.strip(), 'housing.frequency[k], '
                                     'housing.damping[k] or housing.gain[k]: mode k of the '
                                     'compared accelerometer channel')
            if key in out:
                raise ParameterError('--fit', raw.strip(), 'each parameter once')
            out.append(key)
            continue
        m = _SERIES_KEY.match(key)
        base = m.group(1) if m else key
        spec = PHYSICAL_SPEC.get(base)
        if spec is None or base.startswith('phi_') or base == 'omega_T' or \
                (spec.series and not m) or (m and not spec.series):
            scalars = [k for k, s in PHYSICAL_SPEC.items() if not s.series and k != 'omega_T']
            raise ParameterError('--fit', raw.strip(), 'a positive gear parameter: one of '
                                 + ', '.join(scalars) + ', or a harmonic khr1[0], e_r[0], ...')
        if key in out:
            raise ParameterError('--fit', raw.strip(), 'each parameter once')
        out.append(key)
    if not out:
        raise ParameterError('--fit', text, 'at least one parameter')
    return out


def value_of(phys: PhysicalParams, key: str, sensor: Accelerometer | None = None) -> float:
    """The value of a fit key in a gear set, or in the channel ``sensor``'s modes (SI)."""
    h = _HOUSING_KEY.match(key)
    if h:
        i = int(h.group(2))
        if sensor is None or i >= len(sensor.modes):
            raise ParameterError('--fit', key, 'a mode of the compared accelerometer channel ('
                                 + (f'{sensor.name} has {len(sensor.modes)}' if sensor else
                                    'none: --signal accel:NAME') + ')')
        return float(getattr(sensor.modes[i], h.group(1)))
    m = _SERIES_KEY.match(key)
    if m:
        series = getattr(phys, m.group(1))
        i = int(m.group(2))
        return float(series[i]) if i < len(series) else 0.0
    return float(getattr(phys, key))


def with_values(phys: PhysicalParams, keys: Sequence[str],
                values: Sequence[float]) -> PhysicalParams:
    """The gear set with ``keys`` set to ``values`` (SI; validated); housing keys are not its."""
    d = phys.as_dict()
    for key, v in zip(keys, values):
        if key.startswith(HOUSING_PREFIX):
            continue
        m = _SERIES_KEY.match(key)
        if m:
            series = list(d[m.group(1)])
            i = int(m.group(2))
            series += [0.0] * (i + 1 - len(series))
            series[i] = float(v)
            d[m.group(1)] = series
        else:
            d[key] = float(v)
    return PhysicalParams.from_dict(d)


def sensor_with(sensor: Accelerometer | None, keys: Sequence[str],
                values: Sequence[float]) -> Accelerometer | None:
    """The channel with its housing keys among ``keys`` set to ``values`` (validated)."""
    changes = [(_HOUSING_KEY.match(k), v) for k, v in zip(keys, values)]
    changes = [(m, v) for m, v in changes if m]
    if sensor is None or not changes:
        return sensor
    modes = [m.to_dict() for m in sensor.modes]
    for m, v in changes:
        modes[int(m.group(2))][m.group(1)] = float(v)
    return dataclasses.replace(sensor, modes=tuple(HousingMode(**m) for m in modes))


# ---------------------------------------------------------------- the problem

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
        return _duration(self)

    def target(self, stage: str) -> np.ndarray:
        """What a stage fits to.

        The measured order features ('features'), or the measured samples over the signal's
        rms ('time').
        """
        return _target(self, stage)

    def residual(self, signal: np.ndarray, stage: str, target: np.ndarray) -> np.ndarray:
        """A candidate's signal (m) against a stage's ``target``: the residual vector.

        A non-finite (runaway) candidate gets a far-away constant.
        """
        return _residual(self, signal, stage, target)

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
    if speeds.max() - speeds.min() < 0.01 * speeds.mean():
        raise RecordingError(f'{source}: no speed variation (mesh frequency '
                             f'{speeds.mean() / (2 * np.pi):.1f} Hz throughout): a fit needs '
                             'a run-up, a coast-down or speed steps')
    prob.windows = idx
    prob.phase = phase
    return prob


# ---------------------------------------------------------------- evaluation on workers

_WORKER_PROBLEMS: dict[str, Problem] = {}


def _init_worker(problems: dict[str, Problem]) -> None:
    _WORKER_PROBLEMS.update(problems)


def _evaluate(problem: Problem, what: str | tuple, x: np.ndarray) -> Any:
    """A candidate's signal (``what`` 'signal'), order features ('features') or slopes.

    A tuple (key indices, restarts): the signal and its slopes along those keys
    (:meth:`Problem.slopes`).
    Features are None for a non-finite signal: an invalid or runaway candidate.
    """
    if isinstance(what, tuple):
        return problem.slopes(x, *what)
    signal = problem.signal(x)
    if what == 'signal':
        return signal
    return problem.features(signal) if np.all(np.isfinite(signal)) else None


def _worker_evaluate(name: str, what: str | tuple, x: np.ndarray) -> Any:
    return _evaluate(_WORKER_PROBLEMS[name], what, x)


class _Evaluator:
    """Signals or features of many candidates at once: serially, on a pool or on Dask.

    Features are computed where the signal is (a worker sends back a few kB, not the signal,
    and the order analysis of a generation's candidates runs in parallel too).
    """

    def __init__(self, problem: Problem, pool: Executor | None = None,
                 client: Any = None, name: str = 'full',
                 done: Callable[[float], None] | None = None, exact: bool = True) -> None:
        self.problem, self.pool, self.client, self.name = problem, pool, client, name
        self._remote = client.scatter(problem, broadcast=True) if client is not None else None
        self.evaluations = 0
        self.done = done
        #: Whether the time domain's Jacobians take the model's sensitivities where it has them.
        self.exact = exact
        #: Processes a batch runs on at once: the tangents of a Jacobian are split over them.
        self.width = (getattr(pool, '_max_workers', 1) if pool is not None else
                      len(client.nthreads()) if client is not None else 1)

    def signals(self, xs: Sequence[np.ndarray]) -> list[np.ndarray]:
        """The candidates' signals at ``problem.t_ns`` (NaN for an invalid set)."""
        return self._map('signal', xs)

    def features(self, xs: Sequence[np.ndarray]) -> list[np.ndarray | None]:
        """The candidates' order features (:meth:`Problem.features`), None where non-finite."""
        return self._map('features', xs)

    def jacobian_parts(self, x: np.ndarray, exact: Sequence[int],
                       points: Sequence[np.ndarray], restarts: Sequence[int] = ()
                       ) -> tuple[list[tuple[int, ...]], list[Any], list[np.ndarray]]:
        """One batch: the slopes of the ``exact`` keys at x, and the signals at ``points``.

        The slopes (restarted at ``restarts``: :meth:`Problem.slopes`) are split over the
        processes. Returns (the chunks of ``exact``, per chunk (signal, slopes) or None, the
        signals).
        """
        chunks = [tuple(int(j) for j in c) for c in np.array_split(
            np.asarray(exact, dtype=int), min(len(exact), self.width)) if c.size] \
            if len(exact) else []
        stops = tuple(int(k) for k in restarts)
        out = self._tasks([((c, stops), x) for c in chunks] + [('signal', p) for p in points])
        return chunks, out[:len(chunks)], out[len(chunks):]

    def _map(self, what: str, xs: Sequence[np.ndarray]) -> list[Any]:
        return self._tasks([(what, x) for x in xs])

    def _tasks(self, tasks: Sequence[tuple[Any, np.ndarray]]) -> list[Any]:
        """Run (what, x) pairs (:func:`_evaluate`): serially, on the pool or on Dask."""
        self.evaluations += len(tasks)
        whats, xs = [t[0] for t in tasks], [t[1] for t in tasks]
        if self.client is not None:
            out = self.client.gather([self.client.submit(_evaluate, self._remote, what, x,
                                                         pure=False)
                                      for what, x in zip(whats, xs)])
        elif self.pool is not None and len(xs) > 1:
            out = list(self.pool.map(_worker_evaluate, [self.name] * len(xs), whats, xs))
        else:
            out = [_evaluate(self.problem, what, x) for what, x in zip(whats, xs)]
        if self.done is not None:
            self.done(len(xs) * _duration(self.problem))
        return out


#: Runs a stage plans for n parameters, for the time estimate (the least squares stop earlier
#: when they converge; differential evolution when its population has).
PLANNED_RUNS = {'features': lambda n: 8 * (n + 1), 'points': lambda n: 2 * n + 1,
                'time': lambda n: 10 * (n + 1), 'uncertainty': lambda n: n + 1}


def planned_seconds(problem: Problem, population: int, generations: int,
                    stages: Sequence[str] = ('global', 'features', 'time')) -> float:
    """Seconds of model time (simulated, summed over runs) that :func:`calibrate` plans.

    The total of a progress bar, whose rate then gives the time left.
    """
    n = len(problem.keys)
    proxy = proxy_of(problem) if 'global' in stages else None
    full = _duration(problem)
    total = population * n * (generations + 1) * (_duration(proxy) if proxy else full) \
        if 'global' in stages else 0.0
    for stage in ('features', 'points', 'time', 'uncertainty'):
        if stage in stages or stage in ('points', 'uncertainty'):
            total += PLANNED_RUNS[stage](n) * full
    return total

def _residual(problem: Problem, signal: np.ndarray, stage: str,
              target: np.ndarray) -> np.ndarray:
    if stage == 'features':
        return _feature_residual(problem.features(signal) if np.all(np.isfinite(signal))
                                 else None, target)
    if not np.all(np.isfinite(signal)):      # an invalid or runaway candidate: far away
        return np.full(int(np.isfinite(target).sum()), 1e3)
    return _time_signal(problem, signal) - target


def _feature_residual(features: np.ndarray | None, target: np.ndarray) -> np.ndarray:
    """Features (None: a non-finite candidate, far away) against the target's finite ones."""
    if features is None:
        return np.full(int(np.isfinite(target).sum()), 1e3)
    d = features - target
    return d[np.isfinite(target)].ravel()


def _time_signal(problem: Problem, values: np.ndarray) -> np.ndarray:
    """A signal at the time-domain points, over the scale.

    An arbitrary zero (encoders) is removed over those points alone, so that the chaotic
    windows left out cannot shift it.
    """
    x = values[problem.time_points]
    if problem.quantity == 'rotation_te' and x.size:
        x = x - x.mean()
    return x / _scale(problem)


def _scale(problem: Problem) -> float:
    return problem.rms


def _target(problem: Problem, stage: str) -> np.ndarray:
    if stage == 'features':
        if problem.target_features is not None:
            return problem.target_features
        return problem.features(problem.measured)
    return _time_signal(problem, problem.measured)


#: A recording longer than this gets a time-compressed proxy for the global stage.
PROXY_SECONDS = 2.0


def _show(keys: Sequence[str], x: np.ndarray) -> str:
    return ', '.join(f'{k} {v:.6g}' for k, v in zip(keys, np.exp(x)))


def _duration(problem: Problem) -> float:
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
    duration = _duration(problem)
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


def _smooth_windows(problem: Problem, x: np.ndarray, ev: _Evaluator,
                    h: float = 1e-7) -> Problem:
    """The problem with the order features of windows that do not respond smoothly left out.

    A window whose features change by more than ``SENSITIVITY_LIMIT * h`` when every
    log-parameter moves by h is chaotic or on a jump there (a torque reversal's rattle, a
    jump between coexisting responses): its features are noise to a least-squares fit. They
    become NaN in the features' target (which the residual skips), as do the
    ``GUARD_WINDOWS`` windows after each.
    """
    a, b = ev.features([x, x + h])
    if a is None or b is None:
        return problem
    change = np.abs(b - a).max(axis=1)
    bad = np.flatnonzero(~(change <= SENSITIVITY_LIMIT * h))
    if not bad.size:
        return problem
    keep = np.ones(change.size, dtype=bool)
    for g in range(GUARD_WINDOWS + 1):
        keep[bad[bad + g < keep.size] + g] = False
    if keep.sum() < max(4, len(problem.keys)):
        return problem        # next to nothing smooth (far from the truth): keep them all
    target = _target(problem, 'features').copy()
    target[~keep] = np.nan
    return dataclasses.replace(problem, target_features=target)


def _global_stage(problem: Problem, x_start: np.ndarray, ev: _Evaluator, population: int,
                  generations: int, seed: int) -> tuple[np.ndarray, float]:
    """Differential evolution on the order features; returns (best x, its cost)."""
    from scipy.optimize import differential_evolution
    target = _target(problem, 'features')
    spread = math.log(SPREAD)

    def costs(_func: Any, xs: Any) -> list[float]:
        xs = [np.asarray(v, float) for v in xs]
        return [_trimmed_cost(f, target) for f in ev.features(xs)]

    res = differential_evolution(
        _unused, [(v - spread, v + spread) for v in x_start], x0=x_start, seed=seed,
        popsize=population, maxiter=generations, tol=1e-3, polish=False, init='latinhypercube',
        updating='deferred', workers=costs)
    return np.asarray(res.x), float(res.fun)


def _trimmed_cost(features: np.ndarray | None, target: np.ndarray) -> float:
    """Half the sum of squared feature errors of all windows but the worst ``TRIM``.

    The few windows where a candidate's response is chaotic (a torque reversal's rattle, an
    impact window near a jump) cost it at random whatever its distance to the truth; the
    trimmed sum ranks the candidates on the rest.
    """
    if features is None:
        return 0.5e6 * float(np.isfinite(target).sum())
    d = features - target
    per_window = np.sort(np.nansum(d * d, axis=1))
    keep = per_window.size - int(TRIM * per_window.size)
    return 0.5 * float(per_window[:keep].sum())


def _unused(x: np.ndarray) -> float:     # pragma: no cover - the workers map computes costs
    raise AssertionError('costs are computed in batches')


#: A Jacobian column below this fraction of the largest is a direction the data does not see.
BLIND = 1e-9
#: How the time domain's Jacobians are taken (:func:`calibrate`'s ``jacobian``).
JACOBIANS = ('exact', 'differences')
#: The finite-difference step of each least-squares stage, in log-parameter.
FD_STEP = {'features': 1e-4, 'time': 1e-6}
#: The time stage stops at an accepted point where the full Gauss-Newton step (on the last
#: Jacobian) would move every parameter by less than this fraction of its standard error
#: (the residual's rms there, at least the noise floor): further steps only chase the noise.
STEP_TOL = 0.05
#: ... or within this fraction when the last accepted step was within STEP_TOL (it creeps).
ROUGH_STEP = 0.5


def _step_in_errors(J: np.ndarray, f: np.ndarray,
                    moved: np.ndarray | None = None) -> tuple[float, float]:
    """The largest entries of the Gauss-Newton step -J^+ f and of ``moved``, in errors.

    In units of each parameter's standard error; ``moved`` is the last accepted step (0 if
    None). A direction the data does not see does not move. The errors are for a residual of f's
    rms, at least the noise floor.
    """
    m, n = J.shape
    s = max(math.sqrt(float(f @ f) / max(m - n, 1)), NOISE_FLOOR)
    u, sv, vt = np.linalg.svd(J, full_matrices=False)
    seen = sv > BLIND * max(float(sv.max()), 1e-300)
    step = -(vt[seen].T / sv[seen]) @ (u[:, seen].T @ f)
    se = np.sqrt(np.abs(np.diag(_covariance(J, s))))

    def largest(v: np.ndarray) -> float:
        with np.errstate(divide='ignore', invalid='ignore'):
            return float(np.where(v == 0.0, 0.0, np.abs(v) / se).max(initial=0.0))
    return largest(step), 0.0 if moved is None else largest(moved)


def _negligible_step(J: np.ndarray, f: np.ndarray, moved: np.ndarray | None = None) -> bool:
    """Whether the time stage has arrived: the rest of the way is within the noise.

    The Gauss-Newton step is within ``STEP_TOL`` of every standard error; or within
    ``ROUGH_STEP`` of them while the last accepted step (``moved``) was within ``STEP_TOL``:
    the residual is rough on the scale of the step, Levenberg-Marquardt's steps are rejected
    and it creeps (on noise-free data, the rounding carried out of the chaotic stretches left
    out, about 1e-8 of the signal's energy; measured on a 60 s run-up).
    """
    ratio, crept = _step_in_errors(J, f, moved)
    return ratio <= STEP_TOL or (moved is not None and ratio <= ROUGH_STEP
                                 and crept <= STEP_TOL)


def _time_jacobian(problem: Problem, x: np.ndarray, f0: np.ndarray, ev: _Evaluator,
                   h: float, exact: bool = True,
                   blind: Sequence[int] = ()) -> tuple[np.ndarray, list[int]]:
    """The time residual's Jacobian at x (residual f0) in log-parameters; and its exact columns.

    Exact (the model's forward sensitivities, :meth:`Problem.slopes`) along the keys that have
    them, if ``exact`` and ``ev.exact``; forward differences over h along the others, and along
    all of them where a run cannot carry its sensitivities (a fault). One batch of runs.
    ``blind``: exact columns known to be zero (the data does not see them), not computed.
    """
    n = x.size
    columns = problem.exact_columns(x) if exact and ev.exact else []
    differenced = [j for j in range(n) if j not in columns]
    carried = [j for j in columns if j not in blind]
    chunks, parts, signals = ev.jacobian_parts(
        x, carried, [x + h * np.eye(n)[j] for j in differenced], problem.restarts)
    if any(part is None for part in parts):
        return _time_jacobian(problem, x, f0, ev, h, exact=False)
    target = _target(problem, 'time')
    J = np.zeros((f0.size, n))
    for chunk, (_, slopes) in zip(chunks, parts):
        for j, slope in zip(chunk, slopes):
            J[:, j] = _time_signal(problem, slope)   # linear: the residual's own derivative
    if not _followable(problem, parts, J):
        return _time_jacobian(problem, x, f0, ev, h, exact=False)
    for j, signal in zip(differenced, signals):
        J[:, j] = (_residual(problem, signal, 'time', target) - f0) / h
    return _seen(J), list(columns)


def _followable(problem: Problem, parts: Sequence[Any], J: np.ndarray) -> bool:
    """Whether exact columns J (from the slope runs ``parts``) are the response's slopes.

    A linearisation carried through a chaotic stretch left out grows without bound (1e65 on
    the 1 s encoder run-up of the tests, from a wrong basin): beyond the points' smoothness
    limit (``SENSITIVITY_LIMIT`` times the signal there) it is not, and differences take over.
    """
    if not parts:
        return True
    size = np.abs(_time_signal(problem, parts[0][0])).max(initial=0.0)
    return bool(np.abs(J).max(initial=0.0) <= SENSITIVITY_LIMIT * max(size, 1e-300))


def _seen(J: np.ndarray) -> np.ndarray:
    """J with the columns of parameters the data does not see set to zero, in place.

    Such a column (the coast flank's stiffness without back contact; the half backlash of
    encoders, whose zero takes it) is exact rounding, 1e-27 of the others: scaled by its norm,
    a Levenberg-Marquardt step would send the parameter 1e22 away, and its rounding would
    make the others' errors look infinite. Zero, it does not move and it alone is blind.
    """
    norms = np.linalg.norm(J, axis=0)
    J[:, norms <= BLIND * norms.max(initial=0.0)] = 0.0
    return J


class _Converged(Exception):
    """Raised inside the least squares when its steps have become negligible."""

    def __init__(self, z: np.ndarray) -> None:
        super().__init__()
        self.z = z


def _least_squares(problem: Problem, x0: np.ndarray, stage: str, ev: _Evaluator,
                   start: tuple[np.ndarray, np.ndarray | None] | None = None
                   ) -> tuple[np.ndarray, float]:
    """One least-squares run of a stage from x0; returns (x, cost).

    ``start``: the residual at x0 and its Jacobian (None: to be computed), when the caller
    has them already (a round of runs fewer). The time stage's Jacobians are
    :func:`_time_jacobian`'s (exact columns where the model has them); it also stops by
    ``STEP_TOL``.
    """
    from scipy.optimize import least_squares
    target = _target(problem, stage)
    h = FD_STEP[stage]
    cache: dict[bytes, np.ndarray] = {} if start is None else {x0.tobytes(): start[0]}
    last: list[np.ndarray] = []          # the last Jacobian
    points: list[np.ndarray] = []        # the accepted points
    blind: list[int] = []                # exact columns found zero

    def residuals(xs: list[np.ndarray]) -> list[np.ndarray]:
        if stage == 'features':
            return [_feature_residual(f, target) for f in ev.features(xs)]
        return [_residual(problem, s, stage, target) for s in ev.signals(xs)]

    def fun(x: np.ndarray) -> np.ndarray:
        key = x.tobytes()
        if key not in cache:
            cache.clear()
            cache[key] = residuals([x])[0]
        return cache[key]

    def jac(x: np.ndarray) -> np.ndarray:
        f0 = fun(x)
        # Called at every accepted point: is the rest of the way within the noise?
        if stage == 'time' and last and _negligible_step(last[0], f0,
                                                         x - points[-1] if points else None):
            raise _Converged(x)
        points.append(x.copy())
        if start is not None and start[1] is not None and not last and np.array_equal(x, x0):
            J = start[1]
        elif stage == 'time':
            J, exact = _time_jacobian(problem, x, f0, ev, h, blind=blind)
            # An exact column that is zero stays zero (the points never engage that flank):
            # its sensitivity is not carried again.
            blind[:] = [j for j in exact if not J[:, j].any()]
        else:
            J = np.stack([(r - f0) / h for r in residuals([x + h * e
                                                           for e in np.eye(x.size)])], axis=1)
        last[:] = [J]
        return J

    tight = stage == 'time'
    # Levenberg-Marquardt: unbounded (an invalid candidate is a far-away residual), and far
    # fewer runs than a trust region with bounds on these ill-conditioned problems (measured:
    # 47 against 236 runs to the same point on a 60 s run-up).
    try:
        res = least_squares(fun, x0, jac=jac, method='lm', xtol=1e-12 if tight else 1e-6,
                            ftol=1e-15 if tight else 1e-8, gtol=1e-15 if tight else 1e-8,
                            max_nfev=60 if tight else 40)
    except _Converged as done:
        r = fun(done.z)
        return done.z, 0.5 * float(r @ r)
    return res.x, float(res.cost)


# ---------------------------------------------------------------- the fit

@dataclass
class ParameterFit:
    """One fitted parameter.

    Attributes
    ----------
    key : str
        Its ``gear.*`` name.
    start, value : float
        Starting value and fitted value, SI (``value`` None if not identified).
    std_error : float or None
        Standard error, SI.
    identified : bool
        Whether the data determines it (relative standard error <= IDENTIFIABLE_REL_SE).
    rel_std_error : float
        Standard error over the value (inf when the data carries no information on it).
    """

    key: str
    start: float
    value: float | None
    std_error: float | None
    identified: bool
    rel_std_error: float


@dataclass
class CalibrationResult:
    """What :func:`calibrate` found.

    Attributes
    ----------
    parameters : list of ParameterFit
    correlation : numpy.ndarray
        Correlation matrix of the identified parameters' estimates (their order).
    rms_residual : float
        RMS of measured minus fitted signal, m (time domain, after the skipped start).
    rms_signal : float
        RMS of the measured signal, m.
    phys : PhysicalParams
        The fitted gear set (parameters not identified at their starting values).
    evaluations : int
        Model runs.
    population : int
        Candidates of the global stage.
    warnings : list of str
        One line per parameter the data does not determine, and anything else worth saying.
    sensor : Accelerometer or None
        The compared accelerometer channel with its fitted housing modes (``accel:NAME``).
    """

    parameters: list[ParameterFit]
    correlation: np.ndarray
    rms_residual: float
    rms_signal: float
    phys: PhysicalParams
    evaluations: int
    population: int
    warnings: list[str] = dataclasses.field(default_factory=list)
    sensor: Accelerometer | None = None

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly."""
        ident = [p.key for p in self.parameters if p.identified]
        return {'parameters': [dataclasses.asdict(p) for p in self.parameters],
                'correlation': {'keys': ident, 'matrix': self.correlation.tolist()},
                'rms_residual_m': self.rms_residual, 'rms_signal_m': self.rms_signal,
                'evaluations': self.evaluations, 'population': self.population,
                'warnings': self.warnings}


def _uncertainty(problem: Problem, x: np.ndarray, ev: _Evaluator,
                 active: list[int]) -> tuple[np.ndarray, float, float]:
    """(covariance of log-parameters of ``active``, rms residual m, s used).

    J is exact along the keys the model has sensitivities for (:func:`_time_jacobian`),
    differenced along the others.
    """
    target = _target(problem, 'time')
    # A wider step than the fit's: the rounding noise of a whole run (~1e-10 of the signal)
    # must not pass for sensitivity to a parameter the data does not see.
    h = 1e-4
    eye = np.eye(x.size)
    exact = [j for j in (problem.exact_columns(x) if ev.exact else []) if j in active]
    while True:
        differenced = [j for j in active if j not in exact]
        # A parameter that sets the time scale (a stiffness changes omega_n, and with it every
        # step of a long run) also gets a column at ten times the step: the rounding of
        # another step does not grow with it, a sensitivity does.
        scaled = [j for j in differenced if problem.keys[j] in TIME_SCALE_KEYS]
        chunks, parts, sig = ev.jacobian_parts(
            x, exact, ([] if exact else [x]) + [x + h * eye[j] for j in differenced]
            + [x + 10 * h * eye[j] for j in scaled], problem.restarts)
        J = np.zeros((problem.time_points.size, len(active)))
        if all(part is not None for part in parts):
            for chunk, (_, slopes) in zip(chunks, parts):
                for j, slope in zip(chunk, slopes):
                    J[:, active.index(j)] = _time_signal(problem, slope)
            if _followable(problem, parts, J):
                break
        exact = []                # a fault in the run, or chaos followed: differences
    f0 = _residual(problem, parts[0][0] if exact else sig.pop(0), 'time', target)
    cols = [(_residual(problem, s, 'time', target) - f0) / h for s in sig]
    for j, col in zip(differenced, cols):
        J[:, active.index(j)] = col
    for j, wide in zip(scaled, cols[len(differenced):]):
        col = active.index(j)
        J[:, col] = _rounding_free(J[:, col], wide / 10)
    J = _seen(J)
    scale = _scale(problem)
    m, n = J.shape
    rss = float(f0 @ f0) * scale ** 2
    rms = math.sqrt(rss / max(m, 1))
    s = max(math.sqrt(rss / max(m - n, 1)), NOISE_FLOOR * scale)
    return _covariance(J * scale, s), rms, s     # J * scale: m per unit log-parameter


def _covariance(J: np.ndarray, s: float) -> np.ndarray:
    """s^2 (J^T J)^-1 of a residual with standard deviation s, through the SVD.

    A direction the data does not see (no singular value to speak of) has an infinite
    variance, never the zero a pseudo-inverse would give.
    """
    _, sv, vt = np.linalg.svd(J, full_matrices=False)
    seen = sv > BLIND * max(float(sv.max()), 1e-300)
    cov = s ** 2 * (vt[seen].T / sv[seen] ** 2) @ vt[seen]
    blind = (np.abs(vt[~seen]) > 1e-6).any(axis=0)
    cov[blind, :] = np.inf
    cov[:, blind] = np.inf
    return cov


def _rounding_free(near: np.ndarray, wide: np.ndarray) -> np.ndarray:
    """A sensitivity column over h, or zeros where it is rounding, not sensitivity.

    Rounding: the column over 10 h (``wide``, per h too) disagrees by more than half (a key in
    ``TIME_SCALE_KEYS`` moves every step of a run, and with them the run's rounding).
    """
    if np.linalg.norm(near - wide) > 0.5 * np.linalg.norm(wide):
        return np.zeros_like(near)
    return near


@dataclass
class _TimePoints:
    """What :func:`_time_points` finds: the points, and the time stage's start there."""

    #: Indices into ``t_ns`` of the points compared.
    index: np.ndarray
    #: The time residual at x and its Jacobian over FD_STEP['time'] (columns per parameter).
    residual: np.ndarray
    jacobian: np.ndarray
    #: Samples where the points continue on the other flank (the sensitivities restart
    #: there: :attr:`Problem.restarts`).
    restarts: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))


def _time_points(problem: Problem, x: np.ndarray, ev: _Evaluator) -> _TimePoints:
    """The time-domain points: windows in permanent contact that respond smoothly.

    A window counts when the measured signal stays beyond the fitted half backlash (plus
    ``CONTACT_MARGIN``) on one flank throughout -- no impact, so no coexisting impact and
    no-impact responses whose choice flips with a tiny change of the parameters -- and a
    relative change h of any one parameter changes the model there by at most
    ``SENSITIVITY_LIMIT * h`` times its largest value (no chaos, no jump: there the change grows
    to the size of the oscillation, about 1/h times more), linearly (its slopes over h and
    10 h agree within ``LINEARITY`` of its largest, along the parameters not in
    ``TIME_SCALE_KEYS``: at most 2 n + 1 runs for n parameters). The
    ``GUARD_WINDOWS`` windows after one that does not count are left out as well (the
    transient it leaves).
    Decimated evenly to at most ``MAX_TIME_POINTS``.

    The same runs give the time stage its start: the residual and Jacobian at x.
    """
    w = problem.windows
    h = FD_STEP['time']
    # One perturbation per parameter: a jump one direction crosses can hide in their sum.
    n = x.size
    linear = [j for j, key in enumerate(problem.keys) if key not in TIME_SCALE_KEYS]
    a, *moved = ev.signals([x] + [x + h * e for e in np.eye(n)]
                           + [x + 10 * h * np.eye(n)[j] for j in linear])
    none = _TimePoints(np.zeros(0, dtype=int), np.zeros(0), np.zeros((0, n)))
    if not all(np.all(np.isfinite(v)) for v in (a, *moved)):
        return none
    near, far = moved[:n], dict(zip(linear, moved[n:]))

    def per_window(ufunc: np.ufunc, v: np.ndarray) -> np.ndarray:
        return ufunc.reduceat(v[:w[-1]], w[:-1])

    phys = with_values(problem.base, problem.keys, np.exp(x))
    backlash = value_of(phys, 'backlash_half') * (1.0 + CONTACT_MARGIN)
    # Contact is judged on the DTE: measured, or (encoders: their zero is unknown) the
    # model's at x, which fits the measurement there.
    m = problem.measured if problem.quantity == 'dte' else problem.run(phys, 'dte')[0]
    drive = per_window(np.minimum, m) > backlash
    contact = drive | (per_window(np.maximum, m) < -backlash)
    size = per_window(np.maximum, np.abs(a))
    change = np.max([per_window(np.maximum, np.abs(b - a)) for b in near], axis=0)
    smooth = change <= SENSITIVITY_LIMIT * h * np.maximum(size, 1e-30)
    # ... and linearly: the slopes over h and 10 h agree (after a rattle a perturbation is
    # still amplified, and the fit's finite differences there would mislead it).
    # Judged on the window's largest slope: a parameter it hardly sees has a slope of the
    # size of the rounding, whose two estimates need not agree.
    # Only along the parameters that keep the time scale: omega_n follows the mean mesh
    # stiffness, and a run on another step carries other rounding, as large on a long run as
    # the slope of a 1e-6 change (measured on a 60 s run-up). The others see a rattle's
    # transient as well (measured on a torque reversal: ch and e_r[0] as khm1 does).
    slopes = [(far[j] - a) / 10 if j in far else near[j] - a for j in range(n)]
    scale = np.max([per_window(np.maximum, np.abs(sl)) for sl in slopes], axis=0)
    for j in linear:
        smooth &= per_window(np.maximum, np.abs((near[j] - a) - slopes[j])) <= LINEARITY * scale
    ok = contact & smooth
    bad = np.flatnonzero(~ok)
    for g in range(1, GUARD_WINDOWS + 1):
        ok[bad[bad + g < ok.size] + g] = False
    idx = np.concatenate([np.arange(w[i], w[i + 1]) for i in np.flatnonzero(ok)]
                         or [np.zeros(0, dtype=int)])
    restarts = _restarts(problem, x, ev, ok, drive, [(b - a) / h for b in near])
    step = max(1, int(math.ceil(idx.size / MAX_TIME_POINTS)))
    idx = idx[::step]
    if not idx.size:
        return none
    points = dataclasses.replace(problem, time_points=idx)
    target = _target(points, 'time')
    f0 = _residual(points, a, 'time', target)
    J = np.stack([(_residual(points, b, 'time', target) - f0) / h for b in near], axis=1)
    return _TimePoints(idx, f0, J, restarts)


def _restarts(problem: Problem, x: np.ndarray, ev: _Evaluator, ok: np.ndarray,
              drive: np.ndarray, differences: Sequence[np.ndarray]) -> np.ndarray:
    """The samples where the time stage's sensitivities restart (:attr:`Problem.restarts`).

    At the first window compared after windows left out when the loaded flank changed across
    them (a torque reversal: the pair rattles through the backlash), or when the
    sensitivities carried through them (run once at x) exceed there ``CHAOS_GROWTH`` times the
    slopes the points' ``differences`` (per parameter, over their step) see: the stretch
    left out was chaotic, and a linearisation through it grew where a difference saturates.
    """
    w = problem.windows
    kept = np.flatnonzero(ok)
    if not ev.exact or not kept.size:
        return np.zeros(0, dtype=np.int64)                  # differences: nothing carried
    starts = kept[np.diff(kept, prepend=-1) != 1]            # after windows left out
    before = np.full(starts.size, -1)
    before[starts != kept[0]] = kept[np.searchsorted(kept, starts[starts != kept[0]]) - 1]
    chosen = {int(k) for k, b in zip(starts, before) if b >= 0 and drive[k] != drive[b]}
    exact = problem.exact_columns(x)
    if exact and starts.size:
        chunks, parts, _ = ev.jacobian_parts(x, exact, [])
        if all(part is not None for part in parts):
            slopes = dict(zip([j for c in chunks for j in c],
                              [row for _, rows in parts for row in rows]))
            for k in starts:
                window = slice(int(w[k]), int(w[k + 1]))
                carried = max(float(np.abs(slopes[j][window]).max()) for j in exact)
                seen = max(float(np.abs(differences[j][window]).max()) for j in exact)
                if not carried <= CHAOS_GROWTH * seen:
                    chosen.add(int(k))
    grid = grid_after(problem.events, int(problem.snapshot['t0_ns']),
                      problem.config.sample_rate)
    return np.array([grid.first_at_or_after(int(problem.t_ns[w[k]])) - 1
                     for k in sorted(chosen)], dtype=np.int64)


def calibrate(problem: Problem, *, population: int = 8, generations: int = 25,
              workers: int = 1, executor: Any = None, seed: int = 0,
              stages: Sequence[str] = ('global', 'features', 'time'),
              progress: Callable[[str], None] | None = None,
              model_time: Callable[[float], None] | None = None,
              jacobian: str = 'exact') -> CalibrationResult:
    """Fit ``problem.keys`` to the measurement; see the module docstring for the method.

    Parameters
    ----------
    problem : Problem
        From :func:`problem_from`.
    population, generations : int
        Differential evolution of the global stage: ``population`` candidates per fitted
        parameter, at most ``generations`` generations (the recorded set is one candidate).
    workers : int
        Local processes: the candidates of a generation and the Jacobian's columns run on them.
    executor : dask.distributed.Client, optional
        Run on a Dask cluster instead (the problem is scattered once).
    seed : int
        Seed of the global stage (the fit is deterministic for a seed).
    stages : sequence of {'global', 'features', 'time'}
        The stages to run, in order: differential evolution on the order features within
        [p / SPREAD, p * SPREAD], least squares on them, least squares in the time domain.
    progress : callable, optional
        Called with one line per step done.
    model_time : callable, optional
        Called with the seconds of model time every batch of runs simulated (a progress bar
        over :func:`planned_seconds`).
    jacobian : {'exact', 'differences'}
        The time domain's Jacobians (its least squares and the standard errors): the model's
        forward sensitivities along the keys that have them (:meth:`Problem.exact_columns`;
        forward differences along the rest), or forward differences throughout.
    """
    if jacobian not in JACOBIANS:
        raise ParameterError('jacobian', jacobian, ' or '.join(JACOBIANS))
    say = progress or (lambda _line: None)
    keys = list(problem.keys)
    x_start = np.log([max(problem.value_of(k), 1e-300) for k in keys])
    for k, v in zip(keys, np.exp(x_start)):
        if not v > 0:
            raise ParameterError(display_key(k), v, 'a positive starting value to fit from')
    proxy = proxy_of(problem) if 'global' in stages else None
    problems = {'full': problem, **({'proxy': proxy} if proxy is not None else {})}
    pool = None
    if executor is None and workers > 1:
        ctx = multiprocessing.get_context('spawn')
        pool = ProcessPoolExecutor(max_workers=workers, mp_context=ctx,
                                   initializer=_init_worker, initargs=(problems,))
    try:
        ev = _Evaluator(problem, pool, executor, done=model_time, exact=jacobian == 'exact')
        x = x_start.copy()
        if 'global' in stages:
            gev = ev if proxy is None else _Evaluator(proxy, pool, executor, 'proxy',
                                                      done=model_time)
            x, cost = _global_stage(_smooth_windows(gev.problem, x_start, gev), x_start, gev,
                                    population, generations, seed)
            say('global stage (differential evolution on order features'
                + ('' if proxy is None else f' of a {_duration(proxy):.2g} s proxy run-up')
                + f'): cost {cost:.3g} after {gev.evaluations} runs; {_show(keys, x)}')
            ev.evaluations += gev.evaluations if gev is not ev else 0
        if 'features' in stages:
            x, cost = _least_squares(_smooth_windows(problem, x, ev), x, 'features', ev)
            say(f'order features: cost {cost:.3g}; {_show(keys, x)}')
        # Time-domain windows whose response is a smooth function of the parameters: where it
        # is chaotic or sits on a jump, a perturbation of 1e-7 grows to the size of the signal.
        points = _time_points(problem, x, ev)
        problem = dataclasses.replace(problem, time_points=points.index,
                                      restarts=points.restarts)
        kept = problem.time_points.size / max(problem.t_ns.size, 1)
        if problem.time_points.size < 16:
            stages = [st for st in stages if st != 'time']
            # The standard errors then come from every sample (decimated), honestly large.
            every = np.arange(problem.t_ns.size)
            problem = dataclasses.replace(problem, time_points=every[::max(
                1, int(math.ceil(every.size / MAX_TIME_POINTS)))])
            warnings_early = ['no window of the signal stays in contact and responds smoothly '
                              'to the parameters (impacts, chaos or jumps throughout): fitted on '
                              'order features only, to their accuracy']
        else:
            warnings_early = []
        say(f'time-domain points: {problem.time_points.size} ({100 * kept:.0f} % of the '
            'signal: in contact, responding smoothly)'
            + (f'; the sensitivities restart at {problem.restarts.size} of the stretches after '
               'those left out' if problem.restarts.size else ''))
        if 'time' in stages:
            # The points' Jacobian is differenced (it judges linearity); the model's own
            # sensitivities replace it where it has them.
            exact = ev.exact and bool(problem.exact_columns(x))
            x, cost = _least_squares(problem, x, 'time', ev,
                                     (points.residual, None if exact else points.jacobian))
            say(f'time domain: cost {cost:.3g}; {_show(keys, x)}')
        cov, rms, _ = _uncertainty(problem, x, ev, list(range(len(keys))))
    finally:
        if pool is not None:
            pool.shutdown()
    values = np.exp(x)
    diag = np.diag(cov)
    rel = np.where(np.isfinite(diag), np.sqrt(np.abs(diag)), np.inf)   # of log p: relative
    ident = rel <= IDENTIFIABLE_REL_SE
    blind = ~(rel <= NO_INFORMATION_REL_SE)
    warnings = list(warnings_early)
    params = []
    for j, key in enumerate(keys):
        start = float(math.exp(x_start[j]))
        if not ident[j]:
            warnings.append(
                f'{display_key(key)} is not determined by this data (relative standard error '
                + (f'{rel[j]:.3g}' if np.isfinite(rel[j]) else 'infinite: the signal does not '
                   'depend on it') + '); ' + (f'held at {start:.6g}' if blind[j] else
                                              f'the file keeps the best fit {values[j]:.6g}'))
        params.append(ParameterFit(display_key(key), start,
                                   float(values[j]) if ident[j] else None,
                                   float(values[j] * rel[j]) if ident[j] else None,
                                   bool(ident[j]), float(rel[j])))
    sub = cov[np.ix_(ident, ident)]
    d = np.sqrt(np.diag(sub))
    corr = sub / np.outer(d, d) if d.size else sub
    kept = [p.start if b else v for v, p, b in zip(values, params, blind)]
    return CalibrationResult(params, corr, rms, _scale(problem),
                             with_values(problem.base, keys, kept), ev.evaluations,
                             population * len(keys), warnings,
                             sensor_with(problem.sensor, keys, kept))
