"""Figures in the paper's style: A against omega_h with regime markers, bifurcation diagrams."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from gear_dynamics.model.steady_state import Regime
from gear_dynamics.study.periodic import Branch
from gear_dynamics.study.sweep import SweepPoint

# The paper's markers: o no impact, * single-sided, a filled marker for double-sided.
#: The mesh-frequency axis of every figure: the dimensionless omega_h is not a frequency in Hz.
OMEGA_H_LABEL = r'$\omega_h$ = mesh frequency / $\omega_n$'

REGIME_STYLE = {
    Regime.NONE: dict(marker='o', facecolors='none', edgecolors='tab:green', label='no impact'),
    Regime.SINGLE: dict(marker='*', color='tab:blue', label='single-sided impact'),
    Regime.DOUBLE: dict(marker='s', color='tab:red', label='double-sided impact'),
}


def _figure(figsize: tuple[float, float] = (7.0, 4.5)):  # noqa: ANN202 - matplotlib types
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    return plt.subplots(figsize=figsize)


def draw_sweep(ax, points: Sequence[SweepPoint], title: str = '') -> None:  # noqa: ANN001
    """Draw A against omega_h, one marker style per regime, up and down sweeps apart."""
    for direction, shade in (('up', 1.0), ('down', 0.45)):
        pts = [p for p in points if p.direction == direction]
        if not pts:
            continue
        pts_sorted = sorted(pts, key=lambda p: p.state.omega_h)
        ax.plot([p.state.omega_h for p in pts_sorted], [p.state.A for p in pts_sorted],
                '-', color='0.6', lw=0.6, alpha=shade, zorder=1)
        unbounded = [p.state.omega_h for p in pts if p.state.diverged]
        if unbounded:
            ax.scatter(unbounded, [0.0] * len(unbounded), marker='x', color='k', s=22,
                       alpha=shade, zorder=3, label='unbounded (diverged)'
                       + (' (down)' if direction == 'down' else ''))
        for regime, style in REGIME_STYLE.items():
            sel = [p for p in pts if p.state.regime == regime and not p.state.diverged]
            if sel:
                label = style['label'] + (' (down)' if direction == 'down' else '')
                ax.scatter([p.state.omega_h for p in sel], [p.state.A for p in sel], s=18,
                           alpha=shade, zorder=2, **{**style, 'label': label})
    ax.set_xlabel(OMEGA_H_LABEL)
    ax.set_ylabel('A (peak-to-peak DTE / b)')
    if title:
        ax.set_title(title)
    ax.grid(True, lw=0.3)
    ax.legend(fontsize=7, loc='best')


def draw_bifurcation(ax, points: Sequence[SweepPoint], title: str = '') -> None:  # noqa: ANN001
    """Draw the Poincare samples of lambda against omega_h."""
    for direction, color in (('up', 'k'), ('down', 'tab:orange')):
        xs, ys = [], []
        for p in points:
            if p.direction == direction:
                xs.extend([p.state.omega_h] * len(p.state.poincare))
                ys.extend(p.state.poincare)
        if xs:
            ax.plot(xs, ys, ',', color=color, alpha=0.8, label=f'{direction} sweep')
            ax.scatter(xs, ys, s=0.6, color=color, alpha=0.6)
    ax.set_xlabel(OMEGA_H_LABEL)
    ax.set_ylabel(r'$\lambda_n$ (once per mesh period)')
    if title:
        ax.set_title(title)
    ax.grid(True, lw=0.3)


def save(draw, points: Sequence[SweepPoint], path: str, title: str = '') -> None:  # noqa: ANN001
    """Write one panel drawn by ``draw`` (:func:`draw_sweep`, :func:`draw_bifurcation`) as PNG."""
    fig, ax = _figure()
    draw(ax, points, title)
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    fig.clf()


BIFURCATION_MARKERS = {'fold': ('D', 'tab:purple'), 'period_doubling': ('v', 'tab:red'),
                       'neimark_sacker': ('h', 'tab:brown'), 'grazing': ('|', 'k')}


def draw_branch(ax, branch: Branch, label: str = '') -> None:  # noqa: ANN001
    """A continued branch: stable parts solid, unstable parts dashed, bifurcations marked."""
    pts = branch.points
    x = np.array([p.value for p in pts])
    y = np.array([p.A for p in pts])
    stable = np.array([p.stable for p in pts])
    color = 'tab:blue' if pts and pts[0].period_n == 1 else 'tab:green'
    # Draw each run of equal stability, joined to its neighbours.
    start = 0
    for i in range(1, len(pts) + 1):
        if i == len(pts) or stable[i] != stable[start]:
            sl = slice(max(start - 1, 0), i)
            ax.plot(x[sl], y[sl], '-' if stable[start] else '--', color=color, lw=1.2,
                    label=(label or f'period-{pts[0].period_n} branch') if start == 0 else None)
            start = i
    seen = set()
    for bif in branch.bifurcations:
        if bif.kind == 'grazing' or not np.isfinite(bif.value):
            continue
        marker, c = BIFURCATION_MARKERS[bif.kind]
        i = bif.index
        a = np.interp(bif.value, sorted([x[i], x[i + 1]]),
                      [y[i], y[i + 1]] if x[i] <= x[i + 1] else [y[i + 1], y[i]])
        ax.scatter([bif.value], [a], marker=marker, color=c, s=40, zorder=4,
                   label=bif.kind.replace('_', ' ') if bif.kind not in seen else None)
        seen.add(bif.kind)


def save_branches(path: str, branches: Sequence[Branch], points: Sequence[SweepPoint] = (),
                  title: str = '') -> None:
    """Branches with stability over the brute-force sweep points (if any), as PNG."""
    fig, ax = _figure((8.0, 5.0))
    if points:
        draw_sweep(ax, points)
    for br in branches:
        draw_branch(ax, br)
    ax.set_xlabel(OMEGA_H_LABEL if not branches or branches[0].key == 'omega_h'
                  else branches[0].key)
    ax.set_ylabel('A (peak-to-peak DTE / b)')
    ax.set_title(title or 'periodic orbits: solid stable, dashed unstable')
    ax.grid(True, lw=0.3)
    handles, labels = ax.get_legend_handles_labels()
    unique = dict(zip(labels, handles))           # one entry per label over all branches
    from matplotlib.lines import Line2D
    for stable, style in ((True, '-'), (False, '--')):  # what solid and dashed mean
        unique['stable' if stable else 'unstable'] = Line2D([], [], color='0.3', ls=style)
    ax.legend(unique.values(), unique.keys(), fontsize=7, loc='best')
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    fig.clf()


def save_basins(path: str, result: dict, title: str = '') -> None:
    """The basin labels as an image: one colour per attractor, grey for not periodic."""
    from matplotlib.colors import ListedColormap
    fig, ax = _figure((6.5, 5.5))
    labels = result['labels']
    n = len(result['attractors'])
    colors = ['0.8'] + [f'C{i % 10}' for i in range(n)]
    (a0, a1), (b0, b1) = ((v[0], v[-1]) for v in result['axes'])
    ax.imshow(labels.T + 1, origin='lower', extent=(a0, a1, b0, b1), aspect='auto',
              cmap=ListedColormap(colors), vmin=-0.5, vmax=n + 0.5, interpolation='nearest')
    from matplotlib.patches import Patch
    handles = [Patch(color=colors[i + 1], label=f"period-{a['period']} {a['regime']}, "
                     f"A = {a['A']:.3g} ({100 * a['fraction']:.0f} %)")
               for i, a in enumerate(result['attractors'])]
    if result.get('not_periodic_fraction'):
        handles.append(Patch(color=colors[0], label='not periodic '
                             f"({100 * result['not_periodic_fraction']:.0f} %)"))
    ax.legend(handles=handles, fontsize=7, loc='upper right')
    ax.set_xlabel(result['coordinates'][0])
    ax.set_ylabel(result['coordinates'][1])
    ax.set_title(title or f"basins of attraction at omega_h = {result['omega_h']:g}")
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    fig.clf()
