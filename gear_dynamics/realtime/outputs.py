"""What the gear pair says of its samples: per-tick outputs, the impact regime, the orders.

The derived outputs of :class:`gear_dynamics.realtime.VirtualGearPair` (mixed into it): the
mesh force's components and moment, a tick's outputs (the node's 100 Hz topics), the impact
window's regime and A, and the DTE's mesh orders over the window.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gear_dynamics.dsp.orders import order_cuts, whole_periods
from gear_dynamics.model import kernels as K
from gear_dynamics.model.steady_state import classify_regime, Regime
from gear_dynamics.realtime.events import Batch, TickOutputs

#: The trace columns of the window's (:data:`gear_dynamics.realtime.window.COLUMNS`; the
#: time's is overwritten).
_WINDOW_TRACE_COLS = np.array([K.T_MIN, K.T_MAX, K.T_MIN, K.T_LAMBDA, K.T_LAMBDA_DOT, K.T_PHASE])

#: How often the DTE's orders over the impact window are computed by default, Hz (the node's
#: ``rates.orders_rate``; the FMU's ``dte_order`` outputs): the window spans some 20 mesh
#: periods, so a faster rate repeats most of it.
ORDERS_RATE = 10.0


@dataclass(frozen=True)
class OrderAmplitudes:
    """The window's mesh orders of the DTE: order k is ``amplitude[k-1] cos(k phi + phase[k-1])``.

    Attributes
    ----------
    amplitude : numpy.ndarray
        a_k, m (NaN above a quarter of the sampling rate).
    phase : numpy.ndarray
        theta_k against the mesh phase phi, rad.
    mesh_hz : float
        Mesh frequency over the window, Hz (order k is at k times it).
    """

    amplitude: np.ndarray
    phase: np.ndarray
    mesh_hz: float


class OutputsMixin:
    """The derived outputs of :class:`VirtualGearPair` (SI)."""

    def force_components(self, mesh_force: float | np.ndarray):
        """Mesh force on the pinion in the paper's frame, N: (a1 F, -a2 F, -a3 F)."""
        a1, a2, a3 = self.directions
        return a1 * mesh_force, -a2 * mesh_force, -a3 * mesh_force

    def mesh_moment(self, mesh_force: float | np.ndarray):
        """Moment of the mesh force about the pinion axis, F_z rm1, N*m (balances the torque)."""
        return -self.directions[2] * mesh_force * self.scaling.rm1

    def tick_outputs(self, batch: Batch, reduction: str = 'mean') -> TickOutputs:
        """A non-empty batch's per-tick outputs (the node's 100 Hz topics).

        ``reduction``: ``mean`` (the tick mean: no aliasing of the mesh frequency into the
        mean) or ``last`` (the last sample).
        """
        if reduction == 'mean':
            dte, force = float(batch.dte.mean()), float(batch.mesh_force.mean())
            bearing = batch.bearing_force.mean(axis=0)
        else:
            dte, force = float(batch.dte[-1]), float(batch.mesh_force[-1])
            bearing = batch.bearing_force[-1]
        regime, _ = self.window_summary()
        return TickOutputs(
            t_ns=int(batch.t_ns[-1]), dte=dte,
            dte_peak_to_peak=float(batch.dte.max() - batch.dte.min()), mesh_force=force,
            force_xyz=tuple(float(f) for f in self.force_components(force)),
            moment_x=float(self.mesh_moment(force)), regime=int(regime),
            joints=self.phys.joints(float(batch.mesh_phase[-1]), batch.pinion_speed,
                                    batch.torque),
            bearings=(tuple(float(v) for v in bearing[:3]),
                      tuple(float(v) for v in bearing[3:])))

    def _push_window(self, rows: np.ndarray, index: np.ndarray) -> None:
        # The trace's window columns, the time's from the index, in one compiled pass.
        self._window.push_trace(rows, _WINDOW_TRACE_COLS, index, float(self.config.sample_rate))

    def window_summary(self) -> tuple[Regime, float]:
        """Impact regime and A (peak-to-peak DTE, m) over the last ``window_periods`` periods."""
        if self._window.count == 0:
            return Regime.NONE, 0.0
        lo, hi = self._window.extremes(self._window_samples(self.pinion_speed))
        regime = classify_regime(lo, hi, self.params.b, self.commands.torque)
        return regime, (hi - lo) * self.scaling.length

    def order_amplitudes(self, orders: int = 5) -> OrderAmplitudes | None:
        """The DTE's mesh orders 1..``orders`` over the window's whole mesh periods.

        Order tracking of :func:`gear_dynamics.dsp.orders.order_cuts` on the window: the DTE
        resampled to the mesh phase, one angle-domain FFT bin per order, so a speed change
        inside the window does not smear it. NaN for an order above a quarter of the sampling
        rate; None while the window holds less than one whole mesh period (standstill).
        """
        if self.pinion_speed == 0.0:
            return None
        rows = self._window.last(self._window_samples(self.pinion_speed))
        if rows.shape[0] < 4:
            return None
        phase = rows[:, 5]
        _, periods = whole_periods(phase)
        if periods < 1:
            return None
        b = self.scaling.length
        cut = order_cuts(rows[:, 2], rows[:, 3] * b, rows[:, 4] * b * self.scaling.omega_n,
                         phase, self.scaling.z1, orders=orders, window_periods=periods)
        if not cut['t_s']:
            return None
        ks = range(1, orders + 1)
        return OrderAmplitudes(np.array([cut['orders'][k][-1] for k in ks]),
                               np.array([cut['phases'][k][-1] for k in ks]),
                               cut['mesh_hz'][-1])
