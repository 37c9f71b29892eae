"""A batch cut into pieces, as the ticks of a run cut the samples (tests of the sensors)."""

import numpy as np

from gear_dynamics.realtime import Batch

_ARRAYS = ('index', 't_ns', 'dte', 'dte_rate', 'mesh_force', 'mesh_phase', 'rotation_te',
           'bearing_force', 'state')


def slice_batch(b: Batch, start: int, stop: int) -> Batch:
    """Samples ``start:stop`` of a batch as a batch of their own."""
    arrays = {f: getattr(b, f)[start:stop] for f in _ARRAYS}
    return Batch(**arrays, pinion_speed=b.pinion_speed, torque=b.torque, lag=0.0, steps=0)


def cut(b: Batch, lengths: list[int]) -> list[Batch]:
    """The batch in consecutive pieces of ``lengths`` (cycled no further; the rest last)."""
    bounds = np.cumsum(lengths)
    out, start = [], 0
    for stop in [*bounds[bounds < b.index.size], b.index.size]:
        out.append(slice_batch(b, start, int(stop)))
        start = int(stop)
    return out
