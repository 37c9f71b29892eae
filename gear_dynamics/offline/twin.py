"""The twin of a recording: its events, and the run re-simulated from them.

The recording's metadata holds the start state (:meth:`Recording.twin`) and its ``events``
channel every command, reset, skip and clock jump with the sample it took effect at, so the
real-time core replays the run sample for sample.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from gear_dynamics.bag.reader import decode_json, Recording, RecordingError
from gear_dynamics.realtime import RunEvent
from gear_dynamics.realtime.time_grid import grid_after


def recorded_events(rec: Recording) -> list[RunEvent]:
    """The run's events from the ``events`` channel, in the order they happened."""
    topic = rec.topic_of('events')
    out = []
    for _, _, msg in rec.messages.get(topic, []) if topic else []:
        try:
            out.append(RunEvent.from_dict(decode_json(msg.data)))
        except (KeyError, TypeError, ValueError, AttributeError):
            raise RecordingError(f'{rec.path}: an event that is not an event: '
                                 f'{msg.data!r}') from None
    return out


def resimulate(rec: Recording) -> dict[str, Any]:
    """Run the model again from the recorded parameters, start state and events.

    The events channel holds every command, reset, skip and clock jump with the sample it took
    effect at, so the replay follows the run whatever happened to it. Returns the largest
    deviation from the recorded full-rate DTE and mesh force (m, N) and the sample count
    compared: with the fixed-step integrator it is exactly 0.
    """
    v = rec.twin()
    if rec.topic_of('events') is None:
        raise RecordingError(f'{rec.path}: no events channel (recorded by an older sim_node)')
    cfg = v.config
    events = recorded_events(rec)
    s = rec.samples()
    if s['dte'].size == 0:
        raise RecordingError(f'{rec.path}: no full-rate samples recorded')
    last = grid_after(events, v.t0_ns, cfg.sample_rate).nearest(int(s['t_ns'][-1]))
    out = v.replay(events, last)
    pos = _align(out.t_ns, s['t_ns'])
    ok = pos >= 0
    dte_dev = np.abs(out.dte[pos[ok]] - s['dte'][ok])
    force_dev = np.abs(out.mesh_force[pos[ok]] - s['mesh_force'][ok])
    return {
        'samples_compared': int(ok.sum()), 'samples_recorded': int(ok.size),
        'commands_replayed': sum(1 for e in events if e.kind in ('torque', 'speed')),
        'events_replayed': len(events),
        'max_abs_dte_deviation_m': float(dte_dev.max()) if dte_dev.size else math.nan,
        'max_abs_force_deviation_n': float(force_dev.max()) if force_dev.size else math.nan,
    }


def _align(replayed_ns: np.ndarray, recorded_ns: np.ndarray) -> np.ndarray:
    """Position in ``replayed_ns`` of each recorded stamp, in order (-1 where none)."""
    starts = np.flatnonzero(replayed_ns == recorded_ns[0])
    if starts.size:
        p0 = int(starts[0])
        seg = replayed_ns[p0:p0 + recorded_ns.size]
        if seg.size == recorded_ns.size and np.array_equal(seg, recorded_ns):
            return np.arange(p0, p0 + recorded_ns.size)      # the usual case: no gap at all
    replayed = replayed_ns.tolist()
    pos = np.full(recorded_ns.size, -1, dtype=np.int64)
    j = 0
    for i, t in enumerate(recorded_ns.tolist()):
        k = j
        while k < len(replayed) and replayed[k] != t:
            k += 1
        if k < len(replayed):
            pos[i] = k
            j = k + 1
    return pos
