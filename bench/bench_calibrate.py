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

from benchlib import fit_args, fits, one_model_run, package_tree, print_against

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, package_tree(ROOT))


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
    ap.add_argument('--with-khm2', action='store_true',
                    help='fit the coast-flank stiffness as a fifth parameter (unchanged, and '
                    'not determined without back contact: it must be flagged)')
    fit_args(ap, ROOT, 'recording')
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
        one = one_model_run(problem, keys, base)
        print(f'# calibrate {", ".join(keys)} from a {args.seconds:g} s run-up '
              f'({problem.t_ns.size} samples), {args.workers} workers')
        print(f'one model run over the recording: {one:.2f} s')
        total = fits(problem, args, hidden, 'target < 120 s on two cores')
        print_against(os.path.abspath(__file__), args, total, 'the same recording',
                      ['--recording', path, '--workers', args.workers, '--seconds', args.seconds]
                      + (['--with-khm2'] if args.with_khm2 else []))

if __name__ == '__main__':
    main()
