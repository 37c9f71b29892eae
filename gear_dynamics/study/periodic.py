"""Periodic orbits by shooting, their Floquet multipliers, and their continuation through folds.

A period-n orbit of (2.9) at mesh frequency omega_h is a state y0 at mesh phase phi = 0 that the
flow maps onto itself after tau = n T, T = 2 pi / omega_h. It is found by Newton's method on
F(y0) = Phi_nT(y0) - y0, whose Jacobian M - I comes from the monodromy matrix M = dPhi_nT / dy0,
integrated with the variational equations on the same fixed-step, switch-locating engine
(:mod:`gear_dynamics.model.variational`). The eigenvalues of M are the Floquet multipliers: the
orbit is stable when all 14 lie inside the unit circle. A real multiplier through +1 is a fold
(saddle-node), through -1 a period doubling, a complex pair through the unit circle a
Neimark-Sacker (torus) bifurcation. Grazing is where lambda_max or lambda_min of the orbit reaches
+-b: contact loss or back-side contact begins, the regime boundaries of the paper.

:func:`continue_branch` follows a branch in omega_h (or in any parameter key) by pseudo-arclength
continuation: it passes turning points, where a brute-force sweep jumps.

The torque ripple (f_1v at omega_T) must be absent or commensurate with n T for an orbit to be
periodic in this sense; the defaults have none.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
import math
from typing import Any

import numpy as np

from gear_dynamics.model import kernels as K
from gear_dynamics.model.engine import Engine, EngineState, new_stats, simulate, step_size
from gear_dynamics.model.faults import model_period
from gear_dynamics.model.gear_pair import MeshPhase, PackedModel
from gear_dynamics.model.params import DimensionlessParams
from gear_dynamics.model.steady_state import classify_regime, Regime
from gear_dynamics.model.validation import ParameterError
from gear_dynamics.model.variational import advance_with_jacobian

#: Steps per mesh period of the shooting integrator: RK4 error ~ (24 / 256)^4 of the default.
SHOOTING_STEPS = 256
#: |multiplier| within this of 1 counts as on the unit circle when classifying.
UNIT_TOL = 1e-6


class NoConvergence(RuntimeError):
    """Newton's method found no periodic orbit (the message says how far it got)."""


@dataclass
class PeriodicOrbit:
    """A periodic orbit and its stability.

    Attributes
    ----------
    omega_h : float
        Dimensionless mesh frequency.
    period_n : int
        Period in mesh periods (1, 2, 4, ...).
    y0 : numpy.ndarray
        The 14 states at mesh phase 0 (dimensionless: lengths in b).
    multipliers : numpy.ndarray
        The 14 Floquet multipliers (complex), largest modulus first.
    A : float
        Peak-to-peak lambda over the orbit, in b.
    lambda_min, lambda_max : float
        Extremes of lambda over the orbit, in b (refined between grid points).
    regime : Regime
        Impact regime of the orbit.
    iterations : int
        Newton iterations.
    residual : float
        max |Phi(y0) - y0| at the end.
    converged : bool
        The residual met the tolerance.
    monodromy : numpy.ndarray
        M = dPhi_nT / dy0 (14 x 14).
    value : float
        The continuation parameter's value (omega_h unless continuing in another key).
    """

    omega_h: float
    period_n: int
    y0: np.ndarray
    multipliers: np.ndarray
    A: float
    lambda_min: float
    lambda_max: float
    regime: Regime
    iterations: int
    residual: float
    converged: bool
    monodromy: np.ndarray = field(repr=False)
    value: float = math.nan

    @property
    def stable(self) -> bool:
        """All multipliers strictly inside the unit circle."""
        return bool(np.abs(self.multipliers).max() < 1.0)

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly summary (``multipliers`` as [re, im] pairs)."""
        return {'omega_h': self.omega_h, 'converged': self.converged, 'A': self.A,
                'lambda_min': self.lambda_min, 'lambda_max': self.lambda_max,
                'regime': self.regime.label, 'period_n': self.period_n,
                'multipliers': [[float(m.real), float(m.imag)] for m in self.multipliers],
                'stable': self.stable, 'iterations': self.iterations,
                'residual': self.residual}


def _check_orbit_args(omega_h: float, period_n: int, steps_per_period: int,
                      base: int = 1) -> None:
    """``base``: the model's own period (mesh periods, :func:`model_period`)."""
    if not (isinstance(omega_h, (int, float)) and math.isfinite(omega_h) and omega_h > 0):
        raise ParameterError('omega_h', omega_h, 'a number > 0')
    if isinstance(period_n, bool) or int(period_n) != period_n or not 1 <= period_n <= 64 * base:
        raise ParameterError('period_n', period_n, f'an integer from 1 to {64 * base}')
    if period_n % base:
        raise ParameterError('period_n', period_n,
                             f'a multiple of {base} mesh periods: the tooth faults repeat only '
                             'over that (one revolution of the faulty member, or the hunting '
                             'period lcm(Z1, Z2) with faults on both)')
    if isinstance(steps_per_period, bool) or int(steps_per_period) != steps_per_period \
            or not 8 <= steps_per_period <= 100_000:
        raise ParameterError('steps_per_period', steps_per_period, 'an integer from 8 to 100000')


def _clock(y0: np.ndarray, omega_h: float, b: float) -> np.ndarray:
    return np.array([0.0, 0.0, omega_h, float(MeshPhase.of(y0[K.Y_LAMBDA], b))])


def flow(model: PackedModel, y0: np.ndarray, omega_h: float, period_n: int = 1,
         steps_per_period: int = SHOOTING_STEPS,
         jacobian: bool = True) -> tuple[np.ndarray, np.ndarray | None]:
    """The state after n mesh periods from y0 at phase 0, and the monodromy matrix.

    Parameters
    ----------
    model : PackedModel
        The packed parameter set.
    y0 : numpy.ndarray
        14 states at mesh phase 0.
    omega_h : float
        Dimensionless mesh frequency.
    period_n : int
        Mesh periods.
    steps_per_period : int
        Fixed steps per mesh period.
    jacobian : bool
        Also integrate the variational equations (M = dPhi / dy0), else return None for it.
    """
    y = np.array(y0, dtype=float)
    clock = _clock(y, omega_h, model.params.b)
    h = step_size(omega_h, steps_per_period)
    n = period_n * steps_per_period
    if not jacobian:
        Engine(model).advance(EngineState(y, clock), h, n)
        return y, None
    phi = np.eye(K.N_STATE)
    advance_with_jacobian(y, clock, h, n, model.arrays, phi)
    return y, phi


def _extremes(model: PackedModel, y0: np.ndarray, omega_h: float, period_n: int,
              steps_per_period: int) -> tuple[float, float]:
    state = EngineState(np.array(y0, dtype=float), _clock(y0, omega_h, model.params.b))
    stats = new_stats()
    Engine(model).advance(state, step_size(omega_h, steps_per_period), period_n * steps_per_period,
                          stats=stats)
    return float(stats[K.S_MIN]), float(stats[K.S_MAX])


def orbit_at(model: PackedModel, y0: np.ndarray, omega_h: float, period_n: int,
             steps_per_period: int, iterations: int, residual: float, converged: bool,
             monodromy: np.ndarray, value: float | None = None) -> PeriodicOrbit:
    """A :class:`PeriodicOrbit` from a converged state and its monodromy matrix."""
    mult = np.linalg.eigvals(monodromy)
    mult = mult[np.argsort(-np.abs(mult), kind='stable')]
    lo, hi = _extremes(model, y0, omega_h, period_n, steps_per_period)
    p = model.params
    return PeriodicOrbit(omega_h, period_n, np.array(y0, dtype=float), mult, hi - lo, lo, hi,
                         classify_regime(lo, hi, p.b, p.f_1m), iterations, residual, converged,
                         monodromy, omega_h if value is None else value)


def initial_state(params: DimensionlessParams, omega_h: float, *, transient_periods: int = 300,
                  from_sweep: str | None = None, sweep_start: float | None = None,
                  sweep_step: float = 0.005) -> np.ndarray:
    """A start for Newton: the state at phase 0 after a brute-force transient.

    Parameters
    ----------
    params : DimensionlessParams
        The model.
    omega_h : float
        Target mesh frequency.
    transient_periods : int
        Mesh periods run at each frequency.
    from_sweep : {'up', 'down'}, optional
        Reach omega_h by a continuation sweep (from 0.5 up or from 1.5 down, or from
        ``sweep_start``), so that the orbit is the one that sweep lands on; else from the static
        equilibrium at omega_h.
    """
    return _transient(params, omega_h, transient_periods, from_sweep, sweep_start,
                      sweep_step)[0]


def _transient(params: DimensionlessParams, omega_h: float, transient_periods: int,
               from_sweep: str | None, sweep_start: float | None,
               sweep_step: float) -> tuple[np.ndarray, int | None]:
    """The start state and the period the brute-force run settled to (None: not periodic)."""
    if from_sweep is None:
        r = simulate(params, omega_h, transient_periods=transient_periods, periods=32)
        return _at_phase_zero(r), r.summary.period
    if from_sweep not in ('up', 'down'):
        raise ParameterError('from_sweep', from_sweep, "'up' or 'down'")
    start = sweep_start if sweep_start is not None else (0.5 if from_sweep == 'up' else 1.5)
    n = max(2, int(round(abs(omega_h - start) / sweep_step)) + 1)
    state = None
    for w in np.linspace(start, omega_h, n):
        state = simulate(params, float(w), transient_periods=transient_periods // 3 or 1,
                         periods=1, state=state).final
    r = simulate(params, omega_h, transient_periods=transient_periods, periods=32, state=state)
    return _at_phase_zero(r), r.summary.period


def _at_phase_zero(r: Any) -> np.ndarray:
    """The final state of a run of whole mesh periods (its mesh phase is 0 mod 2 pi)."""
    return r.final.y.copy()


def shoot(params: DimensionlessParams | PackedModel, omega_h: float,
          y0: np.ndarray | None = None, *, period_n: int | None = 1,
          steps_per_period: int = SHOOTING_STEPS, tol: float = 1e-10, max_iter: int = 40,
          transient_periods: int = 300) -> PeriodicOrbit:
    """Find the period-n orbit near y0 by Newton's method on Phi_nT(y0) - y0.

    Parameters
    ----------
    params : DimensionlessParams or PackedModel
        The model.
    omega_h : float
        Dimensionless mesh frequency omega_h (period T = 2 pi / omega_h in tau).
    y0 : numpy.ndarray, optional
        Start (14 states at mesh phase 0); default: after ``transient_periods`` brute-force
        periods from the static equilibrium.
    period_n : int or None
        Period in mesh periods; None: the period the brute-force transient settled to (1 if it
        is not periodic), which needs the default start.
    steps_per_period : int
        Fixed steps per mesh period (the shooting integrator's accuracy).
    tol : float
        Newton stops when max |Phi(y0) - y0| <= tol max(1, max |y0|).
    max_iter : int
        Newton iterations allowed.

    Raises
    ------
    NoConvergence
        When Newton does not meet the tolerance (a chaotic or quasi-periodic response, or a
        poor start).
    """
    model = params if isinstance(params, PackedModel) else PackedModel.from_params(params)
    geo = model.params.geometry
    base = model_period(model.params.faults, geo.z1, geo.z2)
    _check_orbit_args(omega_h, period_n or base, steps_per_period, base)
    if y0 is None:
        y0, detected = _transient(model.params, omega_h, transient_periods, None, None, 0.0)
        # A faulty pair repeats over its own period, not one found once per mesh period.
        period_n = period_n or (detected or 1 if base == 1 else base)
    elif period_n is None:
        raise ParameterError('period_n', period_n, 'an integer when a start state is given')
    y = np.array(y0, dtype=float)
    best = math.inf
    for it in range(1, max_iter + 1):
        yT, M = flow(model, y, omega_h, period_n, steps_per_period)
        r = yT - y
        res = float(np.abs(r).max())
        if not math.isfinite(res):
            raise NoConvergence(f'omega_h = {omega_h:g}: the flow diverged after {it} '
                                'Newton iterations')
        if res <= tol * max(1.0, float(np.abs(y).max())):
            return orbit_at(model, y, omega_h, period_n, steps_per_period, it, res, True, M)
        J = M - np.eye(K.N_STATE)
        if np.linalg.cond(J) > 1e14:
            raise NoConvergence(f'omega_h = {omega_h:g}, period {period_n}: a multiplier at +1 '
                                '(a fold, or free flight with no restoring force on lambda for a '
                                'whole period: try another period_n)')
        dy = np.linalg.solve(J, -r)
        # Damped Newton: halve the step while the residual grows (a nonsmooth flow).
        step = 1.0
        for _ in range(12):
            trial = y + step * dy
            rt = np.abs(flow(model, trial, omega_h, period_n, steps_per_period,
                             jacobian=False)[0] - trial).max()
            if math.isfinite(rt) and rt < res:
                break
            step *= 0.5
        y = trial
        best = min(best, res)
    raise NoConvergence(f'omega_h = {omega_h:g}: Newton did not converge in {max_iter} '
                        f'iterations (best residual {best:.2e}; period {period_n} may be wrong, '
                        'or the response is not periodic)')


# ----------------------------------------------------------------------------- continuation


@dataclass
class Bifurcation:
    """A change along a branch, located between two continuation points.

    Attributes
    ----------
    kind : {'fold', 'period_doubling', 'neimark_sacker', 'grazing'}
        What changes: a real multiplier through +1, through -1, a complex pair through the unit
        circle, or the orbit touching |lambda| = b (contact loss or back-side contact).
    value : float
        Where (the continuation parameter), interpolated between the two points.
    index : int
        The branch point after which it lies.
    detail : str
        For grazing: which boundary and the regimes either side.
    """

    kind: str
    value: float
    index: int
    detail: str = ''

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly."""
        return {'kind': self.kind, 'value': self.value, 'index': self.index,
                'detail': self.detail}


@dataclass
class Branch:
    """A continued branch of periodic orbits.

    Attributes
    ----------
    key : str
        The continuation parameter ('omega_h' or a parameter key).
    points : list of PeriodicOrbit
        In arclength order.
    bifurcations : list of Bifurcation
        Detected between consecutive points.
    stopped : str
        Why the continuation ended.
    """

    key: str
    points: list[PeriodicOrbit]
    bifurcations: list[Bifurcation]
    stopped: str = ''
    params: DimensionlessParams | None = field(default=None, repr=False)
    steps_per_period: int = SHOOTING_STEPS

    def params_at(self, value: float) -> DimensionlessParams:
        """The parameter set at a value of the continuation parameter."""
        assert self.params is not None
        return self.params if self.key == 'omega_h' else self.params.replace(
            **{self.key: value})

    def rows(self) -> list[dict[str, Any]]:
        """One row per point (for CSV): value, omega_h, A, extremes, regime, stability."""
        return [{self.key: p.value, 'omega_h': p.omega_h, 'period_n': p.period_n, 'A': p.A,
                 'lambda_min': p.lambda_min, 'lambda_max': p.lambda_max,
                 'regime': p.regime.label, 'stable': p.stable,
                 'max_abs_multiplier': float(np.abs(p.multipliers).max())}
                for p in self.points]


def _signature(mult: np.ndarray) -> tuple[int, int, int]:
    """(real multipliers > 1, real multipliers < -1, all multipliers outside the unit circle)."""
    real = np.abs(mult.imag) <= 1e-9 * np.maximum(1.0, np.abs(mult))
    out = np.abs(mult) > 1.0 + UNIT_TOL
    return (int(np.sum(real & out & (mult.real > 0))), int(np.sum(real & out & (mult.real < 0))),
            int(np.sum(out)))


class _Problem:
    """F(y0, value) = Phi(y0) - y0 for a continuation in omega_h or in a parameter key."""

    def __init__(self, params: DimensionlessParams, key: str, omega_h: float, period_n: int,
                 steps_per_period: int) -> None:
        self.params, self.key, self.omega_h = params, key, omega_h
        self.period_n, self.steps = period_n, steps_per_period
        self._models: dict[float, PackedModel] = {}
        self._fixed = PackedModel.from_params(params)

    def model(self, value: float) -> tuple[PackedModel, float]:
        if self.key == 'omega_h':
            return self._fixed, value
        if value not in self._models:
            if len(self._models) > 8:
                self._models.clear()
            self._models[value] = PackedModel.from_params(
                self.params.replace(**{self.key: value}))
        return self._models[value], self.omega_h

    def residual(self, y: np.ndarray, value: float,
                 jacobian: bool = True) -> tuple[np.ndarray, np.ndarray | None]:
        model, w = self.model(value)
        yT, M = flow(model, y, w, self.period_n, self.steps, jacobian)
        return yT - y, (None if M is None else M - np.eye(K.N_STATE))

    def d_value(self, y: np.ndarray, value: float,
                at: np.ndarray | None = None) -> np.ndarray:
        """dF/d(value) by differences.

        Forward from ``at`` = F(y, value) when given (one flow: the corrector and the tangent
        need no more), else central.
        """
        d = 1e-7 * max(1.0, abs(value))
        if at is not None:
            return (self.residual(y, value + d, False)[0] - at) / d
        return (self.residual(y, value + d, False)[0]
                - self.residual(y, value - d, False)[0]) / (2 * d)

    def orbit(self, y: np.ndarray, value: float, M: np.ndarray, iterations: int,
              residual: float) -> PeriodicOrbit:
        model, w = self.model(value)
        return orbit_at(model, y, w, self.period_n, self.steps, iterations, residual, True,
                        M + np.eye(K.N_STATE), value)


def _tangent(J: np.ndarray, previous: np.ndarray | None) -> np.ndarray:
    """Unit null vector of the 14 x 15 Jacobian [F_y F_value], oriented along ``previous``."""
    _, _, vh = np.linalg.svd(J)
    t = vh[-1]
    if previous is not None and float(t @ previous) < 0:
        t = -t
    elif previous is None and t[-1] < 0:
        t = -t
    return t / np.linalg.norm(t)


def continue_branch(params: DimensionlessParams, start: float, stop: float, *,
                    key: str = 'omega_h', omega_h: float | None = None,
                    y0: np.ndarray | None = None, period_n: int = 1,
                    steps_per_period: int = SHOOTING_STEPS, ds: float = 0.02,
                    ds_min: float = 1e-5, ds_max: float = 0.1, max_points: int = 2000,
                    tol: float = 1e-9, bounds: tuple[float, float] | None = None,
                    progress: Callable[[int], None] | None = None) -> Branch:
    """Follow a branch of period-n orbits from ``start`` towards ``stop`` by pseudo-arclength.

    Parameters
    ----------
    params : DimensionlessParams
        The model.
    start, stop : float
        Range of the continuation parameter (omega_h, or the value of ``key``).
    key : str
        'omega_h' or a DimensionlessParams key (then ``omega_h`` is held fixed).
    omega_h : float, optional
        The fixed mesh frequency when ``key`` is not 'omega_h'.
    y0 : numpy.ndarray, optional
        A start near the orbit at ``start`` (default: a brute-force transient there).
    period_n : int
        Period of the branch in mesh periods.
    steps_per_period : int
        Fixed steps per mesh period of the shooting integrator.
    ds, ds_min, ds_max : float
        Initial, smallest and largest arclength step (in the joint space of the 14 states, in
        b, and the parameter).
    max_points : int
        Stop after this many points.
    tol : float
        Corrector tolerance on max |Phi(y0) - y0|.
    bounds : (lo, hi), optional
        Where the branch may go (default: between start and stop); it starts towards stop.
    progress : callable, optional
        Called with 1 per point found.

    Returns
    -------
    Branch
        The points, with folds, period doublings, Neimark-Sacker and grazing points located
        between them. The branch leaves the range either end, or stops with a reason.
    """
    if key == 'omega_h':
        omega_fixed = start
    else:
        if omega_h is None:
            raise ParameterError('omega_h', omega_h, 'a mesh frequency, to continue in ' + key)
        params.replace(**{key: start})          # a clear error for an unknown key
        omega_fixed = omega_h
    problem = _Problem(params, key, omega_fixed, period_n, steps_per_period)
    first_model, w0 = problem.model(start)
    first = shoot(first_model, w0, y0 if y0 is not None else initial_state(
        first_model.params, w0), period_n=period_n, steps_per_period=steps_per_period,
        tol=tol)
    first.value = start
    points = [first]
    x = np.append(first.y0, start)
    direction = 1.0 if stop >= start else -1.0
    J = np.column_stack([first.monodromy - np.eye(K.N_STATE), problem.d_value(first.y0, start)])
    t = _tangent(J, None)
    if t[-1] * direction < 0:
        t = -t
    lo, hi = bounds if bounds is not None else (min(start, stop), max(start, stop))
    stopped = f'reached {stop:g}'
    while len(points) < max_points:
        accepted = False
        while ds >= ds_min:
            xp = x + ds * t
            xc = xp.copy()
            ok = False
            it = 0
            Fp = None
            while it < 8:
                it += 1
                r, Fy = problem.residual(xc[:-1], xc[-1])
                res = float(np.abs(r).max())
                if not math.isfinite(res):
                    break
                if res <= tol * max(1.0, float(np.abs(xc[:-1]).max())):
                    ok = True
                    break
                Fp = problem.d_value(xc[:-1], xc[-1], at=r)
                A = np.vstack([np.column_stack([Fy, Fp]), t])
                rhs = -np.append(r, t @ (xc - xp))
                try:
                    xc = xc + np.linalg.solve(A, rhs)
                except np.linalg.LinAlgError:
                    break
            if ok:
                accepted = True
                break
            ds *= 0.5
        if not accepted:
            stopped = f'step below {ds_min:g} at {x[-1]:g} (corrector failed)'
            break
        if Fp is None:                # converged at once: no derivative from the corrector
            Fp = problem.d_value(xc[:-1], xc[-1], at=r)
        t_new = _tangent(np.column_stack([Fy, Fp]), t)   # F_value of the last iterate suffices
        orbit = problem.orbit(xc[:-1], float(xc[-1]), Fy, it, res)
        points.append(orbit)
        if progress is not None:
            progress(1)
        x, t = xc, t_new
        ds = min(ds_max, ds * (1.5 if it <= 3 else 1.0 if it <= 5 else 0.7))
        if not lo <= x[-1] <= hi:
            stopped = f'left the range at {x[-1]:g}'
            break
    else:
        stopped = f'{max_points} points'
    return Branch(key, points, detect_bifurcations(points, problem.params.b), stopped, params,
                  steps_per_period)


def detect_bifurcations(points: Sequence[PeriodicOrbit], b: float) -> list[Bifurcation]:
    """Folds, period doublings, Neimark-Sacker and grazing points between consecutive points."""
    found = []
    for i in range(len(points) - 1):
        p, q = points[i], points[i + 1]
        sp, sq = _signature(p.multipliers), _signature(q.multipliers)

        def where(f0: float, f1: float, v0: float = p.value, v1: float = q.value) -> float:
            s = f0 / (f0 - f1) if f0 != f1 else 0.5
            return v0 + min(max(s, 0.0), 1.0) * (v1 - v0)

        # A real multiplier through +1 (-1) changes the parity of the real ones beyond +1 (-1);
        # two real ones merging into a complex pair outside the circle changes it by two.
        fold = (sp[0] - sq[0]) % 2 == 1
        doubling = (sp[1] - sq[1]) % 2 == 1
        if fold:
            found.append(Bifurcation('fold', where(_margin(p.multipliers, 1.0),
                                                   _margin(q.multipliers, 1.0)), i))
        if doubling:
            found.append(Bifurcation('period_doubling', where(_margin(p.multipliers, -1.0),
                                                              _margin(q.multipliers, -1.0)), i))
        # What the real crossings do not explain went through the circle as a complex pair.
        if abs(sq[2] - sp[2]) > int(fold) + int(doubling):
            found.append(Bifurcation('neimark_sacker', where(
                _complex_radius(p.multipliers) - 1.0, _complex_radius(q.multipliers) - 1.0), i))
        for level, name in ((b, '+b'), (-b, '-b')):
            for attr in ('lambda_min', 'lambda_max'):
                f0, f1 = getattr(p, attr) - level, getattr(q, attr) - level
                if f0 * f1 < 0:
                    found.append(Bifurcation('grazing', where(f0, f1), i,
                                             f'{attr} crosses {name}: {p.regime.label} -> '
                                             f'{q.regime.label}'))
    return found


def _margin(mult: np.ndarray, target: float) -> float:
    """|mu| - 1 of the multiplier nearest ``target``: zero where it crosses the circle there."""
    return float(np.abs(mult[np.argmin(np.abs(mult - target))]) - 1.0)


def _complex_radius(mult: np.ndarray) -> float:
    cplx = mult[np.abs(mult.imag) > 1e-9 * np.maximum(1.0, np.abs(mult))]
    return float(np.abs(cplx).max()) if cplx.size else math.nan


def switch_to_doubled(branch: Branch, bif: Bifurcation, *, eps: float = 0.05,
                      tol: float = 1e-9) -> PeriodicOrbit:
    """The period-2n orbit born at a period doubling of ``branch``, by branch switching.

    Starts Newton for period 2n just past the doubling (where the period-n orbit is unstable)
    from the period-n orbit plus ``eps`` times the eigenvector of the multiplier near -1.
    """
    if bif.kind != 'period_doubling':
        raise ParameterError('bifurcation', bif.kind, "a 'period_doubling'")
    after = branch.points[bif.index + 1]
    vals, vecs = np.linalg.eig(after.monodromy)
    v = np.real(vecs[:, int(np.argmin(np.abs(vals + 1.0)))])
    v /= np.abs(v).max()
    model = PackedModel.from_params(branch.params_at(after.value))
    errors = []
    for sign in (1.0, -1.0):
        try:
            orbit = shoot(model, after.omega_h, after.y0 + sign * eps * v,
                          period_n=2 * after.period_n, steps_per_period=branch.steps_per_period,
                          tol=tol)
        except NoConvergence as e:
            errors.append(str(e))
            continue
        # Newton may fall back onto the period-n orbit (run twice): that is not the new branch.
        if np.abs(orbit.y0 - after.y0).max() > 1e-6 * max(1.0, np.abs(after.y0).max()):
            orbit.value = after.value
            return orbit
        errors.append(f'sign {sign:+g}: back on the period-{after.period_n} orbit')
    raise NoConvergence('no period-doubled orbit found: ' + '; '.join(errors))


def branch_family(params: DimensionlessParams, start: float, stop: float, *,
                  key: str = 'omega_h', omega_h: float | None = None, period_n: int = 1,
                  steps_per_period: int = SHOOTING_STEPS, ds_max: float = 0.02,
                  switch: bool = True, warn: Callable[[str], None] | None = None) -> list[Branch]:
    """A branch from ``start`` and, with ``switch``, the period-doubled branches born on it.

    Each doubled branch is followed over the whole range [start, stop] (both ways from its
    birth), so that it ends where it folds, doubles again or leaves the range. ``warn`` receives
    a line for each doubling where no new orbit was found.
    """
    kw = dict(key=key, omega_h=omega_h, steps_per_period=steps_per_period,
              ds=min(0.02, ds_max), ds_max=ds_max, bounds=(min(start, stop), max(start, stop)))
    first = continue_branch(params, start, stop, period_n=period_n, **kw)
    family = [first]
    for bif in first.bifurcations if switch else ():
        if bif.kind != 'period_doubling':
            continue
        try:
            born = switch_to_doubled(first, bif)
        except NoConvergence as e:
            if warn is not None:
                warn(f'{key} = {bif.value:.6g}: {e}')
            continue
        try:
            family.append(continue_branch(params, born.value, stop, y0=born.y0,
                                          period_n=born.period_n, **kw))
        except NoConvergence as e:
            if warn is not None:
                warn(f'{key} = {bif.value:.6g}: {e}')
    return family
