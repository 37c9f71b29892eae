#!/usr/bin/env python3
"""Why the tracker is a moving horizon and not a Kalman filter: what each costs, side by side.

The default set at 350 rad/s in drive-flank contact, encoders at 10 kHz (0.1 ms, 8 RK4 steps
between two samples), n = 1 and 4 tracked parameters, each measured in one run:

* **moving horizon** (the tracker): one window's run with the exact sensitivities of n
  parameters (:meth:`VirtualGearPair.replay_sensitivity`), 0.6 s a window of 0.5 s (its 0.1 s
  lead-in): its real-time factor, and the window's Gauss-Newton step (numpy);
* **extended Kalman filter** on the state augmented with the parameters (14 + n): between two
  encoder samples the state and its 14 x 14 flow Jacobian through the same 8 RK4 steps
  (:func:`gear_dynamics.model.variational.advance_with_jacobian`, compiled), the covariance
  propagated (Phi P Phi^T + Q) and updated with the sample (numpy): per second of data, 10 000
  of them; the parameter columns of the Jacobian (n more tangents) are left out, which makes it
  a lower bound;
* **unscented Kalman filter** on the same augmented state: 2 (14 + n) + 1 sigma points
  propagated 8 steps each between two samples, each with a gear set of its own: the packed
  model of a parameter value (what a sigma point with another stiffness needs) and its 8 steps,
  timed; a lower bound again (filterpy's own bookkeeping is on top).

Run: .venv/bin/python bench/bench_track_filters.py
"""

from __future__ import annotations

import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import numpy as np  # noqa: E402

from gear_dynamics.model import kernels as K  # noqa: E402
from gear_dynamics.model.engine import Engine, EngineState  # noqa: E402
from gear_dynamics.model.gear_pair import PackedModel  # noqa: E402
from gear_dynamics.model.params import PhysicalParams  # noqa: E402
from gear_dynamics.model.sensitivity import parameter_direction  # noqa: E402
from gear_dynamics.model.variational import advance_with_jacobian  # noqa: E402
from gear_dynamics.realtime import compile_kernels, RunEvent, VirtualGearPair  # noqa: E402
from gear_dynamics.settings.fit_keys import value_of, with_values  # noqa: E402
from gear_dynamics.tracking import window_fit  # noqa: E402

KEYS4 = ('khm1', 'ch', 'e_r[0]', 'khm2')
SPEED, TORQUE, ENC_RATE = 350.0, 96.25, 10_000.0


def mhe(phys: PhysicalParams, keys: tuple[str, ...]) -> float:
    """Real-time factor of one 0.5 s window (0.6 s run with n sensitivities + its step)."""
    v = VirtualGearPair(phys, SPEED, torque=TORQUE)
    fs = v.config.sample_rate
    last = int(0.6 * fs)
    dirs = np.array([parameter_direction(phys, lambda f, k=k: with_values(
        phys, [k], [value_of(phys, k) * f])) for k in keys])
    events = [RunEvent(t0_ns=0, sample_index=10, kind='torque', value=TORQUE)]
    best = np.inf
    for _ in range(3):
        w = VirtualGearPair(phys, SPEED, torque=TORQUE)
        t = time.perf_counter()
        _, series, _, slopes = w.replay_sensitivity(events, last, 'rotation_te', dirs)
        y = series[::2] + 1e-8 * np.random.default_rng(0).standard_normal(series[::2].size)
        window_fit(np.zeros(len(keys)), (y - series[::2]) / series.std(),
                   slopes[:, ::2] / series.std(), 0.05)
        best = min(best, time.perf_counter() - t)
    return 0.5 / best


def ekf(phys: PhysicalParams, n: int, seconds: float = 0.2) -> float:
    """Real-time factor of the augmented EKF's propagation and updates (a lower bound)."""
    v = VirtualGearPair(phys, SPEED, torque=TORQUE)
    model = v.engine.model
    state = EngineState.at_rest(v.params, v.scaling.omega_h(SPEED),
                                f_1m=v.scaling.f_1m(TORQUE))
    y, clock = state.y.copy(), state.clock.copy()
    h = v.config.dt * v.scaling.omega_n
    steps = int(round(v.config.sample_rate * v.config.substeps / ENC_RATE))
    m = K.N_STATE + n
    p = np.eye(m) * 1e-6
    q = np.eye(m) * 1e-9
    hrow = np.zeros((1, m))
    hrow[0, 6] = 1.0
    big = np.eye(m)
    samples = int(seconds * ENC_RATE)
    phi = np.eye(K.N_STATE)
    advance_with_jacobian(y, clock, h, steps, model.arrays, phi)      # compiled
    t = time.perf_counter()
    for _ in range(samples):
        phi[:] = np.eye(K.N_STATE)
        advance_with_jacobian(y, clock, h, steps, model.arrays, phi)
        big[:K.N_STATE, :K.N_STATE] = phi
        p = big @ p @ big.T + q
        s = hrow @ p @ hrow.T + 1e-6
        gain = p @ hrow.T / s
        p = p - gain @ hrow @ p
    return seconds / (time.perf_counter() - t)


def ukf(phys: PhysicalParams, n: int, seconds: float = 0.01) -> float:
    """Real-time factor of the augmented UKF's sigma-point propagation (a lower bound)."""
    v = VirtualGearPair(phys, SPEED, torque=TORQUE)
    h = v.config.dt * v.scaling.omega_n
    steps = int(round(v.config.sample_rate * v.config.substeps / ENC_RATE))
    points = 2 * (K.N_STATE + n) + 1
    rng = np.random.default_rng(0)
    state = EngineState.at_rest(v.params, v.scaling.omega_h(SPEED),
                                f_1m=v.scaling.f_1m(TORQUE))
    samples = max(1, int(seconds * ENC_RATE))
    t = time.perf_counter()
    for _ in range(samples):
        for _ in range(points):
            # A sigma point's own stiffness: its packed model, then its 8 steps.
            sigma = with_values(phys, ['khm1'], [phys.khm1 * (1 + 1e-3 * rng.standard_normal())])
            engine = Engine(PackedModel.from_params(sigma.to_dimensionless(
                TORQUE, scaling=phys.scaling)))
            engine.advance(EngineState(state.y.copy(), state.clock.copy()), h, steps)
    return seconds / (time.perf_counter() - t)


def main() -> int:
    compile_kernels()
    phys = PhysicalParams()
    ukf(phys, 1, 1e-4)                                      # compiled before timing
    rows = []
    for n, keys in ((1, KEYS4[:1]), (4, KEYS4)):
        rows.append((n, mhe(phys, keys), ekf(phys, n), ukf(phys, n)))
    print(f'# {os.uname().nodename}, {os.cpu_count()} cores; real-time factors (higher is '
          'faster), measured in this run')
    for n, a, b, c in rows:
        print(f'n = {n}: moving horizon {a:.1f}x real time; EKF (augmented, propagation and '
              f'updates only) {b:.2f}x ({a / b:.0f}x slower than the moving horizon); UKF '
              f'(sigma points only) {c:.4f}x ({a / c:.0f}x slower)')
    return 0


if __name__ == '__main__':
    sys.exit(main())
