"""A rig's own signals read from its bag: the shaft angle (tachometer, encoder), accelerometers.

One grammar for both, shared with ``--signal`` (``KIND:TOPIC[:ARG...]``, the topic a recorded
name or its suffix):

* ``--angle tach:TOPIC:N[:SHAFT]``: a tachometer of N pulses per revolution of SHAFT
  (``pinion``, default, or ``gear``). Accepted (:data:`TACH_TYPES`): one
  ``sensor_msgs/TimeReference`` a pulse (the pulse at ``header.stamp``, the system time the
  measurement is valid for, the clock the accelerometers are stamped on; ``time_ref`` is the
  DAQ's own clock), or batches of pulse times (``sensor_msgs/PointCloud2``, float64 ``t`` and
  optionally ``pulse``, the pulse numbers: the twin's ``tachometer``, N from its metadata). A
  counter sampled at a rate (``std_msgs/UInt32`` and the like) is not accepted: it quantises
  the angle to whole pulses at the sample times, which no interpolation recovers; publish
  the pulse times.
* ``--angle encoder:TOPIC[:JOINT[:SHAFT]]``: an encoder's ``sensor_msgs/JointState``
  ``position`` of JOINT (default ``pinion``; SHAFT defaults to the joint's name if it is
  ``pinion`` or ``gear``), at any rate, or batches with a field per joint
  (``encoder_samples``).
* ``--signal accel:TOPIC[.FIELD]`` or ``accel:NAME:TOPIC[.FIELD]``: an accelerometer
  (:data:`ACCEL_FIELDS`): ``sensor_msgs/Imu`` (``linear_acceleration.x|y|z``),
  ``geometry_msgs/AccelStamped`` (``accel.linear.x|y|z``), ``std_msgs/Float64`` (``data``, at
  the log time: no header), or batches (``sensor_msgs/PointCloud2`` of float64 fields, the
  first ``t`` in s from ``header.stamp``, FIELD the channel: the node's ``accel_samples``
  layout, which a DAQ bridge fills from its buffers).

The sampling of a signal is checked from its stamps
(:class:`gear_dynamics.dsp.sampling.SamplingCheck`): the rate, its
jitter, gaps (each a break the averages do not bridge), and a rate too low for the mesh.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
import math
from typing import Any

import numpy as np

from gear_dynamics.bag.fields import field_unit, field_value, numeric_fields
from gear_dynamics.bag.recording import Recording, RecordingError
from gear_dynamics.bag.rig_messages import (
    ACCEL_FIELDS,
    ENCODER_TYPES,
    joint_angle,
    message_samples,
    POINT_CLOUD,
    TACH_TYPES,
)
from gear_dynamics.dsp.angle import clean_pulses, ShaftAngle
from gear_dynamics.model.params import PhysicalParams
from gear_dynamics.realtime.rig_condition import AngleSpec, SignalSpec


def split_topic(rec: Recording, signal: str) -> tuple[str, str]:
    """``/a/b.c.d`` -> (the longest recorded topic it starts with, the field path)."""
    for topic in sorted(rec.topics, key=len, reverse=True):
        for name in (topic, topic.lstrip('/')):
            if signal == name:
                return name, ''
            if signal.startswith(name + '.'):
                return name, signal[len(name) + 1:]
    topic, _, path = signal.partition('.')
    return topic, path


def _topic(rec: Recording, name: str, what: str) -> str:
    topic = rec.topic_of(name)
    if topic is None:
        raise RecordingError(f'{rec.path}: no topic {name!r} for {what} (recorded: '
                             + ', '.join(sorted(rec.topics)) + ')')
    if not rec.counts.get(topic) or not rec.counts[topic].count:
        raise RecordingError(f'{rec.path}: no messages on {topic} ({what})')
    return topic


# ----------------------------------------------------------------------------- angle


@dataclass(frozen=True)
class AngleReference:
    """A measured shaft angle and what it took to get it.

    Attributes
    ----------
    angle : ShaftAngle
        The measured shaft's angle, rad.
    shaft : str
        ``pinion`` or ``gear``.
    spec : str
        The ``--angle`` it was read with.
    summary : dict
        JSON-ready: kind, topic, type, shaft, and for a tachometer its pulses, bridged and
        dropped ones.
    """

    angle: ShaftAngle
    shaft: str
    spec: str
    summary: dict[str, Any]

    def mesh_phase(self, t_ns: np.ndarray, teeth: dict[str, int]) -> np.ndarray:
        """The mesh phase phi = Z times the measured shaft's angle at ``t_ns``, rad."""
        return teeth[self.shaft] * self.angle.at(t_ns)


def angle_reference(rec: Recording, spec: str) -> AngleReference:
    """The shaft angle ``spec`` names (see the module docstring); RecordingError, one line."""
    try:
        parsed = AngleSpec.parse(spec)
    except ValueError as e:
        raise RecordingError(f'--angle {e}') from None
    if parsed.kind == 'tach':
        return _tach(rec, spec, parsed)
    return _encoder(rec, spec, parsed)


def _typed_topic(rec: Recording, spec: str, name: str, what: str,
                 accepted: dict[str, str]) -> tuple[str, str]:
    """(topic, type) of the ``--angle`` topic ``name``; one line if its type is not accepted."""
    topic = _topic(rec, name, f'the {what}')
    type_name = rec.topics[topic]
    if type_name not in accepted:
        article = 'an' if what[0] in 'aeiou' else 'a'
        raise RecordingError(
            f'--angle {spec}: {topic} is a {type_name}, not {article} {what}; accepted: '
            + '; '.join(f'{t} ({carries})' for t, carries in accepted.items()))
    return topic, type_name


def _tach(rec: Recording, spec: str, parsed: AngleSpec) -> AngleReference:
    topic, type_name = _typed_topic(rec, spec, parsed.topic, 'tachometer', TACH_TYPES)
    meta = rec.metadata.get('tachometer') if isinstance(rec.metadata.get('tachometer'),
                                                         dict) else {}
    own = topic == rec.topic_of('tachometer') and bool(meta)
    per_rev = parsed.per_rev
    if per_rev is None and own:
        per_rev = int(meta.get('pulses_per_rev', 10))
    elif per_rev is None:
        raise RecordingError(f'--angle {spec}: how many pulses a revolution? '
                             f'--angle tach:{parsed.topic}:N[:SHAFT]')
    shaft = parsed.shaft or (str(meta.get('shaft', 'pinion')) if own else 'pinion')
    number = None
    if type_name == POINT_CLOUD:
        blocks = list(rec.point_samples(topic))
        t_ns = np.concatenate([b['t_ns'] for b in blocks]) if blocks else np.empty(0, np.int64)
        if blocks and 'pulse' in blocks[0]:
            number = np.concatenate([b['pulse'] for b in blocks])
    else:
        t_ns = rec.header_stamps(topic)
    pulses = clean_pulses(t_ns, per_rev, number)
    if pulses.t_ns.size < 3:
        raise RecordingError(f'--angle {spec}: {pulses.t_ns.size} pulses on {topic}: too few '
                             'for an angle (at least 3)')
    summary = {'kind': 'tach', 'topic': topic, 'type': type_name, 'shaft': shaft,
               **pulses.summary()}
    return AngleReference(ShaftAngle.from_pulses(pulses, spec), shaft, spec, summary)


def _encoder(rec: Recording, spec: str, parsed: AngleSpec) -> AngleReference:
    topic, type_name = _typed_topic(rec, spec, parsed.topic, 'encoder', ENCODER_TYPES)
    joint, shaft = parsed.joint, parsed.shaft or 'pinion'
    velocity = None
    if type_name == POINT_CLOUD:
        blocks = list(rec.point_samples(topic))
        if not blocks or joint not in blocks[0]:
            fields = [k for k in blocks[0] if k != 't_ns'] if blocks else []
            raise RecordingError(f'--angle {spec}: {topic} has no joint {joint!r} (fields: '
                                 + (', '.join(fields) or 'none') + ')')
        t_ns = np.concatenate([b['t_ns'] for b in blocks])
        position = np.concatenate([b[joint] for b in blocks])
    else:
        parts, joints = [], set()
        for _, _, msg in rec.stream(topic):
            joints.update(msg.name)
            if (got := joint_angle(msg, joint))[0].size:
                parts.append(got)
        if not parts:
            raise RecordingError(f'--angle {spec}: no JointState on {topic} gives a position '
                                 f"of {joint!r} (joints: {', '.join(sorted(joints)) or 'none'})")
        t_ns, position, velocity = (np.concatenate(c) for c in zip(*parts))
    if t_ns.size < 3:
        raise RecordingError(f'--angle {spec}: {t_ns.size} angles on {topic}: too few (at '
                             'least 3)')
    angle = ShaftAngle.from_encoder(t_ns, position, velocity, spec)
    summary = {'kind': 'encoder', 'topic': topic, 'type': type_name, 'shaft': shaft,
               'joint': joint, 'samples': int(angle.t_ns.size)}
    return AngleReference(angle, shaft, spec, summary)


# ----------------------------------------------------------------------------- signals


@dataclass(frozen=True)
class SignalSource:
    """A rig's signal: where it is recorded and in what unit.

    Attributes
    ----------
    name : str
        Its label (the channel, or the topic's last part).
    topic, type_name : str
        The recorded topic and its message type.
    path : str
        The field of each message, or the batches' channel.
    unit : str
        ``m/s^2``, or '' where the message does not say (Float64, a batch: V or m/s^2).
    """

    name: str
    topic: str
    type_name: str
    path: str
    unit: str

    @property
    def batched(self) -> bool:
        """Whether the samples come in batches (many a message)."""
        return self.type_name == POINT_CLOUD


def accel_usage() -> str:
    """The ``--signal accel:`` forms, for an error line."""
    return ('--signal accel:TOPIC[.FIELD] (or accel:NAME:TOPIC[.FIELD]) of '
            + ', '.join(f'{t} (.{f})' for t, f in ACCEL_FIELDS.items())
            + f', or {POINT_CLOUD} batches (.CHANNEL)')


def signal_source(rec: Recording, spec: str) -> SignalSource:
    """The accelerometer ``spec`` names (``accel:...``); RecordingError, one line, if none."""
    try:
        parsed = SignalSpec.parse(spec)
    except ValueError:
        raise RecordingError(f'--signal {spec}: {accel_usage()}') from None
    name, where = parsed.name, parsed.where
    topic_part, path = split_topic(rec, where)
    topic = _topic(rec, topic_part, f'--signal {spec}')
    type_name = rec.topics[topic]
    if type_name == POINT_CLOUD:
        blocks = rec.point_samples(topic, 1)
        first = next(iter(blocks), None)
        channels = [k for k in first if k != 't_ns'] if first else []
        if not path and len(channels) == 1:
            path = channels[0]
        if path not in channels:
            raise RecordingError(f'--signal {spec}: {topic} has no channel {path!r} '
                                 f"(channels: {', '.join(channels) or 'none'}): "
                                 f'accel:{topic}.CHANNEL')
        return SignalSource(name or path, topic, type_name, path, '')
    name = name or topic.rsplit('/', 1)[-1]
    path, unit = message_field(rec, spec, topic, path)
    return SignalSource(name, topic, type_name, path, unit or '')


def message_field(rec: Recording, spec: str, topic: str, path: str) -> tuple[str, str]:
    """(field path, unit) of an accelerometer published a sample a message on ``topic``.

    ``path`` '' takes the type's only field (Float64 ``data``); RecordingError (one line, for
    ``--signal spec``) for a type not in :data:`ACCEL_FIELDS`, a missing axis or field, or a
    field in another unit than m/s^2.
    """
    type_name = rec.topics[topic]
    if type_name not in ACCEL_FIELDS:
        raise RecordingError(f'--signal {spec}: {topic} is a {type_name}, not an '
                             f'accelerometer; {accel_usage()}')
    path = path or ('data' if type_name == 'std_msgs/msg/Float64' else '')
    if not path:
        raise RecordingError(f'--signal {spec}: name the axis of the {type_name}: '
                             f'{spec}.{ACCEL_FIELDS[type_name]}')
    unit = field_unit(type_name, path)
    if unit not in (None, 'm/s^2'):
        raise RecordingError(f'--signal {spec}: {topic} {path} is in {unit}, not an '
                             'acceleration in m/s^2')
    msg = next((m for _, _, m in rec.stream(topic)), None)
    try:
        field_value(msg, path)
    except (AttributeError, IndexError, TypeError, ValueError):
        raise RecordingError(f'--signal {spec}: {topic} ({type_name}) has no numeric field '
                             f"{path!r} (fields: {', '.join(numeric_fields(msg))})") from None
    return path, unit or ''


def signal_blocks(rec: Recording, source: SignalSource,
                  block: int = 1 << 16) -> Iterator[tuple[np.ndarray, np.ndarray]]:
    """The signal's (stamps int ns, values) in recorded order, ``block`` samples at a time.

    Batches: each sample at its batch's ``header.stamp`` plus its ``t``; one sample a message:
    at ``header.stamp``, or at the log time for a message without a header.
    """
    if source.batched:
        for b in rec.point_samples(source.topic, block):
            yield b['t_ns'], b[source.path]
        return
    stamps: list[np.ndarray] = []
    values: list[np.ndarray] = []
    for log, _, msg in rec.stream(source.topic):
        t, x = message_samples(msg, source.path, log)
        stamps.append(t)
        values.append(x)
        if len(stamps) >= block:
            yield np.concatenate(stamps), np.concatenate(values)
            stamps, values = [], []
    if stamps:
        yield np.concatenate(stamps), np.concatenate(values)


def mesh_frequency_hz(gear: PhysicalParams, reference: AngleReference) -> float:
    """The largest mesh frequency the angle reference shows, Hz (Z times revolutions a second)."""
    _, speed = reference.angle.speeds()
    z = gear.geometry.teeth[reference.shaft]
    return float(z * np.max(np.abs(speed)) / (2 * math.pi)) if speed.size else 0.0


def rig_candidates(rec: Recording) -> tuple[list[tuple[str, str]], list[str]]:
    """A rig's own signals in a recording: ((topic, ``--signal``) of accelerometers, tachs).

    Topics of an accelerometer's type (Imu, AccelStamped; PointCloud2 batches not of the node)
    as ``accel:TOPIC.FIELD`` (a batch's channel named if it has one), and of a tachometer's
    (TimeReference). A Float64 may be anything (a speed, a torque): it is not offered.
    """
    own = {rec.topic_of(k) for k in ('accel_samples', 'tachometer', 'encoder_samples',
                                     'dte_samples', 'bearing_samples', 'joint_states')}
    accels, tachs = [], []
    for topic, kind in sorted(rec.topics.items()):
        if topic in own:
            continue
        if kind == POINT_CLOUD:
            first = next(iter(rec.point_samples(topic, 1)), None) if rec.counts.get(topic) \
                else None
            channels = [k for k in first if k != 't_ns'] if first else []
            channel = channels[0] if len(channels) == 1 else 'CHANNEL'
            accels.append((topic, f'accel:{topic}.{channel}'))
        elif kind in ACCEL_FIELDS and kind != 'std_msgs/msg/Float64':
            accels.append((topic, f'accel:{topic}.{ACCEL_FIELDS[kind]}'))
        elif kind in TACH_TYPES:
            tachs.append(topic)
    return accels, tachs


def rig_command(rec: Recording) -> str | None:
    """The ``condition`` line of the first rig accelerometer a recording holds (None: none)."""
    accels, tachs = rig_candidates(rec)
    if not accels:
        return None
    angle = f'tach:{tachs[0]}:N' if tachs else 'tach:TOPIC:N'
    return f'gear-dynamics condition {rec.path} --signal {accels[0][1]} --angle {angle}'


def not_analysed(rec: Recording) -> list[str]:
    """What a recording holds that ``analyze`` did not read, and how to read it.

    A rig's own accelerometers and tachometers (:func:`rig_candidates`) and a missing shaft
    angle, each one line.
    """
    accels, tachs = rig_candidates(rec)
    angle = f'tach:{tachs[0]}:N' if tachs else 'tach:TOPIC:N (or encoder:TOPIC[:JOINT])'
    notes = [f"{topic}: a rig's accelerometer, not analysed here (no angle of the twin); its "
             f'condition: condition --signal {signal} --angle {angle}'
             for topic, signal in accels]
    notes += [f'{topic}: a tachometer, not analysed here; the shaft angle of condition --angle '
              f'tach:{topic}:N (N pulses a revolution)' for topic in tachs]
    if rec.topic_of('joint_states') is None:
        notes.append('no joint_states of the twin: no shaft angle, so no order cuts and no '
                     "condition indicators of the twin's signals here")
    return notes
