"""Numba kernels of the sensors: the housing modes, the tachometer's level crossings.

Flat loops over arrays; the orchestration (discretisation, channels, filters, the state carried
from batch to batch) is in :mod:`gear_dynamics.sensors.accelerometer` and
:mod:`gear_dynamics.sensors.encoders`.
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


@kernel
def pulse_crossings(t_ns: np.ndarray, angle: np.ndarray, per_rad: float, out_t: np.ndarray,
                    out_k: np.ndarray) -> int:  # pragma: no cover - compiled
    """The pulses of a shaft angle: where it passes k / per_rad, into out_t (ns) and out_k.

    Between two samples whose counts floor(angle per_rad) differ, pulse k (each level
    crossed, in time order either way round) is at the linear interpolation of the angle;
    returns the number of pulses written (``out_*`` hold at least as many).
    """
    n = 0
    c0 = np.floor(angle[0] * per_rad)
    for i in range(1, angle.size):
        c1 = np.floor(angle[i] * per_rad)
        if c1 != c0:
            a0 = angle[i - 1]
            span = angle[i] - a0
            dt = t_ns[i] - t_ns[i - 1]
            step = 1.0 if c1 > c0 else -1.0
            k = c0 + 1.0 if c1 > c0 else c0
            last = c1 if c1 > c0 else c1 + 1.0
            while True:
                frac = (k / per_rad - a0) / span
                out_t[n] = t_ns[i - 1] + np.int64(np.round(frac * dt))
                out_k[n] = np.int64(k)
                n += 1
                if k == last:
                    break
                k += step
            c0 = c1
    return n


def compile_kernels() -> bool:
    """Compile the sensors' kernels (or load them from numba's disk cache); True if cached.

    What a real-time caller runs before its timer starts, so that no tick compiles.
    """
    one = np.zeros(1)
    modal_response(one, one, 1.0, np.zeros((0, 2, 2)), np.zeros((0, 4, 2)), np.zeros((0, 2)),
                   np.zeros(0), np.zeros((0, 2)), np.zeros(3), one.copy())
    pulse_crossings(np.zeros(2, np.int64), np.array([0.0, 1.0]), 1.0, np.zeros(2, np.int64),
                    np.zeros(2, np.int64))
    stats = [getattr(f, 'stats', None) for f in (modal_response, pulse_crossings)]
    return all(s is not None and bool(s.cache_hits) and not s.cache_misses for s in stats)
