"""Largest Lyapunov exponent of the non-smooth gear model (two trajectories, renormalised).

The right-hand side is continuous across the contact boundaries (f(+-b) = 0, damping always on),
so the saltation matrix at a switch is the identity and a nearby trajectory stays a valid
linearisation probe through impacts. Both trajectories are integrated by the same engine, each
with its own flank region and switch location; after every mesh period the separation is
measured in the full 14-dimensional state, logged, and scaled back to ``d0`` (Benettin).
"""

from __future__ import annotations

import math

import numpy as np

from gear_dynamics.model import kernels as K
from gear_dynamics.model.engine import (
    DEFAULT_STEPS_PER_PERIOD,
    Engine,
    EngineState,
    mesh_period,
    step_size,
)
from gear_dynamics.model.params import DimensionlessParams

#: Above this (per unit tau) a point is marked chaotic: the estimate of a periodic orbit over
#: 200 periods sits at its (negative) decay rate or within ~1e-4 of zero for a neutral direction.
CHAOS_THRESHOLD = 2e-3


def largest_lyapunov(params: DimensionlessParams, omega_h: float, state: EngineState, *,
                     periods: int = 200, align_periods: int = 50,
                     steps_per_period: int = DEFAULT_STEPS_PER_PERIOD, d0: float = 1e-8,
                     seed: int = 0) -> float:
    """Largest Lyapunov exponent, per unit dimensionless time tau, from ``state`` on.

    Parameters
    ----------
    params : DimensionlessParams
        The model.
    omega_h : float
        Mesh frequency.
    state : EngineState
        A state on (or near) the attractor; not modified.
    periods : int
        Mesh periods averaged over (one renormalisation each).
    align_periods : int
        Periods renormalised but not counted first, so the separation turns into the most
        unstable direction before it is measured.
    steps_per_period : int
        Fixed steps per mesh period.
    d0 : float
        Separation kept between the two trajectories (dimensionless state norm).
    seed : int
        Seed of the initial perturbation direction.
    """
    engine = Engine(params)
    h = step_size(omega_h, steps_per_period)
    a = state.copy()
    a.clock[K.C_OMEGA] = omega_h
    rng = np.random.default_rng(seed)
    direction = rng.normal(size=K.N_STATE)
    direction /= np.linalg.norm(direction)
    b = a.copy()
    b.y += d0 * direction
    b.clock[K.C_REGION] = K.region_of(b.y[K.Y_LAMBDA], params.b)
    total = 0.0
    for k in range(align_periods + periods):
        engine.advance(a, h, steps_per_period)
        engine.advance(b, h, steps_per_period)
        diff = b.y - a.y
        d = float(np.linalg.norm(diff))
        if not math.isfinite(d) or d == 0.0:
            return float('nan')
        if k >= align_periods:
            total += math.log(d / d0)
        b.y = a.y + diff * (d0 / d)
        b.clock[:] = a.clock
        b.clock[K.C_REGION] = K.region_of(b.y[K.Y_LAMBDA], params.b)
    return total / (periods * mesh_period(omega_h))
