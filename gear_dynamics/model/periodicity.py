"""The period of a motion from its once-per-period samples: the package's one period detector.

Pure numerics on a sequence of samples, with no knowledge of the gear model: the steady states
(:mod:`gear_dynamics.model.steady_state`) and the condition toolkit
(:func:`gear_dynamics.dsp.condition.response_period`) both ask it.
"""

from __future__ import annotations

import math

import numpy as np


def detect_period(poincare: np.ndarray, max_period: int = 16, rtol: float = 1e-4, *,
                  tol: float | None = None, rms: bool = False, repeats: int = 2) -> int:
    """Period n of the motion from its once-per-mesh-period samples (0: none found up to max).

    The smallest n for which the samples n apart differ by at most ``tol`` (in the samples'
    unit): the largest difference, or with ``rms`` their root mean square (sensor noise then
    does not hide a period). ``tol`` defaults to ``rtol`` times the samples' spread plus an
    absolute floor of 1e-7 (a simulated response: the repeat is exact but for the integrator).
    n is tried while the samples hold at least ``repeats`` periods. The one period detector
    of the package: the steady states' (:func:`gear_dynamics.model.steady_state.summarize`)
    and the condition toolkit's
    (:func:`gear_dynamics.dsp.condition.response_period`).
    """
    x = np.asarray(poincare, dtype=float)
    if x.size < 2:
        return 0
    if tol is None:
        tol = rtol * max(float(np.ptp(x)), 1.0) + 1e-7
    for n in range(1, min(max_period, x.size // repeats) + 1):
        d = x[n:] - x[:-n]
        if (math.sqrt(float(np.mean(d ** 2))) if rms else float(np.max(np.abs(d)))) <= tol:
            return n
    return 0
