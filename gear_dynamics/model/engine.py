"""Integrators over the packed model: the compiled fixed-step engine and the adaptive reference.

* :class:`Engine` steps the compiled kernels on a fixed grid (RK4, or Butcher's sixth-order
  method, with flank-switch location). The real-time node and the sweeps use it.
* :func:`simulate_reference` integrates the same equations with scipy's DOP853 at tight
  tolerance, stopping at every flank switch (event location) and restarting in the new region.

:func:`simulate` runs either to a steady state from MODEL.md's default initial condition and
summarises it (:class:`gear_dynamics.model.steady_state.SteadyState`).
"""

from __future__ import annotations

from dataclasses import dataclass
import math
import time

import numpy as np

from gear_dynamics.model import kernels as K
from gear_dynamics.model.faults import model_period
from gear_dynamics.model.gear_pair import equilibrium, LAMBDA, LAMBDA_DOT, MeshPhase, PackedModel
from gear_dynamics.model.params import DimensionlessParams
from gear_dynamics.model.steady_state import SteadyState, summarize
from gear_dynamics.model.validation import ParameterError

#: Fixed steps per mesh period of the offline tools: the cheapest that meets the 0.5 % target on A
#: with margin. Measured against the tight reference (test_accuracy): 2.4e-4 (no impact),
#: 1.3e-4 (single-sided), 2.0e-3 (double-sided) relative error in A, regimes identical.
DEFAULT_STEPS_PER_PERIOD = 24

#: The fixed-step schemes: name -> order (the kernels' ``order``).
SCHEMES = {'rk4': 4, 'rk6': 6}

#: How :func:`simulate` integrates: fixed-step RK4 (``fixed``), fixed-step sixth order (``rk6``:
#: seven stages per step, so about the cost of RK4 at 1.75x the steps, and far more accurate
#: where the response is smooth), or the adaptive reference.
METHODS = ('fixed', 'rk6', 'reference')


@dataclass
class EngineState:
    """Mutable integrator state: the 14 states and the clock (tau, phase, omega_h, region).

    Attributes
    ----------
    y : numpy.ndarray
        x1, y1, z1, x2, y2, z2, lambda and their tau-derivatives (dimensionless).
    clock : numpy.ndarray
        tau, mesh phase phi (rad), omega_h = dphi/dtau, mesh phase region (-1, 0, 1).
    """

    y: np.ndarray
    clock: np.ndarray

    @classmethod
    def at_rest(cls, params: DimensionlessParams, omega_h: float, *, tau: float = 0.0,
                phase: float = 0.0, f_1m: float | None = None) -> EngineState:
        """Static equilibrium under the mean load (MODEL.md's default initial condition)."""
        y = equilibrium(params, f_1m)
        clock = np.array([tau, phase, omega_h, float(MeshPhase.of(y[LAMBDA], params.b))])
        return cls(y, clock)

    def copy(self) -> EngineState:
        """An independent copy."""
        return EngineState(self.y.copy(), self.clock.copy())

    @property
    def tau(self) -> float:
        """Dimensionless time tau = omega_n t."""
        return float(self.clock[K.C_TAU])

    @property
    def phase(self) -> float:
        """Mesh phase phi, rad."""
        return float(self.clock[K.C_PHASE])

    @property
    def omega_h(self) -> float:
        """Dimensionless mesh frequency omega_h = dphi/dtau."""
        return float(self.clock[K.C_OMEGA])

    @property
    def contact(self) -> MeshPhase:
        """Which flank the integrator is on (the mesh phase *angle* is :attr:`phase`)."""
        return MeshPhase(int(self.clock[K.C_REGION]))

    def is_finite(self) -> bool:
        """True if every state and clock entry is finite."""
        return bool(K.all_finite(self.y, self.clock))


def new_stats() -> np.ndarray:
    """An empty stats accumulator for :meth:`Engine.advance` (min, max, sum, count, switches)."""
    s = np.zeros(K.N_STATS)
    s[K.S_MIN] = np.inf
    s[K.S_MAX] = -np.inf
    return s


class Engine:
    """The compiled fixed-step integrator (flank-switch location) for one parameter set.

    Parameters
    ----------
    params : DimensionlessParams or PackedModel
        The model.
    scheme : {'rk4', 'rk6'}
        Classical RK4 (the default, and the real-time node's), or Butcher's seven-stage
        sixth-order method with extremes refined on the quintic Hermite. Both locate every
        flank switch inside a step and keep the fixed grid.
    """

    def __init__(self, params: DimensionlessParams | PackedModel, scheme: str = 'rk4') -> None:
        if scheme not in SCHEMES:
            raise ParameterError('scheme', scheme, 'one of ' + ', '.join(SCHEMES))
        self.model = params if isinstance(params, PackedModel) else PackedModel.from_params(params)
        self.scheme = scheme
        self.order = SCHEMES[scheme]

    @property
    def params(self) -> DimensionlessParams:
        """The dimensionless parameter set."""
        return self.model.params

    def advance(self, state: EngineState, h: float, n_steps: int, *, stride: int = 0,
                alpha: float = 0.0, stats: np.ndarray | None = None,
                out: np.ndarray | None = None) -> np.ndarray:
        """Advance ``state`` in place by ``n_steps`` steps of ``h`` (dimensionless time).

        Parameters
        ----------
        state : EngineState
            Advanced in place.
        h : float
            Step in tau, > 0.
        n_steps : int
            Number of steps.
        stride : int
            Record every ``stride``-th step (0 records nothing).
        alpha : float
            Mesh angular acceleration d(omega_h)/dtau over these steps (a speed ramp).
        stats : numpy.ndarray, optional
            Accumulator from :func:`new_stats`, updated in place.
        out : numpy.ndarray, optional
            Preallocated trace buffer of at least ``n_steps // stride`` rows.

        Returns
        -------
        numpy.ndarray
            Rows of (tau, phase, 14 states, P), one per recorded step.
        """
        rows = n_steps // stride if stride > 0 else 0
        if out is None or out.shape[0] < rows:
            out = np.empty((rows, K.TRACE_COLS))
        if stats is None:
            stats = new_stats()
        m = self.model
        n = K.advance(state.y, state.clock, float(alpha), float(h), int(n_steps),
                      max(int(stride), 1), m.arrays, out[:rows], stats, self.order)
        return out[:n]


@dataclass(frozen=True)
class KernelLoad:
    """How the compiled kernels became ready (see :func:`compile_kernels`).

    Attributes
    ----------
    seconds : float
        Wall time taken, s.
    from_cache : bool
        Loaded from numba's on-disk cache (False: compiled now, or the no-JIT switch is on).
    jit : bool
        Whether kernels are compiled at all (False under ``GEAR_DYNAMICS_NO_JIT=1``).
    """

    seconds: float
    from_cache: bool
    jit: bool


def compile_kernels() -> KernelLoad:
    """Make every kernel the engine calls ready: compile it, or load it from numba's disk cache.

    A real-time caller runs this before its time grid starts, so that no compilation lands in a
    timer callback. Idempotent: a later call costs one step and returns the first call's
    account (how the kernels became ready, and how long that took).
    """
    global _FIRST_LOAD
    if _FIRST_LOAD is not None:
        Engine(DimensionlessParams()).advance(EngineState.at_rest(DimensionlessParams(), 1.0),
                                              0.1, 1)
        return _FIRST_LOAD
    start = time.perf_counter()
    params = DimensionlessParams()
    state = EngineState.at_rest(params, 1.0)
    rows = Engine(params).advance(state, 0.1, 1, stride=1)
    state.is_finite()
    K.first_beyond(rows, K.T_LAMBDA, 1.0)
    stats = getattr(K.advance, 'stats', None)
    jit = stats is not None
    from_cache = bool(jit and stats.cache_hits and not stats.cache_misses)
    _FIRST_LOAD = KernelLoad(time.perf_counter() - start, from_cache, jit)
    return _FIRST_LOAD


_FIRST_LOAD: KernelLoad | None = None


@dataclass
class SimulationResult:
    """A steady-state run.

    Attributes
    ----------
    summary : SteadyState
        A, regime, lambda extremes and Poincare samples of the window.
    trace : numpy.ndarray or None
        (tau, x1, y1, z1, x2, y2, z2, lambda) rows over the window, if recorded.
    final : EngineState
        The state at the end (for continuation).
    """

    summary: SteadyState
    trace: np.ndarray | None
    final: EngineState


def _check_run(omega_h: float, transient_periods: int, periods: int,
               steps_per_period: int) -> None:
    if not (math.isfinite(omega_h) and 0.0 < omega_h <= 100.0):
        raise ParameterError('omega_h', omega_h, 'a finite number in (0, 100]')
    if transient_periods < 0:
        raise ParameterError('transient_periods', transient_periods, '>= 0')
    if periods < 1:
        raise ParameterError('periods', periods, '>= 1')
    if not 4 <= steps_per_period <= 100000:
        raise ParameterError('steps_per_period', steps_per_period, 'an integer from 4 to 100000')


def mesh_period(omega_h: float) -> float:
    """The mesh period T = 2 pi / omega_h in the dimensionless time tau."""
    return 2.0 * math.pi / omega_h


def step_size(omega_h: float, steps_per_period: int) -> float:
    """The fixed step h = 2 pi / (omega_h N) of N steps per mesh period (dimensionless time)."""
    return 2.0 * math.pi / (omega_h * steps_per_period)


def simulate(params: DimensionlessParams, omega_h: float, *, transient_periods: int = 300,
             periods: int = 100, method: str = 'fixed',
             steps_per_period: int = DEFAULT_STEPS_PER_PERIOD, state: EngineState | None = None,
             record: bool = False) -> SimulationResult:
    """Run to a steady state at one mesh frequency and summarise the last ``periods`` periods.

    Parameters
    ----------
    params : DimensionlessParams
        The model.
    omega_h : float
        Dimensionless mesh frequency omega_h = omega_mesh / omega_n.
    transient_periods : int
        Mesh periods discarded before the window.
    periods : int
        Mesh periods in the analysed window; for a faulty pair rounded up to whole periods of
        the faults (:func:`~gear_dynamics.model.faults.model_period`), at least 4 of them.
    method : {'fixed', 'rk6', 'reference'}
        Compiled fixed-step RK4, compiled fixed-step sixth order, or scipy DOP853 with event
        location.
    steps_per_period : int
        Fixed steps per mesh period (also the trace resolution of the reference).
    state : EngineState, optional
        Start here (continuation) instead of the static equilibrium; its omega_h is replaced.
    record : bool
        Keep the trace of the window.
    """
    _check_run(omega_h, transient_periods, periods, steps_per_period)
    if method not in METHODS:
        raise ParameterError('method', method, 'one of ' + ', '.join(METHODS))
    base = model_period(params.faults, params.geometry.z1, params.geometry.z2)
    if base > 1:                 # a Poincare section of several periods of the faults
        periods = max(4, -(-periods // base)) * base
    if state is None:
        state = EngineState.at_rest(params, omega_h)
    else:
        state = state.copy()
        state.clock[K.C_OMEGA] = omega_h
    if method == 'reference':
        return simulate_reference(params, omega_h, transient_periods=transient_periods,
                                  periods=periods, samples_per_period=steps_per_period,
                                  state=state, record=record)
    engine = Engine(params, 'rk6' if method == 'rk6' else 'rk4')
    h = step_size(omega_h, steps_per_period)
    engine.advance(state, h, transient_periods * steps_per_period)
    if not _bounded(state):
        return _diverged(params, omega_h, state, periods)
    stats = new_stats()
    n = periods * steps_per_period
    stride = 1 if record else steps_per_period
    rows = engine.advance(state, h, n, stride=stride, stats=stats)
    if not _bounded(state) or max(-stats[K.S_MIN], stats[K.S_MAX]) > DIVERGENCE_LIMIT:
        return _diverged(params, omega_h, state, periods)
    poincare = (rows[steps_per_period - 1::steps_per_period, K.T_LAMBDA] if record
                else rows[:, K.T_LAMBDA])
    summary = summarize(omega_h, params, stats[K.S_MIN], stats[K.S_MAX],
                        stats[K.S_SUM] / stats[K.S_COUNT], poincare, int(stats[K.S_SWITCHES]))
    trace = (np.column_stack([rows[:, K.T_TAU], rows[:, K.T_STATE:K.T_STATE + 7]]) if record
             else None)
    return SimulationResult(summary, trace, state)


#: |lambda| (in half backlashes) beyond which a steady state counts as unbounded.
DIVERGENCE_LIMIT = 1e6


def _bounded(state: EngineState) -> bool:
    return state.is_finite() and abs(state.y[LAMBDA]) < DIVERGENCE_LIMIT


def _diverged(params: DimensionlessParams, omega_h: float, state: EngineState,
              periods: int) -> SimulationResult:
    """Summarise a run whose response grew without bound (e.g. a parametric instability).

    A is inf, the extremes are NaN, and a continuation goes on from the equilibrium.
    """
    nan = float('nan')
    s = summarize(omega_h, params, nan, nan, nan, np.full(periods, nan))
    s.A = float('inf')
    s.diverged = True
    return SimulationResult(s, None, EngineState.at_rest(params, omega_h, tau=state.tau))


def simulate_reference(params: DimensionlessParams, omega_h: float, *,
                       transient_periods: int = 300, periods: int = 100,
                       samples_per_period: int = DEFAULT_STEPS_PER_PERIOD,
                       state: EngineState | None = None, record: bool = False,
                       rtol: float = 1e-11, atol: float = 1e-12) -> SimulationResult:
    """The adaptive reference: DOP853 at tight tolerance with event location at lambda = +-b.

    Each flank region is integrated with its own smooth formula until lambda crosses a boundary
    (a terminal event); the integration restarts there in the region the motion heads for. The
    extremes of lambda are refined on the dense output where d(lambda)/dtau changes sign.
    """
    from scipy.integrate import solve_ivp
    from scipy.optimize import brentq

    if state is None:
        state = EngineState.at_rest(params, omega_h)
    model = PackedModel.from_params(params)
    b = params.b
    tau0, phase0 = state.tau, state.phase
    period = mesh_period(omega_h)
    t_start = tau0 + transient_periods * period
    t_end = t_start + periods * period
    y = state.y.copy()
    region = int(state.clock[K.C_REGION])
    dy = np.empty(K.N_STATE)

    def fun(t: float, yy: np.ndarray, reg: int) -> np.ndarray:
        K.rhs(t, phase0 + omega_h * (t - tau0), omega_h, 0.0, yy, reg, model.arrays, dy)
        return dy.copy()

    def upper(t: float, yy: np.ndarray, reg: int) -> float:
        return yy[LAMBDA] - b

    def lower(t: float, yy: np.ndarray, reg: int) -> float:
        return yy[LAMBDA] + b

    upper.terminal = lower.terminal = True
    segments = []
    t = tau0
    switches = 0
    while t < t_end:
        # Only the boundaries of the current region can end it, in the outward direction.
        upper.direction = -1.0 if region == 1 else 1.0
        lower.direction = 1.0 if region == -1 else -1.0
        events = [upper] if region == 1 else [lower] if region == -1 else [upper, lower]
        sol = solve_ivp(fun, (t, t_end), y, method='DOP853', rtol=rtol, atol=atol, args=(region,),
                        events=events, dense_output=True)
        if sol.status == -1:
            raise RuntimeError(f'reference integration failed at tau = {t:g}: {sol.message}')
        if sol.t[-1] > t_start:
            segments.append((t, sol.t[-1], sol.sol))
        t = float(sol.t[-1])
        y = sol.y[:, -1].copy()
        if sol.status == 1 and t < t_end:
            switches += int(t >= t_start)
            level_up = any(len(te) for te, ev in zip(sol.t_events, events) if ev is upper)
            if level_up:
                region = 1 if y[LAMBDA_DOT] > 0 else 0
            else:
                region = 0 if y[LAMBDA_DOT] > 0 else -1

    def lam_at(tt: np.ndarray) -> np.ndarray:
        out = np.empty_like(tt)
        for (a, c, dense) in segments:
            sel = (tt >= a) & (tt <= c)
            if sel.any():
                out[sel] = dense(tt[sel])[LAMBDA]
        return out

    lo, hi = np.inf, -np.inf
    for (a, c, dense) in segments:
        a = max(a, t_start)
        if c <= a:
            continue
        n = max(8, int(math.ceil((c - a) / period * 256)))
        tt = np.linspace(a, c, n + 1)
        yy = dense(tt)
        lam, lamd = yy[LAMBDA], yy[LAMBDA_DOT]
        lo, hi = min(lo, lam.min()), max(hi, lam.max())
        for i in np.nonzero(np.sign(lamd[:-1]) * np.sign(lamd[1:]) < 0)[0]:
            tx = brentq(lambda s, d=dense: d(s)[LAMBDA_DOT], tt[i], tt[i + 1], xtol=1e-14)
            lx = float(dense(tx)[LAMBDA])
            lo, hi = min(lo, lx), max(hi, lx)
    grid = t_start + np.arange(1, periods * samples_per_period + 1) * (period / samples_per_period)
    grid[-1] = min(grid[-1], t_end)
    poincare = lam_at(grid[samples_per_period - 1::samples_per_period])
    lam_grid = lam_at(grid)
    summary = summarize(omega_h, params, lo, hi, float(lam_grid.mean()), poincare, switches)
    trace = None
    if record:
        trace = np.empty((grid.size, 8))
        trace[:, 0] = grid
        for (a, c, dense) in segments:
            sel = (grid >= a) & (grid <= c)
            if sel.any():
                trace[sel, 1:] = dense(grid[sel])[:7].T
    final = EngineState(y, np.array([t_end, phase0 + omega_h * (t_end - tau0), omega_h,
                                     float(region)]))
    return SimulationResult(summary, trace, final)
