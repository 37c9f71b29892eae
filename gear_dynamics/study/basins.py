"""Basins of attraction where attractors coexist: which initial states end on which response.

A grid over two coordinates of the state (the others at the static equilibrium, the mesh phase
0) is run to steady state with the engine; each run is labelled by the attractor it reaches: a
periodic response is identified by its period and its Poincare samples (one per mesh period, up
to a cyclic shift), anything that is not periodic within the window gets the label 'not
periodic'. The fraction of initial states that end double-sided is a design number: how likely
rattle is at this operating point.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from concurrent.futures import Executor
from dataclasses import dataclass
import math
from typing import Any

import numpy as np

from gear_dynamics.model import kernels as K
from gear_dynamics.model.engine import DEFAULT_STEPS_PER_PERIOD, EngineState, simulate
from gear_dynamics.model.gear_pair import equilibrium, MeshPhase, STATE_NAMES
from gear_dynamics.model.params import DimensionlessParams
from gear_dynamics.model.steady_state import Regime
from gear_dynamics.model.validation import ParameterError
from gear_dynamics.study.sweep import default_workers, local_executor

#: Coordinates a basin grid can span: the 7 coordinates and their rates ('<name>_dot').
COORDINATES = STATE_NAMES + tuple(f'{n}_dot' for n in STATE_NAMES)
#: Poincare samples within this (in b) count as the same attractor.
MATCH_TOL = 1e-5


@dataclass(frozen=True)
class BasinRun:
    """Where one initial state ended: period (None if not periodic), regime, A, Poincare cycle."""

    period: int | None
    regime: Regime
    A: float
    cycle: tuple[float, ...]


def _index(name: str) -> int:
    if name not in COORDINATES:
        raise ParameterError('coordinate', name, 'one of ' + ', '.join(COORDINATES))
    return COORDINATES.index(name)


def _canonical(poincare: np.ndarray, period: int) -> tuple[float, ...]:
    """The last period's Poincare samples, rotated to start at their smallest."""
    last = poincare[-period:]
    k = int(np.argmin(last))
    return tuple(float(v) for v in np.roll(last, -k))


def run_row(params: DimensionlessParams, omega_h: float, coords: tuple[int, int],
            row_value: float, values: Sequence[float], transient_periods: int,
            periods: int, steps_per_period: int) -> list[BasinRun]:
    """One grid row: the first coordinate at ``row_value``, the second over ``values``."""
    out = []
    base = equilibrium(params)
    for v in values:
        y = base.copy()
        y[coords[0]] = row_value
        y[coords[1]] = v
        state = EngineState(y, np.array([0.0, 0.0, omega_h,
                                         float(MeshPhase.of(y[K.Y_LAMBDA], params.b))]))
        s = simulate(params, omega_h, transient_periods=transient_periods, periods=periods,
                     steps_per_period=steps_per_period, state=state).summary
        period = s.period or None                  # SteadyState says 0 for not periodic
        cycle = _canonical(s.poincare, period) if period else ()
        out.append(BasinRun(period, s.regime, float(s.A), cycle))
    return out


def label_runs(runs: Sequence[BasinRun], tol: float = MATCH_TOL) -> tuple[list[int], list[dict]]:
    """Cluster runs into attractors: (label per run, attractor descriptions); -1 not periodic."""
    attractors: list[dict[str, Any]] = []
    labels = []
    for r in runs:
        if r.period is None:
            labels.append(-1)
            continue
        for i, a in enumerate(attractors):
            if a['period'] == r.period and np.abs(np.subtract(a['cycle'], r.cycle)).max() <= tol:
                labels.append(i)
                break
        else:
            attractors.append({'period': r.period, 'regime': r.regime.label, 'A': r.A,
                               'cycle': list(r.cycle)})
            labels.append(len(attractors) - 1)
    return labels, attractors


def basins(params: DimensionlessParams, omega_h: float, *,
           coordinates: tuple[str, str] = ('lambda', 'lambda_dot'),
           ranges: tuple[tuple[float, float], tuple[float, float]] = ((-3.0, 3.0), (-3.0, 3.0)),
           grid: tuple[int, int] = (41, 41), transient_periods: int = 300, periods: int = 32,
           steps_per_period: int = DEFAULT_STEPS_PER_PERIOD, workers: int | None = None,
           executor: Executor | Any | None = None,
           progress: Callable[[int], None] | None = None) -> dict[str, Any]:
    """Label a grid of initial states by the attractor each reaches.

    Parameters
    ----------
    params : DimensionlessParams
        The model.
    omega_h : float
        Dimensionless mesh frequency.
    coordinates : pair of str
        The two state coordinates the grid spans (names of :data:`COORDINATES`; lengths in b,
        rates in b per tau); the others start at the static equilibrium.
    ranges : pair of (lo, hi)
        Their ranges.
    grid : (n, m)
        Points along each.
    transient_periods, periods : int
        Mesh periods discarded, then analysed for the period and the Poincare cycle.
    workers : int, optional
        Local processes (default: all cores); 1 runs here.
    executor : Executor or dask.distributed.Client, optional
        Where to submit the rows instead of a local pool.
    progress : callable, optional
        Called with the number of initial states finished.

    Returns
    -------
    dict
        ``labels`` (n x m ints, -1 not periodic), ``attractors`` (period, regime, A, cycle,
        fraction), ``fractions`` per attractor, ``regime_fractions`` (none / single / double,
        over all runs), ``not_periodic_fraction``, the axes and the coordinate names.
    """
    ia, ib = _index(coordinates[0]), _index(coordinates[1])
    if ia == ib:
        raise ParameterError('coordinates', coordinates, 'two different coordinates')
    n, m = (int(g) for g in grid)
    if not (1 <= n <= 2000 and 1 <= m <= 2000):
        raise ParameterError('grid', grid, 'from 1x1 to 2000x2000 points')
    for r in ranges:
        if not (math.isfinite(r[0]) and math.isfinite(r[1]) and r[0] <= r[1]):
            raise ParameterError('range', r, 'finite lo <= hi')
    a_values = np.linspace(ranges[0][0], ranges[0][1], n)
    b_values = np.linspace(ranges[1][0], ranges[1][1], m)
    args = [(params, float(omega_h), (ia, ib), float(a), tuple(b_values.tolist()),
             transient_periods, periods, steps_per_period) for a in a_values]
    rows: list[list[BasinRun] | None] = [None] * n
    if executor is None:
        workers = default_workers() if workers is None else int(workers)
        if workers < 1:
            raise ParameterError('workers', workers, '>= 1')
    if executor is None and (workers == 1 or n == 1):
        for i, a in enumerate(args):
            rows[i] = run_row(*a)
            if progress is not None:
                progress(m)
    else:
        pool = local_executor(min(workers, n)) if executor is None else None
        target = pool if pool is not None else executor
        try:
            futures = [target.submit(run_row, *a) for a in args]
            for i, f in enumerate(futures):
                rows[i] = f.result()
                if progress is not None:
                    progress(m)
        finally:
            if pool is not None:
                pool.shutdown()
    runs = [r for row in rows for r in row]  # type: ignore[union-attr]
    labels, attractors = label_runs(runs)
    grid_labels = np.array(labels, dtype=int).reshape(n, m)
    total = grid_labels.size
    fractions = [float(np.sum(grid_labels == i)) / total for i in range(len(attractors))]
    # Every run counts for its regime, periodic or not: a chaotic rattle is double-sided too.
    regimes = {r.label: sum(run.regime == r for run in runs) / total for r in Regime}
    for a, f in zip(attractors, fractions):
        a['fraction'] = f
    return {'omega_h': float(omega_h), 'coordinates': list(coordinates),
            'axes': [a_values.tolist(), b_values.tolist()], 'labels': grid_labels,
            'attractors': attractors, 'fractions': fractions, 'regime_fractions': regimes,
            'not_periodic_fraction': float(np.sum(grid_labels < 0)) / total}
