"""Numba kernels of the sensors: the housing modes stepped on the full-rate grid.

Flat loops over arrays; the orchestration (discretisation, channels, filters) is in
:mod:`gear_dynamics.sensors.accelerometer`.
"""

from __future__ import annotations

import numpy as np

from gear_dynamics.model.jit import kernel


@kernel
def modal_response(u: np.ndarray, du: np.ndarray, h: float, phi: np.ndarray,
                   gamma: np.ndarray, out_c: np.ndarray, out_d: np.ndarray,
                   state: np.ndarray, prev: np.ndarray,
                   out: np.ndarray) -> None:  # pragma: no cover - compiled
    """The summed acceleration of the housing modes at each sample, added into ``out``.

    Mode m is q'' + 2 zeta w q' + w^2 q = g u(t), a = q'' (``u`` the force, N, and ``du`` its
    rate, N/s, at samples h apart). Between samples u is the cubic Hermite of its values and
    rates, written as u0 + c1 s + c2 s^2 + c3 s^3; the state advances exactly for that input:
    x(h) = phi x(0) + sum_j j! c_j gamma_j (``phi`` (m, 2, 2), ``gamma`` (m, 4, 2)). The
    output is a = out_c . x + out_d u. ``state`` (m, 2) holds q, q' after the last sample and
    ``prev`` its (u, du); the first sample after a start (``prev[2]`` 0) puts every mode at
    its static deflection under that force (q = g u / w^2, at rest: no spurious ringing).
    """
    n_modes = phi.shape[0]
    for i in range(u.size):
        u1 = u[i]
        d1 = du[i]
        if prev[2] == 0.0:
            for m in range(n_modes):
                state[m, 0] = -out_d[m] * u1 / out_c[m, 0]
                state[m, 1] = 0.0
        else:
            u0 = prev[0]
            d0 = prev[1]
            slope = (u1 - u0) / h
            c1 = d0
            c2 = (3.0 * slope - 2.0 * d0 - d1) / h
            c3 = (d0 + d1 - 2.0 * slope) / (h * h)
            for m in range(n_modes):
                q = state[m, 0]
                v = state[m, 1]
                nq = (phi[m, 0, 0] * q + phi[m, 0, 1] * v + u0 * gamma[m, 0, 0]
                      + c1 * gamma[m, 1, 0] + 2.0 * c2 * gamma[m, 2, 0]
                      + 6.0 * c3 * gamma[m, 3, 0])
                nv = (phi[m, 1, 0] * q + phi[m, 1, 1] * v + u0 * gamma[m, 0, 1]
                      + c1 * gamma[m, 1, 1] + 2.0 * c2 * gamma[m, 2, 1]
                      + 6.0 * c3 * gamma[m, 3, 1])
                state[m, 0] = nq
                state[m, 1] = nv
        prev[0] = u1
        prev[1] = d1
        prev[2] = 1.0
        acc = 0.0
        for m in range(n_modes):
            acc += out_c[m, 0] * state[m, 0] + out_c[m, 1] * state[m, 1] + out_d[m] * u1
        out[i] += acc
