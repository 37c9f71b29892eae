"""The condition indicators of a rig's own signal, on the rig's own shaft angle.

What ``condition --signal accel:... --angle tach:...`` computes on a bag that holds only the
rig's topics: each sample's mesh phase from the measured angle
(:mod:`gear_dynamics.offline.rig_signals`), the signal averaged over each shaft's whole
revolutions (:class:`gear_dynamics.dsp.condition.ShaftAverages`), the pair's own period from
the signal once per mesh period, and the indicators of :mod:`gear_dynamics.dsp.condition`.

Which revolutions: those whose speed lies within ``speed_band`` of the median speed of the
angle reference (default +-5 %: a rig's drift of a few percent is averaged, as order tracking
allows, a run-up to that speed is not: the dynamics, not the resampling, change with the
speed). A gap in the samples, the end of the angle reference, or a stretch outside the band
breaks the averaging (no revolution spans a break); each is counted in ``left_out``. Memory:
a block of samples and one revolution per shaft.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from gear_dynamics.bag.recording import Recording, RecordingError
from gear_dynamics.dsp.condition import MIN_REVOLUTIONS, ResponsePeriod, ShaftAverages
from gear_dynamics.dsp.sampling import MIN_SAMPLES_PER_MESH, SamplingCheck
from gear_dynamics.model.params import PhysicalParams
from gear_dynamics.offline.condition import POINCARE_KEPT
from gear_dynamics.offline.rig_signals import (
    angle_reference,
    AngleReference,
    mesh_frequency_hz,
    signal_blocks,
    signal_source,
    SignalSource,
)
from gear_dynamics.realtime.rig_condition import RigConditionMonitor, RigRecord, SPEED_BAND
from gear_dynamics.sensors.accelerometer import Accelerometer


def speed_stretches(reference: AngleReference,
                    band: float = SPEED_BAND) -> tuple[np.ndarray, dict[str, Any]]:
    """Where the measured shaft turns within ``band`` of its median speed.

    Returns (stretches, summary): an array (n, 2) of [start, end] ns, each a run of knot
    intervals inside the band, and the speeds (rad/s of the measured shaft) JSON-ready.
    """
    angle = reference.angle
    _, speed = angle.speeds()
    if speed.size == 0:
        return np.empty((0, 2), np.int64), {}
    median = float(np.median(speed))
    inside = np.abs(speed - median) <= band * abs(median)
    edges = np.diff(np.concatenate([[0], inside.astype(np.int8), [0]]))
    starts, ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    stretches = np.column_stack([angle.t_ns[starts], angle.t_ns[ends]])
    summary = {'median': median, 'band': band, 'min': float(speed.min()),
               'max': float(speed.max()),
               'in_band_s': float(np.sum(stretches[:, 1] - stretches[:, 0]) * 1e-9)}
    return stretches, summary


def _segments(t_ns: np.ndarray, breaks: np.ndarray,
              stretches: np.ndarray) -> list[tuple[int, int, int]]:
    """(start, end, stretch) index runs of a block inside the stretches, split at ``breaks``."""
    which = np.searchsorted(stretches[:, 0], t_ns, side='right') - 1
    inside = (which >= 0) & (t_ns <= stretches[np.clip(which, 0, None), 1])
    label = np.where(inside, which, -1)
    cuts = np.flatnonzero(np.diff(label)) + 1
    cuts = np.union1d(cuts, breaks[(breaks > 0) & (breaks < t_ns.size)])
    bounds = np.concatenate([[0], cuts, [t_ns.size]]).astype(np.int64)
    return [(int(a), int(b), int(label[a])) for a, b in zip(bounds[:-1], bounds[1:])
            if b > a and label[a] >= 0]


def rig_condition(rec: Recording, signal: str, angle: str, gear: PhysicalParams, *,
                  speed_band: float = SPEED_BAND, block: int = 1 << 16,
                  response_period: int = 0) -> dict[str, Any]:
    """The condition section of a rig's signal on its measured angle.

    Parameters
    ----------
    rec : Recording
        The rig's bag.
    signal : str
        ``--signal accel:...`` (:func:`gear_dynamics.offline.rig_signals.signal_source`).
    angle : str
        ``--angle tach:...`` or ``encoder:...``.
    gear : PhysicalParams
        The gear set (tooth numbers Z1, Z2; the contact ratio names the tooth).
    speed_band : float
        See :data:`SPEED_BAND`.
    block : int
        Samples read at a time.
    response_period : int
        The pair's period (mesh periods) where the signal's own detection finds none (a
        housing's noise hides it): the twin's at that speed; 0: none.

    Returns the section ``condition`` prints (``pinion`` and ``gear`` indicators, ``_tsa``),
    with ``angle``, ``sampling``, ``speed_rad_s`` and ``left_out`` saying what was used.
    Raises RecordingError (one line) where no indicator can be computed, naming why.
    """
    source = signal_source(rec, signal)
    reference = angle_reference(rec, angle)
    return condition_on(rec, source, reference, gear, speed_band=speed_band, block=block,
                        response_period=response_period)


def condition_on(rec: Recording, source: SignalSource, reference: AngleReference,
                 gear: PhysicalParams, *, speed_band: float = SPEED_BAND,
                 block: int = 1 << 16, stretches: np.ndarray | None = None,
                 response_period: int = 0) -> dict[str, Any]:
    """:func:`rig_condition` of a signal and an angle reference already resolved.

    ``stretches``: the spans to average (an array (n, 2) of [start, end] ns) instead of
    :func:`speed_stretches` of the reference (another reference's, to compare two on the same
    samples).
    """
    teeth = gear.geometry.teeth
    own, speed = speed_stretches(reference, speed_band)
    stretches = own if stretches is None else np.asarray(stretches, np.int64)
    if not stretches.size:
        raise RecordingError(f'{rec.path}: {reference.spec}: the shaft does not turn')
    f_mesh = mesh_frequency_hz(gear, reference)
    sampling = SamplingCheck()
    shafts = ShaftAverages(teeth)
    response = ResponsePeriod(POINCARE_KEPT)
    used_ns = outside_angle = 0
    last_ns = 0
    last: tuple[int, int] | None = None                # (stretch, last index fed + 1)
    first_ns = None
    a_lo, a_hi = reference.angle.span_ns
    fed = 0
    for t_ns, x in signal_blocks(rec, source, block):
        if first_ns is None:
            first_ns = int(t_ns[0])
        breaks = sampling.feed(t_ns)
        rate = sampling.rate_hz
        if rate is not None and f_mesh > 0 and rate < MIN_SAMPLES_PER_MESH * f_mesh:
            raise RecordingError(
                f'{rec.path}: {source.topic} is sampled at {rate:.4g} Hz: below '
                f'{MIN_SAMPLES_PER_MESH} samples a mesh period at the {f_mesh:.4g} Hz mesh '
                f'frequency of {reference.spec} (at least {MIN_SAMPLES_PER_MESH * f_mesh:.4g}'
                ' Hz); nothing analysed')
        outside_angle += int(np.sum((t_ns < a_lo) | (t_ns > a_hi)))
        last_ns = int(t_ns[-1])
        for a, b, stretch in _segments(t_ns, breaks, stretches):
            continues = last is not None and last == (stretch, fed + a) and a not in breaks
            if not continues:
                shafts.interrupt()
            t, v = t_ns[a:b], x[a:b]
            phi = reference.mesh_phase(t, teeth)
            shafts.feed(phi, v)
            if t.size > 2:
                sec = (t - t[0]) * 1e-9
                response.feed(sec, phi, v, np.gradient(v, sec))
            used_ns += int(t[-1] - t[0])
            last = (stretch, fed + b)
        fed += t_ns.size
    if sampling.samples == 0:
        raise RecordingError(f'{rec.path}: no samples on {source.topic}')
    if shafts.revolutions < MIN_REVOLUTIONS:
        counts = ', '.join(f'{m} {a.revolutions}' for m, a in shafts.averages.items())
        raise RecordingError(
            f'{rec.path}: {source.topic} on {reference.spec}: {counts} whole revolutions '
            f'within {speed_band:.0%} of the median speed {speed["median"]:.4g} rad/s (at '
            f'least {MIN_REVOLUTIONS} of both shafts)')
    period = response.period or response_period
    eps = gear.faults.contact_ratio
    out: dict[str, Any] = {
        'signal': source.name, 'topic': source.topic, 'unit': source.unit or 'as recorded',
        'contact_ratio': eps, 'response_period': period, 'angle': reference.summary,
        'sampling': sampling.summary(), 'mesh_hz': f_mesh, 'speed_rad_s': speed,
        't_s': [(int(stretches[0, 0]) - first_ns) * 1e-9,
                (int(stretches[-1, 1]) - first_ns) * 1e-9],
        'analysed_s': used_ns * 1e-9,
        'left_out': {'outside_angle_samples': outside_angle,
                     'before_angle_s': max(0, a_lo - first_ns) * 1e-9,
                     'after_angle_s': max(0, last_ns - a_hi) * 1e-9,
                     'gaps': sampling.gaps, 'stretches': int(stretches.shape[0])}}
    for member, ind in shafts.indicators(eps, period).items():
        out[member] = ind.to_dict()
    out['_tsa'] = {m: a.tsa for m, a in shafts.averages.items()}
    out['notes'] = _notes(out, source, reference)
    return out


def _notes(section: dict[str, Any], source: SignalSource,
           reference: AngleReference) -> list[str]:
    """What a user should know about the inputs: cleaned pulses, gaps, jitter, a stopped tach."""
    notes = []
    ang = section['angle']
    if ang.get('bridged') or ang.get('dropped'):
        notes.append(f"{ang['topic']}: {ang['bridged']} missing pulse(s) bridged, "
                     f"{ang['dropped']} spurious pulse(s) dropped")
    s = section['sampling']
    if s['gaps']:
        notes.append(f"{source.topic}: {s['gaps']} gap(s) in the samples ({s['gap_s']:.3g} s); "
                     'no revolution spans one')
    if s['jitter'] > 0.01:
        notes.append(f"{source.topic}: stamps jitter by {s['jitter']:.1%} of the interval")
    out = section['left_out']
    revolution = 2 * math.pi / abs(section['speed_rad_s']['median'])
    for key, what in (('before_angle_s', 'starts'), ('after_angle_s', 'stops')):
        if out[key] > revolution:            # more than the edge of the pulse train
            notes.append(f'{reference.spec} {what} {out[key]:.3g} s '
                         f"{'after' if what == 'starts' else 'before'} {source.topic} does: "
                         'those samples are left out (no angle there)')
    if source.type_name == 'std_msgs/msg/Float64':
        notes.append(f'{source.topic} (std_msgs/Float64) has no header: each sample is taken at '
                     "the bag's receive time")
    if out['stretches'] > 1:
        notes.append(f"{out['stretches']} stretches within the speed band averaged together")
    return notes


def rig_condition_records(rec: Recording, signal: str, angle: str, gear: PhysicalParams, *,
                          record_s: float = 1.0, speed_band: float = SPEED_BAND,
                          block: int = 1 << 16, response_period: int = 0
                          ) -> tuple[list[RigRecord], dict[str, Any]]:
    """The records a live sim_node computes from the same signal and angle (``--record-s``).

    The bag's pulses (or encoder angles) and samples fed to
    :class:`gear_dynamics.realtime.rig_condition.RigConditionMonitor`, the node's own: the
    same records, to the last digit a key value carries. Returns (records, the monitor's
    status: samples taken, left out, records, cleaned pulses).
    """
    source = signal_source(rec, signal)
    reference = angle_reference(rec, angle)
    summary = reference.summary
    monitor = RigConditionMonitor(
        gear, reference.shaft, summary.get('per_rev') if summary['kind'] == 'tach' else None,
        record_s=record_s, speed_band=speed_band, held_s=math.inf)
    monitor.period_hint = response_period
    if summary['kind'] == 'tach':
        monitor.add_pulses(rec.header_stamps(summary['topic'])
                           if summary['type'] != 'sensor_msgs/msg/PointCloud2'
                           else reference.angle.t_ns)
    else:
        a = reference.angle
        monitor.add_angles(a.t_ns, a.angle, a.rate)
    records: list[RigRecord] = []
    for t_ns, x in signal_blocks(rec, source, block):
        monitor.add_samples(t_ns, x)
        records += monitor.step(1 << 62)
    records += monitor.finish()
    return records, monitor.status()


def path_shift(phys: PhysicalParams, channel: Accelerometer, speed: float, torque: float, *,
               seconds: float = 1.5) -> dict[str, int]:
    """Teeth by which the path to ``channel`` moves a fault's TSA peak, per member.

    The twin knows the path: it runs with a 30 % crack on tooth 7 of each member in turn at
    ``speed`` (pinion, rad/s) and ``torque`` (N*m), the channel noise-free, and the shift is
    the channel's peak tooth less its DTE's (in (-Z/2, Z/2]). A housing delays and reshapes a
    fault's signature (its group delay alone explains little of it: 0.05 teeth for a 6 kHz
    mode at a 2 kHz mesh, against a shift of one to three teeth), so it is simulated rather
    than computed from the transfer function.
    """
    import dataclasses
    import tempfile

    from gear_dynamics.bag.reader import read
    from gear_dynamics.model.faults import MemberFaults, ToothFaults
    from gear_dynamics.offline.analysis import analyze
    from gear_dynamics.offline.runup import run_up, RunupProfile
    from gear_dynamics.realtime.config import RealtimeConfig
    quiet = dataclasses.replace(channel, noise=0.0)
    # A grid fine enough for the sensor's band (below half its rate).
    config = RealtimeConfig(sample_rate=max(20000.0, 2.5 * channel.bandwidth))
    out = {}
    with tempfile.TemporaryDirectory() as d:
        for member, z in phys.geometry.teeth.items():
            faults = ToothFaults(**{member: MemberFaults(7, 0.3, 'drive', 0.0)})
            path = run_up(dataclasses.replace(phys, faults=faults),
                          RunupProfile(speed, speed, 1.0, torque_start=torque, dwell=seconds),
                          d, config=config, prefix=f'path_{member}', accelerometers=(quiet,),
                          tachometer=None)
            section = analyze(read(path)).get('condition') or {}
            own = (section.get('accelerometers') or {}).get(quiet.name)
            if not section or not own:
                continue
            shift = (own[member]['tsa_peak_tooth'] - section[member]['tsa_peak_tooth']) % z
            out[member] = shift - z if shift > z // 2 else shift
    return out
