#!/usr/bin/env python3
"""What tooth faults and the condition indicators cost, and the dataset's cases per second.

1. The core's 100 Hz tick at 20 kHz (``VirtualGearPair.advance_to_index``), healthy and with
   a crack on one pinion tooth, every fault on both members (a crack, a spall, pitch errors
   on every tooth, runout), and the
   healthy tick plus the live ``ConditionMonitor`` the node runs: interleaved blocks of ticks,
   median tick time and the ratios against the healthy core, side by side in one run.
2. ``write_dataset`` of a grid of cases (each 1 s to steady state and 1 s recorded at
   20 kHz) on 1 and on 2 local processes: cases per second, and per second per core.

Run: .venv/bin/python bench/bench_faults.py [--ticks 300] [--blocks 7] [--cases 16]
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import numpy as np  # noqa: E402

from gear_dynamics.model.faults import MemberFaults, ToothFaults  # noqa: E402
from gear_dynamics.model.params import PhysicalParams  # noqa: E402
from gear_dynamics.offline.dataset import CaseSetup, DatasetSpec, write_dataset  # noqa: E402
from gear_dynamics.realtime import compile_kernels, TICK_RATE, VirtualGearPair  # noqa: E402
from gear_dynamics.realtime.condition import ConditionMonitor  # noqa: E402

_rng = np.random.default_rng(1)
FAULTY = ToothFaults(
    pinion=MemberFaults(tooth=7, stiffness_loss=0.3, spall_depth=2e-6,
                        pitch_errors=tuple(1e-6 * _rng.standard_normal(36)), runout=1e-6),
    gear=MemberFaults(tooth=12, stiffness_loss=0.2, flank='both',
                      pitch_errors=tuple(1e-6 * _rng.standard_normal(40)), runout=1e-6))
CRACK = ToothFaults(pinion=MemberFaults(tooth=7, stiffness_loss=0.3))
VARIANTS = ('healthy', 'pinion crack', 'every fault', 'healthy + condition')


def make(variant: str):  # noqa: ANN201 - a closure
    faults = {'pinion crack': CRACK, 'every fault': FAULTY}.get(variant, ToothFaults())
    phys = PhysicalParams(faults=faults)
    sim = VirtualGearPair(phys, 353.4)
    monitor = ConditionMonitor(phys) if variant.endswith('condition') else None
    per_tick = int(round(sim.config.sample_rate / TICK_RATE))
    state = {'k': 0}

    def tick() -> None:
        state['k'] += 1
        batch = sim.advance_to_index(state['k'] * per_tick)
        if monitor is not None:
            monitor.feed(batch)
    return tick


def ticks(args: argparse.Namespace) -> None:
    fns = {v: make(v) for v in VARIANTS}
    for f in fns.values():                      # warm: compile, fill the caches
        for _ in range(20):
            f()
    times: dict[str, list[float]] = {v: [] for v in VARIANTS}
    for _ in range(args.blocks):
        for v, f in fns.items():
            for _ in range(args.ticks):
                t = time.perf_counter()
                f()
                times[v].append(time.perf_counter() - t)
    base = statistics.median(times['healthy'])
    print(f'{"tick (20 kHz, 100 Hz)":24s} {"median us":>10s} {"mean us":>9s} {"x healthy":>10s}')
    for v in VARIANTS:
        med, mean = statistics.median(times[v]), statistics.fmean(times[v])
        print(f'{v:24s} {med * 1e6:10.1f} {mean * 1e6:9.1f} {med / base:10.2f}')
    mean_ratio = statistics.fmean(times['healthy + condition']) / statistics.fmean(
        times['healthy'])
    print(f'condition monitor, mean cost over a record: x{mean_ratio:.2f} of the healthy tick '
          f'({(statistics.fmean(times["healthy + condition"]) - statistics.fmean(times["healthy"])) * TICK_RATE * 100:.2f} % of a core)')  # noqa: E501


def dataset(args: argparse.Namespace) -> None:
    spec = DatasetSpec(faults=('healthy', 'crack', 'spall', 'pitch', 'runout'),
                       teeth=(3, 7), severities={'crack': (0.15, 0.3), 'spall': (2e-6,),
                                                 'pitch': (1e-6,), 'runout': (2e-6,)},
                       settle_s=1.0, seconds=1.0)
    z = {'pinion': 36, 'gear': 40}
    cases = spec.grid(z)[:args.cases]
    setup = CaseSetup({}, spec.settle_s, spec.seconds)
    for workers in (1, 2):
        with tempfile.TemporaryDirectory() as d:
            t = time.perf_counter()
            write_dataset(cases, setup, d, spec, workers=workers)
            wall = time.perf_counter() - t
        print(f'dataset, {len(cases)} cases of 2 s at 20 kHz on {workers} process(es): '
              f'{wall:.2f} s, {len(cases) / wall:.2f} cases/s, '
              f'{len(cases) / wall / workers:.2f} cases/s per core')


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--ticks', type=int, default=300)
    ap.add_argument('--blocks', type=int, default=7)
    ap.add_argument('--cases', type=int, default=16)
    args = ap.parse_args()
    compile_kernels()
    ticks(args)
    dataset(args)


if __name__ == '__main__':
    main()
