"""The moving-horizon estimate: one window's Gauss-Newton step, then the prior's update.

Per window (``track.window`` seconds of the measured signal y, its points after the skipped
start), with h(x) the model's output at the current estimate x (log-parameters) and S its exact
sensitivities dh/dx from the same run (both with their mean over the points removed where the
signal's zero is arbitrary, and scaled by the signal's rms)::

    r = y - h(x),   F = S S^T / s^2,   delta = (S S^T)^-1 S r,
    s^2 = max(|r - S^T delta|^2 / (m - n), NOISE_FLOOR^2)

``x + delta`` is the window's own estimate (its Gauss-Newton step from x) with covariance
``F^-1``: what the change detector reads, free of any prior. The tracked estimate then takes it
as a measurement of the parameters the window determines (a Kalman update of the prior
``N(x, P + drift^2 every I)``), which is one Gauss-Newton iteration of the moving-horizon
problem ``|r(x)|^2 / s^2 + |x - x_prior|^2_(P + Q)^-1`` warm-started at the prior: the
real-time iteration of moving-horizon estimation.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: The residual's floor, relative to the signal's rms: a noiseless signal still has the
#: integrator's and the interpolation's error (the offline fit's ``NOISE_FLOOR``).
NOISE_FLOOR = 1e-3
#: A parameter whose slope's rms exceeds this many signal rms per unit log-parameter (a 1 %
#: change moving the output by its whole rms) is carried through a chaotic stretch (a rattle,
#: a jump): its linearisation says nothing of the data (the offline fit's limit).
SLOPE_LIMIT = 100.0


@dataclass
class WindowFit:
    """One window's own Gauss-Newton step (log-parameters; relative units).

    Attributes
    ----------
    determined : numpy.ndarray of bool
        Which parameters the window determines (relative standard error <= ``max_se``).
    estimate : numpy.ndarray
        x + delta for the determined ones (x elsewhere).
    cov : numpy.ndarray
        Its covariance over the determined ones (n_det, n_det).
    se : numpy.ndarray
        Each parameter's standard error from the window alone (inf where not determined).
    residual : float
        The rms of the residual after the step, relative to the signal's rms.
    residual_before : float
        The same at x, before the step.
    points : int
        Samples compared.
    correlation : float
        The lag-1 autocorrelation of the residual after the step: near 0 where the model
        follows the rig and what is left is the sensors' noise; near cos(2 pi / samples a mesh
        period) where the response differs (another orbit, a rattle), and the standard errors
        of a residual that is not white are too small.
    chaotic : bool
        Whether a slope exceeded :data:`SLOPE_LIMIT`.
    """

    determined: np.ndarray
    estimate: np.ndarray
    cov: np.ndarray
    se: np.ndarray
    residual: float
    residual_before: float
    points: int
    correlation: float = 0.0
    chaotic: bool = False


def window_fit(x: np.ndarray, residual: np.ndarray, slopes: np.ndarray,
               max_se: float) -> WindowFit:
    """The Gauss-Newton step of one window, with the parameters it does not determine held.

    Parameters
    ----------
    x : numpy.ndarray
        The current estimate, log-parameters (n,).
    residual : numpy.ndarray
        y - h(x) at the compared points, in units of the signal's rms (m,).
    slopes : numpy.ndarray
        dh/dx there, same units (n, m).
    max_se : float
        The largest relative standard error of a determined parameter.

    The least determined parameter is dropped until every remaining one is within ``max_se``
    (one that does not move the output at all first), as the offline fit does.
    """
    n, m = slopes.shape
    keep = np.ones(n, bool)
    with np.errstate(over='ignore', invalid='ignore'):      # a chaotic run's 1e200 slopes
        size = float(np.sqrt(np.max(np.mean(slopes * slopes, axis=1)))) if m else 0.0
    if not size <= SLOPE_LIMIT:
        held = _held(x, residual, m)
        held.chaotic = True
        return held
    while True:
        idx = np.flatnonzero(keep)
        if idx.size == 0 or m <= idx.size:
            return _held(x, residual, m)
        s = slopes[idx]
        norms = np.sqrt(np.einsum('ij,ij->i', s, s))
        if np.any(norms <= 1e-12 * np.sqrt(m)):
            keep[idx[int(np.argmin(norms))]] = False
            continue
        # Least squares on the columns scaled to unit norm: the conditioning of the
        # parameters' joint information, not of their units.
        a = (s / norms[:, None]).T
        u, sv, vt = np.linalg.svd(a, full_matrices=False)
        if sv[-1] <= 1e-10 * sv[0]:
            keep[idx[int(np.argmax(np.abs(vt[-1])))]] = False
            continue
        coef = vt.T @ ((u.T @ residual) / sv)
        delta = coef / norms
        after = residual - a @ coef
        s2 = max(float(after @ after) / (m - idx.size), NOISE_FLOOR ** 2)
        inv = (vt.T / sv ** 2) @ vt
        cov = s2 * inv / np.outer(norms, norms)
        se = np.sqrt(np.diag(cov))
        worst = int(np.argmax(se))
        if se[worst] > max_se:
            keep[idx[worst]] = False
            continue
        est = x.copy()
        est[idx] += delta
        se_all = np.full(n, np.inf)
        se_all[idx] = se
        return WindowFit(keep, est, cov, se_all, _rms(after), _rms(residual), m,
                         lag_correlation(after))


def _held(x: np.ndarray, residual: np.ndarray, m: int) -> WindowFit:
    n = x.size
    r = _rms(residual)
    return WindowFit(np.zeros(n, bool), x.copy(), np.zeros((0, 0)), np.full(n, np.inf), r, r,
                     m, lag_correlation(residual))


#: The lag-1 autocorrelation at or below which a fit's residual is taken for the sensors' white
#: noise (the model follows): what a fit leaves where it is off (a mesh order's amplitude or
#: phase) is correlated over the few samples of a mesh period. The tracker's default
#: ``track.max_correlation`` and calibrate's acceptance of the least squares from the start.
WHITE_CORRELATION = 0.3


def lag_correlation(v: np.ndarray) -> float:
    """The lag-1 autocorrelation of a residual (0 for white noise; NaN for fewer than 3)."""
    if v.size < 3:
        return float('nan')
    d = v - v.mean()
    den = float(d @ d)
    return float(d[1:] @ d[:-1]) / den if den > 0 else 0.0


def _rms(v: np.ndarray) -> float:
    return float(np.sqrt(np.mean(v * v))) if v.size else 0.0


def track_update(x: np.ndarray, cov: np.ndarray, fit: WindowFit,
                 process: float) -> tuple[np.ndarray, np.ndarray]:
    """The tracked estimate after a window: its prior widened by ``process``, then updated.

    Parameters
    ----------
    x, cov : numpy.ndarray
        The tracked estimate (log-parameters) and its covariance before the window.
    fit : WindowFit
        The window's own estimate of what it determines.
    process : float
        The prior's widening, drift^2 * every (log-parameters squared).

    Returns the estimate and covariance after it: a Kalman update with the window's
    estimate as the measurement of its determined parameters; the others keep their value
    (held), their covariance widened.
    """
    p = cov + process * np.eye(x.size)
    idx = np.flatnonzero(fit.determined)
    if idx.size == 0:
        return x.copy(), p
    h = np.zeros((idx.size, x.size))
    h[np.arange(idx.size), idx] = 1.0
    s = h @ p @ h.T + fit.cov
    gain = np.linalg.solve(s, h @ p).T
    # Held means held: what the window does not determine does not move through its
    # correlation with what it does (the covariance then in Joseph's form, valid for any gain).
    gain[~fit.determined] = 0.0
    x_new = x + gain @ (fit.estimate[idx] - x[idx])
    a = np.eye(x.size) - gain @ h
    p_new = a @ p @ a.T + gain @ fit.cov @ gain.T
    return x_new, 0.5 * (p_new + p_new.T)
