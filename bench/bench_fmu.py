#!/usr/bin/env python3
"""The FMU's speed: FMPy at a 1 ms communication step against VirtualGearPair run directly.

The default gear set at 3 000 rpm, ``--seconds`` simulated seconds each, in one process, the
variants alternated ``--rounds`` times (a shared machine drifts; the ratios hold):

* **direct**: ``VirtualGearPair.advance_to_index`` every 1 ms (the engine alone, its batch);
* **unit**: :class:`gear_dynamics.fmu.CoSimulationUnit` every 1 ms, reading DTE, mesh force
  and impact state (the outputs are computed when read; the orders at 10 Hz), no FMI;
* **FMPy loop, 3 outputs**: the FMI 3.0 FMU through FMPy's low-level API, ``doStep`` and a
  get of DTE, mesh force and impact state each step (what a co-simulation master does);
* **simulate_fmu, 3 outputs / all outputs**: ``fmpy.simulate_fmu`` at ``output_interval``
  1 ms (its input handling and recorder on top), recording those 3 or all 28 outputs;
* **FMI 2.0, simulate_fmu, 3 outputs**: the same through pythonfmu.

Each prints its real-time factor (simulated s / wall s) and its time over direct's (the
FMU's overhead). Run: ``.venv/bin/python bench/bench_fmu.py [--seconds 10] [--rounds 3]``

``--long 3600``: one FMI 3.0 instance through FMPy's loop for an hour of simulated time at
1 ms steps, a torque command every step, all outputs read every 10 s: the process's resident
memory at ten points of the run (what grows with run time must not).
"""

from __future__ import annotations

import argparse
import contextlib
import math
import os
import shutil
import sys
import tempfile
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from bench_node_memory import rss_mb  # noqa: E402
import numpy as np  # noqa: E402

from gear_dynamics.fmu import CoSimulationUnit, interface  # noqa: E402
from gear_dynamics.fmu.build import build_fmu  # noqa: E402
from gear_dynamics.model.params import PhysicalParams  # noqa: E402
from gear_dynamics.realtime import compile_kernels, VirtualGearPair  # noqa: E402

SPEED = 3000 * 2 * math.pi / 60
STEP = 1e-3
THREE = ['dte', 'mesh_force', 'impact_state']


def direct(seconds: float) -> float:
    v = VirtualGearPair(PhysicalParams(), SPEED)
    start = time.perf_counter()
    for k in range(1, int(round(seconds / STEP)) + 1):
        v.advance_to_index(v.sample_index_at(k * STEP), catch_up=False)
    return time.perf_counter() - start


def unit(seconds: float) -> float:
    u = CoSimulationUnit(interface({'operating_point.speed': SPEED}))
    u.start(0.0)
    start = time.perf_counter()
    for k in range(int(round(seconds / STEP))):
        u.step(k * STEP, STEP)
        u.get('dte'), u.get('mesh_force'), u.get('impact_state')
    return time.perf_counter() - start


@contextlib.contextmanager
def started_fmu(path: str, name: str):  # noqa: ANN201
    """An FMI 3.0 instance through FMPy's low-level API, started at SPEED: (fmu, variables).

    Extracted, instantiated and out of initialization; terminated, freed and removed after.
    """
    import fmpy
    from fmpy import read_model_description
    from fmpy.fmi3 import FMU3Slave
    md = read_model_description(path)
    folder = fmpy.extract(path)
    fmu = FMU3Slave(guid=md.guid, unzipDirectory=folder,
                    modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)
    try:
        fmu.instantiate()
        fmu.enterInitializationMode(startTime=0.0)
        variables = {v.name: v for v in md.modelVariables}
        fmu.setFloat64([variables['pinion_speed'].valueReference], [SPEED])
        fmu.exitInitializationMode()
        yield fmu, variables
        fmu.terminate()
    finally:
        fmu.freeInstance()
        shutil.rmtree(folder, ignore_errors=True)


def fmpy_loop(path: str, seconds: float) -> float:
    with started_fmu(path, 'bench') as (fmu, variables):
        reals = [variables[n].valueReference for n in ('dte', 'mesh_force')]
        ints = [variables['impact_state'].valueReference]
        start = time.perf_counter()
        for k in range(int(round(seconds / STEP))):
            fmu.doStep(currentCommunicationPoint=k * STEP, communicationStepSize=STEP)
            fmu.getFloat64(reals)
            fmu.getInt32(ints)
        return time.perf_counter() - start


def long_run(path: str, seconds: float) -> None:
    with started_fmu(path, 'long') as (fmu, variables):
        outputs = [v for v in variables.values() if v.causality == 'output']
        reals = [v.valueReference for v in outputs if v.type == 'Float64']
        ints = [v.valueReference for v in outputs if v.type == 'Int32']
        torque = variables['pinion_torque'].valueReference
        steps = int(round(seconds / STEP))
        marks = {int(steps * k / 10) for k in range(1, 11)}
        start = time.perf_counter()
        print(f'{"simulated s":>12s} {"wall s":>8s} {"RSS MB":>8s}')
        for k in range(steps):
            fmu.setFloat64([torque], [96.25 + (k % 50) * 0.1])
            fmu.doStep(currentCommunicationPoint=k * STEP, communicationStepSize=STEP)
            if k % 10_000 == 0:
                fmu.getFloat64(reals)
                fmu.getInt32(ints)
            if k + 1 in marks:
                print(f'{(k + 1) * STEP:12.0f} {time.perf_counter() - start:8.1f} '
                      f'{rss_mb(os.getpid()):8.1f}', flush=True)


def simulate(path: str, seconds: float, outputs: list | None) -> float:
    import fmpy
    start = time.perf_counter()
    fmpy.simulate_fmu(path, stop_time=seconds, output_interval=STEP, output=outputs,
                      start_values={'pinion_speed': SPEED})
    return time.perf_counter() - start


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--seconds', type=float, default=10.0, help='simulated seconds a run')
    ap.add_argument('--rounds', type=int, default=3)
    ap.add_argument('--long', type=float, default=0.0, metavar='SECONDS',
                    help='one long run instead: its memory over time')
    args = ap.parse_args()
    compile_kernels()
    if args.long:
        tmp = tempfile.mkdtemp(prefix='bench_fmu_')
        try:
            long_run(build_fmu({}, os.path.join(tmp, 'gear_pair3.fmu'), 3), args.long)
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
        return
    tmp = tempfile.mkdtemp(prefix='bench_fmu_')
    try:
        fmu3 = build_fmu({}, os.path.join(tmp, 'gear_pair3.fmu'), 3)
        fmu2 = build_fmu({}, os.path.join(tmp, 'gear_pair2.fmu'), 2)
        variants = {
            'direct (VirtualGearPair)': lambda s: direct(s),
            'unit (3 outputs read, no FMI)': lambda s: unit(s),
            'FMI 3.0, FMPy loop, 3 outputs': lambda s: fmpy_loop(fmu3, s),
            'FMI 3.0, simulate_fmu, 3 outputs': lambda s: simulate(fmu3, s, THREE),
            'FMI 3.0, simulate_fmu, all outputs': lambda s: simulate(fmu3, s, None),
            'FMI 2.0, simulate_fmu, 3 outputs': lambda s: simulate(fmu2, s, THREE),
        }
        for run in variants.values():       # warm: the FMU's first load, numba's cache
            run(0.05)
        walls: dict[str, list[float]] = {k: [] for k in variants}
        for _ in range(args.rounds):
            for name, run in variants.items():
                walls[name].append(run(args.seconds))
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    base = np.median(walls['direct (VirtualGearPair)'])
    print(f'{args.seconds:g} s simulated at 1 ms steps, default set at 3000 rpm, '
          f'{args.rounds} rounds alternated; median wall:')
    print(f'{"variant":38s} {"wall s":>8s} {"x real time":>12s} {"/ direct":>9s}')
    for name, w in walls.items():
        m = float(np.median(w))
        print(f'{name:38s} {m:8.3f} {args.seconds / m:12.1f} {m / base:9.2f}')


if __name__ == '__main__':
    main()
