"""The fit's stages: global search, smooth windows, Jacobians and the least squares.

The time domain's Jacobian is exact (forward sensitivities) or differenced.
"""

from __future__ import annotations

from collections.abc import Sequence
import dataclasses
import math
from typing import Any

import numpy as np

from gear_dynamics.offline.calibrate.problem import (
    feature_residual,
    Problem,
    stage_residual,
    stage_target,
    time_signal,
)
from gear_dynamics.offline.calibrate.tuning import (
    BLIND,
    FD_STEP,
    GUARD_WINDOWS,
    NOISE_FLOOR,
    ROUGH_STEP,
    SENSITIVITY_LIMIT,
    SPREAD,
    STEP_TOL,
    TRIM,
)
from gear_dynamics.offline.calibrate.workers import Evaluator


def smooth_windows(problem: Problem, x: np.ndarray, ev: Evaluator,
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
    target = stage_target(problem, 'features').copy()
    target[~keep] = np.nan
    return dataclasses.replace(problem, target_features=target)


def global_stage(problem: Problem, x_start: np.ndarray, ev: Evaluator, population: int,
                  generations: int, seed: int) -> tuple[np.ndarray, float]:
    """Differential evolution on the order features; returns (best x, its cost)."""
    from scipy.optimize import differential_evolution
    target = stage_target(problem, 'features')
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


def step_in_errors(J: np.ndarray, f: np.ndarray,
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
    se = np.sqrt(np.abs(np.diag(covariance_of(J, s))))

    def largest(v: np.ndarray) -> float:
        with np.errstate(divide='ignore', invalid='ignore'):
            return float(np.where(v == 0.0, 0.0, np.abs(v) / se).max(initial=0.0))
    return largest(step), 0.0 if moved is None else largest(moved)


def negligible_step(J: np.ndarray, f: np.ndarray, moved: np.ndarray | None = None) -> bool:
    """Whether the time stage has arrived: the rest of the way is within the noise.

    The Gauss-Newton step is within ``STEP_TOL`` of every standard error; or within
    ``ROUGH_STEP`` of them while the last accepted step (``moved``) was within ``STEP_TOL``:
    the residual is rough on the scale of the step, Levenberg-Marquardt's steps are rejected
    and it creeps (on noise-free data, the rounding carried out of the chaotic stretches left
    out, about 1e-8 of the signal's energy; measured on a 60 s run-up).
    """
    ratio, crept = step_in_errors(J, f, moved)
    return ratio <= STEP_TOL or (moved is not None and ratio <= ROUGH_STEP
                                 and crept <= STEP_TOL)


def time_jacobian(problem: Problem, x: np.ndarray, f0: np.ndarray, ev: Evaluator,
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
        return time_jacobian(problem, x, f0, ev, h, exact=False)
    target = stage_target(problem, 'time')
    J = np.zeros((f0.size, n))
    for chunk, (_, slopes) in zip(chunks, parts):
        for j, slope in zip(chunk, slopes):
            J[:, j] = time_signal(problem, slope)   # linear: the residual's own derivative
    if not followable(problem, parts, J):
        return time_jacobian(problem, x, f0, ev, h, exact=False)
    for j, signal in zip(differenced, signals):
        J[:, j] = (stage_residual(problem, signal, 'time', target) - f0) / h
    return seen_columns(J), list(columns)


def followable(problem: Problem, parts: Sequence[Any], J: np.ndarray) -> bool:
    """Whether exact columns J (from the slope runs ``parts``) are the response's slopes.

    A linearisation carried through a chaotic stretch left out grows without bound (1e65 on
    the 1 s encoder run-up of the tests, from a wrong basin): beyond the points' smoothness
    limit (``SENSITIVITY_LIMIT`` times the signal there) it is not, and differences take over.
    """
    if not parts:
        return True
    size = np.abs(time_signal(problem, parts[0][0])).max(initial=0.0)
    return bool(np.abs(J).max(initial=0.0) <= SENSITIVITY_LIMIT * max(size, 1e-300))


def seen_columns(J: np.ndarray) -> np.ndarray:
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


def least_squares_stage(problem: Problem, x0: np.ndarray, stage: str, ev: Evaluator,
                   start: tuple[np.ndarray, np.ndarray | None] | None = None
                   ) -> tuple[np.ndarray, float, np.ndarray]:
    """One least-squares run of a stage from x0; returns (x, cost, the residual at x).

    ``start``: the residual at x0 and its Jacobian (None: to be computed), when the caller
    has them already (a round of runs fewer). The time stage's Jacobians are
    :func:`time_jacobian`'s (exact columns where the model has them); it also stops by
    ``STEP_TOL``.
    """
    from scipy.optimize import least_squares
    target = stage_target(problem, stage)
    h = FD_STEP[stage]
    cache: dict[bytes, np.ndarray] = {} if start is None else {x0.tobytes(): start[0]}
    last: list[np.ndarray] = []          # the last Jacobian
    points: list[np.ndarray] = []        # the accepted points
    blind: list[int] = []                # exact columns found zero

    def residuals(xs: list[np.ndarray]) -> list[np.ndarray]:
        if stage == 'features':
            return [feature_residual(f, target) for f in ev.features(xs)]
        return [stage_residual(problem, s, stage, target) for s in ev.signals(xs)]

    def fun(x: np.ndarray) -> np.ndarray:
        key = x.tobytes()
        if key not in cache:
            cache.clear()
            cache[key] = residuals([x])[0]
        return cache[key]

    def jac(x: np.ndarray) -> np.ndarray:
        f0 = fun(x)
        # Called at every accepted point: is the rest of the way within the noise?
        if stage == 'time' and last and negligible_step(last[0], f0,
                                                         x - points[-1] if points else None):
            raise _Converged(x)
        points.append(x.copy())
        if start is not None and start[1] is not None and not last and np.array_equal(x, x0):
            J = start[1]
        elif stage == 'time':
            J, exact = time_jacobian(problem, x, f0, ev, h, blind=blind)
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
        return done.z, 0.5 * float(r @ r), r
    return res.x, float(res.cost), np.asarray(res.fun)


def covariance_of(J: np.ndarray, s: float) -> np.ndarray:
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
