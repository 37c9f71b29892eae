"""Conversions from the core's SI outputs to standard ROS 2 messages (no logic of their own).

The field layout of ``dte_samples`` and the frame are the recording layout's
(:mod:`gear_dynamics.bag.layout`): the node and the offline tools share one definition.
"""

from __future__ import annotations

import array
import importlib
from typing import Any

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
from geometry_msgs.msg import Vector3Stamped, WrenchStamped
import numpy as np
from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    QoSProfile,
    ReliabilityPolicy,
)
from sensor_msgs.msg import JointState, PointCloud2, PointField
from std_msgs.msg import Header

from gear_dynamics.bag.fields import stamp_ns
from gear_dynamics.bag.layout import (
    BEARINGS,
    FRAME_ID,
    JOINT_NAMES,
    PointLayout,
    SAMPLES,
    Topic,
    unpack_samples,
)
from gear_dynamics.bag.writer import qos_profile
from gear_dynamics.sensors import levels


def message_class(type_name: str) -> type:
    """The generated class of ``pkg/msg/Type``."""
    pkg, _, name = type_name.split('/')
    return getattr(importlib.import_module(f'{pkg}.msg'), name)


def qos(topic: Topic) -> QoSProfile:
    """The QoS of one of the node's topics (:data:`gear_dynamics.bag.layout.TOPICS`).

    Reliable, volatile, keep the last ``depth``; for a measured input best effort (what the
    sensor-data profile is, and what matches a rig's publishers either way) with its own depth:
    the measurements that arrive while a tick runs wait in the history, not beyond it.
    """
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=topic.depth,
                      reliability=(ReliabilityPolicy.RELIABLE if topic.reliable
                                   else ReliabilityPolicy.BEST_EFFORT),
                      durability=DurabilityPolicy.VOLATILE)


def recorded_qos(profile: QoSProfile) -> dict[str, Any]:
    """The QoS an endpoint has, in the bag's form (``offered_qos_profiles``, version 9).

    What a recording says of each topic is what the node published or subscribed with, so a
    ``ros2 bag play`` republishes it with the QoS the rig used (best effort for the measured
    inputs and a best-effort rig topic).
    """
    return qos_profile(profile.reliability == ReliabilityPolicy.RELIABLE, profile.depth,
                       profile.durability == DurabilityPolicy.TRANSIENT_LOCAL)


#: A republished topic whose recording says nothing of its QoS: reliable, the last 100.
REPLAY_DEPTH = 100
#: ``/clock`` as rosbag2 and the simulators publish it.
CLOCK_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                       reliability=ReliabilityPolicy.RELIABLE)


def replayed_qos(offered: str | None) -> QoSProfile:
    """The QoS to republish a recorded topic with: the one it was recorded with.

    ``offered`` is a channel's ``offered_qos_profiles`` (rosbag2's YAML, version 9; what
    :func:`recorded_qos` writes): best effort if any profile is (a reliable publisher matches
    only reliable readers), transient local only if all are, the largest depth. A missing or
    unreadable one gives reliable, volatile, :data:`REPLAY_DEPTH`, as ``ros2 bag play`` does.
    """
    import yaml
    try:
        profiles = yaml.safe_load(offered) if offered else None
    except yaml.YAMLError:
        profiles = None
    if not isinstance(profiles, list) or not profiles or \
            not all(isinstance(p, dict) for p in profiles):
        return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=REPLAY_DEPTH,
                          reliability=ReliabilityPolicy.RELIABLE)
    best_effort = any(p.get('reliability') == 'best_effort' for p in profiles)
    latched = all(p.get('durability') == 'transient_local' for p in profiles)
    depth = max(int(p.get('depth') or 0) for p in profiles) or REPLAY_DEPTH
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                      reliability=ReliabilityPolicy.BEST_EFFORT if best_effort
                      else ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL if latched
                      else DurabilityPolicy.VOLATILE)


#: History depth of the subscriptions to a rig's topics (``record.topics``): 0.1 s at 1 kHz.
RIG_DEPTH = 100


def subscription_qos(publisher_qos: list[QoSProfile]) -> QoSProfile:
    """A QoS that matches every publisher: reliable only if all are, as rosbag2 adapts.

    Transient local only if all publishers offer it (a latched setpoint is then recorded from
    its last value); keep the last :data:`RIG_DEPTH`.
    """
    reliable = bool(publisher_qos) and all(
        q.reliability == ReliabilityPolicy.RELIABLE for q in publisher_qos)
    latched = bool(publisher_qos) and all(
        q.durability == DurabilityPolicy.TRANSIENT_LOCAL for q in publisher_qos)
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=RIG_DEPTH,
                      reliability=ReliabilityPolicy.RELIABLE if reliable
                      else ReliabilityPolicy.BEST_EFFORT,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL if latched
                      else DurabilityPolicy.VOLATILE)


def stamp(t_ns: int) -> Time:
    """A builtin_interfaces/Time from integer nanoseconds."""
    ns = int(t_ns)
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def seconds(t: Time) -> float:
    """Seconds from a builtin_interfaces/Time."""
    return t.sec + 1e-9 * t.nanosec


def nanoseconds(t: Time) -> int:
    """Integer nanoseconds from a builtin_interfaces/Time (:func:`bag.fields.stamp_ns`)."""
    return stamp_ns(t)


#: Names of the ``order_amplitudes`` entries: mesh orders 1-5, then A.
ORDER_NAMES = ('order_1', 'order_2', 'order_3', 'order_4', 'order_5', 'A')


def order_amplitudes(t_ns: int, amplitude: np.ndarray, phase: np.ndarray, mesh_hz: float,
                     a_peak_to_peak: float) -> JointState:
    """The window's DTE orders as named entries of a ``sensor_msgs/JointState``.

    ``name`` is :data:`ORDER_NAMES`. For ``order_k``: ``position`` its amplitude a_k, m (NaN
    above a quarter of the sampling rate), ``velocity`` its frequency k f_mesh, Hz, ``effort``
    its phase theta_k against the mesh phase, rad (``a_k cos(k phi + theta_k)``). For ``A``:
    the window's peak-to-peak DTE, m, the mesh frequency f_mesh, Hz, and 0.
    """
    n = len(amplitude)
    msg = JointState()
    msg.header = Header(stamp=stamp(t_ns), frame_id=FRAME_ID)
    msg.name = list(ORDER_NAMES[:n]) + ['A']
    msg.position = [float(v) for v in amplitude] + [float(a_peak_to_peak)]
    msg.velocity = [float(k * mesh_hz) for k in range(1, n + 1)] + [float(mesh_hz)]
    msg.effort = [float(v) for v in phase] + [0.0]
    return msg


#: The entry after the tracked parameters of a ``track`` message.
TRACK_WINDOW = 'window'


def track_message(record: Any) -> JointState:
    """A tracker's record as named entries of a ``sensor_msgs/JointState`` (README: Tracking).

    ``header.stamp``: the window's end (its last compared sample). For each tracked parameter
    (``gear.khm1``): ``position`` the tracked estimate (SI), ``velocity`` its standard error,
    ``effort`` its relative change from the reference; then ``gear.khm1.window``: the window's
    own estimate (NaN where the window does not determine it), its standard error, and its
    distance from the reference in standard errors (z). Last ``window``: the residual rms
    relative to the signal's, the samples compared, and the alarm level (0 OK, 1 WARN,
    2 ERROR).
    """
    msg = JointState()
    msg.header = Header(stamp=stamp(record.end_ns), frame_id=FRAME_ID)
    names, pos, vel, eff = [], [], [], []
    for j, name in enumerate(record.names):
        names += [name, f'{name}.window']
        pos += [record.value[j], record.window_value[j]]
        vel += [record.se[j], record.window_se[j]]
        eff += [record.change[j], record.z[j]]
    names.append(TRACK_WINDOW)
    pos.append(record.residual)
    vel.append(float(record.points))
    eff.append(float(record.level))
    msg.name = names
    msg.position = [float(v) for v in pos]
    msg.velocity = [float(v) for v in vel]
    msg.effort = [float(v) for v in eff]
    return msg


def samples_cloud(t_ns: np.ndarray, dte: np.ndarray, dte_rate: np.ndarray,
                  force: np.ndarray, frame_id: str = FRAME_ID) -> PointCloud2:
    """Pack a batch of full-rate samples (SI; times in ns) into a PointCloud2."""
    return cloud(SAMPLES, frame_id, t_ns, dte, dte_rate, force)


def bearing_cloud(t_ns: np.ndarray, bearing_force: np.ndarray,
                  frame_id: str = FRAME_ID) -> PointCloud2:
    """A batch's bearing forces (N, shape (n, 6): pinion X, Y, Z, gear X, Y, Z) as a cloud."""
    return cloud(BEARINGS, frame_id, t_ns, *bearing_force.T)


def channel_levels(t_ns: int, names: tuple[str, ...], values: np.ndarray) -> JointState:
    """A tick's level per channel (``accel_rms``).

    ``position`` its RMS, ``velocity`` its largest absolute value, ``effort`` its mean
    (``values`` shape (n, channels), in the channels' units).
    """
    msg = JointState()
    msg.header = Header(stamp=stamp(t_ns))
    msg.name = list(names)
    rms, peak, mean = levels(values)
    msg.position, msg.velocity, msg.effort = _doubles(rms), _doubles(peak), _doubles(mean)
    return msg


def _doubles(values: np.ndarray) -> array.array:
    """A float64 array as the ``array('d')`` a message's float64[] field takes unchecked.

    The generated setters check a list element by element (tens of us for a JointState);
    an ``array.array`` of the right type code is taken as it is.
    """
    out = array.array('d')
    out.frombytes(np.ascontiguousarray(values, dtype='<f8').tobytes())
    return out


def cloud(layout: PointLayout, frame_id: str, t_ns: np.ndarray,
          *columns: np.ndarray) -> PointCloud2:
    """Full-rate columns (after ``t``) as a ``sensor_msgs/PointCloud2`` of ``layout``."""
    stamp_ns, data = layout.pack(t_ns, *columns)
    msg = PointCloud2()
    msg.header = Header(stamp=stamp(stamp_ns), frame_id=frame_id)
    msg.height = 1
    msg.width = t_ns.size
    msg.fields = [PointField(name=n, offset=8 * i, datatype=PointField.FLOAT64, count=1)
                  for i, n in enumerate(layout.fields)]
    msg.is_bigendian = False
    msg.point_step = layout.point_step
    msg.row_step = layout.point_step * t_ns.size
    msg.is_dense = True
    msg.data = data
    return msg


def cloud_samples(msg: PointCloud2) -> dict[str, np.ndarray]:
    """Unpack :func:`samples_cloud`: ``t_ns`` (ns), ``t`` (s), and the SI sample fields."""
    out = unpack_samples(stamp_ns(msg.header.stamp),
                         msg.data, msg.width)
    out['t'] = out['t_ns'] * 1e-9
    return out


def wrench(t_ns: int, force_xyz: tuple[float, float, float], moment_x: float,
           frame_id: str = FRAME_ID) -> WrenchStamped:
    """Mesh force on the pinion (N) and its moment about the pinion axis (N*m)."""
    msg = WrenchStamped()
    msg.header = Header(stamp=stamp(t_ns), frame_id=frame_id)
    msg.wrench.force.x, msg.wrench.force.y, msg.wrench.force.z = (float(v) for v in force_xyz)
    msg.wrench.torque.x = float(moment_x)
    return msg


def per_sample(t_ns: int, dte: float, dte_rate: float, force: float,
               frame_id: str = FRAME_ID) -> Vector3Stamped:
    """One full-rate sample as a stamped vector (x: DTE m, y: DTE rate m/s, z: force N)."""
    msg = Vector3Stamped()
    msg.header = Header(stamp=stamp(t_ns), frame_id=frame_id)
    msg.vector.x, msg.vector.y, msg.vector.z = float(dte), float(dte_rate), float(force)
    return msg


def joint_state(t_ns: int, positions: tuple[float, float], velocities: tuple[float, float],
                efforts: tuple[float, float]) -> JointState:
    """Pinion and gear as joints: angle (rad), speed (rad/s), torque (N*m)."""
    msg = JointState()
    msg.header = Header(stamp=stamp(t_ns), frame_id='')
    msg.name = list(JOINT_NAMES)
    msg.position = [float(v) for v in positions]
    msg.velocity = [float(v) for v in velocities]
    msg.effort = [float(v) for v in efforts]
    return msg


LEVELS = {'OK': DiagnosticStatus.OK, 'WARN': DiagnosticStatus.WARN,
          'ERROR': DiagnosticStatus.ERROR}


def status(name: str, level: str, message: str, values: dict[str, object]) -> DiagnosticStatus:
    """A DiagnosticStatus with key/value pairs (values formatted as strings)."""
    return DiagnosticStatus(
        level=LEVELS[level], name=name, message=message, hardware_id='virtual_gear_pair',
        values=[KeyValue(key=k, value=f'{v:.6g}' if isinstance(v, float) else str(v))
                for k, v in values.items()])
