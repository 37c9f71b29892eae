"""The calibration itself: the stages in order, the standard errors, the result.

What the data does not identify is reported, held at its start and the rest fitted again.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
import dataclasses
from dataclasses import dataclass, field
import math
import multiprocessing
from typing import Any

import numpy as np

from gear_dynamics.model.params import PhysicalParams
from gear_dynamics.model.validation import ParameterError
from gear_dynamics.offline.calibrate.problem import (
    Problem,
    proxy_of,
    signal_duration,
    signal_scale,
    stage_residual,
    stage_target,
    time_signal,
)
from gear_dynamics.offline.calibrate.stages import (
    covariance_of,
    followable,
    global_stage,
    least_squares_stage,
    seen_columns,
    smooth_windows,
)
from gear_dynamics.offline.calibrate.tuning import (
    CHAOS_GROWTH,
    CONTACT_MARGIN,
    FD_STEP,
    GUARD_WINDOWS,
    IDENTIFIABLE_REL_SE,
    JACOBIANS,
    LINEARITY,
    LOCAL_FIT,
    MAX_TIME_POINTS,
    NO_INFORMATION_REL_SE,
    NOISE_FLOOR,
    SEARCHES,
    SENSITIVITY_LIMIT,
    TIME_SCALE_KEYS,
)
from gear_dynamics.offline.calibrate.workers import (
    Evaluator,
    global_first,
    init_worker,
    planned_seconds,
)
from gear_dynamics.realtime.time_grid import grid_after
from gear_dynamics.sensors import Accelerometer
from gear_dynamics.settings.fit_keys import display_key, sensor_with, value_of, with_values
from gear_dynamics.tracking.estimator import lag_correlation, WHITE_CORRELATION


def _show(keys: Sequence[str], x: np.ndarray) -> str:
    return ', '.join(f'{k} {v:.6g}' for k, v in zip(keys, np.exp(x)))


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


def _uncertainty(problem: Problem, x: np.ndarray, ev: Evaluator,
                 active: list[int]) -> tuple[np.ndarray, float, float]:
    """(covariance of log-parameters of ``active``, rms residual m, s used).

    J is exact along the keys the model has sensitivities for (:func:`time_jacobian`),
    differenced along the others.
    """
    target = stage_target(problem, 'time')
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
                    J[:, active.index(j)] = time_signal(problem, slope)
            if followable(problem, parts, J):
                break
        exact = []                # a fault in the run, or chaos followed: differences
    f0 = stage_residual(problem, parts[0][0] if exact else sig.pop(0), 'time', target)
    cols = [(stage_residual(problem, s, 'time', target) - f0) / h for s in sig]
    for j, col in zip(differenced, cols):
        J[:, active.index(j)] = col
    for j, wide in zip(scaled, cols[len(differenced):]):
        col = active.index(j)
        J[:, col] = _rounding_free(J[:, col], wide / 10)
    J = seen_columns(J)
    scale = signal_scale(problem)
    m, n = J.shape
    rss = float(f0 @ f0) * scale ** 2
    rms = math.sqrt(rss / max(m, 1))
    s = max(math.sqrt(rss / max(m - n, 1)), NOISE_FLOOR * scale)
    return covariance_of(J * scale, s), rms, s     # J * scale: m per unit log-parameter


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


def _time_points(problem: Problem, x: np.ndarray, ev: Evaluator) -> _TimePoints:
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
    target = stage_target(points, 'time')
    f0 = stage_residual(points, a, 'time', target)
    J = np.stack([(stage_residual(points, b, 'time', target) - f0) / h for b in near], axis=1)
    return _TimePoints(idx, f0, J, restarts)


def _restarts(problem: Problem, x: np.ndarray, ev: Evaluator, ok: np.ndarray,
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


@dataclass(frozen=True)
class _Local:
    """Where the least squares ended: x, the problem with its time points, the warnings."""

    x: np.ndarray
    problem: Problem
    warnings: list[str]
    unexplained: float | None       # rms of the time residual over the signal's; None: none
    correlation: float | None       # the time residual's lag-1 autocorrelation (with it)

    @property
    def explains(self) -> bool:
        """True if the time domain's residual is the sensors' noise: small and white.

        At most ``LOCAL_FIT`` of the signal's rms, and a lag-1 autocorrelation within
        +-``WHITE_CORRELATION``: a wrong basin can leave little (four times the noise on the
        tests' 1 s run-up, khm1 9 % off: +0.65; 0.36 % of a noise-free 60 s run-up's rms,
        khm1 3 % off: -0.63), never white. (A noise-free twin's residual at the truth is
        rounding, not white either: the global stage runs, as it did before.)
        """
        return (self.unexplained is not None and self.unexplained <= LOCAL_FIT
                and abs(self.correlation) <= WHITE_CORRELATION)


def _local_stages(problem: Problem, x: np.ndarray, ev: Evaluator, stages: Sequence[str],
                  say: Callable[[str], None], keys: list[str]) -> _Local:
    """The order features' and the time domain's least squares from x (those in ``stages``)."""
    if 'features' in stages:
        x, cost, _ = least_squares_stage(smooth_windows(problem, x, ev), x, 'features', ev)
        say(f'order features: cost {cost:.3g}; {_show(keys, x)}')
    # Time-domain windows whose response is a smooth function of the parameters: where it
    # is chaotic or sits on a jump, a perturbation of 1e-7 grows to the size of the signal.
    points = _time_points(problem, x, ev)
    problem = dataclasses.replace(problem, time_points=points.index, restarts=points.restarts)
    kept = problem.time_points.size / max(problem.t_ns.size, 1)
    run_time = 'time' in stages
    warnings = []
    if problem.time_points.size < 16:
        run_time = False
        # The standard errors then come from every sample (decimated), honestly large.
        every = np.arange(problem.t_ns.size)
        problem = dataclasses.replace(problem, time_points=every[::max(
            1, int(math.ceil(every.size / MAX_TIME_POINTS)))])
        warnings.append('no window of the signal stays in contact and responds smoothly '
                        'to the parameters (impacts, chaos or jumps throughout): fitted on '
                        'order features only, to their accuracy')
    say(f'time-domain points: {problem.time_points.size} ({100 * kept:.0f} % of the '
        'signal: in contact, responding smoothly)'
        + (f'; the sensitivities restart at {problem.restarts.size} of the stretches after '
           'those left out' if problem.restarts.size else ''))
    unexplained = correlation = None
    if run_time:
        # The points' Jacobian is differenced (it judges linearity); the model's own
        # sensitivities replace it where it has them.
        exact = ev.exact and bool(problem.exact_columns(x))
        runs = ev.evaluations
        x, cost, r = least_squares_stage(problem, x, 'time', ev,
                                         (points.residual, None if exact else points.jacobian))
        # The residual is scaled by the signal's rms: this is the rms left over that.
        unexplained = math.sqrt(2 * cost / max(problem.time_points.size, 1))
        correlation = lag_correlation(r)
        say(f'time domain: cost {cost:.3g} ({unexplained:.3g} of the signal rms left, '
            f'lag-1 correlation {correlation:.2f}; {ev.evaluations - runs} runs); '
            f'{_show(keys, x)}')
    return _Local(x, problem, warnings, unexplained, correlation)


def calibrate(problem: Problem, *, population: int = 8, generations: int = 25,
              workers: int = 1, executor: Any = None, seed: int = 0,
              stages: Sequence[str] = ('global', 'features', 'time'),
              progress: Callable[[str], None] | None = None,
              model_time: Callable[[float], None] | None = None,
              jacobian: str = 'exact', search: str = 'fallback',
              replan: Callable[[float], None] | None = None) -> CalibrationResult:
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
        The stages that may run: differential evolution on the order features within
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
    search : {'fallback', 'first'}
        When the global stage runs. 'fallback': first where it is cheap against the least
        squares (:func:`global_first`), else the least squares start from the starting values
        and the global stage runs (then the least squares again from its best) only where their
        time-domain residual is not the noise (over ``LOCAL_FIT`` of the signal's rms, or a
        lag-1 autocorrelation beyond +-``WHITE_CORRELATION``), or where the time domain cannot
        judge (no window responds smoothly). 'first': the global stage first, always.
    replan : callable, optional
        Called with the new total of model time (s) when the global stage is added after the
        least squares: a progress bar's new total.
    """
    if jacobian not in JACOBIANS:
        raise ParameterError('jacobian', jacobian, ' or '.join(JACOBIANS))
    if search not in SEARCHES:
        raise ParameterError('search', search, ' or '.join(SEARCHES))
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
                                   initializer=init_worker, initargs=(problems,))
    try:
        ev = Evaluator(problem, pool, executor, done=model_time, exact=jacobian == 'exact')

        def global_search() -> np.ndarray:
            gev = ev if proxy is None else Evaluator(proxy, pool, executor, 'proxy',
                                                      done=model_time)
            x, cost = global_stage(smooth_windows(gev.problem, x_start, gev), x_start, gev,
                                    population, generations, seed)
            say('global stage (differential evolution on order features'
                + ('' if proxy is None else f' of a {signal_duration(proxy):.2g} s proxy run-up')
                + f'): cost {cost:.3g} after {gev.evaluations} runs; {_show(keys, x)}')
            ev.evaluations += gev.evaluations if gev is not ev else 0
            return x

        first = global_first(problem, population, generations, stages, search)
        local = _local_stages(problem, global_search() if first else x_start.copy(), ev,
                              stages, say, keys)
        if 'global' in stages and not first and not local.explains:
            say('the least squares from the start leave '
                + ('the fit unjudged (no time domain)' if local.unexplained is None else
                   f'{local.unexplained:.3g} of the signal rms unexplained, lag-1 correlation '
                   f'{local.correlation:.2f} (the noise: at most {LOCAL_FIT:g}, within '
                   f'+-{WHITE_CORRELATION:g})') + ': the global stage, then the least squares '
                'again')
            if replan is not None:       # the least squares done, the global stage and again
                replan(sum(planned_seconds(problem, population, generations, stages, way)
                           for way in SEARCHES))
            local = _local_stages(problem, global_search(), ev, stages, say, keys)
        x, problem, warnings_early = local.x, local.problem, local.warnings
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
    return CalibrationResult(params, corr, rms, signal_scale(problem),
                             with_values(problem.base, keys, kept), ev.evaluations,
                             population * len(keys), warnings,
                             sensor_with(problem.sensor, keys, kept))
