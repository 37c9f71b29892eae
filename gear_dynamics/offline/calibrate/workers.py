"""The model runs of a fit on worker processes or a Dask cluster, and a stage's planned time.

One problem is sent once per worker; candidates are evaluated in parallel.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from concurrent.futures import Executor
from typing import Any

import numpy as np

from gear_dynamics.offline.calibrate.problem import Problem, proxy_of, signal_duration
from gear_dynamics.offline.calibrate.tuning import LOCAL_FIRST

_WORKER_PROBLEMS: dict[str, Problem] = {}


def init_worker(problems: dict[str, Problem]) -> None:
    """A worker process's start: the problems it evaluates, by name (sent once)."""
    _WORKER_PROBLEMS.update(problems)


def evaluate(problem: Problem, what: str | tuple, x: np.ndarray) -> Any:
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
    return evaluate(_WORKER_PROBLEMS[name], what, x)


class Evaluator:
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
        """Run (what, x) pairs (:func:`evaluate`): serially, on the pool or on Dask."""
        self.evaluations += len(tasks)
        whats, xs = [t[0] for t in tasks], [t[1] for t in tasks]
        if self.client is not None:
            out = self.client.gather([self.client.submit(evaluate, self._remote, what, x,
                                                         pure=False)
                                      for what, x in zip(whats, xs)])
        elif self.pool is not None and len(xs) > 1:
            out = list(self.pool.map(_worker_evaluate, [self.name] * len(xs), whats, xs))
        else:
            out = [evaluate(self.problem, what, x) for what, x in zip(whats, xs)]
        if self.done is not None:
            self.done(len(xs) * signal_duration(self.problem))
        return out


#: Runs a stage plans for n parameters, for the time estimate (the least squares stop earlier
#: when they converge; differential evolution when its population has).
PLANNED_RUNS = {'features': lambda n: 8 * (n + 1), 'points': lambda n: 2 * n + 1,
                'time': lambda n: 10 * (n + 1), 'uncertainty': lambda n: n + 1}


def _planned_stages(problem: Problem, population: int, generations: int,
                    stages: Sequence[str]) -> tuple[float, float]:
    """Model time (s) the global stage plans, and the least squares with the uncertainty."""
    n = len(problem.keys)
    full = signal_duration(problem)
    glob = 0.0
    if 'global' in stages:
        proxy = proxy_of(problem)
        glob = population * n * (generations + 1) * (signal_duration(proxy) if proxy else full)
    local = sum(PLANNED_RUNS[stage](n) * full for stage in ('features', 'points', 'time',
                                                             'uncertainty')
                if stage in stages or stage in ('points', 'uncertainty'))
    return glob, local


def global_first(problem: Problem, population: int, generations: int,
                 stages: Sequence[str] = ('global', 'features', 'time'),
                 search: str = 'fallback') -> bool:
    """Whether :func:`calibrate` runs its global stage first.

    Always with ``search='first'``; with 'fallback' where it plans at most ``LOCAL_FIRST``
    times the least squares' model time (a long run-up: its candidates run a 2 s proxy), and
    not where it plans more (a rig's bag with a torque reversal: every candidate a run over the
    whole bag): there the least squares try first.
    """
    glob, local = _planned_stages(problem, population, generations, stages)
    return 'global' in stages and (search == 'first' or glob <= LOCAL_FIRST * local)


def planned_seconds(problem: Problem, population: int, generations: int,
                    stages: Sequence[str] = ('global', 'features', 'time'),
                    search: str = 'fallback') -> float:
    """Seconds of model time (simulated, summed over runs) that :func:`calibrate` plans.

    The total of a progress bar, whose rate then gives the time left: the global stage where
    it runs first (:func:`global_first`), the least squares and the uncertainty. Where the
    global stage is added after the least squares, calibrate's ``replan`` gives the new total.
    """
    glob, local = _planned_stages(problem, population, generations, stages)
    return local + (glob if global_first(problem, population, generations, stages, search)
                    else 0.0)
