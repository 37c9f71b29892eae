"""Offline tools on recordings: read (tolerating damage), analyze, export, resimulate.

No rclpy: files are read with the ``mcap`` stream reader and decoded with ``mcap-ros2-support``
from the schemas the file carries. A truncated or corrupt file yields whatever could be read,
with ``Recording.damage`` saying where reading stopped.
"""

from __future__ import annotations

from collections import defaultdict
import csv
from dataclasses import dataclass, field
import json
import math
import os
from typing import Any

import numpy as np

from gear_dynamics import params as P
from gear_dynamics.analysis import classify_regime
from gear_dynamics.params import Geometry, PhysicalParams
from gear_dynamics.realtime import RealtimeConfig, RunEvent, VirtualGearPair
from gear_dynamics.recording import METADATA_NAME

SAMPLES_TYPE = 'sensor_msgs/msg/PointCloud2'


class RecordingError(Exception):
    """A file that is not a readable recording at all (one line for the user)."""


@dataclass
class Recording:
    """What could be read from one MCAP file.

    Attributes
    ----------
    path : str
        The file, or the bag directory.
    metadata : dict
        The ``gear_dynamics`` metadata record, JSON values decoded ({} if absent).
    topics : dict
        topic -> message type name.
    messages : dict
        topic -> list of (log_time_ns, publish_time_ns, decoded message).
    damage : str
        '' for a complete file, else why and where reading stopped.
    summary : bool
        Whether every file has its summary (it was finished cleanly).
    files : list of str
        The MCAP files read, in order.
    """

    path: str
    metadata: dict[str, Any] = field(default_factory=dict)
    topics: dict[str, str] = field(default_factory=dict)
    messages: dict[str, list] = field(default_factory=lambda: defaultdict(list))
    damage: str = ''
    summary: bool = False
    files: list[str] = field(default_factory=list)

    def topic_of(self, suffix: str) -> str | None:
        """The recorded topic whose name ends with ``suffix`` (namespaces vary)."""
        for t in self.topics:
            if t == suffix or t.endswith('/' + suffix.lstrip('/')):
                return t
        return None

    def samples(self) -> dict[str, np.ndarray]:
        """The full-rate samples from ``dte_samples``: t_ns, dte, dte_rate, mesh_force."""
        topic = self.topic_of('dte_samples')
        parts = []
        for _, _, msg in self.messages.get(topic, []) if topic else []:
            arr = np.frombuffer(bytes(msg.data), dtype='<f8').reshape(msg.width, 4)
            stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
            parts.append((stamp + np.round(arr[:, 0] * 1e9).astype(np.int64), arr[:, 1:]))
        if not parts:
            return {k: np.empty(0) for k in ('t_ns', 'dte', 'dte_rate', 'mesh_force')}
        t = np.concatenate([p[0] for p in parts])
        v = np.concatenate([p[1] for p in parts])
        return {'t_ns': t, 'dte': v[:, 0], 'dte_rate': v[:, 1], 'mesh_force': v[:, 2]}


def bad_input_errors() -> tuple[type[BaseException], ...]:
    """The errors the mcap, mcap-ros2, CDR and compression layers raise for damaged bytes.

    Anything else (an AttributeError, a TypeError) is a bug and propagates.
    """
    import struct

    from mcap.exceptions import McapError
    errors: list[type[BaseException]] = [McapError, struct.error, EOFError, ValueError,
                                         IndexError, NotImplementedError, OverflowError]
    try:
        import zstandard
        errors.append(zstandard.ZstdError)
    except ImportError:  # pragma: no cover - mcap requires it
        pass
    errors.append(RuntimeError)      # lz4.frame reports a corrupt frame as RuntimeError
    return tuple(errors)


def read(path: str, topics: set[str] | None = None) -> Recording:
    """Read a recording: a bag directory (every ``<bag>_<n>.mcap`` in order) or one MCAP file.

    Decodes messages of ``topics`` (name suffixes; all if None). A damaged file yields what
    could be read, with ``Recording.damage`` saying where reading stopped. Raises RecordingError
    only when nothing at all can be read.
    """
    if os.path.isdir(path):
        return read_bag(path, topics)
    return _read_file(path, topics)


def bag_files(directory: str) -> list[str]:
    """The storage files of a bag directory in split order, as rosbag2's reindexer finds them."""
    import re

    from gear_dynamics.recording import BAG_FILE_PATTERN
    found = []
    for name in os.listdir(directory):
        m = re.fullmatch(BAG_FILE_PATTERN, name)
        if m and name.endswith('.mcap'):
            found.append((int(m.group(1)), name))
    return [os.path.join(directory, n) for _, n in sorted(found)]


def read_bag(directory: str, topics: set[str] | None = None) -> Recording:
    """Read every file of a bag directory in order, and check its ``metadata.yaml``."""
    from gear_dynamics.recording import METADATA_FILE
    files = bag_files(directory)
    if not files:
        raise RecordingError(f'{directory}: no <name>_<n>.mcap files in this directory')
    rec = Recording(directory)
    rec.summary = True
    notes = []
    for path in files:
        try:
            part = _read_file(path, topics)
        except RecordingError as e:
            notes.append(str(e))
            rec.summary = False
            continue
        if not rec.metadata:
            rec.metadata = part.metadata
        rec.topics.update(part.topics)
        for topic, msgs in part.messages.items():
            rec.messages[topic].extend(msgs)
        rec.summary = rec.summary and part.summary
        if part.damage:
            notes.append(f'{os.path.basename(path)}: {part.damage}')
    listed = _listed_files(os.path.join(directory, METADATA_FILE))
    names = [os.path.basename(f) for f in files]
    if listed is None:
        notes.append(f'no readable {METADATA_FILE} (the recording did not finish): '
                     f'`ros2 bag reindex {directory}` would write one from {len(names)} '
                     f'file(s)')
    elif listed != names:
        notes.append(f'{METADATA_FILE} lists {len(listed)} file(s), the directory holds '
                     f'{len(names)}: `ros2 bag reindex {directory}` would rebuild it')
    rec.files = files
    rec.damage = '; '.join(notes)
    return rec


def _listed_files(path: str) -> list[str] | None:
    import yaml
    try:
        with open(path) as f:
            doc = yaml.safe_load(f)
        return [str(p) for p in doc['rosbag2_bagfile_information']['relative_file_paths']]
    except (OSError, yaml.YAMLError, KeyError, TypeError):
        return None


def _read_file(path: str, topics: set[str] | None = None) -> Recording:
    """Read one MCAP file as far as it goes."""
    from mcap.records import Channel, Footer, Message, Metadata, Schema
    from mcap.stream_reader import StreamReader
    from mcap_ros2.decoder import DecoderFactory

    bad_input = bad_input_errors()
    rec = Recording(path)
    rec.files = [path]
    try:
        f = open(path, 'rb')
    except OSError as e:
        raise RecordingError(f'{path}: {e.strerror}') from None
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    decoders: dict[int, Any] = {}
    factory = DecoderFactory()
    wanted: dict[int, bool] = {}
    count = 0
    with f:
        if os.fstat(f.fileno()).st_size == 0:
            raise RecordingError(f'{path}: empty file')
        try:
            for record in StreamReader(f, skip_magic=False).records:
                if isinstance(record, Schema):
                    schemas[record.id] = record
                elif isinstance(record, Channel):
                    channels[record.id] = record
                    schema = schemas.get(record.schema_id)
                    rec.topics[record.topic] = schema.name if schema else '?'
                    wanted[record.id] = topics is None or any(
                        record.topic.endswith(s) for s in topics)
                elif isinstance(record, Metadata) and record.name == METADATA_NAME:
                    rec.metadata = {k: _json(v) for k, v in record.metadata.items()}
                elif isinstance(record, Message):
                    count += 1
                    ch = channels.get(record.channel_id)
                    if ch is None or not wanted.get(ch.id):
                        continue
                    try:
                        dec = decoders.get(ch.id)
                        if dec is None:
                            dec = decoders[ch.id] = factory.decoder_for(
                                ch.message_encoding, schemas.get(ch.schema_id))
                        if dec is None:
                            raise ValueError(f'no decoder for {ch.message_encoding!r}')
                        msg = dec(record.data)
                    except bad_input as e:          # a corrupt schema or payload: keep going
                        rec.damage = rec.damage or f'undecodable message on {ch.topic}: {e}'
                        continue
                    rec.messages[ch.topic].append((record.log_time, record.publish_time, msg))
                elif isinstance(record, Footer):
                    rec.summary = True
        except bad_input as e:
            what = f'{type(e).__name__}{": " + str(e) if str(e) else ""}'
            if count == 0 and not rec.topics:
                raise RecordingError(f'{path}: not a readable MCAP file ({what})') from None
            rec.damage = f'reading stopped after {count} messages ({what})'
    if not rec.summary and not rec.damage:
        rec.damage = 'no summary: the file was not finished (crash or still being written)'
    return rec


def _json(text: str) -> Any:
    try:
        return json.loads(text)
    except (TypeError, ValueError):
        return text


# ------------------------------------------------------------------------- analysis


def spectrum(t_ns: np.ndarray, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """One-sided amplitude spectrum of uniformly sampled x (Hann window): (Hz, amplitude)."""
    if x.size < 8:
        return np.empty(0), np.empty(0)
    dt = float(np.median(np.diff(t_ns))) * 1e-9
    w = np.hanning(x.size)
    amp = 2.0 * np.abs(np.fft.rfft((x - x.mean()) * w)) / w.sum()
    return np.fft.rfftfreq(x.size, dt), amp


def analyze(rec: Recording, window_s: float = 0.1) -> dict[str, Any]:
    """Summarise a recording.

    Duration, per-topic counts and rates, A and regime per window of ``window_s`` seconds, the
    DTE spectrum with the mesh orders, and speed / torque over time.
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
    meta = rec.metadata
    b = float(meta.get('params_si', {}).get('backlash_half', PhysicalParams().backlash_half))
    z1 = int(meta.get('params_si', {}).get('z1', Geometry().z1))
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
                't_s': i0 * step_ns * 1e-9, 'A_m': float(lam.max() - lam.min()),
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
        out['spectrum'] = {'mesh_hz': mesh_hz, 'orders': orders}
        out['_spectrum'] = (f, amp)
    out['windows'] = windows
    return out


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


def plot_analysis(rec: Recording, result: dict[str, Any], path: str) -> None:
    """Time trace, spectrum with mesh orders, and A / regime against speed (PNG)."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    s = rec.samples()
    fig, axes = plt.subplots(3, 1, figsize=(9, 10))
    if s['dte'].size:
        t = (s['t_ns'] - s['t_ns'][0]) * 1e-9
        axes[0].plot(t, s['dte'] * 1e6, lw=0.4)
        b = float(rec.metadata.get('params_si', {}).get('backlash_half', 35e-6))
        for level in (b, -b):
            axes[0].axhline(level * 1e6, color='r', lw=0.6, ls='--')
        axes[0].set_xlabel('t (s)')
        axes[0].set_ylabel('DTE (µm); dashed: ±b')
        f, amp = result['_spectrum']
        axes[1].semilogy(f, np.maximum(amp * 1e6, 1e-9), lw=0.5)
        mesh = result['spectrum']['mesh_hz']
        if mesh:
            for k in range(1, 6):
                if k * mesh > f[-1]:
                    break
                axes[1].axvline(k * mesh, color='tab:orange', lw=0.6, ls=':')
                axes[1].text(k * mesh, axes[1].get_ylim()[1], f'{k}x', fontsize=7,
                             ha='center', va='top')
        axes[1].set_xlim(0, min(f[-1], 6 * mesh if mesh else f[-1]))
        axes[1].set_xlabel('frequency (Hz); dotted: mesh orders')
        axes[1].set_ylabel('DTE amplitude (µm)')
    w = result['windows']
    if w and any(x['speed_rad_s'] is not None for x in w):
        from gear_dynamics.analysis import Regime
        from gear_dynamics.plots import REGIME_STYLE
        for regime, style in REGIME_STYLE.items():
            sel = [x for x in w if x['regime'] == regime.label]
            if sel:
                axes[2].scatter([x['speed_rad_s'] for x in sel], [x['A_m'] * 1e6 for x in sel],
                                s=14, **style)
        axes[2].set_xlabel('pinion speed (rad/s)')
        axes[2].set_ylabel('A per window (µm)')
        axes[2].legend(fontsize=7)
        del Regime
    fig.suptitle(os.path.basename(rec.path))
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


# ------------------------------------------------------------------------- export


def _flatten(msg: Any, prefix: str = '') -> dict[str, Any]:
    out: dict[str, Any] = {}
    fields = getattr(msg, '__slots__', None) or [k for k in vars(msg) if not k.startswith('_')]
    for name in fields:
        v = getattr(msg, name)
        key = f'{prefix}{name}'
        if hasattr(v, '__slots__') or hasattr(v, '__dict__') and not isinstance(v, (str, bytes)):
            out.update(_flatten(v, key + '.'))
        elif isinstance(v, (list, tuple)) and v and (hasattr(v[0], '__slots__')
                                                      or hasattr(v[0], '__dict__')):
            out[key] = json.dumps([_flatten(x) for x in v])
        elif isinstance(v, (bytes, bytearray)):
            out[key] = f'<{len(v)} bytes>'
        elif isinstance(v, (list, tuple)):
            out[key] = json.dumps(list(v))
        else:
            out[key] = v
    return out


def export(rec: Recording, directory: str) -> list[str]:
    """One CSV per topic (and Parquet too if pyarrow is installed); returns the files."""
    os.makedirs(directory, exist_ok=True)
    written = []
    try:
        import pyarrow  # noqa: F401
        have_arrow = True
    except ImportError:
        have_arrow = False
    for topic, msgs in rec.messages.items():
        if not msgs:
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


def config_from_metadata(meta: dict[str, Any]) -> RealtimeConfig:
    """The real-time settings recorded in a file's metadata."""
    return RealtimeConfig.from_dict(meta['realtime'])


def physical_from_metadata(meta: dict[str, Any]) -> PhysicalParams:
    """The SI gear set recorded in a file's metadata."""
    return PhysicalParams.from_dict(meta['params_si'])


def recorded_events(rec: Recording) -> list[RunEvent]:
    """The run's events from the ``events`` channel, in the order they happened."""
    topic = rec.topic_of('events')
    out = []
    for _, _, msg in rec.messages.get(topic, []) if topic else []:
        try:
            out.append(RunEvent.from_dict(_json(msg.data)))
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
    meta = rec.metadata
    if 'snapshot' not in meta:
        raise RecordingError(f'{rec.path}: no gear_dynamics metadata (not recorded by sim_node)')
    if rec.topic_of('events') is None:
        raise RecordingError(f'{rec.path}: no events channel (recorded by an older sim_node)')
    phys = physical_from_metadata(meta)
    cfg = config_from_metadata(meta)
    snap = meta['snapshot']
    v = VirtualGearPair(phys, float(snap['speed_target']),
                        torque=float(snap['torque_target']), config=cfg)
    v.restore(snap)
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
