"""Compiled kernels of the tooth faults: a tooth's load share, its crack and its TE deviations.

The packed fault vector ``flt`` (:meth:`gear_dynamics.model.faults.ToothFaults.packed`) is
empty for a healthy pair, and every kernel of the stepping loop then skips the faults at the
cost of one test: a healthy pair integrates to the same bits as without faults.

Mesh cycles x = phi / (2 pi) count the teeth through the mesh: pinion tooth j (1..Z1) enters
at x = m for every m = j - 1 (mod Z1), the gear's the same with Z2, and a tooth stays in mesh
for the contact ratio eps mesh cycles. Its load share over its engagement, s = x - m, is

    H(s) = S(s / (eps - 1)) - S((s - 1) / (eps - 1)),   0 <= s < eps,

with S the C2 smooth step 6u^5 - 15u^4 + 10u^3 (0 below u = 0, 1 above u = 1): the shares of
all the teeth in mesh sum to 1 at every x (the sum telescopes), a tooth carries the whole load
where it is alone in contact (eps < 2), and the load passes from tooth to tooth over eps - 1
mesh cycles.
"""

from __future__ import annotations

import math

import numpy as np

from gear_dynamics.model.jit import kernel

# The packed fault vector: the contact ratio, then one block per member (pinion, gear).
F_EPS = 0
F_PINION = 1
F_GEAR = 8
# Offsets in a member's block.
M_Z = 0             # tooth number Z
M_TOOTH = 1         # the faulty tooth, 1..Z (0: none)
M_LOSS = 2          # crack: fraction of the flank stiffness lost at a full load share
M_FLANK = 3         # the cracked flank: +1 drive, -1 coast, 0 both
M_SPALL = 4         # spall: TE deviation at a full load share, / l
M_RUNOUT = 5        # runout: once-per-revolution TE amplitude, / l
M_PITCH = 6         # index in flt of the Z pitch errors (/ l), -1 for none
M_SIZE = 7
F_SPALLED = F_GEAR + M_SIZE    # 1 if a spall moves a flank's contact (the switch location)
F_HEADER = F_SPALLED + 1       # the pitch errors follow


@kernel(inline='always')
def smooth_step(u: float) -> tuple[float, float, float]:
    """S(u) = 6u^5 - 15u^4 + 10u^3 on [0, 1], 0 below, 1 above; with S' and S''."""
    if u <= 0.0:
        return 0.0, 0.0, 0.0
    if u >= 1.0:
        return 1.0, 0.0, 0.0
    v = 1.0 - u
    return (u * u * u * (10.0 - 15.0 * u + 6.0 * u * u), 30.0 * u * u * v * v,
            60.0 * u * v * (1.0 - 2.0 * u))


@kernel
def load_share(s: float, eps: float) -> tuple[float, float, float]:
    """A tooth's load share H(s) at s mesh cycles into its engagement; with dH/ds, d2H/ds2."""
    w = 1.0 / (eps - 1.0)
    a, da, dda = smooth_step(s * w)
    c, dc, ddc = smooth_step((s - 1.0) * w)
    return a - c, (da - dc) * w, (dda - ddc) * w * w


@kernel
def member_faults(x: float, region: int, flt: np.ndarray,
                  at: int) -> tuple[float, float, float, float, float, float]:
    """One member's faults at mesh cycle x: (crack factor, e, de/dx, d2e/dx2, u, du/dx).

    The crack factor multiplies the stiffness of the flank in contact ``region`` (+1 drive,
    -1 coast, 0 none); e is the TE of the pitch errors and the runout, / l (both flanks); u is
    the spall's deviation of its tooth's flank surface, / l (the caller applies it to the
    member's flank, :func:`flank_shift`).
    """
    eps = flt[F_EPS]
    z = int(flt[at + M_Z])
    tooth = int(flt[at + M_TOOTH]) - 1
    pitch = int(flt[at + M_PITCH])
    runout = flt[at + M_RUNOUT]
    if tooth < 0 and pitch < 0 and runout == 0.0:
        return 1.0, 0.0, 0.0, 0.0, 0.0, 0.0     # a healthy member beside a faulty one
    flank = int(flt[at + M_FLANK])
    cracked = region != 0 and (flank == 0 or flank == region)
    loss = flt[at + M_LOSS] if cracked else 0.0
    spall = flt[at + M_SPALL]
    share = 0.0
    dshare = 0.0
    e = 0.0
    de = 0.0
    dde = 0.0
    if pitch < 0:
        # The damaged tooth alone: its engagement nearest x, s cycles in (tooth 1 at x = 0).
        if tooth >= 0:
            s = (x - tooth) % z
            if s < eps:
                share, dshare, _ = load_share(s, eps)
    else:
        first = math.floor(x)
        for k in range(int(math.ceil(eps)) + 1):
            cycle = first - k
            s = x - cycle
            if s >= eps:
                break
            j = int(cycle % z)
            h, dh, ddh = load_share(s, eps)
            amp = flt[pitch + j]
            if j == tooth:
                share += h
                dshare += dh
            e += amp * h
            de += amp * dh
            dde += amp * ddh
    if runout != 0.0:          # once per revolution: x / z revolutions
        w = (2.0 * math.pi) / z
        c = math.cos(w * x)
        sn = math.sin(w * x)
        e += runout * sn
        de += runout * w * c
        dde -= runout * w * w * sn
    return 1.0 - loss * share, e, de, dde, spall * share, spall * dshare


@kernel(inline='always')
def _on_flank(flt: np.ndarray, at: int, flank: int) -> bool:
    """Whether the member's faulty flank (drive +1, coast -1, both 0) is ``flank``."""
    code = int(flt[at + M_FLANK])
    return flank != 0 and (code == 0 or code == flank)


@kernel
def fault_inputs(phase: float, omega: float, alpha: float, region: int,
                 flt: np.ndarray) -> tuple[float, float, float]:
    """The faults' inputs at one instant: (stiffness factor, fe, shift) in flank ``region``.

    fe = -e''(tau) of the pitch errors' and runout's TE; with x = phi / (2 pi),
    e'' = e_xx (omega / 2 pi)^2 + e_x alpha / (2 pi), exact through a speed ramp as the static
    TE's harmonics. ``shift``: the spalls on that flank, / l: its contact is at
    lambda - shift = +-b and its load g (lambda -+ b - shift).
    """
    x = phase / (2.0 * math.pi)
    cp, e1, de1, dde1, u1, _ = member_faults(x, region, flt, F_PINION)
    cg, e2, de2, dde2, u2, _ = member_faults(x, region, flt, F_GEAR)
    rate = omega / (2.0 * math.pi)
    fe = -((dde1 + dde2) * rate * rate + (de1 + de2) * alpha / (2.0 * math.pi))
    return cp * cg, fe, _shift_on(flt, region, u1, u2)


@kernel(inline='always')
def _shift_on(flt: np.ndarray, flank: int, u_pinion: float, u_gear: float) -> float:
    """The spalls' shifts of both members (``member_faults``' u) that lie on ``flank``."""
    shift = 0.0
    if _on_flank(flt, F_PINION, flank):
        shift += u_pinion
    if _on_flank(flt, F_GEAR, flank):
        shift += u_gear
    return shift


@kernel
def flank_shift(phase: float, omega: float, flank: int,
                flt: np.ndarray) -> tuple[float, float]:
    """The spalls' shift of flank ``flank`` (+1 drive, -1 coast) and its rate d/dtau, / l."""
    x = phase / (2.0 * math.pi)
    rate = omega / (2.0 * math.pi)
    u = 0.0
    du = 0.0
    for at in (F_PINION, F_GEAR):
        if _on_flank(flt, at, flank):
            _, _, _, _, v, dv = member_faults(x, 0, flt, at)
            u += v
            du += dv * rate
    return u, du


@kernel
def fault_te(phases: np.ndarray, regions: np.ndarray, flt: np.ndarray,
             out: np.ndarray) -> None:  # pragma: no cover - compiled
    """At every phase: the faults' TE / l, the crack factor and the spalls' shift (3 x n)."""
    for i in range(phases.shape[0]):
        region = int(regions[i])
        x = phases[i] / (2.0 * math.pi)
        cp, e1, _, _, u1, _ = member_faults(x, region, flt, F_PINION)
        cg, e2, _, _, u2, _ = member_faults(x, region, flt, F_GEAR)
        out[0, i] = e1 + e2
        out[1, i] = cp * cg
        out[2, i] = _shift_on(flt, region, u1, u2)
