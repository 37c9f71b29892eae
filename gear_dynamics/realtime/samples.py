"""The trace rows of one advance and what turns them into SI outputs, computed on demand.

:meth:`VirtualGearPair.advance_samples` returns :class:`Samples`; :meth:`VirtualGearPair.
advance_to_index` is its :meth:`Samples.batch`. The scales and the gear set are those the rows
were integrated with (a later change of the gear set does not reach them), so a quantity
computed now or later, of every row or of the last, is the same float: the outputs of an
importer that reads three of them at a 1 ms step cost three (the FMU), not a batch.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from gear_dynamics.model import kernels as K
from gear_dynamics.model.gear_pair import rotation_te
from gear_dynamics.realtime.events import Batch

#: The quantities :func:`series_of` gives (the :class:`Batch` fields of that name).
SERIES = ('dte', 'dte_rate', 'mesh_force', 'rotation_te')


def series_of(rows: np.ndarray, quantity: str, scaling: Any, params: Any) -> np.ndarray:
    """A :class:`Batch` output of trace rows, SI: m, m/s, N or m (``rotation_te``).

    The one formula of each (the batch, the replays, the FMU's last sample): ``scaling`` and
    ``params`` are the :class:`Scaling` and :class:`DimensionlessParams` the rows ran with.
    ``rows`` may be one row (shape (TRACE_COLS,)): the same operations on its scalars, in the
    same order, give the same floats as on the whole array, without an array's overhead.
    """
    b = scaling.length
    if quantity == 'dte':
        return rows[..., K.T_LAMBDA] * b
    if quantity == 'dte_rate':
        return rows[..., K.T_LAMBDA_DOT] * b * scaling.omega_n
    if quantity == 'mesh_force':
        return scaling.k_hm * b * (rows[..., K.T_LOAD] + 2.0 * params.zeta_h
                                   * rows[..., K.T_LAMBDA_DOT])
    if quantity == 'rotation_te':
        return rotation_te(rows[..., K.T_STATE:K.T_STATE + 7], rows[..., K.T_PHASE],
                           params) * b
    raise ValueError(f'quantity {quantity!r}: one of {", ".join(SERIES)}')


@dataclass(frozen=True)
class Samples:
    """The samples of one advance: trace rows, sample indices, and their gear set and grid.

    What the accelerometers take of a :class:`Batch` (``index``, ``state``,
    ``bearing_force``, ``mesh_force``) it has too, computed when asked.

    Attributes
    ----------
    rows : numpy.ndarray
        Trace rows (``gear_dynamics.model.kernels.TRACE_COLS`` columns), one per sample.
    index : numpy.ndarray
        Their sample indices (int64).
    scaling, params, phys : object
        The :class:`Scaling`, :class:`DimensionlessParams` and :class:`PhysicalParams` the rows
        were integrated with.
    grid : TimeGrid
        The time grid of their stamps.
    steps : int
        Integrator steps taken.
    reset : bool
        The state was non-finite or runaway and was reset to equilibrium.
    """

    rows: np.ndarray
    index: np.ndarray
    scaling: Any
    params: Any
    phys: Any
    grid: Any
    steps: int
    reset: bool

    @property
    def size(self) -> int:
        """How many samples."""
        return int(self.index.size)

    @property
    def state(self) -> np.ndarray:
        """Shape (n, 14): the dimensionless states (what the sensors are computed from)."""
        return self.rows[:, K.T_STATE:K.T_STATE + K.N_STATE]

    @property
    def bearing_force(self) -> np.ndarray:
        """Shape (n, 6): the bearing forces, N (:attr:`Batch.bearing_force`)."""
        return self.phys.bearing_forces(self.state)

    @property
    def mesh_force(self) -> np.ndarray:
        """The normal mesh force at every sample, N (:attr:`Batch.mesh_force`)."""
        return self.series('mesh_force')

    def series(self, quantity: str) -> np.ndarray:
        """One of :data:`SERIES` at every sample (SI)."""
        return series_of(self.rows, quantity, self.scaling, self.params)

    def last(self, quantity: str) -> float:
        """One of :data:`SERIES` at the last sample: the same float as ``series()[-1]``."""
        return float(series_of(self.rows[-1], quantity, self.scaling, self.params))

    def last_bearing_force(self) -> np.ndarray:
        """The bearing forces at the last sample, N: pinion X, Y, Z, gear X, Y, Z."""
        return self.phys.bearing_forces(self.state[-1:])[0]

    @property
    def last_phase(self) -> float:
        """The mesh phase at the last sample, rad."""
        return float(self.rows[-1, K.T_PHASE])

    def batch(self, pinion_speed: float, torque: float, lag: float) -> Batch:
        """Every output of every sample: the :class:`Batch` of ``advance_to_index``."""
        index = self.index
        t_ns = self.grid.sample_ns(index) if index.size else np.empty(0, dtype=np.int64)
        return Batch(index=index, t_ns=t_ns, **{q: self.series(q) for q in SERIES},
                     mesh_phase=self.rows[:, K.T_PHASE].copy(),
                     bearing_force=self.bearing_force, state=self.state,
                     pinion_speed=pinion_speed, torque=torque, lag=lag, steps=self.steps,
                     reset=self.reset)

    @classmethod
    def concat(cls, parts: Sequence[Samples]) -> Samples:
        """Consecutive samples of one gear set and grid as one (the last part's set)."""
        if len(parts) == 1:
            return parts[0]
        last = parts[-1]
        return cls(np.concatenate([p.rows for p in parts]),
                   np.concatenate([p.index for p in parts]), last.scaling, last.params,
                   last.phys, last.grid, sum(p.steps for p in parts),
                   any(p.reset for p in parts))
