"""Figures in the paper's style: A against omega_h with regime markers, bifurcation diagrams."""

from __future__ import annotations

from collections.abc import Sequence

from gear_dynamics.model.steady_state import Regime
from gear_dynamics.study.sweep import SweepPoint

# The paper's markers: o no impact, * single-sided, a filled marker for double-sided.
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
    ax.set_xlabel(r'$\omega_h$')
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
    ax.set_xlabel(r'$\omega_h$')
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
