"""Compiled tangents: vectors carried through the same RK4 sub-steps as the state.

Flow-Jacobian columns, or with parameter directions the forward sensitivities to the gear
parameters (:func:`tangent_rk4`); continuous across a flank switch.
"""

from __future__ import annotations

import math

import numpy as np

from gear_dynamics.model import layout as L
from gear_dynamics.model.jit import kernel
from gear_dynamics.model.rhs_kernels import accelerations, dynamics, mesh_coupling
from gear_dynamics.model.tooth_kernels import fault_inputs

#: Rows of the tangent work array ``wv``: the four stage slopes, the stage tangent, the stage
#: state and the parameter forcing. With parameter directions, one row each after them: the
#: terms its forcing has (:func:`forcing_terms`).
WV_ROWS = 7
#: Columns of a direction's terms row (1.0 where the direction moves that part of the packed
#: model): the coefficients :func:`parameter_forcing` reads (bearings, mesh damping and
#: stiffness factors, the backlash), the drive and coast flanks' stiffness harmonics, the
#: static TE's, the torque ripple's.
TERM_COEFFS, TERM_KH1, TERM_KH2, TERM_TE, TERM_RIP = range(5)
#: The P_* entries of :data:`TERM_COEFFS`.
COEFF_ENTRIES = (*range(L.P_ZETA, L.P_K + 6), L.P_ZETA_1H, L.P_ZETA_2H, L.P_K_1H, L.P_K_2H,
                 L.P_ZETA_H, L.P_B)


def tangent_work(dm: np.ndarray, m: tuple) -> np.ndarray:
    """The work array ``wv`` of :func:`tangent_rk4` for the directions ``dm`` (n x L).

    After its :data:`WV_ROWS` rows, a row per direction of the terms its forcing has: a
    direction is sparse (khm1's moves P_K_HM1 alone), and a part it does not move is not
    evaluated (its terms are exact zeros: the same sums, but for the sign of a zero).
    """
    _, kh1, kh2, te, rip, _ = m
    wv = np.zeros((WV_ROWS + dm.shape[0], L.N_STATE))
    bounds = np.cumsum([L.N_PARAMS, 2 * kh1.shape[0], 2 * kh2.shape[0], 2 * te.shape[0],
                        2 * rip.shape[0]])
    for d, dp in enumerate(dm):
        row = wv[WV_ROWS + d]
        row[TERM_COEFFS] = float(np.any(dp[list(COEFF_ENTRIES)] != 0.0))
        for col, lo, hi in zip((TERM_KH1, TERM_KH2, TERM_TE, TERM_RIP), bounds, bounds[1:]):
            row[col] = float(np.any(dp[lo:hi] != 0.0))
    return wv


@kernel(inline='always')
def flat_harmonic_sum(c1: float, s1: float, v: np.ndarray, off: int, n: int) -> float:
    """:func:`harmonic_sum` of n rows stored flat in ``v`` from ``off`` (A cos psi, A sin psi)."""
    total = 0.0
    cr = c1
    sr = s1
    for r in range(n):
        total += v[off + 2 * r] * cr - v[off + 2 * r + 1] * sr
        cr, sr = cr * c1 - sr * s1, sr * c1 + cr * s1
    return total


@kernel(inline='always')
def input_tangent(tau: float, phase: float, c1: float, s1: float, omega: float, alpha: float,
                  region: int, m: tuple, dp: np.ndarray,
                  terms: np.ndarray) -> tuple[float, float]:
    """d(g, drive) along a parameter direction ``dp`` (a row of ``dm``: :func:`tangent_rk4`).

    The derivative of :func:`excitation_at` at fixed time, phase and speed: g and the drive
    are linear in the flank stiffness, static-TE and ripple rows and in f_1m; a tooth fault's
    stiffness factor scales dg as it scales g. ``terms``: the direction's row of
    :func:`tangent_work` (rows it does not move are not summed).
    """
    p, kh1, kh2, te, rip, flt = m
    off1 = L.N_PARAMS
    off2 = off1 + 2 * kh1.shape[0]
    off3 = off2 + 2 * kh2.shape[0]
    off4 = off3 + 2 * te.shape[0]
    dg = 0.0
    if region > 0:
        dg = dp[L.P_K_HM1]
        if terms[TERM_KH1] != 0.0:
            dg += flat_harmonic_sum(c1, s1, dp, off1, kh1.shape[0])
    elif region < 0:
        dg = dp[L.P_K_HM2]
        if terms[TERM_KH2] != 0.0:
            dg += flat_harmonic_sum(c1, s1, dp, off2, kh2.shape[0])
    dfe = 0.0
    cr = c1
    sr = s1
    for r in range(te.shape[0] if terms[TERM_TE] != 0.0 else 0):
        a, b = dp[off3 + 2 * r], dp[off3 + 2 * r + 1]
        dfe += (r + 1) * (r + 1) * omega * omega * (a * cr - b * sr)
        if alpha != 0.0:
            dfe += (r + 1) * alpha * (a * sr + b * cr)
        cr, sr = cr * c1 - sr * s1, sr * c1 + cr * s1
    df1v = 0.0
    if rip.shape[0] > 0 and terms[TERM_RIP] != 0.0:
        df1v = flat_harmonic_sum(math.cos(p[L.P_OMEGA_T] * tau), math.sin(p[L.P_OMEGA_T] * tau),
                                 dp, off4, rip.shape[0])
    if flt.shape[0] > 0 and region != 0:
        dg *= fault_inputs(phase, omega, alpha, region, flt)[0]
    return dg, p[L.P_A3] * (dp[L.P_F_1M] + df1v) + dfe


@kernel(inline='always')
def parameter_forcing(y: np.ndarray, g: float, shift: float, dg: float, ddrive: float,
                      region: int, p: np.ndarray, dp: np.ndarray, out: np.ndarray) -> None:
    """dF/dtheta of (2.9) at the state y along a parameter direction: writes ``out``.

    The derivative of :func:`dynamics` with y held: ``dp`` holds d(P_* scalars) first, dg and
    ddrive the inputs' (:func:`input_tangent`). With the flow's part (:func:`dynamics` of the
    tangent, linear) it is the right-hand side of the forward sensitivity equation
    ds/dtau = A s + dF/dtheta.
    """
    lam = y[L.Y_LAMBDA]
    lamd = y[L.Y_LAMBDA_DOT]
    gap = lam - region * p[L.P_B] - shift
    load = g * gap
    dload = dg * gap - g * region * dp[L.P_B]
    a1 = p[L.P_A1]
    a2 = p[L.P_A2]
    a3 = p[L.P_A3]
    dmesh1 = 2.0 * dp[L.P_ZETA_1H] * lamd + dp[L.P_K_1H] * load + p[L.P_K_1H] * dload
    dmesh2 = 2.0 * dp[L.P_ZETA_2H] * lamd + dp[L.P_K_2H] * load + p[L.P_K_2H] * dload
    for i in range(7):
        out[i] = 0.0
    accelerations(y, dp, dmesh1, dmesh2,
                  ddrive - 2.0 * a3 * a3 * dp[L.P_ZETA_H] * lamd - a3 * a3 * dload,
                  a1, a2, a3, out)


@kernel(inline='always')
def tangent_stage(d: int, dm: np.ndarray, y: np.ndarray, w: np.ndarray,
                  c: float, k: int, g: float, shift: float, dg: float, ddrive: float,
                  region: int, p: np.ndarray, wv: np.ndarray) -> None:
    """Stage k (0..3) slope of tangent d into wv[k], from the stage tangent in wv[4].

    The flow's part A s (:func:`dynamics` with no drive, region 0: the linear part); with
    parameter directions, plus dF/dtheta at the state's own stage y + c h k_{k-1} (c given
    as the multiple of h, its slope in w[k - 1]).
    """
    dynamics(wv[4], g, 0.0, 0.0, 0, p, wv[k])
    if dm.shape[1] == 0:
        return
    if wv[WV_ROWS + d, TERM_COEFFS] == 0.0:
        # Only the flank's stiffness and the drive move: the forcing is the load's and the
        # drive's alone, through the bodies' mesh coupling (none on the flank it does not
        # move, or apart), and of the stage state it needs lambda alone.
        if dg == 0.0 and ddrive == 0.0:
            return
        lam = y[L.Y_LAMBDA] + c * w[k - 1, L.Y_LAMBDA] if k > 0 else y[L.Y_LAMBDA]
        dload = dg * (lam - region * p[L.P_B] - shift)
        a3 = p[L.P_A3]
        for i in range(7, 13):
            wv[6, i] = 0.0
        mesh_coupling(p[L.P_K_1H] * dload, p[L.P_K_2H] * dload, ddrive - a3 * a3 * dload,
                      p[L.P_A1], p[L.P_A2], a3, wv[6])
        for i in range(7, L.N_STATE):
            wv[k, i] += wv[6, i]
        return
    for i in range(L.N_STATE):
        wv[5, i] = y[i] + c * w[k - 1, i] if k > 0 else y[i]
    parameter_forcing(wv[5], g, shift, dg, ddrive, region, p, dm[d], wv[6])
    for i in range(L.N_STATE):
        wv[k, i] += wv[6, i]


@kernel
def tangent_rk4(tan: np.ndarray, dm: np.ndarray, y: np.ndarray, w: np.ndarray, tau: float,
                phase: float, omega: float, alpha: float, h: float, region: int, m: tuple,
                wv: np.ndarray) -> None:
    """One RK4 step of the tangents ``tan`` (n x 14), in place, beside the state's step.

    Each row is a tangent vector s. With ``dm`` of no columns they are columns of the flow
    Jacobian: ds/dtau = A(tau, region) s, A the linear part of the right-hand side
    (:func:`dynamics` with no drive and no backlash offset, at the flank stiffness g of
    ``region``). With ``dm`` (n x L: d(packed model)/dtheta per row, the P_* scalars, then the
    kh1, kh2, te and rip rows flat) they are forward sensitivities, ds/dtau = A s + dF/dtheta,
    whose forcing is evaluated at the state's RK4 stages: ``y`` is the step's start and ``w``
    holds the state's stage slopes (:func:`rk4` just called on the same sub-step), so the result
    is the exact derivative of the RK4 step. ``wv``: a (WV_ROWS, 14) work array.
    """
    p = m[0]
    hh = 0.5 * h
    # The stage times of :func:`rk4`: A depends on them only (the equations are linear in y);
    # the inputs there are the state's step's (row W_START of w: g, shift, cos, sin each).
    ph1 = phase + omega * hh + 0.5 * alpha * hh * hh
    ph2 = phase + omega * h + 0.5 * alpha * h * h
    j = L.W_STAGE_INPUTS
    e = w[L.W_START]
    g0, sh0, c0, s0 = e[j], e[j + 1], e[j + 2], e[j + 3]
    g1, sh1, c1, s1 = e[j + 4], e[j + 5], e[j + 6], e[j + 7]
    g2, sh2, c2, s2 = e[j + 8], e[j + 9], e[j + 10], e[j + 11]
    forced = dm.shape[1] > 0
    dg0 = dd0 = dg1 = dd1 = dg2 = dd2 = 0.0
    for d in range(tan.shape[0]):
        if forced:
            terms = wv[WV_ROWS + d]
            dg0, dd0 = input_tangent(tau, phase, c0, s0, omega, alpha, region, m, dm[d], terms)
            dg1, dd1 = input_tangent(tau + hh, ph1, c1, s1, omega + alpha * hh, alpha, region,
                                     m, dm[d], terms)
            dg2, dd2 = input_tangent(tau + h, ph2, c2, s2, omega + alpha * h, alpha, region, m,
                                     dm[d], terms)
        for i in range(L.N_STATE):
            wv[4, i] = tan[d, i]
        tangent_stage(d, dm, y, w, 0.0, 0, g0, sh0, dg0, dd0, region, p, wv)
        for i in range(L.N_STATE):
            wv[4, i] = tan[d, i] + hh * wv[0, i]
        tangent_stage(d, dm, y, w, hh, 1, g1, sh1, dg1, dd1, region, p, wv)
        for i in range(L.N_STATE):
            wv[4, i] = tan[d, i] + hh * wv[1, i]
        tangent_stage(d, dm, y, w, hh, 2, g1, sh1, dg1, dd1, region, p, wv)
        for i in range(L.N_STATE):
            wv[4, i] = tan[d, i] + h * wv[2, i]
        tangent_stage(d, dm, y, w, h, 3, g2, sh2, dg2, dd2, region, p, wv)
        for i in range(L.N_STATE):
            tan[d, i] += h / 6.0 * (wv[0, i] + 2.0 * wv[1, i] + 2.0 * wv[2, i] + wv[3, i])
