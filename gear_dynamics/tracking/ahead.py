"""A window's first run, and those runs computed one window ahead in a thread of their own.

A window's first run (:func:`window_run`) is the twin's rotation TE with its sensitivities
over the window, from where the last window's run passed the window's start: while the gear
set stays, the windows' first runs are one run cut in pieces, each going on from the last.
Over a finished bag the next window's inputs are all there while this one is fitted, so
:class:`WindowsAhead` runs the next window's piece on the other core meanwhile (the compiled
steps release the interpreter to the fit's and the reading's Python). A piece is taken only
where the window would run exactly it (the same start, gear set and events: the same bits);
where the window goes another way (a change found, a held window), it is dropped and the
window runs its own.
"""

from __future__ import annotations

from collections import deque
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np

from gear_dynamics.model.params import PhysicalParams
from gear_dynamics.realtime import RealtimeConfig, VirtualGearPair
from gear_dynamics.realtime.events import ReplayScript


@dataclass(frozen=True)
class WindowRun:
    """A window's run: stamps (ns), rotation TE (m), its sensitivities (n x samples, m).

    ``marks``: sample -> (the run's snapshot there, its sensitivities there) where it passed
    the samples it was asked to keep (:meth:`ReplayScript.marked`).
    """

    t_ns: np.ndarray
    series: np.ndarray
    slopes: np.ndarray
    marks: dict[int, tuple[dict, np.ndarray | None]]


def window_run(runner: VirtualGearPair | None, phys: PhysicalParams, config: RealtimeConfig,
               snap: dict, tangents: np.ndarray | None, script: ReplayScript, end: int,
               directions: np.ndarray, keep: tuple[int, ...] = ()
               ) -> tuple[WindowRun, VirtualGearPair]:
    """The run from ``snap`` (with ``tangents``, or the equilibrium's) through ``script``.

    To sample ``end``, on gear set ``phys`` along ``directions``; the samples of ``keep`` it
    passes are marked. ``runner``: the twin the last run was made on (continued where it is
    on the same set). Returns the run and the twin it was made on. Raises what
    :meth:`VirtualGearPair.replay_sensitivity` raises.
    """
    v = VirtualGearPair.from_snapshot(phys, snap, config, reuse=runner)
    for k in sorted({k for k in keep if v.sample_index <= k <= end}):
        script = script.marked(k)
    t_ns, series, _, slopes = v.replay_sensitivity(script, end, 'rotation_te', directions,
                                                   from_state=True, tangents=tangents)
    return WindowRun(t_ns, series, slopes, v.marks), v


#: What a piece is computed from, and what a window compares it with: (its start sample,
#: its end, its gear set).
Key = tuple[int, int, PhysicalParams]


class WindowsAhead:
    """The windows' first runs, each going on from the last's, run ahead in a worker thread.

    Use as a context manager: leaving it drops what is queued and waits for the piece in
    progress. One per tracker: the pieces run in turn, on a twin of their own.
    """

    def __init__(self) -> None:
        self._pool = ThreadPoolExecutor(1, thread_name_prefix='track windows')
        self._jobs: deque[tuple[Key, Future]] = deque()
        self._runner: VirtualGearPair | None = None     # the worker's own
        self.taken = 0
        self.dropped = 0

    def take(self, key: Key) -> Future | None:
        """The piece queued for the window of ``key``; the ones before it dropped.

        None where there is none (the pieces queued are of another way: dropped too).
        """
        while self._jobs:
            k, job = self._jobs.popleft()
            if k == key:
                self.taken += 1
                return job
            job.cancel()        # queued: never runs; running: what it gives is dropped
            self.dropped += 1
        return None

    def submit(self, key: Key, config: RealtimeConfig, start: tuple[dict, np.ndarray] | Future,
               script: ReplayScript, directions: np.ndarray,
               keep: tuple[int, ...]) -> Future:
        """Queue the piece of ``key`` (its start sample, end and gear set).

        From ``start`` (a snapshot and its sensitivities), or from where the piece of the
        future ``start`` passed the key's start sample.
        """
        begin, end, phys = key
        job = self._pool.submit(self._run, begin, end, phys, config, start, script,
                                directions, keep)
        self._jobs.append((key, job))
        return job

    def _run(self, begin: int, end: int, phys: PhysicalParams, config: RealtimeConfig,
             start: tuple[dict, np.ndarray] | Future, script: ReplayScript,
             directions: np.ndarray, keep: tuple[int, ...]) -> WindowRun:
        if isinstance(start, Future):
            snap, tangents = start.result().marks[begin]
        else:
            snap, tangents = start
        run, self._runner = window_run(self._runner, phys, config, snap, tangents, script,
                                       end, directions, keep)
        return run

    def clear(self) -> None:
        """Drop every piece queued."""
        while self._jobs:
            self._jobs.popleft()[1].cancel()
            self.dropped += 1

    def close(self) -> None:
        """Drop what is queued, wait for the piece in progress, end the thread."""
        self.clear()
        self._pool.shutdown(wait=True, cancel_futures=True)

    def __enter__(self) -> WindowsAhead:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
