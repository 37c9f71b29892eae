"""Frequency sweeps and bifurcation diagrams on the engine, serial or on all local cores.

Work is cut into *chains*: a chain is a list of mesh frequencies run one after the other,
each point starting from the previous point's final state (continuation) or, for independent
points, from the static equilibrium. An up sweep is one chain, ``both`` is two (run side by side),
independent points are many short chains spread over the workers. Chains are plain picklable
tasks, so any executor with ``submit`` -- a process pool, or a Dask client -- runs them.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import as_completed, Executor, ProcessPoolExecutor
from dataclasses import dataclass, field
import math
import multiprocessing
import os
from typing import Any

import numpy as np

from gear_dynamics.model.engine import DEFAULT_STEPS_PER_PERIOD, EngineState, simulate
from gear_dynamics.model.params import DimensionlessParams
from gear_dynamics.model.steady_state import SteadyState
from gear_dynamics.model.validation import ParameterError

DIRECTIONS = ('up', 'down', 'both')


@dataclass(frozen=True)
class RunSettings:
    """How each point is run.

    Parameters
    ----------
    transient_periods : int
        Mesh periods discarded before each window (the first point of a chain; later points of a
        continuation chain use the same count, starting from the previous state).
    periods : int
        Mesh periods analysed per point.
    steps_per_period : int
        Fixed steps per mesh period.
    method : str
        ``fixed`` or ``reference``.
    lyapunov : bool
        Also estimate the largest Lyapunov exponent at every point (about 2.5x the cost).
    """

    transient_periods: int = 300
    periods: int = 100
    steps_per_period: int = DEFAULT_STEPS_PER_PERIOD
    method: str = 'fixed'
    lyapunov: bool = False


@dataclass(frozen=True)
class Chain:
    """A picklable unit of work: mesh frequencies run in order.

    Parameters
    ----------
    params : DimensionlessParams
        The model.
    omegas : tuple of float
        Mesh frequencies, in the order run.
    settings : RunSettings
        Run lengths and method.
    continuation : bool
        Start each point from the previous final state (True) or from equilibrium (False).
    tag : Any
        Carried through to the result (direction, map row, ...).
    """

    params: DimensionlessParams
    omegas: tuple[float, ...]
    settings: RunSettings = field(default_factory=RunSettings)
    continuation: bool = True
    tag: Any = None


def run_chain(chain: Chain, progress: Callable[[int], None] | None = None) -> list[SteadyState]:
    """Run one chain in this process; ``progress(1)`` is called after each point."""
    s = chain.settings
    state: EngineState | None = None
    out = []
    for w in chain.omegas:
        r = simulate(chain.params, w, transient_periods=s.transient_periods, periods=s.periods,
                     method=s.method, steps_per_period=s.steps_per_period,
                     state=state if chain.continuation else None)
        state = r.final
        if s.lyapunov:
            from gear_dynamics.study.chaos import largest_lyapunov
            r.summary.lyapunov = largest_lyapunov(chain.params, w, r.final,
                                                  steps_per_period=s.steps_per_period)
        out.append(r.summary)
        if progress is not None:
            progress(1)
    return out


def default_workers() -> int:
    """All cores this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


def local_executor(workers: int) -> Executor:
    """A process pool; fork where available (cheap start, the compiled kernels are inherited)."""
    ctx = 'fork' if 'fork' in multiprocessing.get_all_start_methods() else None
    return ProcessPoolExecutor(max_workers=workers,
                               mp_context=multiprocessing.get_context(ctx))


def run_chains(chains: Sequence[Chain], *, workers: int | None = None,
               executor: Executor | Any | None = None,
               progress: Callable[[int], None] | None = None) -> list[list[SteadyState]]:
    """Run chains, in parallel when there is more than one worker; results in input order.

    Parameters
    ----------
    chains : sequence of Chain
        The work.
    workers : int, optional
        Local processes (default: all cores). 1 runs in this process.
    executor : Executor or dask.distributed.Client, optional
        Where to submit the chains instead of a local pool (anything with ``submit``).
    progress : callable, optional
        Called with the number of points finished.
    """
    if executor is None:
        workers = default_workers() if workers is None else int(workers)
        if workers < 1:
            raise ParameterError('workers', workers, '>= 1')
        if workers == 1 or len(chains) == 1:
            return [run_chain(c, progress) for c in chains]    # points as they finish
    return run_tasks(run_chain, chains, workers=workers, executor=executor, progress=progress,
                     weight=lambda c: len(c.omegas))


def run_tasks(fn: Callable[[Any], Any], items: Sequence[Any], *, workers: int | None = None,
              executor: Executor | Any | None = None,
              progress: Callable[[int], None] | None = None,
              weight: Callable[[Any], int] = lambda item: 1) -> list[Any]:
    """``[fn(item) for item in items]`` on the local cores or an executor, in input order.

    ``fn`` and the items must pickle (a module-level function). ``workers``: local processes
    (default all cores; 1 runs here); ``executor``: anything with ``submit`` (a process pool,
    a Dask client) instead. ``progress(weight(item))`` is called as each finishes.
    """
    if executor is None:
        workers = default_workers() if workers is None else int(workers)
        if workers < 1:
            raise ParameterError('workers', workers, '>= 1')
        if workers == 1 or len(items) <= 1:
            out = []
            for item in items:
                out.append(fn(item))
                if progress is not None:
                    progress(weight(item))
            return out
        with local_executor(min(workers, len(items))) as pool:
            return _collect(pool, fn, items, progress, weight)
    return _collect(executor, fn, items, progress, weight)


def _collect(executor: Any, fn: Callable[[Any], Any], items: Sequence[Any],
             progress: Callable[[int], None] | None,
             weight: Callable[[Any], int]) -> list[Any]:
    futures = {executor.submit(fn, item): i for i, item in enumerate(items)}
    results: list[Any] = [None] * len(items)
    for fut in _as_completed(futures):
        i = futures[fut]
        results[i] = fut.result()
        if progress is not None:
            progress(weight(items[i]))
    return results


def _as_completed(futures: Iterable[Any]) -> Iterable[Any]:
    futures = list(futures)
    if futures and type(futures[0]).__module__.startswith('distributed'):
        from distributed import as_completed as dask_as_completed
        return dask_as_completed(futures)
    return as_completed(futures)


def parse_range(text: str, name: str = 'omega-h') -> np.ndarray:
    """Parse ``START:STOP:STEP`` (STOP included when it falls on the grid) into values.

    ``name`` is the option the text came from (``--omega-h``, ``--values``): errors name it.
    """
    try:
        start, stop, step = (float(v) for v in text.split(':'))
    except ValueError:
        raise ParameterError(name, text, 'START:STOP:STEP, three numbers') from None
    if not all(map(math.isfinite, (start, stop, step))) or step <= 0 or stop < start \
            or start <= 0:
        raise ParameterError(name, text, '0 < START <= STOP and STEP > 0')
    n = int(math.floor((stop - start) / step + 1e-9)) + 1
    if n > 100000:
        raise ParameterError(name, text, 'at most 100000 points')
    return start + step * np.arange(n)


@dataclass
class SweepPoint:
    """One point of a sweep: its direction and steady state."""

    direction: str
    state: SteadyState

    def row(self) -> dict[str, Any]:
        """A flat record for CSV / JSON."""
        s = self.state
        return {'omega_h': s.omega_h, 'A': s.A, 'regime': s.regime.label,
                'lambda_min': s.lambda_min, 'lambda_max': s.lambda_max,
                'lambda_mean': s.lambda_mean, 'period': s.period, 'switches': s.switches,
                'lyapunov': s.lyapunov, 'diverged': s.diverged, 'direction': self.direction}


def sweep_chains(params: DimensionlessParams, omegas: Sequence[float], *,
                 direction: str = 'up', continuation: bool = True,
                 settings: RunSettings = RunSettings(), workers: int | None = None,
                 tag: Any = None) -> list[Chain]:
    """The chains of a sweep (up, down or both; independent points split across workers)."""
    if direction not in DIRECTIONS:
        raise ParameterError('direction', direction, 'one of ' + ', '.join(DIRECTIONS))
    omegas = tuple(float(w) for w in omegas)
    dirs = ('up', 'down') if direction == 'both' else (direction,)
    chains = []
    for d in dirs:
        order = omegas if d == 'up' else omegas[::-1]
        if continuation:
            chains.append(Chain(params, order, settings, True, (tag, d)))
        else:
            # Several chunks per worker balance the load; each point starts from rest.
            n = max(1, min(len(order), 4 * (workers or default_workers())))
            for part in np.array_split(np.asarray(order), n):
                if part.size:
                    chains.append(Chain(params, tuple(part), settings, False, (tag, d)))
    return chains


def sweep(params: DimensionlessParams, omegas: Sequence[float], *, direction: str = 'up',
          continuation: bool = True, settings: RunSettings = RunSettings(),
          workers: int | None = None, executor: Any = None,
          progress: Callable[[int], None] | None = None) -> list[SweepPoint]:
    """Frequency response: one :class:`SweepPoint` per mesh frequency and direction.

    Parameters
    ----------
    params : DimensionlessParams
        The model.
    omegas : sequence of float
        Mesh frequencies omega_h, ascending.
    direction : {'up', 'down', 'both'}
        Sweep direction; ``both`` runs the up and down sweeps side by side.
    continuation : bool
        Each point starts from the previous point's final state, so jumps and hysteresis show.
    settings : RunSettings
        Transient and window lengths, step, method.
    workers, executor, progress
        As :func:`run_chains`.
    """
    chains = sweep_chains(params, omegas, direction=direction, continuation=continuation,
                          settings=settings, workers=workers)
    results = run_chains(chains, workers=workers, executor=executor, progress=progress)
    points = []
    for chain, res in zip(chains, results):
        points.extend(SweepPoint(chain.tag[1], s) for s in res)
    # Up rows ascending, then down rows descending, as the sweeps ran.
    points.sort(key=lambda p: (p.direction != 'up', p.state.omega_h if p.direction == 'up'
                               else -p.state.omega_h))
    return points
