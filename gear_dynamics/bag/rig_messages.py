"""A rig's messages as arrays: an accelerometer's samples, a tachometer's pulses, an encoder.

One owner of how a message of a rig's topic becomes samples, for the bag reader
(:mod:`gear_dynamics.offline.rig_signals`) and the live node (``ros/rig_condition.py``) alike:
a decoded message of either (the node's rclpy message or the reader's) has the same fields.

* one sample a message (``sensor_msgs/Imu``, ``geometry_msgs/AccelStamped``,
  ``std_msgs/Float64``): the numeric field ``path`` at ``header.stamp``, or at the receive (log)
  time for a message without a header;
* a batch (``sensor_msgs/PointCloud2`` of float64 fields, the first ``t``): the field
  ``path`` at ``header.stamp`` plus each point's ``t``;
* a tachometer's pulse: ``header.stamp`` of a ``TimeReference``, or every point of a batch;
* an encoder: the ``position`` (and ``velocity``) of a joint of a ``JointState``.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from gear_dynamics.bag.fields import field_value, header_ns, stamp_ns
from gear_dynamics.bag.layout import PointLayout

#: Type of the batches of full-rate samples (the node's layout, a DAQ's buffers).
POINT_CLOUD = 'sensor_msgs/msg/PointCloud2'
#: An accelerometer published a sample a message: the field of each type that holds it.
ACCEL_FIELDS = {'sensor_msgs/msg/Imu': 'linear_acceleration.x|y|z',
                'geometry_msgs/msg/AccelStamped': 'accel.linear.x|y|z',
                'std_msgs/msg/Float64': 'data'}
#: A tachometer's message types, and what each carries.
TACH_TYPES = {'sensor_msgs/msg/TimeReference': 'one message a pulse, at header.stamp',
              POINT_CLOUD: 'batches of pulse times (float64 t, optionally pulse numbers)'}
#: An encoder's message types.
ENCODER_TYPES = {'sensor_msgs/msg/JointState': 'position of the joint',
                 POINT_CLOUD: 'batches of angles, a float64 field per joint'}

_NONE = (np.empty(0, np.int64), np.empty(0))


def _batch(msg: Any) -> dict[str, np.ndarray] | None:
    """A PointCloud2 batch's points (``t_ns`` and a float64 array per field), else None."""
    if not hasattr(msg, 'point_step'):
        return None
    layout = PointLayout.of_message(msg)
    if layout is None:
        return None
    data = msg.data if isinstance(msg.data, bytes) else bytes(msg.data)
    return layout.unpack([stamp_ns(msg.header.stamp)], [msg.width], [data])


def message_samples(msg: Any, path: str, receive_ns: int) -> tuple[np.ndarray, np.ndarray]:
    """(stamps int ns, values) of one message of a rig's signal (see the module docstring).

    Raises AttributeError, IndexError, TypeError, ValueError or KeyError for a message without
    the field ``path`` (or a batch without that channel).
    """
    points = _batch(msg)
    if points is not None:
        return points['t_ns'], points[path]
    stamp = header_ns(msg)
    return (np.array([receive_ns if stamp is None else stamp], np.int64),
            np.array([field_value(msg, path)]))


def pulse_times(msg: Any) -> np.ndarray:
    """A tachometer message's pulse times, int ns (a TimeReference's, or a batch's points)."""
    points = _batch(msg)
    if points is not None:
        return points['t_ns']
    stamp = header_ns(msg)
    return np.empty(0, np.int64) if stamp is None else np.array([stamp], np.int64)


def joint_angle(msg: Any, joint: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(stamp ns, position rad, velocity rad/s or NaN) of ``joint`` in a JointState (or none)."""
    names = list(msg.name)
    if joint not in names or names.index(joint) >= len(msg.position):
        return _NONE[0], _NONE[1], _NONE[1]
    i = names.index(joint)
    v = float(msg.velocity[i]) if i < len(msg.velocity) else float('nan')
    return (np.array([header_ns(msg)], np.int64), np.array([float(msg.position[i])]),
            np.array([v]))


def joint_angles(msg: Any, joints: tuple[str, str]) -> tuple[np.ndarray, np.ndarray]:
    """(stamps int ns, (n, 2) angles rad) of two joints: a JointState, or a batch of both.

    A ``JointState`` naming both (its ``header.stamp``), or a ``PointCloud2`` batch with a
    float64 field per joint. Raises KeyError (naming what the message has) for one without
    both.
    """
    points = _batch(msg)
    if points is not None:
        missing = [j for j in joints if j not in points]
        if missing:
            raise KeyError(f'no field {missing[0]!r} (fields: '
                           + ', '.join(k for k in points if k != 't_ns') + ')')
        return points['t_ns'], np.column_stack([points[j] for j in joints])
    names = list(getattr(msg, 'name', []))
    try:
        angles = [float(msg.position[names.index(j)]) for j in joints]
    except (ValueError, IndexError):
        raise KeyError(f'no position of both joints {joints[0]!r} and {joints[1]!r} (joints: '
                       + (', '.join(map(str, names)) or 'none') + ')') from None
    return np.array([header_ns(msg)], np.int64), np.array([angles])
