#!/usr/bin/env python3
"""A whole figure (4 panels x 201 points, up sweeps, 300 + 100 periods) on all local cores.

Target (issue 5): under 10 s on this machine's two cores. Also prints the one-core time, so the
speed-up is measured side by side.
"""

from __future__ import annotations

import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from gear_dynamics.model.presets import preset
from gear_dynamics.study.reproduce import FIGURES, OMEGAS  # noqa: E402
from gear_dynamics.study.sweep import Chain, default_workers, run_chains, RunSettings  # noqa: E402


def main() -> None:
    fig = FIGURES[3]
    chains = [Chain(preset(fig.preset).replace(**{fig.key: v}), OMEGAS, RunSettings(), True, v)
              for v in fig.values]
    run_chains(chains[:1], workers=1)          # compile / warm the cache
    cores = default_workers()
    t = time.perf_counter()
    run_chains(chains, workers=cores)
    tn = time.perf_counter() - t
    t = time.perf_counter()
    run_chains(chains, workers=1)
    t1 = time.perf_counter() - t
    print(f'Figure 3 (4 x 201 points, 300 + 100 periods): {cores} cores {tn:.2f} s '
          f'(target < 10 s), 1 core {t1:.2f} s -> speed-up {t1 / tn:.2f}x')


if __name__ == '__main__':
    main()
