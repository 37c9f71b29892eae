#!/usr/bin/env python3
"""What a rig's 1 kHz measured inputs cost the twin beyond its integration, side by side.

A twin follows noisy 1 kHz measured speeds and torques (a speed ramp, a torque reversal half-way)
for ``--seconds`` at the default rates; every 10 samples a new constant-input segment starts.
Timed in one process, each the best of ``--repeat``:

1. **live**: the measurements delivered tick by tick (100 Hz) as sim_node and ``twin`` deliver
   them (``measure_speed`` / ``measure_torque``, then ``advance_to_index``);
2. **replay**: the run's recorded events replayed (:meth:`VirtualGearPair.replay`: the events in
   one compiled call), what ``calibrate`` does for every candidate gear set;
3. **kernel**: the bare integration of as many steps at constant inputs, in one call
   (``Engine.advance``): the floor.

Printed: the times, the replay's and the live run's ratio to the floor, the cost per segment
beyond the integration, and whether the replay gives the live run's bits (it must).

``--tree DIR`` times another checkout of the package instead (``git worktree add /tmp/base
COMMIT``: the tree before a change, run one after the other for a ratio).

Run: .venv/bin/python bench/bench_segments.py [--seconds 12] [--repeat 3] [--tree DIR]
"""

from __future__ import annotations

import argparse
import os
import sys
import time


def _tree() -> str:
    """The package tree to time: ``--tree DIR``, else this checkout (read before importing)."""
    if '--tree' in sys.argv:
        return os.path.abspath(sys.argv[sys.argv.index('--tree') + 1])
    return os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


sys.path.insert(0, _tree())

import numpy as np  # noqa: E402

from gear_dynamics.model.engine import EngineState  # noqa: E402
from gear_dynamics.model.params import PhysicalParams  # noqa: E402
from gear_dynamics.realtime import compile_kernels, VirtualGearPair  # noqa: E402
from gear_dynamics.realtime.inputs import InputConfig  # noqa: E402

PHYS = PhysicalParams()
INPUTS = InputConfig(delay=0.005, speed_time_constant=0.01)


def twin() -> VirtualGearPair:
    v = VirtualGearPair(PHYS, 340.0, torque=96.25, inputs=INPUTS)
    v.anchor(0)
    return v


def live(seconds: float, rng_seed: int = 7):
    """The run followed tick by tick; returns (twin, its samples' DTE, seconds taken)."""
    rng = np.random.default_rng(rng_seed)
    n = int(seconds * 1000)
    stamps = np.arange(n) * 1_000_000
    speed = 340.0 + 90.0 * stamps * 1e-9 / seconds + 0.3 * rng.standard_normal(n)
    torque = np.where(stamps * 1e-9 < seconds / 2, 96.25, -96.25) + rng.standard_normal(n)
    v, parts, i = twin(), [], 0
    start = time.perf_counter()
    for k in range(1, int(seconds * 100) + 1):
        while i < n and stamps[i] < k * 10_000_000:
            v.measure_speed(int(stamps[i]), float(speed[i]))
            v.measure_torque(int(stamps[i]), float(torque[i]))
            i += 1
        parts.append(v.advance_to_index(v.sample_index_at(k * 0.01)).dte)
    return v, np.concatenate(parts), time.perf_counter() - start


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--seconds', type=float, default=12.0)
    ap.add_argument('--repeat', type=int, default=3)
    ap.add_argument('--tree', default=_tree(), help='the package tree to time (this one)')
    args = ap.parse_args()
    compile_kernels()
    live(0.1)
    best_live = best_replay = best_kernel = np.inf
    for _ in range(args.repeat):
        v, dte, t_live = live(args.seconds)
        events = v.take_events()
        again = twin()
        start = time.perf_counter()
        out = again.replay(events, v.sample_index)
        t_replay = time.perf_counter() - start
        same = np.array_equal(out.dte, dte)
        bare = twin()
        state = EngineState(bare.state.y.copy(), bare.state.clock.copy())
        steps = v.sample_index * bare.config.substeps
        start = time.perf_counter()
        bare.engine.advance(state, bare._h, steps, stride=bare.config.substeps)
        t_kernel = time.perf_counter() - start
        best_live = min(best_live, t_live)
        best_replay = min(best_replay, t_replay)
        best_kernel = min(best_kernel, t_kernel)
    segments = sum(e.kind in ('torque', 'speed_ramp') for e in events)
    cfg = bare.config
    print(f'# {args.tree}: {args.seconds:g} s of 1 kHz measured inputs at {cfg.sample_rate:g} '
          f'Hz x {cfg.substeps} substeps: {len(events)} events, best of {args.repeat}')
    for name, t in (('live (tick by tick)', best_live), ('replay', best_replay)):
        print(f'{name + ":":22s} {t:.3f} s  {t / best_kernel:.2f}x the kernel')
    print(f'kernel alone:          {best_kernel:.3f} s')
    print(f'beyond the integration, per input event: live '
          f'{(best_live - best_kernel) / segments * 1e6:.1f} us, replay '
          f'{(best_replay - best_kernel) / segments * 1e6:.1f} us')
    print(f"replay gives the live run's bits: {same}")


if __name__ == '__main__':
    main()
