#!/usr/bin/env python3
"""The engine against plain C RK4, per integrator step and per mesh period at equal accuracy.

Measured side by side in one run (ratios hold on a noisy machine):

1. Per step: the engine's step (RK4 with switch location, refined extremes, statistics) against
   a step of plain C RK4 on the same equations (gcc -O3 -march=native), at omega_h = 0.7 and 1.2
   of paper-light. Where the time goes: the same engine without switch location and extremes
   (the package's plain-RK4 kernel), so the difference is what location and refinement cost.
   Target: engine step <= 1.3x the C step.
2. Per mesh period at equal accuracy, in each regime (no impact, single-sided, double-sided): the
   relative error of A against an orbit computed at 4096 steps per period, for C at 64 steps and
   for the engine (RK4 and the sixth-order scheme) at 12 ... 128 steps; the cheapest engine
   setting at least as accurate as C, and its time against C's. Target: <= 0.7x.

Run: .venv/bin/python bench/bench_step.py
"""

from __future__ import annotations

import math
import os
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))
sys.path.insert(0, HERE)

from bench_engine import build_c, run_c  # noqa: E402

from gear_dynamics.model import kernels as K  # noqa: E402
from gear_dynamics.model.engine import Engine, EngineState, new_stats, simulate  # noqa: E402
from gear_dynamics.model.gear_pair import MeshPhase  # noqa: E402
from gear_dynamics.model.presets import preset  # noqa: E402
from gear_dynamics.study.periodic import shoot  # noqa: E402

LIGHT = preset('paper-light')
CASES = {'no impact': (LIGHT, 0.9, 1), 'single-sided': (LIGHT, 1.2, 1),
         'double-sided': (LIGHT.replace(f_1m=0.1), 0.75, 2)}


def engine_time(engine: Engine, state: EngineState, h: float, steps: int,
                repeat: int = 5) -> float:
    best = math.inf
    for _ in range(repeat):
        s = state.copy()
        t = time.perf_counter()
        engine.advance(s, h, steps)
        best = min(best, time.perf_counter() - t)
    return best


def plain_time(engine: Engine, state: EngineState, h: float, steps: int,
               repeat: int = 5) -> float:
    best = math.inf
    for _ in range(repeat):
        y, clock = state.y.copy(), state.clock.copy()
        t = time.perf_counter()
        K.advance_plain_rk4(y, clock, h, steps, engine.model.arrays)
        best = min(best, time.perf_counter() - t)
    return best


def per_step(exe: str, omega_h: float) -> None:
    engine = Engine(LIGHT)
    st = simulate(LIGHT, omega_h, transient_periods=300, periods=1).final
    st.clock[:] = [0.0, 0.0, omega_h, st.clock[K.C_REGION]]
    periods, n = 4000, 24
    steps = periods * n
    h = 2 * math.pi / (omega_h * n)
    six_engine = Engine(LIGHT, 'rk6')
    engine_time(engine, st, h, n)
    engine_time(six_engine, st, h, n)
    plain_time(engine, st, h, n)
    # Interleaved rounds, the best of each: a shared core's slow spells hit all alike.
    e = six = pl = c = math.inf
    for _ in range(5):
        e = min(e, engine_time(engine, st, h, steps, repeat=1) / steps)
        six = min(six, engine_time(six_engine, st, h, steps, repeat=1) / steps)
        pl = min(pl, plain_time(engine, st, h, steps, repeat=1) / steps)
        c = min(c, run_c(exe, engine, st.y, omega_h, 64, periods)[0] / 64)
    print(f'omega_h = {omega_h}: engine step {e * 1e9:.0f} ns, its plain RK4 (no switch '
          f'location, no extremes) {pl * 1e9:.0f} ns, C RK4 step {c * 1e9:.0f} ns -> engine '
          f'{e / c:.2f}x C (target <= 1.3), plain {pl / c:.2f}x C; location + extremes cost '
          f'{(e - pl) * 1e9:.0f} ns per step; a sixth-order step (7 stages) {six * 1e9:.0f} ns, '
          f'{six / e:.2f}x the RK4 step')


def equal_accuracy(exe: str) -> None:
    for name, (params, omega_h, n) in CASES.items():
        engine = Engine(params)
        orbit = shoot(params, omega_h, period_n=n, steps_per_period=4096)
        start = EngineState(orbit.y0.copy(), np.array(
            [0.0, 0.0, omega_h, float(MeshPhase.of(orbit.y0[K.Y_LAMBDA], params.b))]))
        periods = 50 * n
        t_c, _, (lo, hi) = run_c(exe, engine, orbit.y0, omega_h, 64, periods, extremes=True)
        t_c = min(t_c, *(run_c(exe, engine, orbit.y0, omega_h, 64, periods)[0]
                         for _ in range(4)))
        err_c = abs((hi - lo) - orbit.A) / orbit.A
        print(f'{name} (omega_h = {omega_h}, period {n}): A error C 64 steps {err_c:.1e}')
        rows = []
        for scheme in ('rk4', 'rk6'):
            engine = Engine(params, scheme)
            line = []
            for steps in (12, 16, 20, 24, 32, 40, 48, 64, 96, 128):
                h = 2 * math.pi / (omega_h * steps)
                s, stats = start.copy(), new_stats()
                engine.advance(s, h, periods * steps, stats=stats)
                err = abs((stats[K.S_MAX] - stats[K.S_MIN]) - orbit.A) / orbit.A
                t = engine_time(engine, start, h, periods * steps, repeat=3) / periods
                rows.append((scheme, steps, err, t))
                line.append(f'{steps}: {err:.1e}')
            print(f'  engine {scheme} ' + ', '.join(line))
        ok = [r for r in rows if r[2] <= err_c]
        if ok:
            scheme, steps, err, t = min(ok, key=lambda r: r[3])
            # The choice timed again against C in interleaved rounds, the best of each.
            engine, h = Engine(params, scheme), 2 * math.pi / (omega_h * steps)
            for _ in range(5):
                t = min(t, engine_time(engine, start, h, periods * steps, repeat=1) / periods)
                t_c = min(t_c, run_c(exe, engine, orbit.y0, omega_h, 64, periods)[0])
            print(f'  cheapest engine setting at least as accurate as C: {scheme} at {steps} '
                  f'steps, {t * 1e6:.2f} us per period vs C {t_c * 1e6:.2f} us -> '
                  f'{t / t_c:.2f}x (target <= 0.7)')
        else:
            print("  no engine setting up to 128 steps reaches C's accuracy")


def main() -> None:
    exe = build_c()
    # One core for the engine and the C process it starts (inherited): both see the same core.
    cpu = sorted(os.sched_getaffinity(0))[0]
    os.sched_setaffinity(0, {cpu})
    print(f'# engine vs plain C RK4 (gcc -O3 -march=native), paper-light, both on CPU {cpu}')
    for omega_h in (0.7, 1.2):
        per_step(exe, omega_h)
    equal_accuracy(exe)


if __name__ == '__main__':
    main()
