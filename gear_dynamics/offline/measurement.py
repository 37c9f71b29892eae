"""What the rig measured, read from a recording: the signal a twin is compared with.

The node's own full-rate DTE, a numeric field of any recorded topic (a TE sensor), or the
transmission error of two encoders; each as values at integer-ns stamps (:class:`Measurement`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gear_dynamics.bag.fields import field_unit, field_value, header_ns, numeric_fields
from gear_dynamics.bag.layout import JOINT_NAMES
from gear_dynamics.bag.reader import Recording, RecordingError
from gear_dynamics.bag.rig_messages import POINT_CLOUD
from gear_dynamics.model.params import PhysicalParams
from gear_dynamics.offline.rig_signals import message_field, split_topic


@dataclass
class Measurement:
    """A measured signal: values at stamps.

    Attributes
    ----------
    t_ns : numpy.ndarray
        Stamps, integer ns on the recording's clock, increasing.
    values : numpy.ndarray
        The signal, m (a transmission error; an accelerometer's m/s^2 or V).
    name : str
        Where it came from (``dte``, ``/rig/te.data``).
    """

    t_ns: np.ndarray
    values: np.ndarray
    name: str
    #: The model output it is compared with: ``dte`` (lambda_n), ``rotation_te`` (what
    #: two encoders measure, :attr:`Batch.rotation_te`) up to a constant (the encoder zero),
    #: or ``accel:NAME`` (the model's accelerometer channel NAME).
    quantity: str = 'dte'
    #: The mesh phase at the stamps, rad, where the sensor gives it (encoders: Z1 times the
    #: unwrapped pinion angle, from its zero); None otherwise.
    phase: np.ndarray | None = None

    @property
    def offset_free(self) -> bool:
        """Whether the signal's constant is arbitrary (compared with its mean removed)."""
        return self.quantity == 'rotation_te'


def _messages_of(rec: Recording, topic_part: str) -> tuple[str, list]:
    """The recorded topic named ``topic_part`` and its messages; RecordingError if none."""
    topic = rec.topic_of(topic_part)
    if topic is None:
        raise RecordingError(f'{rec.path}: no topic {topic_part!r} (recorded: '
                             + ', '.join(sorted(rec.topics)) + ')')
    msgs = rec.messages.get(topic, [])
    if not msgs:
        raise RecordingError(f'{rec.path}: no messages on {topic}')
    return topic, msgs


#: ``--signal encoders:TOPIC[:PINION,GEAR]``: the default joint names (the node's own).
ENCODER_JOINTS = JOINT_NAMES


def encoder_measurement(rec: Recording, spec: str,
                        gear: PhysicalParams | None = None) -> Measurement:
    """Transmission error from two encoders: a ``sensor_msgs/JointState`` of both angles.

    ``spec`` is ``TOPIC`` or ``TOPIC:PINION_JOINT,GEAR_JOINT`` (default joints ``pinion``,
    ``gear``). Each message carries both joints' ``position`` (rad, each increasing in its own
    direction of rotation when the pair runs forward), stamped by ``header.stamp``; or the
    topic holds full-rate batches with a field per joint (the twin's ``encoder_samples``).
    The angles are unwrapped and combined with the recorded gear set into the TE at the
    pinion's mean radius, ``TE = rm1 (theta_1 - theta_2 Z2 / Z1)`` (m; positive when the
    pinion leads, as lambda_n on the drive flank), which is ``rm1 theta_1x - rm2 theta_2y`` of
    the model plus the encoders' zero offset: it is compared with the model's
    :attr:`Batch.rotation_te` with the mean of both removed.
    """
    topic_part, _, joints = spec.partition(':')
    names = tuple(j.strip() for j in joints.split(',')) if joints else ENCODER_JOINTS
    if len(names) != 2 or not all(names):
        raise RecordingError(f'--signal encoders:{spec}: name two joints, PINION,GEAR')
    if rec.topics.get(rec.topic_of(topic_part) or '', '').endswith('PointCloud2'):
        return _encoder_batches(rec, topic_part, names, gear)
    topic, msgs = _messages_of(rec, topic_part)
    angles = np.empty((len(msgs), 2))
    t_ns = np.empty(len(msgs), dtype=np.int64)
    for i, (_, _, m) in enumerate(msgs):
        try:
            listed = list(m.name)
            angles[i] = [m.position[listed.index(n)] for n in names]
            t_ns[i] = header_ns(m)
        except (AttributeError, IndexError, TypeError, ValueError):
            raise RecordingError(
                f'{rec.path}: {topic} ({rec.topics[topic]}) message {i} has no position of '
                f'both joints {names[0]!r} and {names[1]!r} (a sensor_msgs/JointState with '
                f'name and position; joints: {", ".join(map(str, getattr(m, "name", [])))})') \
                from None
    return _encoder_te(rec, t_ns, angles, f'encoders {topic} ({names[0]}, {names[1]})', gear)


def _encoder_te(rec: Recording, t_ns: np.ndarray, angles: np.ndarray, name: str,
                gear: PhysicalParams | None) -> Measurement:
    """Both angles (rad, shape (n, 2)) at ``t_ns`` as the TE at the pinion's mean radius."""
    order = np.argsort(t_ns, kind='stable')
    theta = np.unwrap(angles[order], axis=0)
    gear = rec.gear_set() if gear is None else gear
    geo = gear.geometry
    te = gear.rm1 * (theta[:, 0] - theta[:, 1] * geo.z2 / geo.z1)
    return Measurement(t_ns[order], te, name, 'rotation_te', geo.z1 * (theta[:, 0] - theta[0, 0]))


def _encoder_batches(rec: Recording, topic_part: str, names: tuple[str, ...],
                     gear: PhysicalParams | None) -> Measurement:
    """Encoders recorded as full-rate batches (``encoder_samples``: fields per joint)."""
    blocks = list(rec.point_samples(topic_part))
    if not blocks or any(n not in blocks[0] for n in names):
        fields = [k for k in blocks[0] if k != 't_ns'] if blocks else []
        raise RecordingError(f'{rec.path}: {topic_part} has no angles of both joints '
                             f'{names[0]!r} and {names[1]!r} (fields: '
                             + (', '.join(fields) or 'no messages') + ')')
    t_ns = np.concatenate([b['t_ns'] for b in blocks])
    angles = np.column_stack([np.concatenate([b[n] for b in blocks]) for n in names])
    return _encoder_te(rec, t_ns, angles, f'encoders {topic_part} ({names[0]}, {names[1]})',
                       gear)


def measurement(rec: Recording, signal: str = 'dte',
                gear: PhysicalParams | None = None) -> Measurement:
    """The measured signal of a recording.

    ``dte``: the node's full-rate DTE (``dte_samples``); ``TOPIC.FIELD`` (or ``TOPIC:FIELD``): a
    numeric field of every message on a topic, e.g. ``/rig/te.data`` of a ``std_msgs/Float64``
    transmission error in m, at its ``header.stamp`` if it has one, else its log time;
    ``encoders:TOPIC[:PINION,GEAR]``: the TE of two encoders (:func:`encoder_measurement`,
    with the gear set ``gear``, default the recording's); ``accel:NAME[:TOPIC]``: the
    accelerometer channel NAME, a field of the full-rate batches of ``accel_samples`` (or of
    another ``sensor_msgs/PointCloud2`` topic in that layout), compared with the model's
    channel of that name (:func:`accelerometer_measurement`).
    Raises RecordingError (one line) for a missing topic or field.
    """
    if signal.startswith('encoders:'):
        return encoder_measurement(rec, signal[len('encoders:'):], gear)
    if signal.startswith('accel:'):
        return accelerometer_measurement(rec, signal[len('accel:'):])
    if signal == 'dte':
        s = rec.samples()
        if s['dte'].size == 0:
            raise RecordingError(f'{rec.path}: no full-rate samples (dte_samples) recorded')
        return Measurement(s['t_ns'].astype(np.int64), s['dte'].astype(float), 'dte')
    topic_part, sep, path = signal.partition(':')
    if not sep:
        topic_part, path = split_topic(rec, signal)
    topic, msgs = _messages_of(rec, topic_part)
    unit = field_unit(rec.topics[topic], path)
    if unit not in (None, 'm'):
        raise RecordingError(
            f'--signal {signal}: {topic} {path} is in {unit} ({rec.topics[topic]}), not a '
            'transmission error in m; an accelerometer is --signal accel:NAME:TOPIC.FIELD, '
            'two encoders --signal encoders:TOPIC')
    t_ns, values = _field_series(rec, topic, msgs, path)
    return Measurement(t_ns, values, f'{topic}.{path}')


def _field_series(rec: Recording, topic: str, msgs: list,
                  path: str) -> tuple[np.ndarray, np.ndarray]:
    """(stamps ns, values) of the numeric field ``path`` of every message, in stamp order.

    At each message's ``header.stamp``, or its log time for a message without a header.
    """
    try:
        values = np.array([field_value(m[2], path) for m in msgs])
    except (AttributeError, IndexError, TypeError, ValueError):
        raise RecordingError(f'{rec.path}: {topic} ({rec.topics[topic]}) has no numeric field '
                             f'{path!r} (fields: ' + ', '.join(numeric_fields(msgs[0][2])) + ')') \
            from None
    stamped = all(hasattr(m[2], 'header') for m in msgs)
    t_ns = np.array([header_ns(m[2]) if stamped else m[0] for m in msgs], dtype=np.int64)
    order = np.argsort(t_ns, kind='stable')
    return t_ns[order], values[order]


def accelerometer_measurement(rec: Recording, spec: str) -> Measurement:
    """An accelerometer channel: ``NAME`` or ``NAME:TOPIC`` (default topic ``accel_samples``).

    The topic holds full-rate batches (``sensor_msgs/PointCloud2`` of float64 fields, the
    first ``t``: :func:`gear_dynamics.bag.layout.accel_layout`); NAME is one of its fields, in
    the unit of the model's channel of that name (m/s^2, or V with a sensitivity).
    """
    name, _, topic_part = spec.partition(':')
    topic_part = topic_part or 'accel_samples'
    if rec.topic_of(topic_part) is None:
        topic, path = split_topic(rec, topic_part)
        if rec.topic_of(topic) is None or not path:
            raise RecordingError(f'{rec.path}: no topic {topic_part!r} (recorded: '
                                 + ', '.join(sorted(rec.topics)) + ')')
        return _message_accelerometer(rec, name, topic, path)
    topic = rec.topic_of(topic_part)
    if rec.topics[topic] != POINT_CLOUD:
        return _message_accelerometer(rec, name, topic, '')
    blocks = list(rec.accelerometer_samples(topic=topic_part))
    if not blocks:
        raise RecordingError(f'{rec.path}: no messages on {topic_part}')
    if name not in blocks[0]:
        fields = [k for k in blocks[0] if k != 't_ns']
        raise RecordingError(f'{rec.path}: {topic_part} has no channel {name!r} (channels: '
                             + ', '.join(fields) + ')')
    t_ns = np.concatenate([b['t_ns'] for b in blocks])
    values = np.concatenate([b[name] for b in blocks])
    order = np.argsort(t_ns, kind='stable')
    return Measurement(t_ns[order], values[order], f'accelerometer {name} ({topic_part})',
                       f'accel:{name}')


def _message_accelerometer(rec: Recording, name: str, topic: str, path: str) -> Measurement:
    """An accelerometer published one sample a message: ``path`` of each (m/s^2, or V)."""
    topic = rec.topic_of(topic) or topic
    path, _ = message_field(rec, f'accel:{name}:{topic}', topic, path)
    _, msgs = _messages_of(rec, topic)
    t_ns, values = _field_series(rec, topic, msgs, path)
    return Measurement(t_ns, values, f'accelerometer {name} ({topic}.{path})', f'accel:{name}')
