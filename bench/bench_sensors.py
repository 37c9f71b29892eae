#!/usr/bin/env python3
"""What the twin's sensors cost per tick, at 20 kHz and 50 kHz: ratios measured side by side.

For each sample rate, the core's 100 Hz tick (``VirtualGearPair.advance_to_index`` and its
``tick_outputs``) is timed alone and with the sensors the node computes by default (the two
accelerometer channels with one housing mode each, the tachometer) and with every sensor on
(also the encoders' angles and a 1.5 kHz sensor low-pass with noise on each channel), in
interleaved blocks of ticks so that the machine's drift falls on all alike. Printed: the
median tick time of each (µs, and as a share of the 10 ms tick: the core's part of the
node's CPU) and the ratios against the core alone. The node's whole CPU share (rclpy, the
messages) is ``bench_node.py``'s.

Run: .venv/bin/python bench/bench_sensors.py [--ticks 300] [--blocks 7]
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import statistics
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from gear_dynamics.model.params import PhysicalParams  # noqa: E402
from gear_dynamics.realtime import (  # noqa: E402
    compile_kernels,
    RealtimeConfig,
    TICK_RATE,
    VirtualGearPair,  # noqa: E402
)
from gear_dynamics.sensors import (  # noqa: E402
    AccelerometerBank,
    DEFAULT_ACCELEROMETERS,
    DEFAULT_TACHOMETER,
    shaft_angles,
    Tachometer,
)

VARIANTS = ('core', 'default sensors', 'every sensor')


def make(rate: float, variant: str):  # noqa: ANN201 - a closure
    """A tick function of one variant at one sample rate, on its own twin."""
    phys = PhysicalParams()
    cfg = RealtimeConfig(sample_rate=rate)
    sim = VirtualGearPair(phys, 392.7, config=cfg)
    channels = DEFAULT_ACCELEROMETERS
    if variant == 'every sensor':
        channels = tuple(dataclasses.replace(c, noise=0.5, bandwidth=min(1500.0, rate / 4))
                         for c in channels)
    bank = AccelerometerBank(channels, phys, rate) if variant != 'core' else None
    tach = Tachometer(DEFAULT_TACHOMETER, phys) if variant != 'core' else None
    state = {'k': 0}
    per_tick = int(round(rate / TICK_RATE))

    def tick() -> None:
        state['k'] += 1
        batch = sim.advance_to_index(state['k'] * per_tick, catch_up=False)
        sim.tick_outputs(batch)
        if bank is not None:
            bank.respond(batch)
            tach.pulses(batch)
        if variant == 'every sensor':
            shaft_angles(phys, batch.mesh_phase, batch.rotation_te)
    return tick


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--ticks', type=int, default=300, help='ticks per block (default 300)')
    ap.add_argument('--blocks', type=int, default=7, help='blocks per variant (default 7)')
    args = ap.parse_args()
    compile_kernels()
    print(f'{args.blocks} interleaved blocks of {args.ticks} ticks per variant; median µs '
          'per 100 Hz tick (share of the 10 ms tick), ratio to the core alone')
    for rate in (20_000.0, 50_000.0):
        ticks = {v: make(rate, v) for v in VARIANTS}
        for f in ticks.values():            # past the start and any first-call cost
            for _ in range(20):
                f()
        times: dict[str, list[float]] = {v: [] for v in VARIANTS}
        for _ in range(args.blocks):
            for v in VARIANTS:
                t = time.perf_counter()
                for _ in range(args.ticks):
                    ticks[v]()
                times[v].append((time.perf_counter() - t) / args.ticks)
        base = statistics.median(times['core'])
        print(f'{rate / 1000:g} kHz:')
        for v in VARIANTS:
            m = statistics.median(times[v])
            ratios = [a / b for a, b in zip(times[v], times['core'])]
            print(f'  {v:<16} {m * 1e6:8.1f} µs ({100 * m * TICK_RATE:5.2f} %)   x'
                  f'{statistics.median(ratios):.3f} (blocks {min(ratios):.3f}-'
                  f'{max(ratios):.3f})' if v != 'core' else
                  f'  {v:<16} {base * 1e6:8.1f} µs ({100 * base * TICK_RATE:5.2f} %)')


if __name__ == '__main__':
    main()
