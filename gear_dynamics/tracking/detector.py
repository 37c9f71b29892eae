"""Change detection: a two-sided CUSUM per parameter on the windows' own estimates.

Each window that determines parameter j gives ``z = (x_window - x_ref) / se_window`` (its own
estimate against the reference, the parameter file's value, in its own standard errors; N(0, 1)
while the pair is as the reference says). The CUSUM ``S+ = max(0, S+ + z - k)``,
``S- = max(0, S- - z - k)`` finds a shift of the mean; it has found one at ``S >= h``, with
``h`` from the false-detection rate (:func:`~gear_dynamics.tracking.settings.cusum_threshold`),
and the change started where that side last left zero. A found change raises an alarm only when
it matters too: the tracked estimate's relative change from the reference at least
``warn`` (WARN) or ``error`` (ERROR); it clears below ``level * (1 - hysteresis)``, or when the
CUSUM no longer holds a change. Windows that determine nothing, or that the model does not
follow, are not steps of the CUSUM: an operating change (a rattle, another orbit) is not
evidence of anything.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np


@dataclass
class ParameterAlarm:
    """A parameter's found change: the level, the change with its uncertainty, since when.

    Attributes
    ----------
    name : str
        The parameter (``gear.khm1``).
    level : int
        1 WARN, 2 ERROR.
    change, change_se : float
        Relative change of the tracked estimate from the reference, and its standard error.
    since_ns : int
        Where the change started (the first window the CUSUM's run took), ns.
    """

    name: str
    level: int
    change: float
    change_se: float
    since_ns: int

    def text(self, t0_ns: int = 0) -> str:
        """One line: ``gear.khm1 -10.4 % +- 1.2 % since 31.2 s`` (since the run's start).

        The uncertainty to two significant digits below 0.1 % (``+- 0.04 %``).
        """
        se = 100 * self.change_se
        se_text = f'{se:.1f}' if se >= 0.095 else f'{se:.2g}'
        return (f'{self.name} {100 * self.change:+.1f} % +- {se_text} % since '
                f'{(self.since_ns - t0_ns) * 1e-9:.1f} s')


#: Windows of a CUSUM's run kept to place the change's start (the newest).
RUN_MEMORY = 256


def change_start(run: deque) -> int:
    """Where a mean shift in a CUSUM's run most likely started: its window start, ns.

    The run holds (window start, z) since the CUSUM last left zero; the start is the tau that
    maximises the likelihood ratio of a shift of unknown size from tau on,
    ``(sum_{i >= tau} z_i)^2 / (n - tau)`` (z in standard errors): a healthy run's small
    excursions before a step do not move it, as "where S last left zero" would.
    """
    z = np.array([v for _, v in run])
    tail = np.cumsum(z[::-1])[::-1]                       # sum from each tau to the end
    score = tail * np.abs(tail) / np.arange(z.size, 0, -1)
    return int(run[int(np.argmax(score))][0])


class ChangeDetector:
    """The two-sided CUSUM of every tracked parameter, with the alarm's levels and hysteresis.

    Parameters
    ----------
    names : sequence of str
        The parameters (display names).
    k, h : float
        The CUSUM's reference value and threshold, standard errors.
    warn, error, hysteresis : float
        Relative changes that raise a WARN / an ERROR once a change is found; the clearing
        margin (relative to the level).
    """

    def __init__(self, names: tuple[str, ...], k: float, h: float, warn: float, error: float,
                 hysteresis: float) -> None:
        self.names = names
        self.k, self.h = k, h
        self.levels = (warn, error)
        self.hysteresis = hysteresis
        n = len(names)
        self.up = np.zeros(n)
        self.down = np.zeros(n)
        #: Each side's run since it last left zero: (window start ns, z), the latest
        #: :data:`RUN_MEMORY`.
        self._runs: list[tuple[deque, deque]] = [(deque(maxlen=RUN_MEMORY),
                                                   deque(maxlen=RUN_MEMORY)) for _ in names]
        self.found = np.zeros(n, bool)
        self.since_ns = np.zeros(n, np.int64)
        self.level = np.zeros(n, int)

    def step(self, start_ns: int, z: np.ndarray, determined: np.ndarray) -> np.ndarray:
        """One window (its compared span starts at ``start_ns``); which changes are new.

        ``z`` is the window's estimate against the reference in its standard errors, read
        where ``determined``. Returns the parameters whose change was found at this window.
        """
        was = self.found.copy()
        for j in np.flatnonzero(determined):
            up, down = self._runs[j]
            if self.up[j] == 0.0:
                up.clear()
            if self.down[j] == 0.0:
                down.clear()
            up.append((start_ns, float(z[j])))
            down.append((start_ns, -float(z[j])))
            # Capped at the threshold: a change that goes away is let go of within h / k
            # windows (30 at the defaults), however large it was.
            self.up[j] = min(max(0.0, self.up[j] + z[j] - self.k), self.h)
            self.down[j] = min(max(0.0, self.down[j] - z[j] - self.k), self.h)
            if self.up[j] >= self.h or self.down[j] >= self.h:
                if not self.found[j]:
                    self.since_ns[j] = change_start(up if self.up[j] >= self.down[j] else down)
                self.found[j] = True
            elif self.up[j] == 0.0 and self.down[j] == 0.0:
                self.found[j] = False
        return self.found & ~was

    def alarms(self, change: np.ndarray, change_se: np.ndarray) -> list[ParameterAlarm]:
        """The alarms, given the tracked estimates' relative change and its standard error."""
        out = []
        for j, name in enumerate(self.names):
            size = abs(float(change[j]))
            level = 0
            if self.found[j]:
                for lv, limit in ((2, self.levels[1]), (1, self.levels[0])):
                    kept = self.level[j] >= lv and size >= limit * (1 - self.hysteresis)
                    if size >= limit or kept:
                        level = lv
                        break
            self.level[j] = level
            if level:
                out.append(ParameterAlarm(name, level, float(change[j]),
                                          float(change_se[j]), int(self.since_ns[j])))
        return out
