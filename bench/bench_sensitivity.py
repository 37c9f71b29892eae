#!/usr/bin/env python3
"""Exact sensitivities against finite differences: cost and accuracy, side by side in one run.

A run of the default gear set in permanent drive-flank contact (1000 N*m, 380 -> 500 rad/s over
``--seconds``), its DTE's derivatives along khm1, ch, backlash_half and e_r[0]:

* cost: one plain run, one run carrying the four sensitivities
  (``VirtualGearPair.replay_sensitivity``), and the n + 1 runs of forward differences, timed
  alternately (median of ``--repeats``); printed as ratios;
* accuracy: each column against a central difference over 1e-4 in log p (the reference: its
  truncation, 1e-8, is below its rounding), for the sensitivities and for forward differences
  over 1e-6, the fit's step.

Run: .venv/bin/python bench/bench_sensitivity.py [--seconds 2] [--repeats 5]
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import numpy as np  # noqa: E402

from gear_dynamics.model.params import PhysicalParams  # noqa: E402
from gear_dynamics.model.sensitivity import parameter_direction  # noqa: E402
from gear_dynamics.offline.calibrate import value_of, with_values  # noqa: E402
from gear_dynamics.realtime import (  # noqa: E402
    compile_kernels,
    RealtimeConfig,
    RunEvent,
    VirtualGearPair,
)

KEYS = ('khm1', 'ch', 'backlash_half', 'e_r[0]')
CFG = RealtimeConfig(torque_slew=3000.0, speed_slew=4000.0)
#: N*m: the drive flank in contact throughout (checked, printed).
TORQUE = 1000.0


def moved(phys: PhysicalParams, key: str, factor: float) -> PhysicalParams:
    return with_values(phys, [key], [value_of(phys, key) * factor])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--seconds', type=float, default=2.0)
    ap.add_argument('--repeats', type=int, default=5)
    args = ap.parse_args()
    compile_kernels()
    phys = PhysicalParams()
    last = int(args.seconds * CFG.sample_rate)
    events = [RunEvent(t0_ns=0, sample_index=100, kind='speed_ramp', value=500.0,
                       samples=last - 200)]

    def run(p: PhysicalParams) -> np.ndarray:
        v = VirtualGearPair(p, 380.0, torque=TORQUE, config=CFG)
        v.reset()
        return v.replay_series(events, last, 'dte')[1]

    dirs = np.array([parameter_direction(phys, lambda f, k=k: moved(phys, k, f))
                     for k in KEYS])

    def exact() -> np.ndarray:
        v = VirtualGearPair(phys, 380.0, torque=TORQUE, config=CFG)
        v.reset()
        return v.replay_sensitivity(events, last, 'dte', dirs)[3]

    h = 1e-6

    def forward() -> np.ndarray:
        base = run(phys)
        return np.array([(run(moved(phys, k, np.exp(h))) - base) / h for k in KEYS])

    exact()
    times: dict[str, list[float]] = {'plain': [], 'exact': [], 'differences': []}
    for _ in range(args.repeats):
        for name, f in (('plain', lambda: run(phys)), ('exact', exact),
                        ('differences', forward)):
            t = time.perf_counter()
            f()
            times[name].append(time.perf_counter() - t)
    med = {k: statistics.median(v) for k, v in times.items()}
    print(f'# {args.seconds:g} s in contact ({last} samples), {len(KEYS)} parameters, '
          f'median of {args.repeats}, this machine')
    print(f"one run {med['plain']:.3f} s; with {len(KEYS)} sensitivities {med['exact']:.3f} s "
          f"({med['exact'] / med['plain']:.2f}x a run); forward differences "
          f"{med['differences']:.3f} s ({med['differences'] / med['plain']:.2f}x): exact "
          f"{med['differences'] / med['exact']:.2f}x faster on one core")
    dte = run(phys)
    print(f'the DTE stays within [{dte.min() / phys.backlash_half:.2f}, '
          f'{dte.max() / phys.backlash_half:.2f}] b: in contact throughout')
    s, d = exact(), forward()
    eps = 1e-4
    for k, sk, dk in zip(KEYS, s, d):
        ref = (run(moved(phys, k, np.exp(eps))) - run(moved(phys, k, np.exp(-eps)))) / (2 * eps)
        scale = np.abs(ref).max()
        print(f'{k:14s} max |exact - central| {np.abs(sk - ref).max() / scale:.1e}, '
              f'|forward(1e-6) - central| {np.abs(dk - ref).max() / scale:.1e} '
              '(relative to the largest)')


if __name__ == '__main__':
    main()
