#!/usr/bin/env python3
"""The paper fit's time on two cores: a sub-grid on one and on two workers, side by side.

``paper_fit`` runs 16 sweep panels x 201 points for every reading of the grid (k_ij x zeta_h x
b x omega_n reading; 180 readings by default). Printed: the time of a sub-grid of readings on one
and on two workers (their ratio is the parallel speed-up), the time per reading, and the whole
grid's time projected from it; ``--full`` times the whole default grid instead (about 20
minutes on two cores).

Run: .venv/bin/python bench/bench_paper_fit.py [--full]
"""

from __future__ import annotations

import argparse
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from gear_dynamics.study import paper_fit as F  # noqa: E402

#: The sub-grid: 2 x 2 readings around the fitted ones.
SUB = dict(k_ijs=(0.25, 1.0), zetas=(0.00625, 0.025), bs=(1.0,), omega_ns=('reference',))


def timed(workers: int, **grid) -> tuple[float, list]:
    t = time.perf_counter()
    rows = F.paper_fit(workers=workers, **grid)
    return time.perf_counter() - t, rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--full', action='store_true', help='time the whole default grid')
    args = ap.parse_args()
    full = len(F.FIT_K_IJ) * len(F.FIT_ZETA_H) * len(F.FIT_B) * len(F.FIT_OMEGA_N)
    if args.full:
        t, rows = timed(2)
        print(f'# whole grid, {len(rows)} readings, {F.points()} sweep points, 2 workers: '
              f'{t / 60:.1f} min; best {rows[0]["total"]:.2f} ({F.describe(rows[0])})')
        return
    timed(2, k_ijs=(1.0,), zetas=(0.05,), bs=(1.0,), omega_ns=('reference',))   # compile
    n = len(SUB['k_ijs']) * len(SUB['zetas'])
    one, _ = timed(1, **SUB)
    two, rows = timed(2, **SUB)
    print(f'# paper fit, {n} readings ({F.points(**SUB)} sweep points)')
    print(f'1 worker {one:.1f} s, 2 workers {two:.1f} s -> {one / two:.2f}x speed-up')
    print(f'per reading on 2 workers {two / n:.1f} s; the default grid ({full} readings) '
          f'projected {full * two / n / 60:.1f} min on two cores')


if __name__ == '__main__':
    main()
