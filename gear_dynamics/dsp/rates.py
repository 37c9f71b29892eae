"""Rates of signals sampled in blocks: d/dt by central differences, as of the whole signal.

What the order tracking of a recorded accelerometer channel needs beside its samples (the
cubic Hermite resampling takes values and rates), computed a block at a time so that an
hour's recording is never in memory.
"""

from __future__ import annotations

import numpy as np


class CentralRates:
    """Blocks of samples with ``<field>_rate`` added: d/dt by central differences (per s).

    ``np.gradient`` of the whole signal (second order inside, one-sided at both ends), computed
    block by block: the last sample waits for the next block, so that every rate uses the
    neighbours it has in the whole signal, however the signal is cut.
    """

    def __init__(self) -> None:
        self._held: dict[str, np.ndarray] | None = None   # the last two samples seen
        self._seen = self._done = 0                         # samples seen, samples given out
        self._last: dict[str, np.ndarray] | None = None

    def feed(self, block: dict[str, np.ndarray]) -> list[dict[str, np.ndarray]]:
        """The next block; the samples whose rates are now known (none or one block)."""
        held = self._held
        joined = block if held is None else {k: np.concatenate([held[k], v])
                                             for k, v in block.items()}
        first = self._seen - (0 if held is None else held['t_ns'].size)   # joined[0]'s index
        self._seen += block['t_ns'].size
        out = _with_gradient(joined)
        n = joined['t_ns'].size
        ready = []
        if self._seen - 1 > self._done:                # all but the newest sample
            ready.append({k: v[self._done - first:n - 1] for k, v in out.items()})
            self._done = self._seen - 1
        self._held = {k: v[-2:] for k, v in joined.items()}
        self._last = {k: v[n - 1:] for k, v in out.items()}
        return ready

    def flush(self) -> list[dict[str, np.ndarray]]:
        """The last sample, once every block was fed."""
        if self._last is not None and self._done < self._seen:
            self._done = self._seen
            return [self._last]
        return []


def _with_gradient(block: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    t = (block['t_ns'] - block['t_ns'][0]) * 1e-9
    out = dict(block)
    for k, v in block.items():
        if k != 't_ns':
            out[f'{k}_rate'] = np.gradient(v, t) if t.size > 1 else np.zeros_like(v)
    return out
