"""Compiled right-hand side of the reduced equations (2.9) and the Runge-Kutta schemes.

The mesh load of a flank region, the excitation (stiffness, static TE, torque ripple), the
dynamics and one fixed-region step of RK4 or Butcher's sixth-order method (:func:`integrate`).
"""

from __future__ import annotations

import math

import numpy as np

from gear_dynamics.model import layout as L
from gear_dynamics.model.jit import kernel
from gear_dynamics.model.tooth_kernels import fault_inputs


@kernel(inline='always')
def region_of(lam: float, b: float) -> int:
    """Flank region of lambda: +1 drive contact (lam > b), -1 coast contact (lam < -b), else 0."""
    if lam > b:
        return 1
    if lam < -b:
        return -1
    return 0


@kernel(inline='always')
def harmonic_sum(c1: float, s1: float, harm: np.ndarray) -> float:
    """sum_r A_r cos(r phi + psi_r) from c1 = cos(phi), s1 = sin(phi).

    ``harm`` rows hold (A_r cos psi_r, A_r sin psi_r); cos(r phi), sin(r phi) follow by the
    angle-addition recurrence, so any number of harmonics costs one cos and one sin in all.
    """
    total = 0.0
    cr = c1
    sr = s1
    for r in range(harm.shape[0]):
        total += harm[r, 0] * cr - harm[r, 1] * sr
        cr, sr = cr * c1 - sr * s1, sr * c1 + cr * s1
    return total


@kernel
def flank_stiffness(phase: float, mean: float, harm: np.ndarray) -> float:
    """g_j(phi) = k_hmj + sum_r k_har_j cos(r phi + phi_hr_j) (harm rows: A cos psi, A sin psi)."""
    return mean + harmonic_sum(math.cos(phase), math.sin(phase), harm)


@kernel
def mesh_load(lam: float, phase: float, region: int, m: tuple) -> float:
    """P = g(lambda) f(lambda), the elastic mesh load of a flank region (smooth extension)."""
    p, kh1, kh2, flt = m[0], m[1], m[2], m[5]
    b = p[L.P_B]
    if region == 0:
        return 0.0
    factor = 1.0
    shift = 0.0
    if flt.shape[0] > 0:          # a cracked tooth's flank in mesh, a spall on it
        factor, _, shift = fault_inputs(phase, 0.0, 0.0, region, flt)
    if region > 0:
        load = flank_stiffness(phase, p[L.P_K_HM1], kh1) * (lam - b - shift)
    else:
        load = flank_stiffness(phase, p[L.P_K_HM2], kh2) * (lam + b - shift)
    if flt.shape[0] > 0:
        load *= factor
    return load


@kernel(inline='always')
def excitation(tau: float, phase: float, omega: float, alpha: float, region: int,
               m: tuple) -> tuple[float, float, float]:
    """The time-varying inputs at one instant: (g, drive, shift); harmonic rows (A cos, A sin).

    g is the stiffness of the region's flank (0 when separated), shift its surface deviation
    (a spall; 0 for a healthy pair: :func:`dynamics`); drive is the external forcing
    of the lambda equation, a3 f_1m + a3 f_1v(tau) + fe(tau), with ``omega`` = dphi/dtau and
    ``alpha`` = d2phi/dtau2 in fe = -e''/l = sum_r F_e,r [(r omega)^2 cos(r phi + phi_e)
    + r alpha sin(r phi + phi_e)], which keeps the excitation exact through a speed ramp.
    """
    return excitation_at(tau, phase, math.cos(phase), math.sin(phase), omega, alpha, region, m)


@kernel(inline='always')
def excitation_at(tau: float, phase: float, c1: float, s1: float, omega: float, alpha: float,
                  region: int, m: tuple) -> tuple[float, float, float]:
    """:func:`excitation` from c1 = cos(phi), s1 = sin(phi) (a caller that has them).

    The tooth faults (an empty ``m[5]`` for a healthy pair) scale the flank stiffness, add
    their TE's forcing and shift the flank's contact (a spall); they alone read ``phase``.
    """
    p, kh1, kh2, te, rip, flt = m
    # Branch-free selection between the flanks (branching between them cost ~1.6x in the stage
    # loop); apart, no flank stiffness is evaluated at all.
    g = 0.0
    if region != 0:
        drive_side = 1.0 if region > 0 else 0.0
        coast_side = 1.0 - drive_side
        g = (drive_side * (p[L.P_K_HM1] + harmonic_sum(c1, s1, kh1))
             + coast_side * (p[L.P_K_HM2] + harmonic_sum(c1, s1, kh2)))
    # fe = sum_r F_r [(r omega)^2 cos(r phi + psi_r) + r alpha sin(r phi + psi_r)]
    fe = 0.0
    cr = c1
    sr = s1
    for r in range(te.shape[0]):
        cos_r = te[r, 0] * cr - te[r, 1] * sr
        fe += (r + 1) * (r + 1) * omega * omega * cos_r
        if alpha != 0.0:  # only during a speed ramp
            fe += (r + 1) * alpha * (te[r, 0] * sr + te[r, 1] * cr)
        cr, sr = cr * c1 - sr * s1, sr * c1 + cr * s1
    f1v = 0.0
    if rip.shape[0] > 0:
        f1v = harmonic_sum(math.cos(p[L.P_OMEGA_T] * tau), math.sin(p[L.P_OMEGA_T] * tau), rip)
    drive = p[L.P_A3] * (p[L.P_F_1M] + f1v) + fe
    shift = 0.0
    if flt.shape[0] > 0:
        factor, fault_fe, shift = fault_inputs(phase, omega, alpha, region, flt)
        g *= factor
        drive += fault_fe
    return g, drive, shift


@kernel(inline='always')
def dynamics(y: np.ndarray, g: float, drive: float, shift: float, region: int, p: np.ndarray,
             dy: np.ndarray) -> float:
    """The algebraic part of (2.9): writes dy/dtau for given inputs and returns P = g f(lambda).

    ``shift``: the flank's surface deviation (a spall, / l; 0 for a healthy pair, the same
    bits): the load is g (lambda - region b - shift).
    """
    lam = y[L.Y_LAMBDA]
    lamd = y[L.Y_LAMBDA_DOT]
    load = g * (lam - region * p[L.P_B] - shift)   # g = 0 when separated
    a1 = p[L.P_A1]
    a2 = p[L.P_A2]
    a3 = p[L.P_A3]
    mesh1 = 2.0 * p[L.P_ZETA_1H] * lamd + p[L.P_K_1H] * load
    mesh2 = 2.0 * p[L.P_ZETA_2H] * lamd + p[L.P_K_2H] * load
    for i in range(7):
        dy[i] = y[7 + i]
    accelerations(y, p, mesh1, mesh2,
                  drive - 2.0 * a3 * a3 * p[L.P_ZETA_H] * lamd - a3 * a3 * load, a1, a2, a3, dy)
    return load


@kernel(inline='always')
def accelerations(y: np.ndarray, c: np.ndarray, mesh1: float, mesh2: float, head: float,
                  a1: float, a2: float, a3: float, out: np.ndarray) -> None:
    """The rate equations of (2.9), out[7:14], from their mesh terms.

    Shared by the right-hand side and its parameter derivative. ``c``: the bearing
    coefficients in the L.P_ZETA / L.P_K layout (the parameters, or their derivative); ``mesh1``
    and ``mesh2`` the mesh force seen by each body; ``head`` the lambda equation's own terms
    (its drive, damping and load), before the bodies' coupling.
    """
    for i in range(6):
        out[7 + i] = -2.0 * c[L.P_ZETA + i] * y[7 + i] - c[L.P_K + i] * y[i]
    mesh_coupling(mesh1, mesh2, head, a1, a2, a3, out)


@kernel(inline='always')
def mesh_coupling(mesh1: float, mesh2: float, head: float, a1: float, a2: float, a3: float,
                  out: np.ndarray) -> None:
    """:func:`accelerations`' mesh terms, added to the bearing terms in out[7:13]; out[13].

    The lambda equation (out[13]) is ``head`` less the bodies' coupling, from out[7:13].
    """
    out[7] += a1 * mesh1
    out[8] -= a2 * mesh1
    out[9] -= a3 * mesh1
    out[10] -= a1 * mesh2
    out[11] += a2 * mesh2
    out[12] += a3 * mesh2
    out[L.Y_LAMBDA_DOT] = head - (a1 * out[7] - a2 * out[8] - a3 * out[9] - a1 * out[10]
                                + a2 * out[11] + a3 * out[12])


@kernel
def rhs(tau: float, phase: float, omega: float, alpha: float, y: np.ndarray, region: int,
        m: tuple, dy: np.ndarray) -> float:
    """Right-hand side of (2.9) in region ``region``; writes dy and returns the mesh load P."""
    g, drive, shift = excitation(tau, phase, omega, alpha, region, m)
    return dynamics(y, g, drive, shift, region, m[0], dy)


@kernel(inline='always')
def stage_inputs(tau: float, phase: float, omega: float, alpha: float, region: int, m: tuple,
                 w: np.ndarray, k: int) -> tuple[float, float, float]:
    """:func:`excitation` at RK4 stage time k (0..2), kept in row W_START of ``w``.

    Returns (g, drive, shift); keeps (g, shift, cos phi, sin phi) from entry
    W_STAGE_INPUTS + 4 k for :func:`tangent_rk4` of the same sub-step.
    """
    c1 = math.cos(phase)
    s1 = math.sin(phase)
    g, drive, shift = excitation_at(tau, phase, c1, s1, omega, alpha, region, m)
    j = L.W_STAGE_INPUTS + 4 * k
    w[L.W_START, j] = g
    w[L.W_START, j + 1] = shift
    w[L.W_START, j + 2] = c1
    w[L.W_START, j + 3] = s1
    return g, drive, shift


@kernel
def rk4(y: np.ndarray, tau: float, phase: float, omega: float, alpha: float, h: float,
        region: int, m: tuple, w: np.ndarray) -> None:
    """One classical RK4 step of length h in a fixed region; the result goes to w[5].

    ``w`` is a (W_ROWS, 14) work array: k1..k4, a stage state, the result, and the inputs at
    the three distinct stage times (stages 2 and 3 share theirs), which are evaluated there
    only, in row W_START from W_STAGE_INPUTS (for :func:`tangent_rk4` of the same sub-step).
    """
    p = m[0]
    hh = 0.5 * h
    g, drive, sh = stage_inputs(tau, phase, omega, alpha, region, m, w, 0)
    dynamics(y, g, drive, sh, region, p, w[0])
    for i in range(L.N_STATE):
        w[4, i] = y[i] + hh * w[0, i]
    g, drive, sh = stage_inputs(tau + hh, phase + omega * hh + 0.5 * alpha * hh * hh,
                                omega + alpha * hh, alpha, region, m, w, 1)
    dynamics(w[4], g, drive, sh, region, p, w[1])
    for i in range(L.N_STATE):
        w[4, i] = y[i] + hh * w[1, i]
    dynamics(w[4], g, drive, sh, region, p, w[2])
    for i in range(L.N_STATE):
        w[4, i] = y[i] + h * w[2, i]
    g, drive, sh = stage_inputs(tau + h, phase + omega * h + 0.5 * alpha * h * h,
                                omega + alpha * h, alpha, region, m, w, 2)
    dynamics(w[4], g, drive, sh, region, p, w[3])
    for i in range(L.N_STATE):
        w[5, i] = y[i] + h / 6.0 * (w[0, i] + 2.0 * w[1, i] + 2.0 * w[2, i] + w[3, i])


@kernel(inline='always')
def inputs_after(tau: float, phase: float, omega: float, alpha: float, dt: float, region: int,
                 m: tuple, c: float, sn: float) -> tuple[float, float, float]:
    """:func:`excitation` at tau + dt on the step's clock.

    At constant speed (alpha = 0) the phase advances linearly and (c, sn) is (cos, sin) of
    the phase at tau + dt, computed by the caller by rotation; in a ramp (the phase is
    quadratic in time) the phase is evaluated directly.
    """
    at = phase + omega * dt + 0.5 * alpha * dt * dt
    if alpha != 0.0:
        c, sn = math.cos(at), math.sin(at)
    # One inlined copy of the series per stage (two would double rk6's compile time).
    return excitation_at(tau + dt, at, c, sn, omega + alpha * dt, alpha, region, m)


# Butcher's coefficients that are not exact binary fractions, as products: a division by a
# constant is not turned into a multiplication without fast-math, and costs far more.
THIRD = 1.0 / 3.0


TWELFTH = 1.0 / 12.0


@kernel
def rk6(y: np.ndarray, tau: float, phase: float, omega: float, alpha: float, h: float,
        region: int, m: tuple, w: np.ndarray) -> None:
    """One step of Butcher's seven-stage sixth-order Runge-Kutta method in a fixed region.

    The result goes to w[5], as :func:`rk4`'s. ``w`` is a (W_ROWS, 14) work array: k1..k4 in
    rows 0-3, the stage state in row 4, k5..k7 in rows 6-8. The inputs are evaluated at the five
    distinct stage times c = 0, 1/3, 2/3, 1/2, 1 (stages 4 and 6 share theirs with 2 and 5).
    """
    p = m[0]
    # cos and sin of the stage phases phi + k omega h / 6 (k = 0, 2, 3, 4, 6) from two pairs,
    # by rotation (used at constant speed only: see inputs_after).
    c0, s0 = math.cos(phase), math.sin(phase)
    cr, sr = math.cos(omega * h / 6.0), math.sin(omega * h / 6.0)
    c2, s2 = cr * cr - sr * sr, 2.0 * sr * cr                        # rotation by 2 h / 6
    ca, sa = c0 * c2 - s0 * s2, s0 * c2 + c0 * s2                    # c = 1/3
    cb, sb = ca * cr - sa * sr, sa * cr + ca * sr                    # c = 1/2
    cc, sc = ca * c2 - sa * s2, sa * c2 + ca * s2                    # c = 2/3
    cd, sd = cc * c2 - sc * s2, sc * c2 + cc * s2                    # c = 1
    g, drive, sh = inputs_after(tau, phase, omega, alpha, 0.0, region, m, c0, s0)
    dynamics(y, g, drive, sh, region, p, w[0])
    for i in range(L.N_STATE):
        w[4, i] = y[i] + h * (THIRD * w[0, i])
    g3, drive3, sh3 = inputs_after(tau, phase, omega, alpha, h / 3.0, region, m, ca, sa)
    dynamics(w[4], g3, drive3, sh3, region, p, w[1])
    for i in range(L.N_STATE):
        w[4, i] = y[i] + h * (2.0 / 3.0 * w[1, i])
    g, drive, sh = inputs_after(tau, phase, omega, alpha, 2.0 * h / 3.0, region, m, cc, sc)
    dynamics(w[4], g, drive, sh, region, p, w[2])
    for i in range(L.N_STATE):
        w[4, i] = y[i] + h * (TWELFTH * (w[0, i] - w[2, i]) + THIRD * w[1, i])
    dynamics(w[4], g3, drive3, sh3, region, p, w[3])
    for i in range(L.N_STATE):
        w[4, i] = y[i] + h * (-0.0625 * w[0, i] + 1.125 * w[1, i] - 0.1875 * w[2, i]
                              - 0.375 * w[3, i])
    g2, drive2, sh2 = inputs_after(tau, phase, omega, alpha, 0.5 * h, region, m, cb, sb)
    dynamics(w[4], g2, drive2, sh2, region, p, w[6])
    for i in range(L.N_STATE):
        w[4, i] = y[i] + h * (1.125 * w[1, i] - 0.375 * w[2, i] - 0.75 * w[3, i]
                              + 0.5 * w[6, i])
    dynamics(w[4], g2, drive2, sh2, region, p, w[7])
    for i in range(L.N_STATE):
        w[4, i] = y[i] + h * (9.0 / 44.0 * w[0, i] - 9.0 / 11.0 * w[1, i]
                              + 63.0 / 44.0 * w[2, i] + 18.0 / 11.0 * w[3, i]
                              - 16.0 / 11.0 * w[7, i])
    g, drive, sh = inputs_after(tau, phase, omega, alpha, h, region, m, cd, sd)
    dynamics(w[4], g, drive, sh, region, p, w[8])
    for i in range(L.N_STATE):
        w[5, i] = y[i] + h * (11.0 / 120.0 * (w[0, i] + w[8, i])
                              + 27.0 / 40.0 * (w[2, i] + w[3, i])
                              - 4.0 / 15.0 * (w[6, i] + w[7, i]))


@kernel(inline='always')
def integrate(order: int, y: np.ndarray, tau: float, phase: float, omega: float, alpha: float,
              h: float, region: int, m: tuple, w: np.ndarray) -> None:
    """One step of the scheme of ``order`` (4 or 6) in a fixed region; the result in w[5]."""
    if order == 6:
        rk6(y, tau, phase, omega, alpha, h, region, m, w)
    else:
        rk4(y, tau, phase, omega, alpha, h, region, m, w)
