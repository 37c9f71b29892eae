"""Forward sensitivities of the model to its gear parameters: the exact columns of a fit.

The derivative of a run's output with respect to a gear parameter theta (a stiffness, the mesh
damping, the half backlash, a harmonic of the static TE, ...) follows from the forward
sensitivity equation carried beside the state through the same RK4 sub-steps
(:func:`gear_dynamics.model.kernels.tangent_rk4`)::

    ds/dtau = A(tau, region) s + dF/dtheta,    s(0) = d y_0 / dtheta,

s = dy/dtheta. The vector field is continuous across a flank switch |lambda| = b, so s does
not jump there, not even when theta is the backlash itself and the switching surface moves
with it: the jump (F- - F+) d tau_switch / dtheta vanishes with F- - F+.

**The scales are held.** A parameter set is integrated in its own dimensionless form, whose
time scale omega_n follows the mean mesh stiffness and whose length scale is the half backlash
(MODEL.md, Scaling). A finite difference in khm1 therefore moves every step of a run in tau,
the mesh frequency omega_h and the units of every length, and a long run's rounding with them.
The sensitivities instead hold the scales of the set they are taken at
(:meth:`PhysicalParams.to_dimensionless` with its ``scaling``): in those units a stiffness,
a damping, the backlash or a harmonic moves its own dimensionless value only, linearly, and
the inputs (speed, torque: omega_h and f_1m) do not move at all. The physical output of a set
does not depend on the scales it is integrated in, so the result is the derivative of the
physical output, to the integrator's accuracy. A parameter that moves the scales otherwise
(a mass, an inertia, a radius: m_e) has no direction here: :func:`parameter_direction` says
None, and a caller differences it.

A direction is d(packed model)/d(log theta): the ``P_*`` scalars, then the flank-stiffness,
static-TE and ripple rows, flat (the layout :func:`tangent_rk4` reads).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from gear_dynamics.model import kernels as K
from gear_dynamics.model.gear_pair import LAMBDA, PackedModel
from gear_dynamics.model.geometry import BEARING_AXES
from gear_dynamics.model.params import DimensionlessParams, PhysicalParams, Scaling
from gear_dynamics.model.validation import ParameterError

#: Relative change of theta whose packed model gives the direction (the map is linear: any
#: size is exact up to rounding; a large one keeps the rounding small against it).
DIRECTION_STEP = 0.5
#: Largest relative departure from linearity of the packed model along a direction.
LINEAR_TOL = 1e-10


def packed_vector(phys: PhysicalParams, scaling: Scaling) -> tuple[np.ndarray, PackedModel]:
    """The packed model of ``phys`` in the units of ``scaling``, flat (a direction's layout)."""
    m = PackedModel.from_params(phys.to_dimensionless(0.0, scaling))
    return np.concatenate([m.p, m.kh1.ravel(), m.kh2.ravel(), m.te.ravel(),
                           m.rip.ravel()]), m


def parameter_direction(phys: PhysicalParams,
                        change: Callable[[float], PhysicalParams]) -> np.ndarray | None:
    """d(packed model)/d(log theta) at ``phys``, its scales held; None if there is none.

    Parameters
    ----------
    phys : PhysicalParams
        The gear set the derivative is taken at (SI).
    change : callable
        ``change(f)``: the set with theta multiplied by f (validated; it may raise
        ParameterError).

    Returns None for a parameter that moves the equivalent mass, the radii, the geometry or
    the tooth faults, or the number of harmonics, or whose packed model is not linear in it
    (checked over two changes): its sensitivity is not a packed-model direction.
    """
    scaling = phys.scaling
    try:
        v0, m0 = packed_vector(phys, scaling)
        moved = [change(1.0 + k * DIRECTION_STEP) for k in (1, 2)]
        if any((c.geometry, c.faults, c.rm1, c.rm2) != (phys.geometry, phys.faults, phys.rm1,
                                                       phys.rm2) for c in moved):
            return None
        (v1, m1), (v2, m2) = (packed_vector(c, scaling) for c in moved)
    except ParameterError:
        return None             # another m_e (to_dimensionless refuses it), or invalid
    shapes = [a.shape for a in m0.arrays]
    if any([a.shape for a in m.arrays] != shapes for m in (m1, m2)) or \
            not (np.array_equal(m1.flt, m0.flt) and np.array_equal(m2.flt, m0.flt)):
        return None
    d1, d2 = (v1 - v0) / DIRECTION_STEP, (v2 - v0) / (2 * DIRECTION_STEP)
    if not np.all(np.abs(d2 - d1) <= LINEAR_TOL * (np.abs(d1) + np.abs(v0) + 1e-300)):
        return None
    d1[K.P_F_1M] = 0.0               # the load is an input: torque over the held force scale
    return d1


def equilibrium_tangent(params: DimensionlessParams, direction: np.ndarray,
                        f_1m: float) -> np.ndarray:
    """The derivative d y_0 / d(log theta) of the static equilibrium.

    Of :func:`gear_dynamics.model.gear_pair.equilibrium`.

    The static equilibrium under the (held) load f_1m moves with the loaded flank's mean
    stiffness, the backlash and the bearing and mesh stiffnesses; ``direction`` is a
    :func:`parameter_direction` of the set ``params`` is the dimensionless form of.
    """
    a1, a2, a3 = params.directions
    dp = direction
    s = np.zeros(K.N_STATE)
    drive = f_1m >= 0
    k_hm = params.k_hm1 if drive else params.k_hm2
    dk_hm = dp[K.P_K_HM1] if drive else dp[K.P_K_HM2]
    s[LAMBDA] = (dp[K.P_B] if drive else -dp[K.P_B]) - f_1m / (a3 * k_hm ** 2) * dk_hm
    load = f_1m / a3
    signs = (a1, -a2, -a3, -a1, a2, a3)
    for i, (sign, axis) in enumerate(zip(signs, BEARING_AXES)):
        kh, dkh = ((params.k_1h, dp[K.P_K_1H]) if i < 3 else (params.k_2h, dp[K.P_K_2H]))
        k, dk = getattr(params, f'k_{axis}'), dp[K.P_K + i]
        s[i] = sign * load * (dkh * k - kh * dk) / k ** 2
    return s


def static_te_tangent(phase: np.ndarray, direction: np.ndarray, model: PackedModel) -> np.ndarray:
    """d(e(phi)/l)/d(log theta) at the phases ``phase`` (rad): the static TE rows' derivative."""
    n_te = model.te.shape[0]
    off = K.N_PARAMS + model.kh1.size + model.kh2.size
    rows = direction[off:off + 2 * n_te].reshape(n_te, 2)
    phase = np.asarray(phase, dtype=float)
    out = np.zeros_like(phase)
    for r, (a, b) in enumerate(rows, start=1):
        if a or b:
            out = out + a * np.cos(r * phase) - b * np.sin(r * phase)
    return out
