"""The paper's unstated quantities, fitted to what its text states about Figures 2, 3, 5 and 6.

The paper leaves the bearing stiffness k_ij and the lambda-equation damping zeta_h unstated, and
two readings open: the length scale l of its dimensionless lengths (the dimensionless half
backlash b = b / l is 1 when l is the half backlash), and which stiffness defines omega_n when a
panel changes one flank (:func:`gear_dynamics.model.presets.read_paper`). For every reading of a
grid (k_ij x zeta_h x b x omega_n reading), every sweep panel of the four figures is run (up
sweep, as :func:`gear_dynamics.study.reproduce.sensitivity`) and its statements are compared
with :data:`gear_dynamics.study.reproduce.PAPER`.

The score
---------
Each stated quantity gives an error in units of the figures' reading accuracy:

* a frequency (``max_A_at``, a jump, an end of a stated range): model minus paper over
  ``READ_OMEGA`` (0.02 in omega_h: a fifth of the 0.1 tick spacing);
* an amplitude (``max_A``): ln(model / paper) over ln(1 + ``READ_A``) (10 %);
* a stated range (``none``, ``single``, ``double``, ``not_double``): the mean of the errors of its
  two ends against the model range that overlaps it most; a stated range the model does not
  have at all, or a stated jump with no model jump within 5 reading accuracies, counts
  ``MISSING`` (5);
* errors are capped at ``MISSING``.

The score of a figure set is the RMS of its errors: 1 means "within the reading accuracy on
average"; a set reproduces the paper within that accuracy when its score is at most 1.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
import math
from typing import Any

import numpy as np

from gear_dynamics.study.reproduce import fmt_value, PAPER, sensitivity_chains, statements
from gear_dynamics.study.sweep import run_chains, RunSettings, SweepPoint

READ_OMEGA = 0.02
READ_A = 0.10
MISSING = 5.0
#: The grid searched: k_ij and zeta_h (zeta_ih = zeta_h k_ih: one mesh damper).
FIT_K_IJ = (0.125, 0.25, 0.5, 1.0, 2.0, 4.0)
FIT_ZETA_H = (0.00625, 0.0125, 0.025, 0.05, 0.1)
#: The length readings searched by default: l the half backlash (b = 1, MODEL.md), the whole
#: backlash (b = 0.5) or a quarter of it (b = 2).
FIT_B = (0.5, 1.0, 2.0)
#: The omega_n readings searched by default (both: they differ on every panel that changes a
#: flank, Figures 2, 3, 5, 6 except the symmetric one).
FIT_OMEGA_N = ('reference', 'mean')
#: The stated presets' reading.
STATED = (1.0, 0.05, 1.0, 'reference')
#: The figures of each load case.
LIGHT, HEAVY = (2, 3), (5, 6)


def _range_error(stated: tuple[float, float], model: list) -> float:
    best, overlap = None, 0.0
    for lo, hi in model or []:
        o = min(hi, stated[1]) - max(lo, stated[0])
        if o > overlap:
            best, overlap = (lo, hi), o
    if best is None:
        return MISSING
    return min(MISSING, 0.5 * (abs(best[0] - stated[0]) + abs(best[1] - stated[1]))
               / READ_OMEGA)


def _not_double(st: dict[str, Any]) -> list:
    """The model's ranges without double-sided impact (none or single), merged."""
    parts = sorted([tuple(r) for r in st.get('none', []) + st.get('single', [])])
    merged: list[list[float]] = []
    for lo, hi in parts:
        if merged and lo <= merged[-1][1] + 0.0051:       # neighbouring sweep points
            merged[-1][1] = max(merged[-1][1], hi)
        else:
            merged.append([lo, hi])
    return merged


def item_errors(model: dict[str, Any], paper: dict[str, Any]) -> list[tuple[str, float]]:
    """(quantity, error in reading accuracies) for every quantity the paper states of a panel."""
    out = []
    for q, stated in paper.items():
        if q == 'max_A':
            got = model.get('max_A')
            err = MISSING if not got or not math.isfinite(got) else \
                min(MISSING, abs(math.log(got / stated)) / math.log(1.0 + READ_A))
            out.append((q, err))
        elif q == 'max_A_at':
            out.append((q, min(MISSING, abs(model['max_A_at'] - stated) / READ_OMEGA)))
        elif q == 'jumps':
            have = model.get('jumps', [])
            for j in stated:
                d = min((abs(j - m) for m in have), default=math.inf)
                out.append((f'jump {j:g}', min(MISSING, d / READ_OMEGA)))
        else:
            ranges = _not_double(model) if q == 'not_double' else model.get(q, [])
            for r in stated:
                out.append((f'{q} [{r[0]:g}, {r[1]:g}]', _range_error(r, ranges)))
    return out


def score(table: dict[tuple[int, float], dict[str, Any]],
          figures: Sequence[int]) -> tuple[float, int]:
    """(RMS error in reading accuracies, number of stated quantities) over ``figures``."""
    errs = []
    for (n, v), st in table.items():
        if n in figures and isinstance(PAPER.get(n), dict):
            errs += [e for _, e in item_errors(st, PAPER[n].get(v, {}))]
    return (math.sqrt(sum(e * e for e in errs) / len(errs)) if errs else math.nan), len(errs)


def paper_fit(k_ijs: Sequence[float] = FIT_K_IJ, zetas: Sequence[float] = FIT_ZETA_H,
              settings: RunSettings | None = None, *, bs: Sequence[float] = FIT_B,
              omega_ns: Sequence[str] = FIT_OMEGA_N, workers: int | None = None,
              executor: Any = None, progress: Callable[[int], None] | None = None
              ) -> list[dict[str, Any]]:
    """Score every reading of the grid; rows sorted by the total score.

    Each row: the reading (``k_ij``, ``zeta_h``, ``b``, ``omega_n``), ``light`` and ``heavy``
    (the score of Figures 2-3 and 5-6) and ``total`` (of all four), with the number of stated
    quantities compared.
    """
    chains = sensitivity_chains(LIGHT + HEAVY, settings, k_ijs=k_ijs, zetas=zetas, bs=bs,
                                omega_ns=omega_ns)
    results = run_chains(chains, workers=workers, executor=executor, progress=progress)
    by: dict[tuple, dict[tuple[int, float], dict[str, Any]]] = {}
    for chain, res in zip(chains, results):
        n, v, *reading = chain.tag
        with np.errstate(invalid='ignore'):      # a diverged point: A is inf there
            by.setdefault(tuple(reading), {})[(n, v)] = statements(
                [SweepPoint('up', s) for s in res])
    rows = []
    for (k, z, b, w), table in by.items():
        light, n_light = score(table, LIGHT)
        heavy, n_heavy = score(table, HEAVY)
        total, n = score(table, LIGHT + HEAVY)
        rows.append({'k_ij': k, 'zeta_h': z, 'b': b, 'omega_n': w, 'light': light,
                     'heavy': heavy, 'total': total, 'items': n, 'items_light': n_light,
                     'items_heavy': n_heavy,
                     'statements': {f'{n}/{v:g}': st for (n, v), st in table.items()}})
    return sorted(rows, key=lambda r: r['total'])


def reading(row: dict[str, Any]) -> tuple[float, float, float, str]:
    """A row's (k_ij, zeta_h, b, omega_n reading); rows of older files read b = 1, reference."""
    return row['k_ij'], row['zeta_h'], row.get('b', 1.0), row.get('omega_n', 'reference')


def describe(row: dict[str, Any]) -> str:
    """A row's reading in words, for the tables."""
    k, z, b, w = reading(row)
    return f'k_ij {k:g}, zeta_h {z:g}, b {b:g}, omega_n {w}'


def _panel(row: dict[str, Any], n: int, v: float) -> dict[str, Any]:
    return row['statements'].get(f'{n}/{v:g}', {})


def comparison_markdown(rows: list[dict[str, Any]]) -> str:
    """Every stated quantity: the paper, the stated presets and the best set of its load case.

    Each cell is the model's value and its error in reading accuracies.
    """
    presets = next(r for r in rows if reading(r) == STATED)
    best = {LIGHT: min(rows, key=lambda r: r['light']), HEAVY: min(rows, key=lambda r: r['heavy'])}
    lines = ['| figure | panel | quantity | paper | stated presets (k_ij 1, zeta_h 0.05, b 1, '
             'omega_n reference) | best of its load case |',
             '| --- | --- | --- | --- | --- | --- |']
    for n, panels in PAPER.items():
        if not isinstance(panels, dict) or n not in LIGHT + HEAVY:
            continue
        fit = best[LIGHT if n in LIGHT else HEAVY]
        for v, stated in panels.items():
            for q, value in stated.items():
                cells = []
                for row in (presets, fit):
                    st = _panel(row, n, v)
                    errs = [e for name, e in item_errors(st, {q: value})]
                    got = _not_double(st) if q == 'not_double' else st.get(q)
                    cells.append(f'{fmt_value(got)} ({max(errs):.1f})' if errs else '—')
                lines.append(f'| {n} | {v:g} | {q} | {fmt_value(value)} | {cells[0]} | '
                             f'{cells[1]} ({describe(fit)}) |')
    return '\n'.join(lines)


def points(k_ijs: Sequence[float] = FIT_K_IJ, zetas: Sequence[float] = FIT_ZETA_H, *,
           bs: Sequence[float] = FIT_B, omega_ns: Sequence[str] = FIT_OMEGA_N) -> int:
    """Sweep points :func:`paper_fit` computes (its progress total)."""
    return sum(len(c.omegas) for c in sensitivity_chains(LIGHT + HEAVY, k_ijs=k_ijs,
                                                         zetas=zetas, bs=bs,
                                                         omega_ns=omega_ns))


def table_markdown(rows: list[dict[str, Any]]) -> str:
    """The scores as a Markdown table, best first, the stated presets marked."""
    lines = ['| k_ij | zeta_h | b | omega_n | Figures 2-3 (light) | Figures 5-6 (heavy) | '
             'all four |', '| --- | --- | --- | --- | --- | --- | --- |']
    for r in rows:
        k, z, b, w = reading(r)
        mark = ' (stated presets)' if reading(r) == STATED else ''
        lines.append(f"| {k:g} | {z:g} | {b:g} | {w}{mark} | {r['light']:.2f} | "
                     f"{r['heavy']:.2f} | {r['total']:.2f} |")
    return '\n'.join(lines)
