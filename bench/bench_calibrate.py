#!/usr/bin/env python3
"""Calibration of four (or five) parameters from a 60 s run-up recording, on two cores.

The twin records a 60 s run-up (280 -> 420 rad/s: single-sided impacts, then permanent contact)
of a gear set with khm1, ch, backlash_half and e_r[0] changed by +30, -40, +25 and +20 %;
``calibrate`` starts from MODEL.md's values (``--with-khm2``: the coast-flank stiffness too,
the issue 22 target of five parameters in under 2 minutes; it must come out not determined).
Printed: the time of one model run over the recording, the time of every stage and in total
(target under 2 minutes on two cores), the runs made, and each parameter's error against the
hidden value with its standard error. ``--both-jacobians`` fits the same recording again with
the other Jacobian (``--jacobian``: the model's exact sensitivities, the default, or finite
differences) in this process and prints the ratio of the two totals. ``--against DIR`` then
fits the same recording with another checkout of the package (the tree before a change), in a
process of its own right after, and prints the ratio of the two totals.

Run: .venv/bin/python bench/bench_calibrate.py [--seconds 60] [--workers 2] [--with-khm2]
     [--against DIR]
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time

from benchlib import (
    jacobians,
    package_tree,
    print_fit,
    print_jacobian_ratio,
    stage_timer,
    total_against,
)

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, package_tree(ROOT))

import numpy as np  # noqa: E402

from gear_dynamics import bag  # noqa: E402
from gear_dynamics.model.params import PhysicalParams  # noqa: E402
from gear_dynamics.offline import calibrate as cal  # noqa: E402
from gear_dynamics.offline.measurement import measurement  # noqa: E402
from gear_dynamics.offline.runup import run_up, RunupProfile  # noqa: E402
from gear_dynamics.realtime import compile_kernels  # noqa: E402

CHANGED = {'khm1': 1.3, 'ch': 0.6, 'backlash_half': 1.25, 'e_r[0]': 1.2}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--seconds', type=float, default=60.0, help='recorded seconds')
    ap.add_argument('--workers', type=int, default=2)
    ap.add_argument('--with-khm2', action='store_true',
                    help='fit the coast-flank stiffness as a fifth parameter (unchanged, and '
                    'not determined without back contact: it must be flagged)')
    ap.add_argument('--tree', default=package_tree(ROOT), help='the package tree to time')
    ap.add_argument('--jacobian', choices=('exact', 'differences'), default='exact',
                    help="the time domain's Jacobians (calibrate's jacobian)")
    ap.add_argument('--both-jacobians', action='store_true',
                    help='then the same recording with the other Jacobian, in this process')
    ap.add_argument('--against', metavar='DIR', help='then the same recording with this tree')
    ap.add_argument('--recording', metavar='DIR', help='fit this run-up instead of recording')
    args = ap.parse_args()
    base = PhysicalParams()
    keys = list(CHANGED) + (['khm2'] if args.with_khm2 else [])
    hidden = cal.with_values(base, list(CHANGED),
                             [cal.value_of(base, k) * f for k, f in CHANGED.items()])
    compile_kernels()              # numba's cache: a cold tree's compilation is not timed
    with tempfile.TemporaryDirectory() as d:
        path = args.recording or run_up(
            hidden, RunupProfile(280.0, 420.0, 140.0 / args.seconds, dwell=0.05), d)
        print(f'# tree {args.tree}')
        rec = bag.read(path)
        rec.metadata['params_si'] = base.as_dict()          # start from MODEL.md's values
        problem = cal.problem_from(rec, measurement(rec), keys)
        x0 = np.log([cal.value_of(base, k) for k in keys])
        problem.signal(x0)             # warm (caches, the order basis): the second is timed
        t = time.perf_counter()
        problem.signal(x0)
        one = time.perf_counter() - t
        print(f'# calibrate {", ".join(keys)} from a {args.seconds:g} s run-up '
              f'({problem.t_ns.size} samples), {args.workers} workers')
        print(f'one model run over the recording: {one:.2f} s')
        totals = {}
        for jacobian in jacobians(args):
            t = time.perf_counter()
            progress = stage_timer()
            print(f'# jacobian: {jacobian}')
            result = cal.calibrate(problem, workers=args.workers, progress=progress,
                                   jacobian=jacobian)
            total = totals[jacobian] = time.perf_counter() - t
            print(f'total {total:.1f} s (target < 120 s on two cores), {result.evaluations} '
                  'model runs')
            print_fit(result, hidden)
        print_jacobian_ratio(totals)
        total = totals[args.jacobian]
        if args.against:
            other, before = total_against(
                os.path.abspath(__file__), args.against,
                ['--recording', path, '--workers', args.workers, '--seconds', args.seconds]
                + (['--with-khm2'] if args.with_khm2 else []))
            print(other, end='')
            print(f'ratio: {args.against} takes {before / total:.2f}x the time of this tree '
                  f'({before:.1f} s against {total:.1f} s, the same recording, one after the '
                  'other)')


if __name__ == '__main__':
    main()
