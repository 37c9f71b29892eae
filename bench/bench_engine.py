#!/usr/bin/env python3
"""Engine speed, measured side by side in one run (ratios hold on a noisy machine).

1. One mesh period at the default step (32 steps, switch location) against plain C RK4 at 64
   steps per period, compiled here with -O3 (target: <= 1.5x). The C code is first checked to
   compute the same numbers as the package's plain-RK4 kernel.
2. Against scipy.integrate.solve_ivp (RK45, rtol 1e-6, Python right-hand side) at equal or
   better accuracy (target: >= 200x).
3. A 201-point sweep, 300 + 100 periods per point, continuation, one core (target: < 3 s);
   independent points on all cores against one core.
4. Numba's on-disk cache: the first call in a fresh process with an empty cache, then again.

Run: .venv/bin/python bench/bench_engine.py
"""

from __future__ import annotations

import math
import os
import statistics
import subprocess
import sys
import tempfile
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))

from gear_dynamics.model import kernels as K  # noqa: E402
from gear_dynamics.model.engine import (  # noqa: E402
    DEFAULT_STEPS_PER_PERIOD,
    Engine,
    simulate,
    simulate_reference,
)
from gear_dynamics.model.presets import preset  # noqa: E402
from gear_dynamics.study.sweep import RunSettings, sweep  # noqa: E402


def build_c() -> str:
    """The C baseline, gcc -O3 -march=native (the fastest plain build of the same equations)."""
    out = os.path.join(HERE, '_build')
    os.makedirs(out, exist_ok=True)
    exe = os.path.join(out, 'rk4_baseline')
    subprocess.run(['gcc', '-O3', '-march=native', '-o', exe,
                    os.path.join(HERE, 'rk4_baseline.c'), '-lm'], check=True)
    return exe


def run_c(exe, engine, y0, omega_h, n, periods, extremes=False):
    """(seconds per mesh period, final state[, (lambda min, lambda max)]) of the C baseline."""
    m = engine.model
    q = engine.params
    harm = [q.k_hr1[0], q.phi_hr1[0], q.k_hr2[0], q.phi_hr2[0], q.F_e[0], q.phi_e[0]]
    args = [exe, repr(float(omega_h)), str(n), str(periods),
            *(repr(float(v)) for v in [*m.p, *harm, *y0])]
    lines = subprocess.run(args, check=True, capture_output=True, text=True).stdout.split()
    y = np.array([float(v) for v in lines[1:15]])
    if extremes:
        return float(lines[0]), y, (float(lines[15]), float(lines[16]))
    return float(lines[0]), y


def python_rhs_factory(p, omega_h):
    """A straightforward numpy right-hand side, the way a user would write it for solve_ivp."""
    a1, a2, a3 = p.directions
    zeta = np.array([p.zeta_1x, p.zeta_1y, p.zeta_1z, p.zeta_2x, p.zeta_2y, p.zeta_2z])
    kb = np.array([p.k_1x, p.k_1y, p.k_1z, p.k_2x, p.k_2y, p.k_2z])
    c = np.array([a1, -a2, -a3, -a1, a2, a3])
    zh = np.array([p.zeta_1h] * 3 + [p.zeta_2h] * 3)
    kh = np.array([p.k_1h] * 3 + [p.k_2h] * 3)

    def f(t, y):
        lam, v = y[6], y[13]
        ph = omega_h * t
        if lam > p.b:
            P = (p.k_hm1 + p.k_hr1[0] * math.cos(ph)) * (lam - p.b)
        elif lam < -p.b:
            P = (p.k_hm2 + p.k_hr2[0] * math.cos(ph)) * (lam + p.b)
        else:
            P = 0.0
        acc = -2 * zeta * y[7:13] - kb * y[:6] + c * (2 * zh * v + kh * P)
        fe = p.F_e[0] * omega_h**2 * math.cos(ph)
        lam_acc = a3 * p.f_1m + fe - 2 * a3**2 * p.zeta_h * v - a3**2 * P - c @ acc
        return np.concatenate([y[7:], acc, [lam_acc]])

    return f


def timeit(fn, repeat=5):
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times)


def main() -> None:
    p = preset('paper-light')
    omega_h = 1.2                     # single-sided impacts: switch location at work
    engine = Engine(p)
    start = simulate(p, omega_h, transient_periods=300, periods=1).final
    N = DEFAULT_STEPS_PER_PERIOD
    print(f'# engine benchmark (default step: {N} steps per mesh period, omega_h = {omega_h})')

    # 0. The C baseline computes the same thing as the package's plain-RK4 kernel.
    exe = build_c()
    st = start.copy()
    st.clock[:] = [0.0, 0.0, omega_h, st.clock[K.C_REGION]]
    m = engine.model
    y_plain = st.y.copy()
    K.advance_plain_rk4(y_plain, st.clock.copy(), 2 * math.pi / (omega_h * 64), 64 * 50,
                        m.arrays)
    _, y_c = run_c(exe, engine, st.y, omega_h, 64, 50)
    agree = np.abs(y_c - y_plain).max()
    print(f'C baseline vs plain-RK4 kernel after 50 periods: max |diff| = {agree:.2e}')
    assert agree < 1e-9, 'the C baseline does not compute the same equations'

    # 1. Cost of one mesh period, interleaved rounds.
    periods = 20000
    h = 2 * math.pi / (omega_h * N)

    def ours():
        s = st.copy()
        engine.advance(s, h, periods * N)

    ours()
    eng_t, c_t = [], []
    for _ in range(7):
        eng_t.append(timeit(ours, 1) / periods)
        c_t.append(run_c(exe, engine, st.y, omega_h, 64, periods)[0])
    e_med, c_med = statistics.median(eng_t), statistics.median(c_t)
    print(f'one mesh period: engine {e_med * 1e6:.2f} us ({N} steps, switch location), '
          f'C -O3 RK4 {c_med * 1e6:.2f} us (64 steps) -> ratio {e_med / c_med:.2f} '
          f'(target <= 1.5)')

    # 2. Against solve_ivp RK45 at rtol 1e-6 with a Python RHS, over 20 periods, same start.
    span = 20
    ref = simulate_reference(p, omega_h, transient_periods=0, periods=span, state=st,
                             rtol=1e-12, atol=1e-13)
    f = python_rhs_factory(p, omega_h)
    from scipy.integrate import solve_ivp
    T = 2 * math.pi / omega_h

    def scipy_run():
        return solve_ivp(f, (0.0, span * T), st.y, method='RK45', rtol=1e-6)

    t_scipy = timeit(scipy_run, 3)
    err_scipy = np.abs(scipy_run().y[:, -1] - ref.final.y).max()

    def engine_run():
        s = st.copy()
        engine.advance(s, h, span * N)
        return s

    t_eng = timeit(engine_run, 21)
    err_eng = np.abs(engine_run().y - ref.final.y).max()
    print(f'vs solve_ivp RK45 rtol=1e-6 (Python RHS), {span} periods: scipy {t_scipy * 1e3:.1f} '
          f'ms, error {err_scipy:.1e}; engine {t_eng * 1e3:.3f} ms, error {err_eng:.1e} -> '
          f'{t_scipy / t_eng:.0f}x faster (target >= 200x), accuracy '
          f'{"equal or better" if err_eng <= err_scipy else "WORSE"}')

    # 3. Sweeps.
    omegas = np.linspace(0.5, 1.5, 201)
    sweep(p, omegas[:3], workers=1)
    t = time.perf_counter()
    sweep(p, omegas, settings=RunSettings(300, 100), workers=1)
    t_sweep = time.perf_counter() - t
    print(f'201-point sweep, 300 + 100 periods per point, continuation, one core: '
          f'{t_sweep:.2f} s (target < 3 s)')
    cores = len(os.sched_getaffinity(0))
    t = time.perf_counter()
    sweep(p, omegas, continuation=False, workers=1)
    t1 = time.perf_counter() - t
    t = time.perf_counter()
    sweep(p, omegas, continuation=False, workers=cores)
    tn = time.perf_counter() - t
    print(f'201 independent points: 1 core {t1:.2f} s, {cores} cores {tn:.2f} s -> '
          f'speed-up {t1 / tn:.2f}x')

    # 4. Numba cache: first call in a fresh process, empty cache, then the same again.
    code = ('import time; t = time.perf_counter(); '
            'from gear_dynamics.model.presets import preset; '
            'from gear_dynamics.model.engine import simulate; '
            'simulate(preset("paper-light"), 1.0, transient_periods=1, periods=1); '
            'print(time.perf_counter() - t)')
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache, PYTHONPATH=os.path.dirname(HERE))
        runs = [float(subprocess.run([sys.executable, '-c', code], env=env, check=True,
                                     capture_output=True, text=True).stdout) for _ in range(2)]
    print(f'import + first simulate in a new process: empty cache {runs[0]:.2f} s, cached '
          f'{runs[1]:.2f} s -> {runs[0] / runs[1]:.1f}x')


if __name__ == '__main__':
    main()
