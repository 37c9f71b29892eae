#!/usr/bin/env python3
"""The virtual run-up and the order analysis of its recording, one run on this machine.

1. ``runup`` of 10 s of physical time at the default rates (20 kHz, 4 substeps, 100 Hz
   topics), recorded: wall time against real time (target >= 20x), beside the model alone
   free running the same profile (what the recording costs).
2. Order analysis (``analyze``: read, windows, order cuts) of a 60 s run-up recording on one
   core (target < 10 s).

Run: .venv/bin/python bench/bench_runup.py
"""

from __future__ import annotations

import os
import sys
import tempfile
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from gear_dynamics import bag, offline  # noqa: E402
from gear_dynamics.model.params import PhysicalParams
from gear_dynamics.offline.runup import run_up, RunupProfile  # noqa: E402
from gear_dynamics.realtime import VirtualGearPair  # noqa: E402


def main() -> None:
    phys = PhysicalParams()
    with tempfile.TemporaryDirectory() as d:
        run_up(phys, RunupProfile(200.0, 210.0, 100.0, dwell=0.05), d)      # warm up
        ten = RunupProfile(200.0, 600.0, 40.0, dwell=0.0)
        t = time.perf_counter()
        run_up(phys, ten, d)
        wall = time.perf_counter() - t
        cfg = ten.config(VirtualGearPair(phys, 200.0).config)
        v = VirtualGearPair(phys, 200.0, config=cfg)
        v.command_speed(600.0)
        t = time.perf_counter()
        for k in range(1, 1001):
            v.advance_to_index(v.sample_index_at(k / 100.0), catch_up=False)
        model = time.perf_counter() - t
        print(f'# run-up of {ten.duration:g} s (200 -> 600 rad/s), default rates')
        print(f'recorded run-up: {wall:.2f} s -> {ten.duration / wall:.1f}x real time '
              f'(target >= 20x); the model alone {ten.duration / model:.1f}x')
        sixty = RunupProfile(200.0, 600.0, 400.0 / 59.0, dwell=0.5)
        path = run_up(phys, sixty, d)
        t = time.perf_counter()
        result = offline.analyze(bag.read(path))
        el = time.perf_counter() - t
        print(f'analyze of a {sixty.duration:g} s run-up recording ({result["samples"]} samples, '
              f'{len(result["orders"]["speed_rad_s"])} order windows), one core: {el:.2f} s '
              f'(target < 10 s)')


if __name__ == '__main__':
    main()
