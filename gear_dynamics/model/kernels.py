"""Compiled kernels of the reduced dimensionless equations (2.9) and the fixed-step integrator.

Kernels are small and flat: they take packed float arrays (see
:mod:`gear_dynamics.model.gear_pair` for the packing) and never allocate in the inner loop.
Python-level orchestration lives in :mod:`gear_dynamics.model.engine`. This module steps:
the switch location and the fixed step across flank changes (:func:`step`), and the loops
over steps; the right-hand side and the schemes are :mod:`~gear_dynamics.model.rhs_kernels`,
the tangents :mod:`~gear_dynamics.model.tangent_kernels`, the index layouts
:mod:`~gear_dynamics.model.layout` (re-exported here: ``K.N_STATE``).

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

# The layouts, the right-hand side and the tangents, re-exported: K.N_STATE, K.rhs, ...
from gear_dynamics.model.layout import (  # noqa: F401
    C_OMEGA,
    C_PHASE,
    C_REGION,
    C_TAU,
    N_PARAMS,
    N_STATE,
    N_STATS,
    P_A1,
    P_A2,
    P_A3,
    P_B,
    P_F_1M,
    P_K,
    P_K_1H,
    P_K_2H,
    P_K_HM1,
    P_K_HM2,
    P_OMEGA_T,
    P_ZETA,
    P_ZETA_1H,
    P_ZETA_2H,
    P_ZETA_H,
    S_COUNT,
    S_MAX,
    S_MIN,
    S_SUM,
    S_SWITCHES,
    T_LAMBDA,
    T_LAMBDA_DOT,
    T_LOAD,
    T_MAX,
    T_MIN,
    T_PHASE,
    T_STATE,
    T_TAU,
    TRACE_COLS,
    W_ROWS,
    W_START,
    Y_LAMBDA,
    Y_LAMBDA_DOT,
)
from gear_dynamics.model.rhs_kernels import (  # noqa: F401
    harmonic_sum,
    integrate,
    mesh_load,
    region_of,
    rhs,
)
from gear_dynamics.model.tangent_kernels import tangent_rk4, tangent_work, WV_ROWS  # noqa: F401
from gear_dynamics.model.tooth_kernels import F_SPALLED, flank_shift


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


#: Most pieces a step is cut into at flank switches (more in one step is a chattering state).
_MAX_SEGMENTS = 6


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
