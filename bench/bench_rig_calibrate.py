#!/usr/bin/env python3
"""Calibration of four parameters from a rig's own bag, on two cores: the issue 22 target.

A rig bag as the rig would record it (rosbags' Writer, MCAP): a drive speed ramp 340 -> 430
rad/s and a flange torque reversing from drive to coast half-way, both at 1 kHz with noise, and
two 24-bit encoders at 10 kHz on a twin with khm1, ch, backlash_half and e_r[0] hidden (+30,
-40, +25, +20 %). ``calibrate`` starts from MODEL.md's values, as ``gear-dynamics calibrate
RIG_BAG --params-file -r ... --signal encoders:/rig/encoders`` does. Printed: the time of one
model run over the bag, every stage's time, the total (target: 4 parameters from a 12 s bag in
under 60 s on 2 cores) and each parameter's error with its standard error.
``--search both`` fits it with calibrate's default (the global stage only where the least
squares from the start leave a residual that is not the noise) and with the global stage first,
one after the other in this process, and prints the ratio of the two totals.

``--both-jacobians`` fits the same bag again with the other Jacobian (``--jacobian``: the
model's exact sensitivities, the default, or finite differences) in this process and prints the
ratio of the two totals. ``--against DIR`` then fits the same bag with another checkout of the
package (``git worktree add /tmp/base COMMIT``: the tree before a change), in a process of its
own right after, and prints the ratio of the two totals (``--tree DIR`` times that checkout
alone; ``--bag DIR`` fits a bag an earlier run kept with ``--keep-bag DIR``).

Run: .venv/bin/python bench/bench_rig_calibrate.py [--seconds 12] [--population 8]
     [--generations 25] [--against DIR]
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import tempfile
import time

from benchlib import fit_args, fits, one_model_run, package_tree, print_against

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, package_tree(ROOT))
sys.path.insert(1, os.path.join(ROOT, 'test'))      # the rig-bag writer the tests use

import numpy as np  # noqa: E402
from rig_bags import SPEED_TOPIC, TORQUE_TOPIC, write_rig_bag  # noqa: E402

from gear_dynamics import bag  # noqa: E402
from gear_dynamics.model.params import PhysicalParams  # noqa: E402
from gear_dynamics.offline import calibrate as cal  # noqa: E402
from gear_dynamics.offline.measurement import measurement  # noqa: E402
from gear_dynamics.offline.twin import follow_rig, recorded_events  # noqa: E402
from gear_dynamics.realtime import compile_kernels  # noqa: E402

HIDDEN = {'khm1': 1.3, 'ch': 0.6, 'backlash_half': 1.25, 'e_r[0]': 1.2}
INPUTS = {'inputs.speed_source': 'joint_state', 'inputs.torque_source': 'wrench',
          'inputs.delay': 0.005}
REMAPS = {'speed_measured': SPEED_TOPIC, 'torque_measured': TORQUE_TOPIC}


def rig_bag(d: str, seconds: float, hidden: PhysicalParams) -> str:
    """The rig's bag: noisy 1 kHz inputs, and encoders on the hidden twin following them."""
    rng = np.random.default_rng(7)
    n = int(seconds * 1000)
    s = np.arange(n) / 1000
    t_ns = 1_700_000_000 * 10**9 + np.arange(n) * 1_000_000
    speed = 340.0 + 90.0 * s / seconds + 0.3 * rng.standard_normal(n)
    half = seconds / 2
    torque = np.interp(s, [0, half, half + 0.1, seconds], [96.25, 96.25, -96.25, -96.25]) \
        + rng.standard_normal(n)
    write_rig_bag(os.path.join(d, 'inputs'), t_ns, speed, torque)
    truth = {**INPUTS, **{f'gear.{k}': v for k, v in hidden.as_dict().items()
                          if k in ('khm1', 'ch', 'backlash_half', 'e_r')}}
    twin = bag.read(follow_rig(bag.read(os.path.join(d, 'inputs')), truth,
                               os.path.join(d, 'twin'), remaps=REMAPS))
    v = twin.twin()
    out = v.replay(recorded_events(twin), v.grid.nearest(int(twin.samples()['t_ns'][-1])))
    g = hidden.geometry
    theta = np.column_stack([out.mesh_phase / g.z1 + out.rotation_te / hidden.rm1 + 0.3,
                             out.mesh_phase / g.z2])[::2]
    theta += 2e-8 / hidden.rm1 * rng.standard_normal(theta.shape)
    q = 2 * np.pi / 2 ** 24
    angles = np.round(np.mod(theta, 2 * np.pi) / q) * q
    path = os.path.join(d, 'rig')
    write_rig_bag(path, t_ns, speed, torque, encoders=(out.t_ns[::2], angles), storage='mcap')
    return path


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--seconds', type=float, default=12.0, help='seconds of rig bag')
    ap.add_argument('--population', type=int, default=8,
                    help="the global stage's population per parameter (calibrate's default)")
    ap.add_argument('--generations', type=int, default=25,
                    help="the global stage's generations (calibrate's default)")
    fit_args(ap, ROOT, 'bag')
    ap.add_argument('--bag', metavar='DIR', help='fit this rig bag instead of writing one')
    ap.add_argument('--keep-bag', metavar='DIR', help='keep the rig bag written here')
    ap.add_argument('--stages', default='global,features,time',
                    help="calibrate's stages, comma-separated (its default: all three)")
    args = ap.parse_args()
    base = PhysicalParams()
    keys = list(HIDDEN)
    hidden = cal.with_values(base, keys, [cal.value_of(base, k) * f for k, f in HIDDEN.items()])
    compile_kernels()              # numba's cache: a cold tree's compilation is not timed
    with tempfile.TemporaryDirectory() as d:
        path = args.bag or rig_bag(d, args.seconds, hidden)
        if args.keep_bag:
            shutil.copytree(path, args.keep_bag)
        print(f'# tree {args.tree}')
        rec = bag.read(path)
        t = time.perf_counter()
        meas = measurement(rec, 'encoders:/rig/encoders', base)
        problem = cal.rig_problem(rec, INPUTS, meas, keys, remaps=REMAPS)
        setup = time.perf_counter() - t
        one = one_model_run(problem, keys, base)
        print(f'# calibrate {", ".join(keys)} from a {args.seconds:g} s rig bag (encoders, '
              f'{problem.t_ns.size} samples), {args.workers} workers, population '
              f'{args.population}, generations {args.generations}')
        print(f'reading the encoders and following the inputs: {setup:.2f} s; one model run '
              f'over the bag: {one:.2f} s')
        total = fits(problem, args, hidden, 'target < 60 s for 12 s on two cores', setup, one,
                     population=args.population, generations=args.generations,
                     stages=tuple(args.stages.split(',')))
        print_against(os.path.abspath(__file__), args, total, 'the same bag',
                      ['--bag', path, '--workers', args.workers, '--population', args.population,
                       '--generations', args.generations])

if __name__ == '__main__':
    main()
