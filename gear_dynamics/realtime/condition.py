"""The live condition indicators of the real-time core: one record of the DTE at a time.

The node's ``condition`` output (``/diagnostics``, once a record): the same definitions as
``analyze``'s condition section (:mod:`gear_dynamics.dsp.condition`), on the samples of the
last record (``record_s`` seconds, at least ``MIN_REVOLUTIONS`` of the slower shaft), with the
mesh phase of every sample from the core itself. ``na4`` takes the mean residual variance of
the records since the start (or the last change of the gear set), its trend form. A record
that a reset, a skip, a standstill, a gear-set change or a speed change beyond 1 %
interrupts starts again.
Memory: one revolution's samples per shaft and the averages.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import numpy as np

from gear_dynamics.dsp.condition import (
    ConditionIndicators,
    MIN_REVOLUTIONS,
    ResponsePeriod,
    ShaftAverages,
)
from gear_dynamics.model.faults import MEMBERS
from gear_dynamics.model.params import PhysicalParams
from gear_dynamics.model.steady_state import speed_varies

#: Samples are averaged in blocks of this long, s: the resampling's cost per call is mostly
#: fixed, and a block's share of work stays far below a tick's period.
BLOCK_S = 0.1


def indicator_values(shafts: dict[str, ConditionIndicators], prefix: str = '') -> dict[str, Any]:
    """Each shaft's indicators as flat ``<prefix><shaft>.<indicator>`` key values."""
    return {f'{prefix}{shaft}.{key}': value for shaft, ind in shafts.items()
            for key, value in ind.to_dict().items()
            if key not in ('excluded_orders', 'residual_variance')}


@dataclass(frozen=True)
class ConditionRecord:
    """The indicators of one record of the live DTE.

    Attributes
    ----------
    t_ns : int
        Stamp of its last sample, ns.
    seconds : float
        Its length, s.
    response_period : int
        The response's period in mesh periods (0: none found).
    shafts : dict
        ``pinion`` and ``gear`` -> ConditionIndicators (DTE in m).
    """

    t_ns: int
    seconds: float
    response_period: int
    shafts: dict[str, ConditionIndicators]

    def key_values(self, prefix: str = '') -> dict[str, Any]:
        """Flat ``<prefix><shaft>.<indicator>`` values (what ``/diagnostics`` carries)."""
        return {f'{prefix}record_s': self.seconds,
                f'{prefix}response_period': self.response_period,
                **indicator_values(self.shafts, prefix)}


def with_na4_trend(shafts: dict[str, ConditionIndicators],
                   variances: dict[str, list]) -> dict[str, ConditionIndicators]:
    """A record's indicators with ``na4`` in its trend form, the run's trend updated.

    na4 = mean(r^4) / var^2 over the mean residual variance of the run's records so far
    (``variances``: member -> [sum, count], this record's added) instead of this record's own.
    """
    out = {}
    for m, own in shafts.items():
        trend = variances.setdefault(m, [0.0, 0])
        trend[0] += own.residual_variance
        trend[1] += 1
        mean_var = trend[0] / trend[1]
        out[m] = dataclasses.replace(
            own, na4=own.na4 * (own.residual_variance / mean_var) ** 2 if mean_var else 0.0)
    return out


class ConditionMonitor:
    """The condition indicators of the DTE, fed the core's batches.

    Parameters
    ----------
    phys : PhysicalParams
        The gear set (tooth numbers, contact ratio).
    record_s : float
        Seconds of samples a record holds, s.
    """

    def __init__(self, phys: PhysicalParams, record_s: float = 1.0) -> None:
        self.record_s = record_s
        self.latest: ConditionRecord | None = None
        self.set_physical(phys)

    def set_physical(self, phys: PhysicalParams) -> None:
        """A new gear set: the record and the NA4 trend start again."""
        self.phys = phys
        self.z = phys.geometry.teeth
        self._variances = {m: [0.0, 0] for m in MEMBERS}      # sum, count of the records
        self._clear()

    def _clear(self) -> None:
        self._avg = ShaftAverages(self.z)
        self._response = ResponsePeriod()
        self._first: int | None = None                         # the record's first stamp, ns
        self._next_index: int | None = None
        self._speed = (np.inf, -np.inf, 0.0, 0)                  # min, max, sum, count
        self._held: list[tuple[np.ndarray, ...]] = []

    def _average_held(self, t0: int) -> None:
        t_ns, phi, dte, rate = (np.concatenate(c) for c in zip(*self._held))
        self._held = []
        self._avg.feed(phi, dte)
        self._response.feed((t_ns - t0) * 1e-9, phi, dte, rate)

    def feed(self, batch: Any) -> ConditionRecord | None:
        """A tick's batch (:class:`gear_dynamics.realtime.Batch`); the record it completes.

        The averages are fed a block of ``BLOCK_S`` at a time (not a record's work at once:
        the real-time loop keeps its deadlines).
        """
        if batch.index.size == 0:
            return None
        if batch.reset or batch.pinion_speed <= 0.0 or (
                self._next_index is not None and batch.index[0] != self._next_index):
            self._clear()                          # a standstill, a reset or a skip
            if batch.pinion_speed <= 0.0:
                return None
        self._next_index = int(batch.index[-1]) + 1
        if self._first is None:
            self._first = int(batch.t_ns[0])
        t0 = self._first
        self._held.append((batch.t_ns, batch.mesh_phase, batch.dte, batch.dte_rate))
        if (int(batch.t_ns[-1]) - int(self._held[0][0][0])) * 1e-9 >= BLOCK_S:
            self._average_held(t0)
        lo, hi, total, n = self._speed
        v = float(batch.pinion_speed)
        self._speed = (min(lo, v), max(hi, v), total + abs(v), n + 1)
        seconds = (int(batch.t_ns[-1]) - t0) * 1e-9
        if seconds < self.record_s or self._avg.revolutions < MIN_REVOLUTIONS:
            return None
        lo, hi, total, n = self._speed
        avg, period = self._avg, self._response.period
        self._clear()
        if speed_varies(lo, hi, total / n):
            return None                                     # not a steady record
        shafts = with_na4_trend(avg.indicators(self.phys.faults.contact_ratio, period),
                                self._variances)
        self.latest = ConditionRecord(int(batch.t_ns[-1]), seconds, period, shafts)
        return self.latest
