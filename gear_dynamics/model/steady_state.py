"""Steady-state analysis primitives: peak-to-peak A, impact regime, Poincare samples, period-n.

Definitions are MODEL.md's: for a load on the drive flank (f_1m >= 0),

* ``none``: lambda > b throughout the window (the teeth never separate);
* ``single``: lambda <= b at some time but never lambda < -b (separation, no back contact);
* ``double``: lambda < -b at some time (coast-flank contact).

For a load on the coast flank the two flanks swap roles.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
import enum
from typing import Any

import numpy as np

from gear_dynamics.model.faults import model_period
from gear_dynamics.model.params import DimensionlessParams
from gear_dynamics.model.periodicity import detect_period

#: A speed is steady while it spans at most this fraction of its mean |speed|: a record of the
#: live condition monitor, a window of ``analyze``, a calibration's run (which needs it to vary).
STEADY_SPEED_CHANGE = 0.01


def speed_varies(lo: float, hi: float, mean_abs: float,
                 change: float = STEADY_SPEED_CHANGE) -> bool:
    """Whether a speed spanning [lo, hi] (any unit) changes by more than ``change`` of its mean."""
    return hi - lo > change * max(mean_abs, 1e-12)


class Regime(enum.IntEnum):
    """Impact regime; the values are those of the ``impact_state`` topic (std_msgs/UInt8)."""

    NONE = 0
    SINGLE = 1
    DOUBLE = 2

    @property
    def label(self) -> str:
        """``none``, ``single`` or ``double``."""
        return self.name.lower()


def classify_regime(lambda_min: float, lambda_max: float, b: float,
                    f_1m: float = 1.0) -> Regime:
    """Impact regime of a window with these lambda extremes (units of the half backlash b).

    Parameters
    ----------
    lambda_min, lambda_max : float
        Extremes of the dynamic transmission error over the window.
    b : float
        Half backlash.
    f_1m : float
        Mean load; its sign says which flank is loaded (negative: coast).
    """
    if f_1m < 0:
        lambda_min, lambda_max = -lambda_max, -lambda_min
    if not lambda_min == lambda_min:      # NaN: an unbounded response hits both flanks
        return Regime.DOUBLE
    if lambda_min > b:
        return Regime.NONE
    if lambda_min >= -b:
        return Regime.SINGLE
    return Regime.DOUBLE


def peak_to_peak(lam: np.ndarray) -> float:
    """A, the peak-to-peak value of lambda over a window."""
    lam = np.asarray(lam, dtype=float)
    return float(lam.max() - lam.min())


@dataclass
class SteadyState:
    """Summary of a steady-state window at one mesh frequency.

    Attributes
    ----------
    omega_h : float
        Dimensionless mesh frequency.
    A : float
        Peak-to-peak of lambda (dimensionless, units of the half backlash).
    regime : Regime
        Impact regime.
    lambda_min, lambda_max, lambda_mean : float
        Extremes and mean of lambda.
    poincare : numpy.ndarray
        lambda once per mesh period.
    switches : int
        Flank switches (contact losses and re-contacts) in the window.
    period : int
        Period-n of the motion from the Poincare samples (0: aperiodic or longer than 16).
    lyapunov : float or None
        Largest Lyapunov exponent per unit tau, if estimated.
    diverged : bool
        The response grew without bound (|lambda| > 1e6 b or non-finite); A is inf.
    """

    omega_h: float
    A: float
    regime: Regime
    lambda_min: float
    lambda_max: float
    lambda_mean: float
    poincare: np.ndarray = field(repr=False)
    switches: int = 0
    period: int = 0
    lyapunov: float | None = None
    diverged: bool = False

    def to_dict(self, with_poincare: bool = False) -> dict[str, Any]:
        """JSON-friendly dict (regime as its label)."""
        d = asdict(self)
        d['regime'] = self.regime.label
        d['poincare'] = [float(v) for v in self.poincare] if with_poincare else None
        if not with_poincare:
            del d['poincare']
        return d


def summarize(omega_h: float, params: DimensionlessParams, lambda_min: float, lambda_max: float,
              lambda_mean: float, poincare: np.ndarray, switches: int = 0) -> SteadyState:
    """Build the :class:`SteadyState` of a window from its lambda statistics.

    ``poincare``: lambda at the end of every mesh period. A faulty pair repeats only over its
    own period P (:func:`~gear_dynamics.model.faults.model_period`): its Poincare section is
    every P-th of them, and its period a multiple of P.
    """
    geo = params.geometry
    base = model_period(params.faults, geo.z1, geo.z2)
    section = np.asarray(poincare, dtype=float)[base - 1::base]
    return SteadyState(
        omega_h=float(omega_h), A=float(lambda_max - lambda_min),
        regime=classify_regime(lambda_min, lambda_max, params.b, params.f_1m),
        lambda_min=float(lambda_min), lambda_max=float(lambda_max),
        lambda_mean=float(lambda_mean), poincare=section,
        switches=int(switches), period=base * detect_period(section))
