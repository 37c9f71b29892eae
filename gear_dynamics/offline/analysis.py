"""Analysis of recordings: spectrum, the DTE per window against speed, order tracking, comparison.

Recordings are read by :mod:`gear_dynamics.bag.reader`; their layout is
:mod:`gear_dynamics.bag.layout`'s.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from gear_dynamics.bag.reader import Recording
from gear_dynamics.dsp.orders import hermite_at, order_cuts
from gear_dynamics.model.geometry import mesh_hz
from gear_dynamics.model.steady_state import classify_regime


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


#: The topics :func:`analyze` and :func:`gear_dynamics.offline.plots.plot_analysis` decode
#: (name suffixes for :func:`gear_dynamics.bag.read`); the others are only counted.
ANALYZED_TOPICS = frozenset({'dte_samples', 'joint_states', 'events'})


def analyze(rec: Recording, window_s: float = 0.1,
            steady_change: float | None = None) -> dict[str, Any]:
    """Summarise a recording.

    Duration, per-topic counts and rates, A and regime per window of ``window_s`` seconds (each
    flagged ``steady`` unless it spans a command or a relative speed change beyond
    ``steady_change``, default :data:`STEADY_SPEED_CHANGE`), the DTE spectrum with the mesh
    orders at a steady speed, the order cuts (:func:`order_tracking`), speed and torque.
    """
    out: dict[str, Any] = {'file': rec.path, 'damage': rec.damage, 'complete': rec.summary}
    # Every topic's count and rate, decoded or not (a reader asked for ANALYZED_TOPICS only).
    present = {topic: c for topic, c in rec.counts.items() if c.count}
    out['topics'] = {topic: {'type': rec.topics.get(topic, '?'), 'count': c.count,
                             'rate_hz': c.rate_hz} for topic, c in present.items()}
    out['duration_s'] = ((max(c.last_ns for c in present.values())
                          - min(c.first_ns for c in present.values())) * 1e-9
                         if present else 0.0)
    s = rec.samples()
    out['samples'] = int(s['dte'].size)
    gear = rec.gear_set()
    b, z1 = gear.backlash_half, gear.geometry.z1
    speed_t, speed = joint_speed(rec)
    torque_t, torque = joint_effort(rec)
    windows = []
    if s['dte'].size:
        t = s['t_ns']
        # Windows of whole samples in recorded order (a clock that jumped back cannot fold them).
        step_ns = float(np.median(np.diff(t))) if t.size > 1 else 0.0
        per = int(round(window_s * 1e9 / step_ns)) if step_ns > 0 else 0
        for i0 in range(0, t.size - per + 1, per) if per >= 4 else ():
            a, c = int(t[i0]), int(t[i0 + per - 1])
            lam = s['dte'][i0:i0 + per]
            tq = value_at(torque_t, torque, (a + c) // 2, default=1.0)
            windows.append({
                't_s': i0 * step_ns * 1e-9, 'window_s': per * step_ns * 1e-9,
                'A_m': float(lam.max() - lam.min()),
                'regime': classify_regime(float(lam.min()), float(lam.max()), b, tq).label,
                'speed_rad_s': value_at(speed_t, speed, (a + c) // 2),
                'torque_nm': tq})
        f, amp = spectrum(t, s['dte'])
        sp = value_at(speed_t, speed, int(t[-1]))
        f_mesh = mesh_hz(z1, sp) if sp is not None else None
        orders = []
        if f.size and f_mesh:
            for k in range(1, 6):
                band = (f > k * f_mesh * 0.97) & (f < k * f_mesh * 1.03)
                if band.any():
                    i = np.flatnonzero(band)[np.argmax(amp[band])]
                    orders.append({'order': k, 'hz': float(f[i]), 'amplitude_m': float(amp[i])})
        varies = speed.size > 1 and float(np.ptp(speed)) > 0.01 * float(np.mean(np.abs(speed)))
        # At a changing speed a time spectrum smears the orders: see the order cuts instead.
        out['spectrum'] = ({'mesh_hz': None, 'orders': [], 'note': 'speed varies: see orders'}
                           if varies else {'mesh_hz': f_mesh, 'orders': orders})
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
    return tracked(t, s['dte'][inside], s['dte_rate'][inside], phi, z1,
                   (t0 - int(s['t_ns'][0])) * 1e-9, window_periods)


def tracked(t: np.ndarray, x: np.ndarray, x_rate: np.ndarray | None, phi: np.ndarray,
            z1: int, t_first: float = 0.0, window_periods: int = 16) -> dict[str, Any]:
    """Order cuts of a signal x (m) at uniform times t (s) with its mesh phase phi (rad).

    In :func:`order_tracking`'s form (JSON-ready, what :func:`compare_orders` takes), the
    window times shifted by ``t_first`` (s). ``x_rate`` (m/s): central differences if None.
    """
    if x_rate is None:
        x_rate = np.gradient(x, t) if t.size > 1 else np.zeros_like(x)
    cuts = order_cuts(t, x, x_rate, phi, z1, window_periods=window_periods)
    return {'window_periods': window_periods, 'speed_rad_s': cuts['speed_rad_s'],
            'mesh_hz': cuts['mesh_hz'], 't_s': [v + t_first for v in cuts['t_s']],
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


def joint_speed(rec: Recording) -> tuple[np.ndarray, np.ndarray]:
    """The pinion speed of ``joint_states``: (log time ns, rad/s)."""
    topic = rec.topic_of('joint_states')
    msgs = rec.messages.get(topic, []) if topic else []
    return (np.array([m[0] for m in msgs], dtype=np.int64),
            np.array([m[2].velocity[0] for m in msgs], dtype=float))


def joint_effort(rec: Recording) -> tuple[np.ndarray, np.ndarray]:
    """The pinion torque of ``joint_states``: (log time ns, N*m)."""
    topic = rec.topic_of('joint_states')
    msgs = rec.messages.get(topic, []) if topic else []
    return (np.array([m[0] for m in msgs], dtype=np.int64),
            np.array([m[2].effort[0] for m in msgs], dtype=float))


def value_at(t: np.ndarray, v: np.ndarray, when: int,
             default: float | None = None) -> float | None:
    """The value of series (t ns, v) at the first stamp at or after ``when`` (ns), or the last."""
    if t.size == 0:
        return default
    i = int(np.clip(np.searchsorted(t, when), 0, t.size - 1))
    return float(v[i])
