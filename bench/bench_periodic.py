#!/usr/bin/env python3
"""Periodic orbits against brute force, measured side by side in one run.

1. One periodic orbit with its 14 Floquet multipliers (shooting, Newton on the monodromy from
   the variational equations) against 400 brute-force mesh periods at the same point (what a
   sweep spends per point), at the sweep's 24 steps per period and at the shooting default 256.
2. A whole frequency-response curve over omega_h in [0.5, 1.5] with stability, at least 201
   converged points (pseudo-arclength, 24 steps per period), against the 201-point up + down
   brute-force sweep it replaces (300 + 100 periods per point, one core). Target: >= 5x faster.
3. Basins of attraction: initial states per second per core.

Run: .venv/bin/python bench/bench_periodic.py
"""

from __future__ import annotations

import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from gear_dynamics.model.engine import simulate  # noqa: E402
from gear_dynamics.model.presets import preset
from gear_dynamics.study.basins import basins  # noqa: E402
from gear_dynamics.study.periodic import continue_branch, shoot  # noqa: E402
from gear_dynamics.study.sweep import sweep  # noqa: E402


def best(fn, repeat: int = 5) -> float:
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return min(times)


def main() -> None:
    p = preset('paper-light')
    omega_h = 1.2
    start = simulate(p, omega_h, transient_periods=300, periods=1).final.y
    shoot(p, omega_h, start, steps_per_period=24)              # compile
    continue_branch(p, 1.2, 1.1, steps_per_period=24)
    print('# periodic orbits vs brute force (paper-light, one core)')
    brute = best(lambda: simulate(p, omega_h, transient_periods=300, periods=100))
    for steps in (24, 256):
        orbit = shoot(p, omega_h, start, steps_per_period=steps)
        t = best(lambda n=steps: shoot(p, omega_h, start, steps_per_period=n))
        print(f'one orbit at omega_h = {omega_h} with multipliers, {steps} steps per period: '
              f'{1e3 * t:.2f} ms ({orbit.iterations} Newton iterations) vs 400 brute-force '
              f'periods at 24 steps {1e3 * brute:.2f} ms -> {brute / t:.1f}x')
    omegas = np.round(np.linspace(0.5, 1.5, 201), 6)

    def sweeps():
        sweep(p, omegas, direction='both', workers=1)

    def curve():
        return continue_branch(p, 0.5, 1.5, steps_per_period=24, ds_max=0.02)

    t_sweep = best(sweeps, repeat=3)
    branch = curve()
    t_curve = best(curve, repeat=5)
    n_stable = sum(q.stable for q in branch.points)
    print(f'frequency response over [0.5, 1.5]: continuation {len(branch.points)} converged '
          f'points ({n_stable} stable, {len(branch.bifurcations)} bifurcations located) in '
          f'{t_curve:.2f} s vs the 201-point up + down sweep {t_sweep:.2f} s -> '
          f'{t_sweep / t_curve:.1f}x (target >= 5x)')
    t = time.perf_counter()
    r = basins(p, 1.13, grid=(20, 20), workers=1)
    el = time.perf_counter() - t
    print(f'basins at omega_h = 1.13, 20 x 20 grid, one core: {400 / el:.0f} initial states/s '
          f'({len(r["attractors"])} attractors)')


if __name__ == '__main__':
    main()
