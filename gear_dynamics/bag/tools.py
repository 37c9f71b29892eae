"""Offline tools on recordings: analyze, export, resimulate (no rclpy).

Recordings are read by :mod:`gear_dynamics.bag.reader`; their layout is
:mod:`gear_dynamics.bag.layout`'s.
"""

from __future__ import annotations

from collections.abc import Callable
import csv
import json
import math
import os
from typing import Any

import numpy as np

from gear_dynamics.bag.reader import decode_json, Recording, RecordingError
from gear_dynamics.model import geometry as P
from gear_dynamics.model.steady_state import classify_regime
from gear_dynamics.realtime import RunEvent
from gear_dynamics.study.orders import campbell, hermite_at, order_cuts

# ------------------------------------------------------------------------- analysis


def spectrum(t_ns: np.ndarray, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """One-sided amplitude spectrum of uniformly sampled x (Hann window): (Hz, amplitude)."""
    if x.size < 8:
        return np.empty(0), np.empty(0)
    dt = float(np.median(np.diff(t_ns))) * 1e-9
    if not dt > 0.0:                # stamps that do not advance (a damaged file)
        return np.empty(0), np.empty(0)
    w = np.hanning(x.size)
    amp = 2.0 * np.abs(np.fft.rfft((x - x.mean()) * w)) / w.sum()
    return np.fft.rfftfreq(x.size, dt), amp


def analyze(rec: Recording, window_s: float = 0.1,
            steady_change: float | None = None) -> dict[str, Any]:
    """Summarise a recording.

    Duration, per-topic counts and rates, A and regime per window of ``window_s`` seconds (each
    flagged ``steady`` unless it spans a command or a relative speed change beyond
    ``steady_change``, default :data:`STEADY_SPEED_CHANGE`), the DTE spectrum with the mesh
    orders at a steady speed, the order cuts (:func:`order_tracking`), speed and torque.
    """
    out: dict[str, Any] = {'file': rec.path, 'damage': rec.damage, 'complete': rec.summary}
    counts = {}
    t_all = []
    for topic, msgs in rec.messages.items():
        if not msgs:
            continue
        ts = np.array([m[0] for m in msgs], dtype=np.int64)
        t_all.append((ts.min(), ts.max()))
        span = (ts.max() - ts.min()) * 1e-9
        counts[topic] = {'type': rec.topics.get(topic, '?'), 'count': len(msgs),
                         'rate_hz': (len(msgs) - 1) / span if span > 0 else None}
    out['topics'] = counts
    out['duration_s'] = ((max(t[1] for t in t_all) - min(t[0] for t in t_all)) * 1e-9
                         if t_all else 0.0)
    s = rec.samples()
    out['samples'] = int(s['dte'].size)
    gear = rec.gear_set()
    b, z1 = gear.backlash_half, gear.geometry.z1
    speed_t, speed = _joint_speed(rec)
    torque_t, torque = _joint_effort(rec)
    windows = []
    if s['dte'].size:
        t = s['t_ns']
        # Windows of whole samples in recorded order (a clock that jumped back cannot fold them).
        step_ns = float(np.median(np.diff(t))) if t.size > 1 else 0.0
        per = int(round(window_s * 1e9 / step_ns)) if step_ns > 0 else 0
        for i0 in range(0, t.size - per + 1, per) if per >= 4 else ():
            a, c = int(t[i0]), int(t[i0 + per - 1])
            lam = s['dte'][i0:i0 + per]
            tq = _at(torque_t, torque, (a + c) // 2, default=1.0)
            windows.append({
                't_s': i0 * step_ns * 1e-9, 'window_s': per * step_ns * 1e-9,
                'A_m': float(lam.max() - lam.min()),
                'regime': classify_regime(float(lam.min()), float(lam.max()), b, tq).label,
                'speed_rad_s': _at(speed_t, speed, (a + c) // 2),
                'torque_nm': tq})
        f, amp = spectrum(t, s['dte'])
        sp = _at(speed_t, speed, int(t[-1]))
        mesh_hz = P.mesh_hz(z1, sp) if sp is not None else None
        orders = []
        if f.size and mesh_hz:
            for k in range(1, 6):
                band = (f > k * mesh_hz * 0.97) & (f < k * mesh_hz * 1.03)
                if band.any():
                    i = np.flatnonzero(band)[np.argmax(amp[band])]
                    orders.append({'order': k, 'hz': float(f[i]), 'amplitude_m': float(amp[i])})
        varies = speed.size > 1 and float(np.ptp(speed)) > 0.01 * float(np.mean(np.abs(speed)))
        # At a changing speed a time spectrum smears the orders: see the order cuts instead.
        out['spectrum'] = ({'mesh_hz': None, 'orders': [], 'note': 'speed varies: see orders'}
                           if varies else {'mesh_hz': mesh_hz, 'orders': orders})
        out['orders'] = order_tracking(rec, s, z1)
        _mark_steady(windows, rec, s, speed_t, speed,
                     STEADY_SPEED_CHANGE if steady_change is None else steady_change)
    out['windows'] = windows
    steady = [w for w in windows if w['steady']]
    out['regime_fractions_steady'] = {
        r: sum(w['regime'] == r for w in steady) / len(steady) for r in
        ('none', 'single', 'double')} if steady else {}
    return out


#: A window whose speed changes by more than this fraction is not a steady state.
STEADY_SPEED_CHANGE = 0.01


def _mark_steady(windows: list[dict[str, Any]], rec: Recording, s: dict[str, np.ndarray],
                 speed_t: np.ndarray, speed: np.ndarray, threshold: float) -> None:
    """Flag windows that span a command or a relative speed change beyond ``threshold``."""
    topic = rec.topic_of('events')
    commands = np.array([m[0] for m in rec.messages.get(topic, []) if topic], dtype=np.int64)
    t = s['t_ns']
    for w in windows:
        a = int(t[0] + w['t_s'] * 1e9)
        b = int(a + (w['window_s'] * 1e9 if 'window_s' in w else 0))
        inside = speed[(speed_t >= a) & (speed_t <= b)] if speed.size else speed
        change = (float(np.ptp(inside)) / max(float(np.mean(np.abs(inside))), 1e-12)
                  if inside.size > 1 else 0.0)
        event = bool(np.any((commands > a) & (commands <= b)))
        w['steady'] = change <= threshold and not event


def order_tracking(rec: Recording, s: dict[str, np.ndarray], z1: int,
                   window_periods: int = 16) -> dict[str, Any]:
    """Order cuts of the DTE: mesh orders 1-5 against speed (m), from the mesh phase.

    The mesh phase at every sample comes from the recorded pinion angle and speed
    (``joint_states``, cubic Hermite between their stamps) times Z1.
    """
    topic = rec.topic_of('joint_states')
    msgs = rec.messages.get(topic, []) if topic else []
    empty = {'window_periods': window_periods, 'speed_rad_s': [], 'mesh_hz': [], 't_s': [],
             'A_m': [], 'orders_m': {}}
    if len(msgs) < 2 or s['dte'].size < 8:
        return empty
    msgs = [m for m in msgs if len(m[2].position) and len(m[2].velocity)]
    if len(msgs) < 2:
        return empty
    jt = np.array([m[0] for m in msgs], dtype=np.int64)
    theta = np.array([m[2].position[0] for m in msgs], dtype=float)
    omega = np.array([m[2].velocity[0] for m in msgs], dtype=float)
    order = np.argsort(jt, kind='stable')
    jt, theta, omega = jt[order], theta[order], omega[order]
    keep = np.isfinite(theta) & np.isfinite(omega) & np.concatenate([[True], np.diff(jt) > 0])
    jt, theta, omega = jt[keep], theta[keep], omega[keep]
    if jt.size < 2:
        return empty
    t0 = int(jt[0])
    inside = (s['t_ns'] >= jt[0]) & (s['t_ns'] <= jt[-1])
    if inside.sum() < 8:
        return empty
    t = (s['t_ns'][inside] - t0) * 1e-9
    with np.errstate(all='ignore'):             # damaged stamps give non-finite phases: cut out
        phi = z1 * hermite_at(t, (jt - t0) * 1e-9, theta, omega)
    cuts = order_cuts(t, s['dte'][inside], s['dte_rate'][inside], phi, z1,
                      window_periods=window_periods)
    t_first = (t0 - int(s['t_ns'][0])) * 1e-9
    return {'window_periods': window_periods, 'speed_rad_s': cuts['speed_rad_s'],
            'mesh_hz': cuts['mesh_hz'], 't_s': [x + t_first for x in cuts['t_s']],
            'A_m': cuts['A'],
            'orders_m': {str(k): [None if v != v else v for v in vals]
                         for k, vals in cuts['orders'].items()}}


def compare_orders(a: dict[str, Any], b: dict[str, Any], bins: int = 40) -> dict[str, Any]:
    """Order cuts of two recordings side by side, on the speeds both cover.

    Parameters
    ----------
    a, b : dict
        :func:`order_tracking` results (``analyze(...)['orders']``): the reference (e.g. the
        rig run, or the twin beside it) and the one compared with it (e.g. an offline run-up).
    bins : int
        Speed bins over the common range; each order's amplitude is the median of its windows
        in a bin.

    Returns
    -------
    dict
        ``overlap_rad_s`` ([lo, hi] or None), ``speed_rad_s`` (bin centres) and per order
        (``'1'`` .. ``'5'`` and ``'A'``): ``a_m`` and ``b_m`` per bin (m, None where empty),
        ``bins`` compared, ``rms_db`` and ``max_abs_db`` of 20 log10(b / a), and the speed of
        each one's peak (``peak_a_rad_s``, ``peak_b_rad_s``) with its amplitude, m.
    """
    sa, sb = np.array(a.get('speed_rad_s', []), float), np.array(b.get('speed_rad_s', []), float)
    out: dict[str, Any] = {'overlap_rad_s': None, 'speed_rad_s': [], 'orders': {}}
    if sa.size == 0 or sb.size == 0:
        return out
    lo, hi = max(sa.min(), sb.min()), min(sa.max(), sb.max())
    if not lo < hi:
        return out
    edges = np.linspace(lo, hi, bins + 1)
    centres = 0.5 * (edges[1:] + edges[:-1])
    out['overlap_rad_s'] = [float(lo), float(hi)]
    out['speed_rad_s'] = centres.tolist()

    def binned(speed: np.ndarray, values: list) -> np.ndarray:
        v = np.array([np.nan if x is None else x for x in values], float)
        idx = np.digitize(speed, edges) - 1
        med = np.full(bins, np.nan)
        for j in range(bins):
            sel = v[(idx == j) & np.isfinite(v)]
            if sel.size:
                med[j] = np.median(sel)
        return med

    series = {k: (a['orders_m'].get(k, []), b['orders_m'].get(k, []))
              for k in a.get('orders_m', {})}
    series['A'] = (a.get('A_m', []), b.get('A_m', []))
    for k, (va, vb) in series.items():
        ma, mb = binned(sa, va), binned(sb, vb)
        both = np.isfinite(ma) & np.isfinite(mb) & (ma > 0) & (mb > 0)
        db = 20.0 * np.log10(mb[both] / ma[both])
        entry: dict[str, Any] = {
            'a_m': [None if x != x else float(x) for x in ma],
            'b_m': [None if x != x else float(x) for x in mb],
            'bins': int(both.sum()),
            'rms_db': float(np.sqrt(np.mean(db ** 2))) if db.size else None,
            'max_abs_db': float(np.abs(db).max()) if db.size else None}
        for name, m in (('a', ma), ('b', mb)):
            ok = np.isfinite(m)
            j = int(np.nanargmax(np.where(ok, m, -np.inf))) if ok.any() else -1
            entry[f'peak_{name}_rad_s'] = float(centres[j]) if j >= 0 else None
            entry[f'peak_{name}_m'] = float(m[j]) if j >= 0 else None
        out['orders'][k] = entry
    return out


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


def _joint_speed(rec: Recording) -> tuple[np.ndarray, np.ndarray]:
    topic = rec.topic_of('joint_states')
    msgs = rec.messages.get(topic, []) if topic else []
    return (np.array([m[0] for m in msgs], dtype=np.int64),
            np.array([m[2].velocity[0] for m in msgs], dtype=float))


def _joint_effort(rec: Recording) -> tuple[np.ndarray, np.ndarray]:
    topic = rec.topic_of('joint_states')
    msgs = rec.messages.get(topic, []) if topic else []
    return (np.array([m[0] for m in msgs], dtype=np.int64),
            np.array([m[2].effort[0] for m in msgs], dtype=float))


def _at(t: np.ndarray, v: np.ndarray, when: int, default: float | None = None) -> float | None:
    if t.size == 0:
        return default
    i = int(np.clip(np.searchsorted(t, when), 0, t.size - 1))
    return float(v[i])


#: Speed units of the plots: rad/s per unit.
SPEED_UNITS = {'rad/s': 1.0, 'rpm': P.RPM}


def _speed_axis(ax: Any, speeds: Any, unit: str) -> None:
    """Label a speed axis; a constant speed reads as itself, not as an offset."""
    ax.set_xlabel(f'pinion speed ({unit})')
    ax.ticklabel_format(axis='x', useOffset=False, style='plain')
    v = np.asarray(speeds, dtype=float)
    v = v[np.isfinite(v)]
    if v.size and v.max() - v.min() <= 1e-6 * max(abs(v.max()), 1e-300):
        ax.set_xlim(v.mean() * 0.99, v.mean() * 1.01)


def _broken(x: Any, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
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


def plot_analysis(rec: Recording, result: dict[str, Any], path: str,
                  unit: str = 'rad/s') -> None:
    """The analysis as a PNG, speeds in ``unit`` ('rad/s' or 'rpm').

    Time trace; spectrum (steady speed) or Campbell diagram (changing speed); A and regime
    against speed; order cuts against speed.
    """
    scale = SPEED_UNITS[unit]
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    s = rec.samples()
    fig, axes = plt.subplots(4, 1, figsize=(9, 13))
    speed_t, speed = _joint_speed(rec)
    gear = rec.gear_set()
    z1 = gear.geometry.z1
    if s['dte'].size:
        t = (s['t_ns'] - s['t_ns'][0]) * 1e-9
        axes[0].plot(t, s['dte'] * 1e6, lw=0.4)
        b = gear.backlash_half
        for level in (b, -b):
            axes[0].axhline(level * 1e6, color='r', lw=0.6, ls='--')
        axes[0].set_xlabel('t (s)')
        axes[0].set_ylabel('DTE (µm); dashed: ±b')
        mesh = result['spectrum']['mesh_hz']
        if mesh or speed.size < 2:
            _draw_spectrum(axes[1], s, mesh)
        else:
            _draw_campbell(fig, axes[1], s, speed_t, speed, z1, unit)
    w = result['windows']
    if w and any(x['speed_rad_s'] is not None for x in w):
        from gear_dynamics.study.plots import REGIME_STYLE
        for regime, style in REGIME_STYLE.items():
            sel = [x for x in w if x['regime'] == regime.label]
            if sel:
                axes[2].scatter([x['speed_rad_s'] / scale for x in sel],
                                [x['A_m'] * 1e6 for x in sel], s=14, **style)
        _speed_axis(axes[2], [x['speed_rad_s'] / scale for x in w
                              if x['speed_rad_s'] is not None], unit)
        axes[2].set_ylabel('A per window (µm)')
        axes[2].legend(fontsize=7)
    cuts = result.get('orders', {})
    if cuts.get('speed_rad_s'):
        sp = np.asarray(cuts['speed_rad_s'], dtype=float) / scale
        for k, values in cuts['orders_m'].items():
            v = np.array([np.nan if x is None else x for x in values]) * 1e6
            axes[3].semilogy(*_broken(sp, v), '.-', ms=2, lw=0.8, label=f'order {k}')
        _speed_axis(axes[3], sp, unit)
        axes[3].set_ylabel('DTE order amplitude (µm)')
        axes[3].set_title(f"order cuts ({cuts['window_periods']} mesh periods per window)",
                          fontsize=9)
        axes[3].legend(fontsize=7)
    fig.suptitle(os.path.basename(rec.path))
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _draw_spectrum(ax: Any, s: dict[str, np.ndarray], mesh: float | None) -> None:
    f, amp = spectrum(s['t_ns'], s['dte'])
    ax.semilogy(f, np.maximum(amp * 1e6, 1e-9), lw=0.5)
    if mesh:
        for k in range(1, 6):
            if k * mesh > f[-1]:
                break
            ax.axvline(k * mesh, color='tab:orange', lw=0.6, ls=':')
            ax.text(k * mesh, ax.get_ylim()[1], f'{k}x', fontsize=7, ha='center', va='top')
    ax.set_xlim(0, min(f[-1], 6 * mesh if mesh else f[-1]))
    ax.set_xlabel('frequency (Hz); dotted: mesh orders')
    ax.set_ylabel('DTE amplitude (µm)')


def _draw_campbell(fig: Any, ax: Any, s: dict[str, np.ndarray], speed_t: np.ndarray,
                   speed: np.ndarray, z1: int, unit: str) -> None:
    """Short spectra binned by speed, on a colour scale.

    Windows over which the speed moved by more than 2 % (a step) are left out, so that a step
    does not smear one spectrum over the speeds between.
    """
    scale = SPEED_UNITS[unit]
    t = (s['t_ns'] - s['t_ns'][0]) * 1e-9
    at = np.interp(s['t_ns'], speed_t, speed)
    c = campbell(t, s['dte'], at)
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
    db = 20 * np.log10(np.maximum(img.T * 1e6, 1e-6))
    centres = 0.5 * (edges[:-1] + edges[1:])
    mesh = ax.pcolormesh(centres, c['hz'], np.ma.masked_invalid(db), shading='nearest',
                         cmap='viridis')
    fig.colorbar(mesh, ax=ax, label='DTE amplitude (dB re 1 µm)')
    sp = np.array([edges[0], edges[-1]])
    for k in range(1, 6):
        ax.plot(sp, k * P.mesh_hz(z1, 1.0) * sp * scale, color='w', lw=0.6, ls=':')
    ax.set_ylim(0, c['hz'][-1])
    _speed_axis(ax, v, unit)
    ax.set_ylabel('frequency (Hz)')
    ax.set_title('Campbell diagram, windows at a steady speed; dotted: mesh orders 1-5',
                 fontsize=9)


# ------------------------------------------------------------------------- export


#: Lists up to this long become one column per element; longer ones one JSON cell.
_LIST_COLUMNS = 64


def _fields(msg: Any) -> list[str]:
    return [f.lstrip('_') for f in getattr(msg, '__slots__', None) or []] or \
        [k for k in vars(msg) if not k.startswith('_')]


def _is_message(v: Any) -> bool:
    return hasattr(v, '__slots__') or hasattr(v, '__dict__') and not isinstance(v, (str, bytes))


def _flatten(msg: Any, prefix: str = '') -> dict[str, Any]:
    """One flat column per field of a decoded message.

    A message with a ``name`` list and arrays of its length (``sensor_msgs/JointState``, the
    node's ``order_amplitudes``) gives a column per name and field (``order_1.position``); other
    short lists a column per element (``covariance.0``); nested messages dotted names.
    """
    out: dict[str, Any] = {}
    fields = _fields(msg)
    names = getattr(msg, 'name', None) if 'name' in fields else None
    named = (isinstance(names, (list, tuple)) and names
             and all(isinstance(n, str) for n in names))
    for name in fields:
        v = getattr(msg, name)
        key = f'{prefix}{name}'
        if _is_message(v):
            out.update(_flatten(v, key + '.'))
        elif named and name == 'name':
            continue
        elif named and isinstance(v, (list, tuple)) and len(v) == len(names):
            for n, x in zip(names, v):
                out[f'{prefix}{n}.{name}'] = x
        elif isinstance(v, (bytes, bytearray)):
            out[key] = f'<{len(v)} bytes>'
        elif isinstance(v, (list, tuple)) and v and all(
                _is_message(x) and hasattr(x, 'key') and hasattr(x, 'value') for x in v):
            for kv in v:                  # diagnostic_msgs/KeyValue: a column per key
                out[f'{key}.{kv.key}'] = kv.value
        elif isinstance(v, (list, tuple)) and v and all(
                _is_message(x) and isinstance(getattr(x, 'name', None), str) for x in v) \
                and len({x.name for x in v}) == len(v):
            for x in v:                   # e.g. diagnostic statuses: columns per status name
                out.update(_flatten(x, f'{key}.{x.name}.'))
        elif isinstance(v, (list, tuple)) and v and _is_message(v[0]):
            out[key] = json.dumps([_flatten(x) for x in v])
        elif isinstance(v, (list, tuple)) and len(v) <= _LIST_COLUMNS and not named:
            for i, x in enumerate(v):
                out[f'{key}.{i}'] = x.item() if hasattr(x, 'item') else x
        elif isinstance(v, (list, tuple)) or hasattr(v, 'tolist'):
            out[key] = json.dumps(list(v.tolist() if hasattr(v, 'tolist') else v))
        else:
            out[key] = v
    return out


def export(rec: Recording, directory: str,
           note: Callable[[str], None] | None = None) -> list[str]:
    """One CSV per topic (and Parquet too if pyarrow is installed); returns the files.

    The full-rate samples are written once, as ``dte_samples.csv`` (t_ns, dte_m, dte_rate_m_s,
    mesh_force_n): the per-sample ``dte_full`` channel holds the same samples and is left out.
    ``note`` is told what was left out and why (no pyarrow: no Parquet).
    """
    note = note or (lambda _line: None)
    os.makedirs(directory, exist_ok=True)
    written = []
    try:
        import pyarrow  # noqa: F401
        have_arrow = True
    except ImportError:
        have_arrow = False
        note('no Parquet files: pyarrow is not installed (pip install pyarrow)')
    full = rec.topic_of('dte_full')
    samples = rec.topic_of('dte_samples')
    for topic, msgs in rec.messages.items():
        if not msgs:
            continue
        if topic == full and samples and rec.messages.get(samples):
            note(f'{topic} left out: the same samples are in the dte_samples file')
            continue
        name = topic.strip('/').replace('/', '__') or 'root'
        path = os.path.join(directory, f'{name}.csv')
        if topic == rec.topic_of('dte_samples'):
            s = rec.samples()
            rows = [{'t_ns': int(t), 'dte_m': d, 'dte_rate_m_s': r, 'mesh_force_n': f}
                    for t, d, r, f in zip(s['t_ns'], s['dte'], s['dte_rate'], s['mesh_force'])]
        else:
            rows = [{'log_time_ns': lt, 'publish_time_ns': pt, **_flatten(m)}
                    for lt, pt, m in msgs]
        keys = list(dict.fromkeys(k for r in rows for k in r))
        with open(path, 'w', newline='') as f:
            w = csv.DictWriter(f, fieldnames=keys)
            w.writeheader()
            w.writerows(rows)
        written.append(path)
        if have_arrow:
            import pyarrow as pa
            import pyarrow.parquet as pq
            table = pa.Table.from_pylist([{k: r.get(k) for k in keys} for r in rows])
            pq.write_table(table, path[:-4] + '.parquet')
            written.append(path[:-4] + '.parquet')
    return written


# ------------------------------------------------------------------------- resimulation


def recorded_events(rec: Recording) -> list[RunEvent]:
    """The run's events from the ``events`` channel, in the order they happened."""
    topic = rec.topic_of('events')
    out = []
    for _, _, msg in rec.messages.get(topic, []) if topic else []:
        try:
            out.append(RunEvent.from_dict(decode_json(msg.data)))
        except (KeyError, TypeError, ValueError, AttributeError):
            raise RecordingError(f'{rec.path}: an event that is not an event: '
                                 f'{msg.data!r}') from None
    return out


def resimulate(rec: Recording) -> dict[str, Any]:
    """Run the model again from the recorded parameters, start state and events.

    The events channel holds every command, reset, skip and clock jump with the sample it took
    effect at, so the replay follows the run whatever happened to it. Returns the largest
    deviation from the recorded full-rate DTE and mesh force (m, N) and the sample count
    compared: with the fixed-step integrator it is exactly 0.
    """
    v = rec.twin()
    if rec.topic_of('events') is None:
        raise RecordingError(f'{rec.path}: no events channel (recorded by an older sim_node)')
    cfg = v.config
    snap = rec.metadata['snapshot']
    events = recorded_events(rec)
    s = rec.samples()
    if s['dte'].size == 0:
        raise RecordingError(f'{rec.path}: no full-rate samples recorded')
    origin = next((e.t0_ns for e in reversed(events) if e.kind in ('skip', 'origin')),
                  int(snap['t0_ns']))
    last = int(round((int(s['t_ns'][-1]) - origin) * cfg.sample_rate * 1e-9))
    out = v.replay(events, last)
    pos = _align(out.t_ns, s['t_ns'])
    ok = pos >= 0
    dte_dev = np.abs(out.dte[pos[ok]] - s['dte'][ok])
    force_dev = np.abs(out.mesh_force[pos[ok]] - s['mesh_force'][ok])
    return {
        'samples_compared': int(ok.sum()), 'samples_recorded': int(ok.size),
        'commands_replayed': sum(1 for e in events if e.kind in ('torque', 'speed')),
        'events_replayed': len(events),
        'max_abs_dte_deviation_m': float(dte_dev.max()) if dte_dev.size else math.nan,
        'max_abs_force_deviation_n': float(force_dev.max()) if force_dev.size else math.nan,
    }


def _align(replayed_ns: np.ndarray, recorded_ns: np.ndarray) -> np.ndarray:
    """Position in ``replayed_ns`` of each recorded stamp, in order (-1 where none)."""
    starts = np.flatnonzero(replayed_ns == recorded_ns[0])
    if starts.size:
        p0 = int(starts[0])
        seg = replayed_ns[p0:p0 + recorded_ns.size]
        if seg.size == recorded_ns.size and np.array_equal(seg, recorded_ns):
            return np.arange(p0, p0 + recorded_ns.size)      # the usual case: no gap at all
    replayed = replayed_ns.tolist()
    pos = np.full(recorded_ns.size, -1, dtype=np.int64)
    j = 0
    for i, t in enumerate(recorded_ns.tolist()):
        k = j
        while k < len(replayed) and replayed[k] != t:
            k += 1
        if k < len(replayed):
            pos[i] = k
            j = k + 1
    return pos
