"""Kernels of the variational equations: the flow of (2.9) together with its state Jacobian.

The equations are piecewise linear in the state: within a flank region, dy/dtau = A(tau, region) y
+ b(tau, region), where A holds the time-varying flank stiffness g(phi(tau)). The Jacobian of the
flow, Phi = dy(tau)/dy(0), obeys dPhi/dtau = A(tau, region) Phi and is integrated here with the
same RK4 stages, the same switch location and the same sub-steps as the state itself, so that it
is the derivative of the map the fixed-step engine computes (up to the crossing-time terms,
below).

No saltation matrix at a flank switch: the vector field is continuous across |lambda| = b (the
mesh load g (lambda -+ b) vanishes on the boundary from both sides, and damping acts on
d(lambda)/dtau, which is continuous), so the jump f+ - f- is zero and the saltation matrix
I + (f+ - f-) n^T / (n^T f-) is the identity. Only A jumps; Phi is continuous.
"""

from __future__ import annotations

import numpy as np

from gear_dynamics.model.jit import kernel, njit
from gear_dynamics.model.kernels import (
    C_OMEGA,
    C_PHASE,
    C_REGION,
    C_TAU,
    N_STATE,
    step,
    W_ROWS,
    WV_ROWS,
)


@njit
def advance_with_jacobian(y: np.ndarray, clock: np.ndarray, h: float, n_steps: int, m: tuple,
                          phi: np.ndarray) -> int:
    """Advance state and flow Jacobian ``n_steps`` fixed steps at constant speed.

    The state follows exactly the engine's steps (RK4 in the current region, a step that ends
    in another region cut at the crossing located on its cubic Hermite, the rest in the new
    region); ``phi`` (14 x 14) is carried through the same sub-steps. Returns the number of
    flank switches.
    """
    tan = np.ascontiguousarray(phi.T)          # the tangents are rows: Phi's columns
    switches = jacobian_steps(y, clock, h, n_steps, m,
                              (tan, np.empty((0, 0)), np.empty((WV_ROWS, N_STATE))),
                              np.empty((W_ROWS, N_STATE)))
    phi[:, :] = tan.T
    return switches


@kernel
def jacobian_steps(y: np.ndarray, clock: np.ndarray, h: float, n_steps: int, m: tuple,
                   tangents: tuple, w: np.ndarray) -> int:
    """:func:`advance_with_jacobian` with the tangents (:func:`step`) and ``w`` given."""
    tau = clock[C_TAU]
    phase = clock[C_PHASE]
    omega = clock[C_OMEGA]
    region = int(clock[C_REGION])
    switches = 0
    for _ in range(n_steps):
        region, sw = step(y, tau, phase, omega, region, 0.0, h, m, w, tangents, 4)
        switches += sw
        tau += h
        phase += omega * h
    clock[C_TAU] = tau
    clock[C_PHASE] = phase
    clock[C_REGION] = region
    return switches
