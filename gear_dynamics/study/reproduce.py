"""The paper's Figures 2-7 from the presets, and what the paper states about each of them.

A figure is four (sweeps) or two (bifurcation diagrams) panels; every panel is one continuation
chain up and one down, and all chains of a figure run in parallel (local cores or Dask).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
import dataclasses
from dataclasses import dataclass
import itertools
import json
import math
import os
from typing import Any

import numpy as np

from gear_dynamics.model.presets import preset, read_paper
from gear_dynamics.model.steady_state import Regime
from gear_dynamics.model.validation import ParameterError
from gear_dynamics.study.chaos import CHAOS_THRESHOLD
from gear_dynamics.study.sweep import Chain, run_chains, RunSettings, SweepPoint

OMEGAS = tuple(float(w) for w in np.round(np.linspace(0.5, 1.5, 201), 6))


@dataclass(frozen=True)
class Figure:
    """One figure of the paper.

    Parameters
    ----------
    number : int
        Figure number.
    preset : str
        ``paper-light`` or ``paper-heavy``.
    key : str
        The swept stiffness key (``k_hm1`` or ``k_hm2``).
    values : tuple of float
        Its value per panel.
    kind : str
        ``sweep`` (A against omega_h) or ``bifurcation``.
    """

    number: int
    preset: str
    key: str
    values: tuple[float, ...]
    kind: str

    @property
    def title(self) -> str:
        """Caption as in the paper."""
        load = 'lightly' if 'light' in self.preset else 'heavily'
        if self.kind == 'bifurcation':
            return f'Figure {self.number}: bifurcation diagram, {load} loaded case'
        side = 'coast' if self.key == 'k_hm2' else 'drive'
        fitted = f' ({self.preset})' if self.preset.endswith('-fit') else ''
        return (f'Figure {self.number}: effect of mean mesh stiffness of {side} side, {load} '
                f'loaded{fitted}')


FIGURES = {
    2: Figure(2, 'paper-light', 'k_hm2', (0.5, 1.0, 1.5, 2.0), 'sweep'),
    3: Figure(3, 'paper-light', 'k_hm1', (0.5, 1.0, 1.5, 2.0), 'sweep'),
    4: Figure(4, 'paper-light', 'k_hm1', (1.0, 2.0), 'bifurcation'),
    5: Figure(5, 'paper-heavy', 'k_hm2', (0.5, 1.0, 1.5, 2.0), 'sweep'),
    6: Figure(6, 'paper-heavy', 'k_hm1', (0.5, 1.0, 1.5, 2.0), 'sweep'),
    7: Figure(7, 'paper-heavy', 'k_hm1', (1.0, 2.0), 'bifurcation'),
}

# What the text of the paper states, figure by figure (section 3).
PAPER = {
    2: {0.5: {'max_A_at': 0.9}, 1.0: {'none': [(0.96, 1.06)], 'max_A': 8.5, 'max_A_at': 0.52}},
    3: {0.5: {'double': [(0.67, 0.79)], 'jumps': [0.67, 0.79, 0.97, 1.25]},
        1.5: {'not_double': [(1.03, 1.17), (1.36, 1.5)]}},
    4: {'chaos': 'chaotic regions increase considerably from k_hm1 = 1 to 2'},
    5: {0.5: {'none': [(0.74, 1.18)], 'double': [(0.5, 0.61)], 'max_A': 15.9, 'max_A_at': 0.52,
              'single': [(0.62, 0.73), (1.19, 1.27), (1.32, 1.5)]}, 1.0: {'max_A': 24}},
    6: {0.5: {'none': [(0.98, 1.33), (0.57, 0.79), (1.44, 1.5)], 'double': [(0.8, 0.91)],
              'jumps': [0.8, 0.91, 0.97], 'max_A': 32, 'max_A_at': 0.92},
        1.0: {'none': [(0.74, 1.18), (1.28, 1.31)]},
        1.5: {'double': [(0.57, 0.76), (1.31, 1.41)]}},
    7: {'chaos': 'no chaos at k_hm1 = 1; two chaotic areas at k_hm1 = 2'},
}


def figure_chains(fig: Figure, settings: RunSettings) -> list[Chain]:
    """Up and down continuation chains for every panel of a figure."""
    chains = []
    for v in fig.values:
        params = preset(fig.preset).replace(**{fig.key: v})
        for direction, order in (('up', OMEGAS), ('down', OMEGAS[::-1])):
            chains.append(Chain(params, order, settings, True, (v, direction)))
    return chains


def figure_panels(fig: Figure, settings: RunSettings, *, workers: int | None = None,
                  executor: Any = None, progress: Callable[[int], None] | None = None
                  ) -> dict[float, list[SweepPoint]]:
    """The up and down sweep points of every panel of a figure."""
    chains = figure_chains(fig, settings)
    results = run_chains(chains, workers=workers, executor=executor, progress=progress)
    panels: dict[float, list[SweepPoint]] = {v: [] for v in fig.values}
    for chain, res in zip(chains, results):
        v, direction = chain.tag
        panels[v].extend(SweepPoint(direction, s) for s in res)
    return panels


def ranges(omegas: np.ndarray, flags: np.ndarray) -> list[tuple[float, float]]:
    """Contiguous omega_h ranges (first, last point) where ``flags`` holds."""
    out = []
    start = None
    for i, f in enumerate(flags):
        if f and start is None:
            start = i
        if start is not None and (not f or i == len(flags) - 1):
            last = i if f else i - 1
            out.append((round(float(omegas[start]), 3), round(float(omegas[last]), 3)))
            start = None
    return out


def jumps(omegas: np.ndarray, A: np.ndarray, rel: float = 0.3, floor: float = 0.5) -> list[float]:
    """Mesh frequencies where A jumps between neighbouring points of a sweep."""
    d = np.abs(np.diff(A))
    big = (d > floor) & (d > rel * np.maximum(A[1:], A[:-1]))
    return [round(float(0.5 * (omegas[i] + omegas[i + 1])), 3) for i in np.flatnonzero(big)]


def statements(points: list[SweepPoint]) -> dict[str, Any]:
    """The quantities the paper states, computed from one panel's up sweep."""
    up = sorted((p.state for p in points if p.direction == 'up'), key=lambda s: s.omega_h)
    w = np.array([s.omega_h for s in up])
    A = np.array([s.A for s in up])
    reg = np.array([int(s.regime) for s in up])
    finite = np.isfinite(A)
    i = int(np.argmax(np.where(finite, A, -np.inf)))
    out = {'diverged': ranges(w, ~finite), 'max_A': round(float(A[i]), 3),
           'max_A_at': round(float(w[i]), 3),
           'none': ranges(w, reg == Regime.NONE), 'single': ranges(w, reg == Regime.SINGLE),
           'double': ranges(w, reg == Regime.DOUBLE), 'jumps': jumps(w, A),
           'double_points': int((reg == Regime.DOUBLE).sum())}
    down = {round(p.state.omega_h, 6): p.state.A for p in points if p.direction == 'down'}
    hyst = [float(s.omega_h) for s in up if round(s.omega_h, 6) in down and
            abs(down[round(s.omega_h, 6)] - s.A) > 0.1 * max(s.A, down[round(s.omega_h, 6)], 1e-9)]
    out['hysteresis'] = ranges(np.array(hyst), np.ones(len(hyst), bool)) if hyst else []
    if up and up[0].lyapunov is not None:
        lam = np.array([s.lyapunov for s in up], dtype=float)
        out['chaotic_points'] = int(np.nansum(lam > CHAOS_THRESHOLD))
        out['chaotic'] = ranges(w, lam > CHAOS_THRESHOLD)
    return out


def run_figure(number: int, out_dir: str, settings: RunSettings | None = None, *,
               workers: int | None = None, executor: Any = None,
               progress: Callable[[int], None] | None = None,
               fitted: bool = False) -> dict[str, Any]:
    """Compute one figure; write PNG, CSV and JSON into out_dir; return its statements.

    ``fitted``: with the paper fit's preset of the load case (``paper-light-fit``, ...)
    instead of the stated one.
    """
    fig = FIGURES[number]
    if fitted:
        fig = dataclasses.replace(fig, preset=fig.preset + '-fit')
    settings = settings or RunSettings()
    if fig.kind == 'bifurcation':
        settings = RunSettings(settings.transient_periods, settings.periods,
                               settings.steps_per_period, settings.method, lyapunov=True)
    panels = figure_panels(fig, settings, workers=workers, executor=executor,
                           progress=progress)
    os.makedirs(out_dir, exist_ok=True)
    stem = os.path.join(out_dir, f'figure{number}')
    _write_data(stem, fig, panels)
    _plot(stem + '.png', fig, panels)
    return {'figure': number, 'title': fig.title,
            'panels': {str(v): statements(pts) for v, pts in panels.items()}}


def _write_data(stem: str, fig: Figure, panels: dict[float, list[SweepPoint]]) -> None:
    import csv
    with open(stem + '.csv', 'w', newline='') as f:
        w = csv.writer(f)
        w.writerow([fig.key, 'direction', 'omega_h', 'A', 'regime', 'lambda_min', 'lambda_max',
                    'period', 'lyapunov', 'poincare'])
        for v, pts in panels.items():
            for p in pts:
                s = p.state
                w.writerow([v, p.direction, s.omega_h, s.A, s.regime.label, s.lambda_min,
                            s.lambda_max, s.period, '' if s.lyapunov is None else s.lyapunov,
                            ' '.join(f'{x:.6g}' for x in s.poincare)])
    with open(stem + '.json', 'w') as f:
        json.dump({'figure': fig.number, 'preset': fig.preset, 'key': fig.key,
                   'panels': {str(v): [{**p.row(), 'lyapunov': p.state.lyapunov,
                                        'poincare': [float(x) for x in p.state.poincare]}
                                       for p in pts] for v, pts in panels.items()}}, f)


def _plot(path: str, fig: Figure, panels: dict[float, list[SweepPoint]]) -> None:
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    from gear_dynamics.study.plots import draw_bifurcation, draw_sweep
    n = len(panels)
    rows, cols = (2, 2) if n == 4 else (1, 2)
    f, axes = plt.subplots(rows, cols, figsize=(6.5 * cols, 4.3 * rows), squeeze=False)
    for ax, (v, pts), letter in zip(axes.flat, panels.items(), 'abcd'):
        label = f'({letter}) {fig.key} = {v:g}'
        if fig.kind == 'sweep':
            draw_sweep(ax, pts, label)
        else:
            draw_bifurcation(ax, pts, label)
            chaotic = [p.state.omega_h for p in pts if p.direction == 'up'
                       and p.state.lyapunov is not None and p.state.lyapunov > CHAOS_THRESHOLD]
            if chaotic:
                ax.scatter(chaotic, [ax.get_ylim()[0]] * len(chaotic), marker='|',
                           color='tab:red', s=40, label='chaotic (Lyapunov > 0)')
                ax.legend(fontsize=7, loc='upper right')
    f.suptitle(fig.title)
    f.tight_layout()
    f.savefig(path, dpi=110)
    plt.close(f)


def regime_map(preset_name: str, key: str, values: np.ndarray, omegas: np.ndarray,
               settings: RunSettings | None = None, *, workers: int | None = None,
               executor: Any = None,
               progress: Callable[[int], None] | None = None) -> dict[str, np.ndarray]:
    """Regime and A over ``key`` x omega_h (each row a continuation chain in omega_h)."""
    settings = settings or RunSettings()
    chains = [Chain(preset(preset_name).replace(**{key: float(v)}), tuple(map(float, omegas)),
                    settings, True, float(v)) for v in values]
    res = run_chains(chains, workers=workers, executor=executor, progress=progress)
    regime = np.array([[int(s.regime) for s in row] for row in res])
    A = np.array([[s.A for s in row] for row in res])
    period = np.array([[s.period for s in row] for row in res])
    return {'values': np.asarray(values), 'omegas': np.asarray(omegas), 'regime': regime,
            'A': A, 'period': period}


def plot_map(m: dict[str, np.ndarray], key: str, path: str, title: str) -> None:
    """The regime map as an image, A as contours."""
    import matplotlib
    matplotlib.use('Agg')
    from matplotlib.colors import ListedColormap
    import matplotlib.pyplot as plt
    f, ax = plt.subplots(figsize=(8, 5))
    cmap = ListedColormap(['tab:green', 'tab:blue', 'tab:red'])
    w, v = m['omegas'], m['values']
    im = ax.pcolormesh(w, v, m['regime'], cmap=cmap, vmin=-0.5, vmax=2.5, shading='nearest')
    cb = f.colorbar(im, ax=ax, ticks=[0, 1, 2])
    cb.ax.set_yticklabels(['no impact', 'single-sided', 'double-sided'])
    finite = np.where(np.isfinite(m['A']), m['A'], np.nan)
    contours = ax.contour(w, v, finite, levels=8, colors='k', linewidths=0.4)
    ax.clabel(contours, fontsize=6, fmt='A=%.3g')
    from gear_dynamics.study.plots import OMEGA_H_LABEL
    ax.set_xlabel(OMEGA_H_LABEL)
    ax.set_ylabel(key)
    ax.set_title(title)
    f.tight_layout()
    f.savefig(path, dpi=120)
    plt.close(f)


SENSITIVITY_K_IJ = (0.5, 1.0, 4.0)
SENSITIVITY_ZETA_H = (0.025, 0.05)


SENSITIVITY_FIGURES = (2, 3, 5, 6)


def sensitivity_chains(numbers: tuple[int, ...] = SENSITIVITY_FIGURES,
                       settings: RunSettings | None = None, *,
                       k_ijs: Sequence[float] = SENSITIVITY_K_IJ,
                       zetas: Sequence[float] = SENSITIVITY_ZETA_H,
                       bs: Sequence[float] = (1.0,),
                       omega_ns: Sequence[str] = ('reference',)) -> list[Chain]:
    """Up sweeps of every panel under every reading of the unstated quantities.

    Readings: k_ij in ``k_ijs`` x zeta_h in ``zetas`` x b in ``bs`` x omega_n reading in
    ``omega_ns`` (:func:`read_paper`; zeta_ih = zeta_h k_ih, one mesh damper). Each chain's tag
    is (figure, panel value, k_ij, zeta_h, b, omega_n reading).
    """
    settings = settings or RunSettings()
    chains = []
    for n in numbers:
        fig = FIGURES[n]
        for v in fig.values:
            stated = preset(fig.preset).replace(**{fig.key: v})
            for reading in itertools.product(k_ijs, zetas, bs, omega_ns):
                k, z, b, w = reading
                chains.append(Chain(read_paper(stated, k, z, b=b, omega_n=w), OMEGAS,
                                    settings, True, (n, v, *reading)))
    return chains


def points(numbers: Sequence[int], with_sensitivity: bool = False) -> int:
    """Sweep points that :func:`run_figure` (and :func:`sensitivity`) will compute.

    The progress total of a reproduction, counted from the same chains that are run.
    """
    chains = [c for n in numbers for c in figure_chains(FIGURES[n], RunSettings())]
    if with_sensitivity:
        chains += sensitivity_chains()
    return sum(len(c.omegas) for c in chains)


def sensitivity(numbers: tuple[int, ...] = SENSITIVITY_FIGURES,
                settings: RunSettings | None = None, *, workers: int | None = None,
                executor: Any = None, progress: Callable[[int], None] | None = None) -> str:
    """How each stated quantity moves with the two parameters the paper leaves unstated.

    Every sweep panel is run (up sweep) for k_ij in SENSITIVITY_K_IJ and zeta_h in
    SENSITIVITY_ZETA_H (zeta_ih = zeta_h k_ih: one mesh damper); returns a Markdown table with
    the paper's value, the presets' value (k_ij = 1, zeta_h = 0.05) and the spread.
    """
    chains = sensitivity_chains(numbers, settings)
    keys = [c.tag for c in chains]
    results = run_chains(chains, workers=workers, executor=executor, progress=progress)
    table: dict[tuple[int, float], dict[tuple[float, float], dict[str, Any]]] = {}
    for (n, v, k, z, *_), res in zip(keys, results):
        table.setdefault((n, v), {})[(k, z)] = statements([SweepPoint('up', s) for s in res])
    lines = ['| figure | panel | quantity | paper | presets (k_ij 1, zeta_h 0.05) | '
             'over k_ij x zeta_h |', '| --- | --- | --- | --- | --- | --- |']
    for (n, v), by in table.items():
        fig = FIGURES[n]
        paper = PAPER.get(n, {}).get(v, {}) if isinstance(PAPER.get(n), dict) else {}
        for q in ('max_A', 'max_A_at', 'none', 'double', 'jumps'):
            vals = {kz: st.get(q) for kz, st in by.items()}
            if q in ('max_A', 'max_A_at'):
                nums = [x for x in vals.values() if isinstance(x, (int, float))]
                spread = f'{min(nums):g} – {max(nums):g}' if nums else '—'
            else:
                spread = '; '.join(f'({k:g}, {z:g}): {fmt_value(x)}' for (k, z), x in vals.items())
            lines.append(f'| {n} | {fig.key} = {v:g} | {q} | {fmt_value(paper.get(q, "—"))} | '
                         f'{fmt_value(vals.get((1.0, 0.05)))} | {spread} |')
    return '\n'.join(lines)


def fmt_value(v: Any) -> str:
    """A stated or computed quantity for a Markdown table: ranges, lists, numbers."""
    if isinstance(v, list):
        return ', '.join(f'[{a:g}, {b:g}]' if isinstance(a, float | int) else str(a)
                         for a, b in v) if v and isinstance(v[0], (tuple, list)) else \
            ', '.join(f'{x:g}' for x in v) if v else '—'
    if isinstance(v, float):
        return f'{v:g}'
    return str(v)


def comparison_table(results: list[dict[str, Any]]) -> str:
    """Markdown table: what the paper states beside what this package computes."""
    lines = ['| figure | panel | quantity | paper | this package |', '| --- | --- | --- | --- | '
             '--- |']
    for r in results:
        n = r['figure']
        fig = FIGURES[n]
        stated = PAPER.get(n, {})
        for v, st in r['panels'].items():
            paper = stated.get(float(v), {}) if isinstance(stated, dict) else {}
            keys = list(paper) or (['chaotic_points'] if 'chaotic_points' in st else
                                   ['max_A', 'max_A_at'])
            for k in keys:
                ours = st.get('single' if k == 'not_double' else k)
                if k == 'not_double':
                    ours = [rg for rg in st['none'] + st['single']]
                lines.append(f'| {n} | {fig.key} = {float(v):g} | {k} | '
                             f'{fmt_value(paper.get(k, "—"))} | {fmt_value(ours)} |')
        if isinstance(stated.get('chaos'), str):
            lines.append(f"| {n} | all | chaos | {stated['chaos']} | chaotic points per panel: "
                         + ', '.join(f"{fig.key} = {float(v):g}: {st.get('chaotic_points')}"
                                     for v, st in r['panels'].items()) + ' |')
    return '\n'.join(lines)


def nan_to_none(x: Any) -> Any:
    """JSON-friendly: NaN and inf to None, recursively."""
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, dict):
        return {k: nan_to_none(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [nan_to_none(v) for v in x]
    return x


def orbit_figure(number: int, out_dir: str, settings: RunSettings | None = None, *,
                 workers: int | None = None, executor: Any = None,
                 progress: Callable[[int], None] | None = None) -> dict[str, Any]:
    """A sweep figure with its periodic orbits: continued branches over the brute-force sweeps.

    Per panel: the up and down sweeps (markers), the period-1 branch and the period-doubled
    branches born on it (solid stable, dashed unstable) with their folds, period doublings and
    Neimark-Sacker points. Writes ``orbits_figure<n>.png`` and ``orbits_figure<n>.json`` (the
    bifurcations per panel) into out_dir and returns the latter's content.
    """
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    from gear_dynamics.study.periodic import branch_family, NoConvergence
    from gear_dynamics.study.plots import draw_branch, draw_sweep
    fig = FIGURES[number]
    if fig.kind != 'sweep':
        raise ParameterError('figure', number, 'a sweep figure (2, 3, 5 or 6)')
    settings = settings or RunSettings()
    panels = figure_panels(fig, settings, workers=workers, executor=executor,
                           progress=progress)
    f, axes = plt.subplots(2, 2, figsize=(13.0, 8.6), squeeze=False)
    summary: dict[str, Any] = {'figure': number, 'key': fig.key, 'panels': {}}
    for ax, (v, pts), letter in zip(axes.flat, panels.items(), 'abcd'):
        params = preset(fig.preset).replace(**{fig.key: v})
        # Seeds at both ends and in the middle, each continued both ways: a resonance peak's
        # upper branch turns back at its fold, the rest of the curve is reached from elsewhere.
        family = []
        for seed in (OMEGAS[0], OMEGAS[len(OMEGAS) // 2], OMEGAS[-1]):
            for target in (OMEGAS[0], OMEGAS[-1]):
                if target == seed:
                    continue
                try:
                    family += branch_family(params, seed, target,
                                            steps_per_period=settings.steps_per_period,
                                            ds_max=0.01)
                except NoConvergence:
                    continue                  # no period-1 orbit at this seed
        orbit_summary = {}
        for br in family:
            for b in br.bifurcations:
                orbit_summary.setdefault((br.points[0].period_n, b.kind,
                                          round(b.value, 3)), b.to_dict())
        draw_sweep(ax, pts, f'({letter}) {fig.key} = {v:g}')
        for br in family:
            draw_branch(ax, br)
        handles, labels = ax.get_legend_handles_labels()
        unique = dict(zip(labels, handles))
        ax.legend(unique.values(), unique.keys(), fontsize=6, loc='upper right')
        summary['panels'][str(v)] = {
            'branches': [{'period_n': br.points[0].period_n, 'points': len(br.points),
                          'stable_points': sum(p.stable for p in br.points),
                          'stopped': br.stopped} for br in family],
            'bifurcations': [{'period_n': n, **b} for (n, _, _), b in
                             sorted(orbit_summary.items(), key=lambda kv: kv[1]['value'])]}
    f.suptitle(fig.title + ': periodic orbits (lines: solid stable, dashed unstable) over the '
               'up and down sweeps (markers)')
    f.tight_layout()
    os.makedirs(out_dir, exist_ok=True)
    f.savefig(os.path.join(out_dir, f'orbits_figure{number}.png'), dpi=110)
    plt.close(f)
    with open(os.path.join(out_dir, f'orbits_figure{number}.json'), 'w') as fh:
        json.dump(nan_to_none(summary), fh, indent=1)
    return summary
