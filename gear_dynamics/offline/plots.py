"""Pictures of recordings, as PNG (matplotlib, Agg).

The analysis of one recording (trace, spectrum or Campbell diagram, A and regime, order cuts)
and two recordings' order cuts side by side.
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np

from gear_dynamics.bag.reader import Recording
from gear_dynamics.dsp.condition import (
    mesh_orders,
    order_amplitudes,
    POINTS_PER_TOOTH,
    without_orders,
)
from gear_dynamics.dsp.orders import campbell
from gear_dynamics.dsp.spectrum import spectrum
from gear_dynamics.model.geometry import mesh_hz, SPEED_UNITS
from gear_dynamics.offline.analysis import joint_speed


def speed_axis(ax: Any, speeds: Any, unit: str) -> None:
    """Label a speed axis; a constant speed reads as itself, not as an offset."""
    ax.set_xlabel(f'pinion speed ({unit})')
    ax.ticklabel_format(axis='x', useOffset=False, style='plain')
    v = np.asarray(speeds, dtype=float)
    v = v[np.isfinite(v)]
    if v.size and v.max() - v.min() <= 1e-6 * max(abs(v.max()), 1e-300):
        ax.set_xlim(v.mean() * 0.99, v.mean() * 1.01)


def broken_at_jumps(x: Any, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(x, y) with a NaN where the speed jumps by more than a tenth of its range.

    An order cut after a speed step is two clusters of windows: a line between them would draw
    amplitudes at speeds the run never held.
    """
    x = np.asarray(x, dtype=float)
    if x.size < 2:
        return x, y
    span = np.nanmax(x) - np.nanmin(x)
    cut = np.flatnonzero(np.abs(np.diff(x)) > 0.1 * span) + 1 if span > 0 else []
    return np.insert(x, cut, np.nan), np.insert(np.asarray(y, dtype=float), cut, np.nan)


def plot_comparison(result: dict[str, Any], labels: tuple[str, str], path: str,
                    unit: str = 'rad/s') -> None:
    """Order cuts and A of two recordings over their common speeds, as a PNG.

    ``labels`` names the two recordings; ``unit`` is the speed axis' ('rad/s' or 'rpm').
    """
    scale = SPEED_UNITS[unit]
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(2, 1, figsize=(9, 8), sharex=True)
    speed = result['speed_rad_s']
    for i, (k, entry) in enumerate(result['orders'].items()):
        ax = axes[1] if k == 'A' else axes[0]
        colour = f'C{i}'
        for key, style, name in (('a_m', '-', labels[0]), ('b_m', '--', labels[1])):
            v = np.array([np.nan if x is None else x for x in entry[key]]) * 1e6
            ax.semilogy(np.asarray(speed) / scale, v, style, color=colour, lw=0.9,
                        label=f"{'peak-to-peak' if k == 'A' else 'order ' + k}: {name}")
    axes[0].set_ylabel('DTE order amplitude (µm)')
    axes[1].set_ylabel('A, peak-to-peak DTE (µm)')
    axes[1].set_xlabel(f'pinion speed ({unit})')
    for ax in axes:
        ax.legend(fontsize=6, ncol=2)
    fig.suptitle(f'order cuts: {labels[0]} (solid) against {labels[1]} (dashed)', fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_condition(runs: list[tuple[str, dict[str, Any]]], shaft: str, path: str) -> None:
    """The TSAs of one shaft of several recordings, their residuals and sidebands, as a PNG.

    ``runs``: (label, condition section with its ``_tsa``) per recording. Top: the TSA over
    one revolution (the mean removed), the teeth marked; middle: the residual (the TSA without
    its mesh harmonics) with each run's peak tooth; bottom: the shaft orders around mesh
    order 1 (Z - 8 .. Z + 8, the SER's six sidebands each side shaded), log scale.
    """
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(3, 1, figsize=(9, 9))
    stems = []
    for i, (label, section) in enumerate(runs):
        tsa = np.asarray(section['_tsa'][shaft])
        ind = section[shaft]
        unit, scale = ('µm', 1e6) if section.get('unit', 'm') == 'm' else (section['unit'], 1.0)
        n = tsa.size
        z = n // POINTS_PER_TOOTH
        teeth = np.arange(n) * z / n                         # mesh cycles from tooth 1's entry
        name = f"{label}: SER {ind['ser']:.3g}, FM4 {ind['fm4']:.3g}"
        axes[0].plot(teeth, (tsa - tsa.mean()) * scale, color=f'C{i}', lw=0.8, label=name)
        residual = without_orders(tsa, mesh_orders(z, n)) * scale
        axes[1].plot(teeth, residual, color=f'C{i}', lw=0.8,
                     label=f"{label}: peak tooth {ind['tsa_peak_tooth']}")
        amp = order_amplitudes(tsa) * scale
        k = np.arange(max(1, z - 8), min(amp.size, z + 9))
        x = k + 0.15 * (i - (len(runs) - 1) / 2)
        axes[2].semilogy(x, amp[k], 'o', color=f'C{i}', ms=4, label=label)
        stems.append((x, amp[k], f'C{i}'))
    floor = 0.3 * min((float(a[a > 0].min()) for _, a, _ in stems if np.any(a > 0)), default=1.0)
    for x, a, colour in stems:
        axes[2].vlines(x, floor, a, color=colour, lw=0.8)
    axes[2].axvspan(z - 6.5, z - 0.5, color='0.9')
    axes[2].axvspan(z + 0.5, z + 6.5, color='0.9')
    axes[0].set_ylabel(f'TSA of the {shaft} ({unit})')
    axes[1].set_ylabel(f'residual ({unit})')
    for ax in axes[:2]:
        ax.set_xlabel(f'teeth of the {shaft} from tooth 1 entering (mesh cycles)')
        ax.set_xlim(0, z)
        ax.legend(fontsize=7)
    axes[2].set_xlabel(f'{shaft} shaft order (mesh order 1 = {z}); the SER sidebands shaded')
    axes[2].set_ylabel(f'amplitude ({unit})')
    axes[2].legend(fontsize=7)
    fig.suptitle(f'time-synchronous average of the {shaft}: '
                 + ' against '.join(label for label, _ in runs), fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_analysis(rec: Recording, result: dict[str, Any], path: str,
                  unit: str = 'rad/s', channel: str | None = None) -> None:
    """The analysis as a PNG, speeds in ``unit`` ('rad/s' or 'rpm').

    Time trace; spectrum (steady speed) or Campbell diagram (changing speed); A and regime
    against speed; order cuts against speed. Of the DTE, or of the accelerometer ``channel``
    (its section of ``result['accelerometers']``), whose order cuts are drawn over the DTE's
    regime per speed.
    """
    scale = SPEED_UNITS[unit]
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    gear = rec.gear_set()
    if channel is None:
        s = rec.samples()
        x, what = s['dte'] * 1e6, Signal('DTE', 'µm', 1e6, db_ref=1.0)
        section = result
    else:
        section = result.get('accelerometers', {}).get(channel)
        if section is None:
            raise ValueError(f'no accelerometer channel {channel!r} recorded (channels: '
                             + ', '.join(result.get('accelerometers', {})) + ')')
        blocks = list(rec.accelerometer_samples())
        s = {'t_ns': np.concatenate([bl['t_ns'] for bl in blocks]),
             'x': np.concatenate([bl[channel] for bl in blocks])}
        x, what = s['x'], Signal(channel, section['unit'], 1.0)
    fig, axes = plt.subplots(4, 1, figsize=(9, 13))
    speed_t, speed = joint_speed(rec)
    z1 = gear.geometry.z1
    if x.size:
        t = (s['t_ns'] - s['t_ns'][0]) * 1e-9
        axes[0].plot(t, x, lw=0.4)
        axes[0].set_xlabel('t (s)')
        if channel is None:
            b = gear.backlash_half
            for level in (b, -b):
                axes[0].axhline(level * 1e6, color='r', lw=0.6, ls='--')
            axes[0].set_ylabel('DTE (µm); dashed: ±b')
        else:
            axes[0].set_ylabel(what.label)
        mesh = section['spectrum']['mesh_hz']
        if mesh or speed.size < 2:
            _draw_spectrum(axes[1], s['t_ns'], x, mesh, what)
        else:
            _draw_campbell(fig, axes[1], s['t_ns'], x, speed_t, speed, z1, unit, what)
    w = result['windows']
    if w and any(x['speed_rad_s'] is not None for x in w):
        from gear_dynamics.study.plots import REGIME_STYLE
        for regime, style in REGIME_STYLE.items():
            sel = [x for x in w if x['regime'] == regime.label]
            if sel:
                axes[2].scatter([x['speed_rad_s'] / scale for x in sel],
                                [x['A_m'] * 1e6 for x in sel], s=14, **style)
        speed_axis(axes[2], [x['speed_rad_s'] / scale for x in w
                              if x['speed_rad_s'] is not None], unit)
        axes[2].set_ylabel('A per window (µm)')
        axes[2].legend(fontsize=7)
    cuts = section.get('orders', {})
    if cuts.get('speed_rad_s'):
        draw_order_cuts(axes[3], cuts, what, unit, result['windows'] if channel else None)
    name = os.path.basename(os.path.normpath(rec.path))
    fig.suptitle(name if channel is None else f'{name}: {channel}')
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


class Signal:
    """What a plot shows: its name, unit and the factor from the recorded unit."""

    def __init__(self, name: str, unit: str, scale: float, db_ref: float | None = None) -> None:
        self.name, self.unit, self.scale, self.db_ref = name, unit, scale, db_ref

    @property
    def label(self) -> str:
        """Name and unit, for an axis."""
        return f'{self.name} ({self.unit})'


def draw_order_cuts(ax: Any, cuts: dict[str, Any], what: Signal, unit: str,
                    windows: list[dict[str, Any]] | None = None) -> None:
    """Order cuts against speed, on ``ax``.

    With ``windows`` (the analysis' DTE windows), the speeds where each impact regime was seen
    are shaded behind them.
    """
    scale = SPEED_UNITS[unit]
    sp = np.asarray(cuts['speed_rad_s'], dtype=float) / scale
    orders = cuts.get('orders_m', cuts.get('orders', {}))
    if windows:
        _shade_regimes(ax, windows, scale)
    for k, values in orders.items():
        v = np.array([np.nan if x is None else x for x in values]) * what.scale
        ax.semilogy(*broken_at_jumps(sp, v), '.-', ms=2, lw=0.8, label=f'order {k}')
    speed_axis(ax, sp, unit)
    ax.set_ylabel(f'{what.name} order amplitude ({what.unit})')
    ax.set_title(f"order cuts ({cuts['window_periods']} mesh periods per window)"
                 + ('; shaded: the DTE regime at that speed' if windows else ''), fontsize=9)
    ax.legend(fontsize=7, ncol=2)


#: Background colour of each regime's speeds in :func:`draw_order_cuts`.
REGIME_SHADE = {'none': 'tab:green', 'single': 'tab:blue', 'double': 'tab:red'}


def _shade_regimes(ax: Any, windows: list[dict[str, Any]], scale: float) -> None:
    """A band per run of windows in one regime, over the speeds they span."""
    sel = [w for w in windows if w['speed_rad_s'] is not None]
    seen = set()
    i = 0
    while i < len(sel):
        j = i
        while j + 1 < len(sel) and sel[j + 1]['regime'] == sel[i]['regime']:
            j += 1
        regime = sel[i]['regime']
        lo, hi = sorted((sel[i]['speed_rad_s'] / scale, sel[j]['speed_rad_s'] / scale))
        if hi > lo:
            ax.axvspan(lo, hi, color=REGIME_SHADE[regime], alpha=0.12, lw=0,
                       label=None if regime in seen else f'{regime} impact' if regime != 'none'
                       else 'no impact')
            seen.add(regime)
        i = j + 1


def _draw_spectrum(ax: Any, t_ns: np.ndarray, x: np.ndarray, mesh: float | None,
                   what: Signal) -> None:
    f, amp = spectrum(t_ns, x)
    ax.semilogy(f, np.maximum(amp, 1e-9 * max(float(amp.max(initial=0.0)), 1e-300)), lw=0.5)
    if mesh:
        for k in range(1, 6):
            if k * mesh > f[-1]:
                break
            ax.axvline(k * mesh, color='tab:orange', lw=0.6, ls=':')
            ax.text(k * mesh, ax.get_ylim()[1], f'{k}x', fontsize=7, ha='center', va='top')
    ax.set_xlim(0, min(f[-1], 6 * mesh if mesh else f[-1]))
    ax.set_xlabel('frequency (Hz); dotted: mesh orders')
    ax.set_ylabel(f'{what.name} amplitude ({what.unit})')


def _draw_campbell(fig: Any, ax: Any, t_ns: np.ndarray, x: np.ndarray, speed_t: np.ndarray,
                   speed: np.ndarray, z1: int, unit: str, what: Signal) -> None:
    """Short spectra binned by speed, on a colour scale.

    Windows over which the speed moved by more than 2 % (a step) are left out, so that a step
    does not smear one spectrum over the speeds between.
    """
    scale = SPEED_UNITS[unit]
    t = (t_ns - t_ns[0]) * 1e-9
    at = np.interp(t_ns, speed_t, speed)
    c = campbell(t, x, at)
    steady = c['speed_spread'] <= 0.02 * np.maximum(c['speed_rad_s'], 1e-9)
    if not steady.any():
        return
    v, amp = c['speed_rad_s'][steady] / scale, c['amplitude'][steady]
    edges = np.linspace(v.min(), v.max(), min(120, max(2, v.size)) + 1)
    if edges[-1] == edges[0]:
        edges = np.array([v.min() * 0.99, v.max() * 1.01])
    which = np.clip(np.searchsorted(edges, v, side='right') - 1, 0, edges.size - 2)
    img = np.full((edges.size - 1, amp.shape[1]), np.nan)
    for b in np.unique(which):
        img[b] = amp[which == b].mean(axis=0)
    ref = what.db_ref or (float(np.nanmax(img)) if np.isfinite(img).any() else 1.0)
    db = 20 * np.log10(np.maximum(img.T / ref, 1e-6))
    centres = 0.5 * (edges[:-1] + edges[1:])
    mesh = ax.pcolormesh(centres, c['hz'], np.ma.masked_invalid(db), shading='nearest',
                         cmap='viridis')
    fig.colorbar(mesh, ax=ax, label=f'{what.name} amplitude (dB re {ref:.3g} {what.unit})')
    sp = np.array([edges[0], edges[-1]])
    for k in range(1, 6):
        ax.plot(sp, k * mesh_hz(z1, 1.0) * sp * scale, color='w', lw=0.6, ls=':')
    ax.set_ylim(0, c['hz'][-1])
    speed_axis(ax, v, unit)
    ax.set_ylabel('frequency (Hz)')
    ax.set_title('Campbell diagram, windows at a steady speed; dotted: mesh orders 1-5',
                 fontsize=9)


def plot_track(result: Any, path: str,
               truth: dict[str, tuple[np.ndarray, np.ndarray]] | None = None) -> None:
    """A tracking's estimates over time with their 2-sigma bands and its alarms, as a PNG.

    One panel per tracked parameter: the tracked estimate's relative change from the reference
    (%), its +-2 standard-error band, the windows' own estimates (dots; where determined), the
    truth where it is known (``truth``: name -> (s, relative change)), the windows held
    (grey ticks) and the span of each alarm (WARN yellow, ERROR red), against seconds from the
    run's start.
    """
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    records = result.records
    names = result.settings.names
    fig, axes = plt.subplots(len(names), 1, figsize=(9, 2.6 * len(names) + 0.6), sharex=True,
                             squeeze=False)
    t = np.array([(r.end_ns - result.t0_ns) * 1e-9 for r in records])
    for j, (ax, name) in enumerate(zip(axes[:, 0], names)):
        change = np.array([r.change[j] for r in records]) * 100
        band = 2 * np.array([r.change_se[j] for r in records]) * 100
        det = np.array([bool(r.determined[j]) for r in records])
        # The window's own estimate as a change: its value over the tracked one's, scaled.
        own = np.array([r.window_value[j] / r.value[j] * (1 + r.change[j]) - 1
                        if r.determined[j] else np.nan for r in records]) * 100
        level = np.array([max((a.level for a in r.alarms if a.name == name), default=0)
                          for r in records])
        for lv, colour in ((1, '#f6e27a'), (2, '#f4a3a3')):
            on = level == lv
            edges = np.diff(np.concatenate([[0], on.astype(int), [0]]))
            for a, b in zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)):
                ax.axvspan(t[a] - result.settings.every, t[b - 1], color=colour, lw=0,
                           label=('WARN' if lv == 1 else 'ERROR') if a == np.flatnonzero(
                               edges == 1)[0] else None)
        ax.fill_between(t, change - band, change + band, color='C0', alpha=0.25, lw=0,
                        label='tracked +- 2 se')
        ax.plot(t, change, color='C0', lw=1.0, label='tracked')
        ax.plot(t[det], own[det], '.', color='C1', ms=2.5, label="window's own")
        if (~det).any():
            ax.plot(t[~det], np.zeros((~det).sum()), '|', color='0.6', ms=6, label='held')
        if truth and name in truth:
            ts, rel = truth[name]
            ax.plot(ts, np.asarray(rel) * 100, 'k--', lw=1.0, label='truth')
        ax.set_ylabel(f'{name} change (%)')
        ax.legend(fontsize=7, loc='lower left', ncol=3)
        ax.grid(alpha=0.3)
    axes[-1, 0].set_xlabel("s from the run's start")
    fig.suptitle(f'tracking: window {result.settings.window:g} s every '
                 f'{result.settings.every:g} s, detector h = {result.settings.threshold:.1f} '
                 f'(one false detection in {result.settings.false_alarm_days:g} days)',
                 fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
