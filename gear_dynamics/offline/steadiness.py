"""Which windows of a recording are steady: speed and load within a fraction, no event between.

:func:`gear_dynamics.offline.analysis.analyze` flags its windows with :func:`mark_steady` once
the recording is read, and decides them while it is read with :class:`Steadiness` (the same
flags) for the condition's stretch built in the pass.
"""

from __future__ import annotations

import bisect
from collections.abc import Iterator
from typing import Any

import numpy as np

from gear_dynamics.bag.decoding import decode_json
from gear_dynamics.bag.reader import Recording

#: Events that end a steady stretch whatever the speed and the load do: the state or the
#: model changed under the samples, or a speed command moved the operating point on purpose
#: (``speed``: a run-up's ramp changes it by less than 1 % a window). A measured input
#: (``speed_ramp``, and ``torque``, which is a command's or a measurement's) does not by
#: itself: whether it changed the operating point is read from the speed and the load (a twin
#: that follows a rig's measured inputs logs one per message).
BREAKING_EVENTS = frozenset({'reset', 'skip', 'origin', 'fault', 'gear', 'config', 'speed'})


def breaks(rec: Recording) -> np.ndarray:
    """Log times (ns) of the recorded events that end a steady stretch."""
    out = []
    for log, _, msg in rec.stream('events'):
        event = decode_json(getattr(msg, 'data', ''))
        kind = event.get('kind') if isinstance(event, dict) else None   # unreadable: a break
        if kind is None or kind in BREAKING_EVENTS:
            out.append(log)
    return np.array(out, dtype=np.int64)


def relative_change(t: np.ndarray, v: np.ndarray | None, a: int, b: int) -> float:
    """Peak-to-peak of ``v`` at stamps in [a, b] over its mean magnitude (0: fewer than two)."""
    lo, hi = np.searchsorted(t, a, 'left'), np.searchsorted(t, b, 'right')
    inside = v[lo:hi]
    return (float(np.ptp(inside)) / max(float(np.mean(np.abs(inside))), 1e-12)
            if inside.size > 1 else 0.0)


def steady(a: int, b: int, speed_t: np.ndarray, speed: np.ndarray, threshold: float,
            torque_t: np.ndarray | None, torque: np.ndarray | None, breaks: np.ndarray) -> bool:
    """Whether the window [a, b] (ns) is steady.

    Its speed and its load change by at most ``threshold`` of their means, and no event of
    :data:`BREAKING_EVENTS` (``breaks``, ns) falls inside it.
    """
    change = relative_change(speed_t, speed, a, b)
    load = 0.0 if torque_t is None else relative_change(torque_t, torque, a, b)
    event = bool(np.any((breaks > a) & (breaks <= b)))
    return change <= threshold and load <= threshold and not event


def window_ns(first_ns: int, t_s: float, window_s: float) -> tuple[int, int]:
    """A window's [a, b] in ns from its start and length (s from ``first_ns``)."""
    a = int(first_ns + t_s * 1e9)
    return a, int(a + window_s * 1e9)


def mark_steady(windows: list[dict[str, Any]], breaks: np.ndarray, first_ns: int,
                 speed_t: np.ndarray, speed: np.ndarray, threshold: float,
                 torque_t: np.ndarray | None = None, torque: np.ndarray | None = None) -> None:
    """Flag each window ``steady`` or not (:func:`steady`; ``breaks``: :func:`breaks`)."""
    for w in windows:
        a, b = window_ns(first_ns, w['t_s'], w.get('window_s', 0.0))
        w['steady'] = steady(a, b, speed_t, speed, threshold, torque_t, torque, breaks)


class Steadiness:
    """Each window's steady flag (as :func:`mark_steady` gives it) while the files are read.

    A window is decided once a joint state stamped after its end has been read (the joint
    states in time order, ``ordered``); ``flags`` holds the decisions so far.
    """

    def __init__(self, breaks: np.ndarray, threshold: float) -> None:
        self.breaks, self.threshold = breaks, threshold
        self.flags: list[bool] = []

    def decide(self, windows: Any, joints: Any, first_ns: int,
               final: bool = False) -> Iterator[tuple[float, float, bool]]:
        """(t_s, window_s, steady) of the windows decided now (``final``: every one left)."""
        t = joints.t
        while len(self.flags) < len(windows):
            t_s, window_s = windows.span(len(self.flags))
            a, b = window_ns(first_ns, t_s, window_s)
            j = bisect.bisect_right(t, b)
            if j == len(t) and not final:
                return
            i = bisect.bisect_left(t, a, 0, j)
            speed_t, speed = joints.present('velocity', i, j)
            torque_t, torque = joints.present('effort', i, j)
            self.flags.append(steady(a, b, speed_t, speed, self.threshold, torque_t, torque,
                                      self.breaks))
            yield t_s, window_s, self.flags[-1]
