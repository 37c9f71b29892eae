"""Compiled kernels of the reduced dimensionless equations (2.9) and the fixed-step integrator.

Kernels are small and flat: they take packed float arrays (see
:mod:`gear_dynamics.model.gear_pair` for the packing) and never allocate in the inner loop.
Python-level orchestration lives in :mod:`gear_dynamics.model.engine`.

State vector ``y`` (14): x1, y1, z1, x2, y2, z2, lambda, then their tau-derivatives.
Clock vector ``clock`` (4): tau, mesh phase phi, omega_h = dphi/dtau, flank region.
The region (-1 coast contact, 0 separated, +1 drive contact) is integrator state: a sub-step is
integrated with the smooth extension of one region's formula, so every stage sees a smooth
right-hand side and the step keeps its order across impacts. Two schemes share the switch
location: classical RK4 (``order`` 4, the default everywhere) and Butcher's seven-stage
sixth-order method (``order`` 6), whose extremes are refined on the quintic Hermite.
"""

from __future__ import annotations

import math

import numpy as np

from gear_dynamics.model.jit import kernel, njit
from gear_dynamics.model.tooth_kernels import F_SPALLED, fault_inputs, flank_shift

# Indices into the packed parameter vector p.
P_ZETA = 0      # 0..5: zeta_1x, zeta_1y, zeta_1z, zeta_2x, zeta_2y, zeta_2z
P_K = 6         # 6..11: k_1x ... k_2z
P_ZETA_1H = 12
P_ZETA_2H = 13
P_K_1H = 14
P_K_2H = 15
P_ZETA_H = 16
P_A1 = 17
P_A2 = 18
P_A3 = 19
P_B = 20
P_F_1M = 21
P_K_HM1 = 22
P_K_HM2 = 23
P_OMEGA_T = 24
N_PARAMS = 25

# Clock vector layout.
C_TAU = 0
C_PHASE = 1
C_OMEGA = 2
C_REGION = 3

# State vector y: the 7 coordinates (x1, y1, z1, x2, y2, z2, lambda), then their rates.
N_STATE = 14
Y_LAMBDA = 6
Y_LAMBDA_DOT = 13

# Columns of a recorded trace: tau, phase, the 14 states, the mesh load P = g(lambda) f(lambda),
# then the refined min and max of lambda since the previous recorded row.
T_TAU = 0
T_PHASE = 1
T_STATE = 2                       # first of the 14 state columns
T_LAMBDA = T_STATE + Y_LAMBDA
T_LAMBDA_DOT = T_STATE + Y_LAMBDA_DOT
T_LOAD = 16
T_MIN = 17
T_MAX = 18
TRACE_COLS = 19

# The packed model every kernel reads: the tuple (p, kh1, kh2, te, rip, flt) of
# PackedModel.arrays, the tooth faults flt last (tooth_kernels),
# scalars laid out as the P_* indices and (n, 2) harmonic rows (A cos psi, A sin psi) of the
# drive / coast flank stiffness, the static TE and the torque ripple.

# Stats vector: lambda min, max, sum, sample count, flank switches.
S_MIN = 0
S_MAX = 1
S_SUM = 2
S_COUNT = 3
S_SWITCHES = 4
N_STATS = 5

_MAX_SEGMENTS = 6

#: Rows of the stepping work array: stages, the stage state (4), the result (5), and row 9,
#: whose first entry keeps lambda'' at the step's start (the first stage's, for the quintic
#: extreme refinement).
W_ROWS = 10
W_START = 9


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
    b = p[P_B]
    if region == 0:
        return 0.0
    factor = 1.0
    shift = 0.0
    if flt.shape[0] > 0:          # a cracked tooth's flank in mesh, a spall on it
        factor, _, shift = fault_inputs(phase, 0.0, 0.0, region, flt)
    if region > 0:
        load = flank_stiffness(phase, p[P_K_HM1], kh1) * (lam - b - shift)
    else:
        load = flank_stiffness(phase, p[P_K_HM2], kh2) * (lam + b - shift)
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
        g = (drive_side * (p[P_K_HM1] + harmonic_sum(c1, s1, kh1))
             + coast_side * (p[P_K_HM2] + harmonic_sum(c1, s1, kh2)))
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
        f1v = harmonic_sum(math.cos(p[P_OMEGA_T] * tau), math.sin(p[P_OMEGA_T] * tau), rip)
    drive = p[P_A3] * (p[P_F_1M] + f1v) + fe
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
    lam = y[Y_LAMBDA]
    lamd = y[Y_LAMBDA_DOT]
    load = g * (lam - region * p[P_B] - shift)   # g = 0 when separated
    a1 = p[P_A1]
    a2 = p[P_A2]
    a3 = p[P_A3]
    mesh1 = 2.0 * p[P_ZETA_1H] * lamd + p[P_K_1H] * load
    mesh2 = 2.0 * p[P_ZETA_2H] * lamd + p[P_K_2H] * load
    for i in range(7):
        dy[i] = y[7 + i]
    accelerations(y, p, mesh1, mesh2, drive - 2.0 * a3 * a3 * p[P_ZETA_H] * lamd - a3 * a3 * load,
                  a1, a2, a3, dy)
    return load


@kernel(inline='always')
def accelerations(y: np.ndarray, c: np.ndarray, mesh1: float, mesh2: float, head: float,
                  a1: float, a2: float, a3: float, out: np.ndarray) -> None:
    """The rate equations of (2.9), out[7:14], from their mesh terms.

    Shared by the right-hand side and its parameter derivative. ``c``: the bearing
    coefficients in the P_ZETA / P_K layout (the parameters, or their derivative); ``mesh1``
    and ``mesh2`` the mesh force seen by each body; ``head`` the lambda equation's own terms
    (its drive, damping and load), before the bodies' coupling.
    """
    for i in range(6):
        out[7 + i] = -2.0 * c[P_ZETA + i] * y[7 + i] - c[P_K + i] * y[i]
    out[7] += a1 * mesh1
    out[8] -= a2 * mesh1
    out[9] -= a3 * mesh1
    out[10] -= a1 * mesh2
    out[11] += a2 * mesh2
    out[12] += a3 * mesh2
    out[Y_LAMBDA_DOT] = head - (a1 * out[7] - a2 * out[8] - a3 * out[9] - a1 * out[10]
                                + a2 * out[11] + a3 * out[12])


@kernel
def rhs(tau: float, phase: float, omega: float, alpha: float, y: np.ndarray, region: int,
        m: tuple, dy: np.ndarray) -> float:
    """Right-hand side of (2.9) in region ``region``; writes dy and returns the mesh load P."""
    g, drive, shift = excitation(tau, phase, omega, alpha, region, m)
    return dynamics(y, g, drive, shift, region, m[0], dy)


@kernel
def rk4(y: np.ndarray, tau: float, phase: float, omega: float, alpha: float, h: float,
        region: int, m: tuple, w: np.ndarray) -> None:
    """One classical RK4 step of length h in a fixed region; the result goes to w[5].

    ``w`` is a work array of at least 6 rows of 14: k1..k4, a stage state, the result. The
    inputs are evaluated at the three distinct stage times only (stages 2 and 3 share theirs).
    """
    p = m[0]
    hh = 0.5 * h
    g, drive, sh = excitation(tau, phase, omega, alpha, region, m)
    dynamics(y, g, drive, sh, region, p, w[0])
    for i in range(N_STATE):
        w[4, i] = y[i] + hh * w[0, i]
    g, drive, sh = excitation(tau + hh, phase + omega * hh + 0.5 * alpha * hh * hh,
                          omega + alpha * hh, alpha, region, m)
    dynamics(w[4], g, drive, sh, region, p, w[1])
    for i in range(N_STATE):
        w[4, i] = y[i] + hh * w[1, i]
    dynamics(w[4], g, drive, sh, region, p, w[2])
    for i in range(N_STATE):
        w[4, i] = y[i] + h * w[2, i]
    g, drive, sh = excitation(tau + h, phase + omega * h + 0.5 * alpha * h * h, omega + alpha * h,
                          alpha, region, m)
    dynamics(w[4], g, drive, sh, region, p, w[3])
    for i in range(N_STATE):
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
    for i in range(N_STATE):
        w[4, i] = y[i] + h * (THIRD * w[0, i])
    g3, drive3, sh3 = inputs_after(tau, phase, omega, alpha, h / 3.0, region, m, ca, sa)
    dynamics(w[4], g3, drive3, sh3, region, p, w[1])
    for i in range(N_STATE):
        w[4, i] = y[i] + h * (2.0 / 3.0 * w[1, i])
    g, drive, sh = inputs_after(tau, phase, omega, alpha, 2.0 * h / 3.0, region, m, cc, sc)
    dynamics(w[4], g, drive, sh, region, p, w[2])
    for i in range(N_STATE):
        w[4, i] = y[i] + h * (TWELFTH * (w[0, i] - w[2, i]) + THIRD * w[1, i])
    dynamics(w[4], g3, drive3, sh3, region, p, w[3])
    for i in range(N_STATE):
        w[4, i] = y[i] + h * (-0.0625 * w[0, i] + 1.125 * w[1, i] - 0.1875 * w[2, i]
                              - 0.375 * w[3, i])
    g2, drive2, sh2 = inputs_after(tau, phase, omega, alpha, 0.5 * h, region, m, cb, sb)
    dynamics(w[4], g2, drive2, sh2, region, p, w[6])
    for i in range(N_STATE):
        w[4, i] = y[i] + h * (1.125 * w[1, i] - 0.375 * w[2, i] - 0.75 * w[3, i]
                              + 0.5 * w[6, i])
    dynamics(w[4], g2, drive2, sh2, region, p, w[7])
    for i in range(N_STATE):
        w[4, i] = y[i] + h * (9.0 / 44.0 * w[0, i] - 9.0 / 11.0 * w[1, i]
                              + 63.0 / 44.0 * w[2, i] + 18.0 / 11.0 * w[3, i]
                              - 16.0 / 11.0 * w[7, i])
    g, drive, sh = inputs_after(tau, phase, omega, alpha, h, region, m, cd, sd)
    dynamics(w[4], g, drive, sh, region, p, w[8])
    for i in range(N_STATE):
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


@kernel(inline='always')
def illinois(theta: float, f: float, lo: float, f_lo: float, hi: float, f_hi: float,
             side: int) -> tuple[float, float, float, float, int]:
    """One bracket update of Illinois regula falsi.

    f at theta replaces the end of its sign; the end kept twice running has its value halved
    (no stagnation).
    """
    if (f > 0) == (f_hi > 0):
        hi, f_hi = theta, f
        if side == 1:
            f_lo *= 0.5
        side = 1
    else:
        lo, f_lo = theta, f
        if side == -1:
            f_hi *= 0.5
        side = -1
    return lo, f_lo, hi, f_hi, side


@kernel
def hermite_crossing(l0: float, m0: float, l1: float, m1: float, h: float, level: float) -> float:
    """Fraction theta in (0, 1] where the cubic Hermite of lambda over a step crosses ``level``.

    l0, l1 are lambda at the ends, m0, m1 its derivatives, h the step. The crossing is bracketed
    (l0 and l1 lie on either side of level); Illinois regula falsi on the cubic needs no RHS call.
    """
    lo, hi = 0.0, 1.0
    f_lo, f_hi = l0 - level, l1 - level
    side = 0
    theta = 1.0
    for _ in range(40):
        if f_hi == f_lo:
            break
        theta = (lo * f_hi - hi * f_lo) / (f_hi - f_lo)
        t2 = theta * theta
        t3 = t2 * theta
        f = ((2 * t3 - 3 * t2 + 1) * l0 + (t3 - 2 * t2 + theta) * h * m0
             + (-2 * t3 + 3 * t2) * l1 + (t3 - t2) * h * m1) - level
        if abs(f) < 1e-15 * (1.0 + abs(level)):
            break
        lo, f_lo, hi, f_hi, side = illinois(theta, f, lo, f_lo, hi, f_hi, side)
    return min(max(theta, 1e-9), 1.0)


@kernel
def hermite_extremum(l0: float, m0: float, l1: float, m1: float, h: float) -> float:
    """The interior extreme value of the cubic Hermite of lambda over a step where m0 m1 <= 0."""
    a = 6.0 * (l0 - l1) + 3.0 * h * (m0 + m1)
    bb = -6.0 * (l0 - l1) - h * (4.0 * m0 + 2.0 * m1)
    c = h * m0
    theta = -1.0
    if abs(a) < 1e-300:
        if bb != 0.0:
            theta = -c / bb
    else:
        disc = bb * bb - 4.0 * a * c
        if disc >= 0.0:
            sq = math.sqrt(disc)
            q = -0.5 * (bb + math.copysign(sq, bb))
            r1 = q / a
            r2 = c / q if q != 0.0 else -1.0
            theta = r1 if 0.0 <= r1 <= 1.0 else r2
    if not 0.0 <= theta <= 1.0:
        return l0 if abs(m0) < abs(m1) else l1
    t2 = theta * theta
    t3 = t2 * theta
    return ((2 * t3 - 3 * t2 + 1) * l0 + (t3 - 2 * t2 + theta) * h * m0
            + (-2 * t3 + 3 * t2) * l1 + (t3 - t2) * h * m1)


@kernel
def quintic_extremum(l0: float, m0: float, a0: float, l1: float, m1: float, a1: float,
                     h: float) -> float:
    """The interior extreme value of the quintic Hermite of lambda over a step where m0 m1 <= 0.

    l0, l1 are lambda at the ends, m0, m1 its first and a0, a1 its second derivatives, h the
    step: the interpolant is exact to O(h^6), as the sixth-order step. Its derivative changes
    sign over the step; the root is bracketed and found by Illinois regula falsi.
    """
    d0 = h * m0
    d1 = h * m1
    s0 = h * h * a0
    s1 = h * h * a1
    lo, hi = 0.0, 1.0
    f_lo, f_hi = d0, d1
    theta = 0.0 if d0 == 0.0 else 1.0
    side = 0
    if d0 != 0.0 and d1 != 0.0:
        for _ in range(60):                   # Illinois regula falsi on the derivative
            theta = (lo * f_hi - hi * f_lo) / (f_hi - f_lo)
            t2 = theta * theta
            t3 = t2 * theta
            t4 = t3 * theta
            f = ((-30.0 * t2 + 60.0 * t3 - 30.0 * t4) * (l0 - l1)
                 + (1.0 - 18.0 * t2 + 32.0 * t3 - 15.0 * t4) * d0
                 + 0.5 * (2.0 * theta - 9.0 * t2 + 12.0 * t3 - 5.0 * t4) * s0
                 + (-12.0 * t2 + 28.0 * t3 - 15.0 * t4) * d1
                 + 0.5 * (3.0 * t2 - 8.0 * t3 + 5.0 * t4) * s1)
            if abs(f) <= 1e-15 * (abs(d0) + abs(d1)) or f_hi == f_lo:
                break
            lo, f_lo, hi, f_hi, side = illinois(theta, f, lo, f_lo, hi, f_hi, side)
    t2 = theta * theta
    t3 = t2 * theta
    t4 = t3 * theta
    t5 = t4 * theta
    return ((1.0 - 10.0 * t3 + 15.0 * t4 - 6.0 * t5) * l0
            + (theta - 6.0 * t3 + 8.0 * t4 - 3.0 * t5) * d0
            + 0.5 * (t2 - 3.0 * t3 + 3.0 * t4 - t5) * s0
            + (10.0 * t3 - 15.0 * t4 + 6.0 * t5) * l1
            + (-4.0 * t3 + 7.0 * t4 - 3.0 * t5) * d1
            + 0.5 * (t3 - 2.0 * t4 + t5) * s1)


#: Rows of the tangent work array ``wv``: the four stage slopes, the stage tangent, the stage
#: state and the parameter forcing.
WV_ROWS = 7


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
                  region: int, m: tuple, dp: np.ndarray) -> tuple[float, float]:
    """d(g, drive) along a parameter direction ``dp`` (a row of ``dm``: :func:`tangent_rk4`).

    The derivative of :func:`excitation_at` at fixed time, phase and speed: g and the drive
    are linear in the flank stiffness, static-TE and ripple rows and in f_1m; a tooth fault's
    stiffness factor scales dg as it scales g.
    """
    p, kh1, kh2, te, rip, flt = m
    off1 = N_PARAMS
    off2 = off1 + 2 * kh1.shape[0]
    off3 = off2 + 2 * kh2.shape[0]
    off4 = off3 + 2 * te.shape[0]
    dg = 0.0
    if region > 0:
        dg = dp[P_K_HM1] + flat_harmonic_sum(c1, s1, dp, off1, kh1.shape[0])
    elif region < 0:
        dg = dp[P_K_HM2] + flat_harmonic_sum(c1, s1, dp, off2, kh2.shape[0])
    dfe = 0.0
    cr = c1
    sr = s1
    for r in range(te.shape[0]):
        a, b = dp[off3 + 2 * r], dp[off3 + 2 * r + 1]
        dfe += (r + 1) * (r + 1) * omega * omega * (a * cr - b * sr)
        if alpha != 0.0:
            dfe += (r + 1) * alpha * (a * sr + b * cr)
        cr, sr = cr * c1 - sr * s1, sr * c1 + cr * s1
    df1v = 0.0
    if rip.shape[0] > 0:
        df1v = flat_harmonic_sum(math.cos(p[P_OMEGA_T] * tau), math.sin(p[P_OMEGA_T] * tau),
                                 dp, off4, rip.shape[0])
    if flt.shape[0] > 0 and region != 0:
        dg *= fault_inputs(phase, omega, alpha, region, flt)[0]
    return dg, p[P_A3] * (dp[P_F_1M] + df1v) + dfe


@kernel(inline='always')
def parameter_forcing(y: np.ndarray, g: float, shift: float, dg: float, ddrive: float,
                      region: int, p: np.ndarray, dp: np.ndarray, out: np.ndarray) -> None:
    """dF/dtheta of (2.9) at the state y along a parameter direction: writes ``out``.

    The derivative of :func:`dynamics` with y held: ``dp`` holds d(P_* scalars) first, dg and
    ddrive the inputs' (:func:`input_tangent`). With the flow's part (:func:`dynamics` of the
    tangent, linear) it is the right-hand side of the forward sensitivity equation
    ds/dtau = A s + dF/dtheta.
    """
    lam = y[Y_LAMBDA]
    lamd = y[Y_LAMBDA_DOT]
    gap = lam - region * p[P_B] - shift
    load = g * gap
    dload = dg * gap - g * region * dp[P_B]
    a1 = p[P_A1]
    a2 = p[P_A2]
    a3 = p[P_A3]
    dmesh1 = 2.0 * dp[P_ZETA_1H] * lamd + dp[P_K_1H] * load + p[P_K_1H] * dload
    dmesh2 = 2.0 * dp[P_ZETA_2H] * lamd + dp[P_K_2H] * load + p[P_K_2H] * dload
    for i in range(7):
        out[i] = 0.0
    accelerations(y, dp, dmesh1, dmesh2,
                  ddrive - 2.0 * a3 * a3 * dp[P_ZETA_H] * lamd - a3 * a3 * dload, a1, a2, a3, out)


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
    for i in range(N_STATE):
        wv[5, i] = y[i] + c * w[k - 1, i] if k > 0 else y[i]
    parameter_forcing(wv[5], g, shift, dg, ddrive, region, p, dm[d], wv[6])
    for i in range(N_STATE):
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
    # The stage times of :func:`rk4`: A depends on them only (the equations are linear in y).
    ph1 = phase + omega * hh + 0.5 * alpha * hh * hh
    ph2 = phase + omega * h + 0.5 * alpha * h * h
    g0, _, sh0 = excitation(tau, phase, omega, alpha, region, m)
    g1, _, sh1 = excitation(tau + hh, ph1, omega + alpha * hh, alpha, region, m)
    g2, _, sh2 = excitation(tau + h, ph2, omega + alpha * h, alpha, region, m)
    forced = dm.shape[1] > 0
    c0 = s0 = c1 = s1 = c2 = s2 = 0.0
    if forced:
        c0, s0 = math.cos(phase), math.sin(phase)
        c1, s1 = math.cos(ph1), math.sin(ph1)
        c2, s2 = math.cos(ph2), math.sin(ph2)
    dg0 = dd0 = dg1 = dd1 = dg2 = dd2 = 0.0
    for d in range(tan.shape[0]):
        if forced:
            dg0, dd0 = input_tangent(tau, phase, c0, s0, omega, alpha, region, m, dm[d])
            dg1, dd1 = input_tangent(tau + hh, ph1, c1, s1, omega + alpha * hh, alpha, region,
                                     m, dm[d])
            dg2, dd2 = input_tangent(tau + h, ph2, c2, s2, omega + alpha * h, alpha, region, m,
                                     dm[d])
        for i in range(N_STATE):
            wv[4, i] = tan[d, i]
        tangent_stage(d, dm, y, w, 0.0, 0, g0, sh0, dg0, dd0, region, p, wv)
        for i in range(N_STATE):
            wv[4, i] = tan[d, i] + hh * wv[0, i]
        tangent_stage(d, dm, y, w, hh, 1, g1, sh1, dg1, dd1, region, p, wv)
        for i in range(N_STATE):
            wv[4, i] = tan[d, i] + hh * wv[1, i]
        tangent_stage(d, dm, y, w, hh, 2, g1, sh1, dg1, dd1, region, p, wv)
        for i in range(N_STATE):
            wv[4, i] = tan[d, i] + h * wv[2, i]
        tangent_stage(d, dm, y, w, h, 3, g2, sh2, dg2, dd2, region, p, wv)
        for i in range(N_STATE):
            tan[d, i] += h / 6.0 * (wv[0, i] + 2.0 * wv[1, i] + 2.0 * wv[2, i] + wv[3, i])


@kernel(inline='always')
def region_shifted(lam: float, b: float, drive_shift: float, coast_shift: float) -> int:
    """:func:`region_of` with the flanks' surfaces shifted (spalls): lambda - shift vs +-b."""
    if lam - drive_shift > b:
        return 1
    if lam - coast_shift < -b:
        return -1
    return 0


@kernel(inline='always')
def crossing_level(region: int, r_end: int, b: float) -> float:
    """The boundary a trial step from ``region`` that ended in ``r_end`` crosses first: +-b."""
    return b if (region == 1 or (region == 0 and r_end == 1)) else -b


@kernel(inline='always')
def crossing_fraction(y: np.ndarray, w: np.ndarray, rem: float, level: float) -> float:
    """Where in the trial step (y -> w[5], length rem) lambda reaches ``level``, in (0, 1]."""
    return hermite_crossing(y[Y_LAMBDA], y[Y_LAMBDA_DOT], w[5, Y_LAMBDA], w[5, Y_LAMBDA_DOT],
                            rem, level)


@kernel(inline='always')
def region_after(level: float, lambda_dot: float) -> int:
    """The region on the side of the boundary ``level`` that the motion heads for."""
    if level > 0:
        return 1 if lambda_dot > 0 else 0
    return 0 if lambda_dot > 0 else -1


@kernel(inline='always')
def step(y: np.ndarray, tau: float, phase: float, omega: float, region: int, alpha: float,
         h: float, m: tuple, w: np.ndarray, tangents: tuple, order: int) -> tuple[int, int]:
    """Advance y by one fixed step h from (tau, phase, omega), locating flank switches inside it.

    Returns (region at the end, number of flank switches). ``order`` picks the scheme (4 or 6,
    :func:`integrate`). ``tangents`` = (tan, dm, wv): with rows in ``tan`` (n x 14), tangent
    vectors are carried through the same sub-steps (:func:`tangent_rk4`, work array ``wv``,
    WV_ROWS x 14; order 4 only): flow-Jacobian columns, or with ``dm`` forward sensitivities to
    parameters. A tangent is continuous at a switch: the right-hand side is (see
    :mod:`gear_dynamics.model.variational`). A trial step in the current
    region that ends in another region is cut at the crossing (located on the step's cubic
    Hermite, accurate to O(h^4), which costs only O(h^12) in the solution since the RHS is
    continuous there) and the rest of the step is integrated in the new region. The clock is
    passed as scalars: kept in arrays, every store into y or w would force LLVM to reload it.
    """
    b = m[0][P_B]
    flt = m[5]
    tan, dm, wv = tangents
    # A spall moves its flank's contact: lambda - shift = +-b.
    spalled = flt.shape[0] > 0 and flt[F_SPALLED] != 0.0
    done = 0.0
    switches = 0
    for seg in range(_MAX_SEGMENTS):
        rem = h - done
        t0 = tau + done
        ph0 = phase + omega * done + 0.5 * alpha * done * done
        om0 = omega + alpha * done
        integrate(order, y, t0, ph0, om0, alpha, rem, region, m, w)
        if seg == 0:                # lambda'' at the step's start, for the extreme refinement
            w[W_START, 0] = w[0, Y_LAMBDA_DOT]
        if spalled:
            # Both flanks' shifts at the trial's end: the region, and the crossing's far end.
            ph1 = ph0 + om0 * rem + 0.5 * alpha * rem * rem
            om1 = om0 + alpha * rem
            ud, dud = flank_shift(ph1, om1, 1, flt)
            uc, duc = flank_shift(ph1, om1, -1, flt)
            r_end = region_shifted(w[5, Y_LAMBDA], b, ud, uc)
        else:
            ud = dud = uc = duc = 0.0
            r_end = region_of(w[5, Y_LAMBDA], b)
        if r_end == region or seg == _MAX_SEGMENTS - 1 or rem <= 1e-12 * h:
            if tan.shape[0]:
                tangent_rk4(tan, dm, y, w, t0, ph0, om0, alpha, rem, region, m, wv)
            for i in range(N_STATE):
                y[i] = w[5, i]
            if r_end != region:
                switches += 1
                region = r_end
            break
        level = crossing_level(region, r_end, b)
        if spalled:
            # The crossing of lambda - shift on the cubic Hermite of both, the flank's shift.
            flank = 1 if level > 0 else -1
            u0, du0 = flank_shift(ph0, om0, flank, flt)
            u1, du1 = (ud, dud) if flank > 0 else (uc, duc)
            s = hermite_crossing(y[Y_LAMBDA] - u0, y[Y_LAMBDA_DOT] - du0, w[5, Y_LAMBDA] - u1,
                                 w[5, Y_LAMBDA_DOT] - du1, rem, level) * rem
        else:
            s = crossing_fraction(y, w, rem, level) * rem
        integrate(order, y, t0, ph0, om0, alpha, s, region, m, w)
        if tan.shape[0]:
            tangent_rk4(tan, dm, y, w, t0, ph0, om0, alpha, s, region, m, wv)
        for i in range(N_STATE):
            y[i] = w[5, i]
        done += s
        switches += 1
        rate = y[Y_LAMBDA_DOT]
        if spalled:
            rate -= flank_shift(phase + omega * done + 0.5 * alpha * done * done,
                                omega + alpha * done, 1 if level > 0 else -1, flt)[1]
        region = region_after(level, rate)
    return region, switches


@njit
def advance(y: np.ndarray, clock: np.ndarray, alpha: float, h: float, n_steps: int,
            stride: int, m: tuple, trace: np.ndarray, stats: np.ndarray, order: int) -> int:
    """Advance n_steps fixed steps; record every stride-th step end into trace; update stats.

    trace has TRACE_COLS columns (tau, phase, 14 states, P, lambda min and max since the previous
    row) and as many rows as it should hold
    (0 rows records nothing). stats accumulates lambda min / max (refined between grid points on
    the cubic Hermite, the quintic one at order 6), sum, count and flank switches. ``order``: the
    scheme, 4 or 6 (:func:`integrate`). Returns the number of rows written.
    Everything accumulates per step, so splitting a run into calls does not change a bit of it.
    """
    return advance_steps(y, clock, alpha, h, n_steps, stride, m, trace, stats, order,
                         np.empty((W_ROWS, N_STATE)), no_tangents())


@njit
def no_tangents() -> tuple:
    """The ``tangents`` of a step that carries none (three empty arrays: one compiled type)."""
    none = np.empty((0, N_STATE))
    return none, np.empty((0, 0)), none


@kernel
def advance_steps(y: np.ndarray, clock: np.ndarray, alpha: float, h: float, n_steps: int,
                  stride: int, m: tuple, trace: np.ndarray, stats: np.ndarray, order: int,
                  w: np.ndarray, tangents: tuple) -> int:
    """:func:`advance` with its work arrays given: ``w`` (W_ROWS x 14) and the ``tangents``.

    ``tangents``: (tan, dm, wv) of :func:`step` (:func:`no_tangents` for none). Carried, each
    recorded row also gets the n tangents in the columns after TRACE_COLS (tangent d's 14
    entries from TRACE_COLS + 14 d): the trace must be that wide.
    """
    tan = tangents[0]
    rows = trace.shape[0]
    k = 0
    lo = stats[S_MIN]
    hi = stats[S_MAX]
    total = stats[S_SUM]
    switches = 0
    tau = clock[C_TAU]
    phase = clock[C_PHASE]
    omega = clock[C_OMEGA]
    region = int(clock[C_REGION])
    next_row = stride
    row_lo = np.inf
    row_hi = -np.inf
    for i in range(n_steps):
        l0 = y[Y_LAMBDA]
        m0 = y[Y_LAMBDA_DOT]
        region, sw = step(y, tau, phase, omega, region, alpha, h, m, w, tangents, order)
        switches += sw
        tau += h
        phase += omega * h + 0.5 * alpha * h * h
        omega += alpha * h
        l1 = y[Y_LAMBDA]
        m1 = y[Y_LAMBDA_DOT]
        ext_lo = l1
        ext_hi = l1
        if m0 * m1 <= 0.0 and order == 6:
            rhs(tau, phase, omega, alpha, y, region, m, w[4])
            ext = quintic_extremum(l0, m0, w[W_START, 0], l1, m1, w[4, Y_LAMBDA_DOT], h)
            ext_lo = min(ext_lo, ext)
            ext_hi = max(ext_hi, ext)
        elif m0 * m1 <= 0.0:
            ext = hermite_extremum(l0, m0, l1, m1, h)
            ext_lo = min(ext_lo, ext)
            ext_hi = max(ext_hi, ext)
        lo = min(lo, ext_lo)
        hi = max(hi, ext_hi)
        row_lo = min(row_lo, ext_lo)
        row_hi = max(row_hi, ext_hi)
        total += l1
        if k < rows and i + 1 == next_row:
            next_row += stride
            trace[k, T_TAU] = tau
            trace[k, T_PHASE] = phase
            for j in range(N_STATE):
                trace[k, T_STATE + j] = y[j]
            trace[k, T_LOAD] = mesh_load(l1, phase, region, m)
            trace[k, T_MIN] = row_lo
            trace[k, T_MAX] = row_hi
            for d in range(tan.shape[0]):
                for j in range(N_STATE):
                    trace[k, TRACE_COLS + N_STATE * d + j] = tan[d, j]
            row_lo = np.inf
            row_hi = -np.inf
            k += 1
    clock[C_TAU] = tau
    clock[C_PHASE] = phase
    clock[C_OMEGA] = omega
    clock[C_REGION] = region
    stats[S_MIN] = lo
    stats[S_MAX] = hi
    stats[S_SUM] = total
    stats[S_COUNT] += n_steps
    stats[S_SWITCHES] += switches
    return k


@njit
def advance_plain_rk4(y: np.ndarray, clock: np.ndarray, h: float, n_steps: int,
                      m: tuple) -> None:
    """Plain RK4 with no switch location (the region is read from lambda at every stage).

    Kept only as the baseline of the convergence study: it drops to about second order in
    impacting regimes.
    """
    plain_rk4_steps(y, clock, h, n_steps, m, np.empty((5, N_STATE)))


@kernel
def plain_rk4_steps(y: np.ndarray, clock: np.ndarray, h: float, n_steps: int, m: tuple,
                    w: np.ndarray) -> None:
    """:func:`advance_plain_rk4` with its work array ``w`` (5 x 14) given."""
    b = m[0][P_B]
    tau = clock[C_TAU]
    phase = clock[C_PHASE]
    omega = clock[C_OMEGA]
    for _ in range(n_steps):
        hh = 0.5 * h
        rhs(tau, phase, omega, 0.0, y, region_of(y[Y_LAMBDA], b), m, w[0])
        for i in range(N_STATE):
            w[4, i] = y[i] + hh * w[0, i]
        rhs(tau + hh, phase + omega * hh, omega, 0.0, w[4], region_of(w[4, Y_LAMBDA], b), m,
            w[1])
        for i in range(N_STATE):
            w[4, i] = y[i] + hh * w[1, i]
        rhs(tau + hh, phase + omega * hh, omega, 0.0, w[4], region_of(w[4, Y_LAMBDA], b), m,
            w[2])
        for i in range(N_STATE):
            w[4, i] = y[i] + h * w[2, i]
        rhs(tau + h, phase + omega * h, omega, 0.0, w[4], region_of(w[4, Y_LAMBDA], b), m,
            w[3])
        for i in range(N_STATE):
            y[i] += h / 6.0 * (w[0, i] + 2.0 * w[1, i] + 2.0 * w[2, i] + w[3, i])
        tau += h
        phase += omega * h
    clock[C_TAU] = tau
    clock[C_PHASE] = phase
    clock[C_REGION] = region_of(y[Y_LAMBDA], b)


@kernel
def first_beyond(rows: np.ndarray, col: int, limit: float) -> int:  # pragma: no cover
    """The first row whose ``col`` is not within +-limit (NaN is not), or -1 if none.

    The health check of a segment's trace rows in one pass (lambda against the runaway
    limit: a non-finite state reaches lambda within a step).
    """
    for i in range(rows.shape[0]):
        v = rows[i, col]
        if not (-limit <= v <= limit):
            return i
    return -1


@kernel
def all_finite(a: np.ndarray, b: np.ndarray) -> bool:  # pragma: no cover - compiled
    """Whether every entry of two 1-D arrays is finite (the state and the clock)."""
    for i in range(a.size):
        if not np.isfinite(a[i]):
            return False
    for i in range(b.size):
        if not np.isfinite(b[i]):
            return False
    return True
