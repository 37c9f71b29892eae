"""The ``condition`` section of ``analyze``: each shaft's indicators where the speed is steady.

The longest stretch of steady windows (``analyze``'s) is read again (from the blocks ``analyze``
kept of its pass, or the files): each sample's mesh phase
phi comes from the recorded pinion angle and speed (``joint_states``, cubic Hermite between
their stamps, times Z1), the pinion's angle is phi / Z1 and the gear's phi / Z2, and the DTE
(and each accelerometer channel) is averaged over each shaft's whole revolutions
(:class:`gear_dynamics.dsp.condition.ShaftAverages`). The pair's own period comes from
the DTE once per mesh period (phi = 2 pi k): a period-n response's whole orders kZ/n are left
out of the indicators (see :mod:`gear_dynamics.dsp.condition`).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np

from gear_dynamics.bag.layout import accelerometers_from_metadata
from gear_dynamics.bag.reader import Recording
from gear_dynamics.dsp.condition import MIN_REVOLUTIONS, ResponsePeriod, ShaftAverages
from gear_dynamics.dsp.orders import hermite_at
from gear_dynamics.model.params import PhysicalParams

#: The once-per-mesh samples kept to find the response's period.
POINCARE_KEPT = 2048


def steady_span(windows: Sequence[dict[str, Any]]) -> tuple[float, float] | None:
    """(start, end) in s from the first sample of the longest run of steady windows."""
    best, run = None, None
    for w in windows:
        if w.get('steady'):
            run = (run[0] if run else w['t_s'], w['t_s'] + w['window_s'])
            if best is None or run[1] - run[0] > best[1] - best[0]:
                best = run
        else:
            run = None
    return best


def _shafts(gear: PhysicalParams) -> ShaftAverages:
    """The two shafts' averages of one signal."""
    return ShaftAverages(gear.geometry.teeth)


def _result(shafts: ShaftAverages, contact_ratio: float, period: int) -> dict[str, Any] | None:
    """Each shaft's indicators, and under ``_tsa`` their TSAs (not JSON: for plots)."""
    if shafts.revolutions < MIN_REVOLUTIONS:
        return None
    out: dict[str, Any] = {m: ind.to_dict() for m, ind in
                           shafts.indicators(contact_ratio, period).items()}
    out['_tsa'] = {m: a.tsa for m, a in shafts.averages.items()}
    return out


class _Phase:
    """The mesh phase of samples inside [lo_ns, hi_ns], from the pinion angle knots."""

    def __init__(self, knots: tuple[list, list, list], z1: int, lo_ns: int, hi_ns: int) -> None:
        self.kt = np.asarray(knots[0], dtype=np.int64)
        self.t_knots = (self.kt - self.kt[0]) * 1e-9
        self.theta, self.omega = np.asarray(knots[1]), np.asarray(knots[2])
        self.z1, self.lo, self.hi = z1, max(lo_ns, self.kt[0]), min(hi_ns, self.kt[-1])

    def of(self, block: dict[str, np.ndarray]
           ) -> tuple[dict[str, np.ndarray], np.ndarray] | None:
        """The block's samples inside the span and their phase (rad); None: not one."""
        t_ns = block['t_ns']
        keep = (t_ns >= self.lo) & (t_ns <= self.hi)
        if not keep.any():
            return None
        phi = self.z1 * hermite_at((t_ns[keep] - self.kt[0]) * 1e-9, self.t_knots, self.theta,
                                   self.omega)
        return {k: v[keep] for k, v in block.items()}, phi


def condition(rec: Recording, windows: Sequence[dict[str, Any]], first_ns: int,
              knots: tuple[list, list, list],
              blocks: Iterable[tuple[str, dict[str, np.ndarray]]]) -> dict[str, Any] | None:
    """The ``condition`` section: indicators per shaft of the DTE and of each accelerometer.

    Parameters
    ----------
    rec : Recording
        The recording (its gear set, topics and metadata).
    windows : sequence of dict
        ``analyze``'s windows (``t_s``, ``window_s``, ``steady``).
    first_ns : int
        The first sample's stamp, ns (the windows' origin).
    knots : tuple of lists
        Pinion angle knots: log times (ns), angles (rad), speeds (rad/s).
    blocks : iterable of (suffix, block)
        The recording's ``dte_samples`` and ``accel_samples`` blocks as
        :meth:`Recording.stream_blocks` gives them (``SAMPLE_LAYOUT``): the ones ``analyze``
        kept, or read again (``analysis._blocks`` decides).

    Returns None where no steady stretch holds ``MIN_REVOLUTIONS`` of both shafts. Each
    signal's ``_tsa`` holds its TSA per shaft (arrays: :func:`without_tsa` for JSON). A
    recording without the DTE (``dte_samples``) but with accelerometer channels gives their
    section alone: its top level is the first channel's, the pair's period found in it.
    """
    span = steady_span(windows)
    if span is None or len(knots[0]) < 2:
        return None
    gear = rec.gear_set()
    z1 = gear.geometry.z1
    lo, hi = first_ns + int(span[0] * 1e9), first_ns + int(span[1] * 1e9)
    eps = gear.faults.contact_ratio
    out: dict[str, Any] = {'t_s': [span[0], span[1]], 'contact_ratio': eps}
    period = 0
    has_dte = rec.topic_of('dte_samples') is not None
    has_accel = rec.topic_of('accel_samples') is not None
    dte, dte_response = _shafts(gear), ResponsePeriod(POINCARE_KEPT)
    channels: dict[str, ShaftAverages] = {}
    # Without the DTE the pair's period comes from the first channel itself.
    response = None if has_dte else ResponsePeriod(POINCARE_KEPT)
    first = None
    phase = _Phase(knots, z1, lo, hi)
    # The DTE and the accelerometers in one pass over their blocks.
    for suffix, raw in blocks:
        if (phased := phase.of(raw)) is None:
            continue
        block, phi = phased
        if suffix == 'dte_samples':
            dte.feed(phi, block['dte'])
            dte_response.feed((block['t_ns'] - block['t_ns'][0]) * 1e-9, phi, block['dte'],
                              block['dte_rate'])
            continue
        for name in block:
            if name != 't_ns':
                channels.setdefault(name, _shafts(gear)).feed(phi, block[name])
                first = first or name
        if response is not None and first is not None and block['t_ns'].size > 2:
            t = (block['t_ns'] - block['t_ns'][0]) * 1e-9
            response.feed(t, phi, block[first], np.gradient(block[first], t))
    if has_dte:
        period = dte_response.period
        shafts = _result(dte, eps, period)
        if shafts is None:
            return None
        out.update({'signal': 'dte', 'unit': 'm', 'response_period': period, **shafts})
    if has_accel:
        if response is not None:
            period = response.period
        out['accelerometers'] = {name: _result(s, eps, period) for name, s in channels.items()}
        if 'signal' in out:
            # The path to a housing delays and reshapes the fault's signature: the channel's
            # peak tooth is where the signal points; the DTE's is the tooth at the mesh.
            for section in out['accelerometers'].values():
                for member in ('pinion', 'gear') if section else ():
                    section[member]['mesh_tooth'] = out[member]['tsa_peak_tooth']
        if 'signal' not in out:                 # the first channel stands for the section
            section = out['accelerometers'].get(first) if first else None
            if section is None:
                return None
            try:
                units = {c.name: c.unit for c in accelerometers_from_metadata(rec.metadata)[0]}
            except ValueError:
                units = {}
            out.update({'signal': first, 'unit': units.get(first, 'm/s^2'),
                        'response_period': period, **section})
    return out if 'signal' in out else None


def without_tsa(section: dict[str, Any] | None) -> dict[str, Any] | None:
    """The condition section as JSON takes it: the TSAs (``_tsa``) left out."""
    if section is None:
        return None
    out = {k: v for k, v in section.items() if k != '_tsa'}
    if 'accelerometers' in out:
        out['accelerometers'] = {n: without_tsa(c) for n, c in out['accelerometers'].items()}
    return out
