#!/usr/bin/env python3
"""Whether a healthy pair gives the same bits as another tree of the package (before a change).

Hashes (SHA-1) the outputs of the paper presets' steady states at three mesh frequencies and of
a 1 s real-time run of the default set at 20 kHz, in this tree and in ``--base`` (a checkout of
an earlier commit: ``git worktree add /tmp/base <commit>``), each in its own process, and
prints both hashes and whether they are equal.

Run: .venv/bin/python bench/check_healthy_bits.py --base /tmp/base
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

PROBE = r"""
import hashlib, sys
sys.path.insert(0, sys.argv[1])
import numpy as np
from gear_dynamics.model.engine import simulate
from gear_dynamics.model.params import PhysicalParams
from gear_dynamics.model.presets import PRESETS
from gear_dynamics.realtime import VirtualGearPair
h = hashlib.sha1()
for name, p in sorted(PRESETS.items()):
    for omega in (0.6, 0.9, 1.3):
        r = simulate(p, omega, transient_periods=50, periods=20)
        for v in vars(r).values():
            if isinstance(v, np.ndarray):
                h.update(np.ascontiguousarray(v).tobytes())
b = VirtualGearPair(PhysicalParams(), 330.0).advance_to_index(20000, catch_up=False)
for field in ('dte', 'rotation_te', 'mesh_force', 'state'):
    h.update(np.ascontiguousarray(getattr(b, field)).tobytes())
print(h.hexdigest())
"""


def digest(tree: str) -> str:
    out = subprocess.run([sys.executable, '-c', PROBE, tree], capture_output=True, text=True,
                         check=True, cwd='/')
    return out.stdout.strip()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--base', required=True, help='the other tree (a worktree of a commit)')
    args = ap.parse_args()
    here, base = digest(ROOT), digest(os.path.abspath(args.base))
    print(f'this tree: {here}\nbase tree: {base}\n'
          f"{'the same bits' if here == base else 'DIFFERENT'}")


if __name__ == '__main__':
    main()
