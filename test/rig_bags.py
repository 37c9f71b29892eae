"""A rig's own bags, written by rosbags' Writer (another rosbag2 writer than the project's).

What a test rig records with its own tools: a drive's ``sensor_msgs/JointState`` (measured
speed), a torque flange's ``geometry_msgs/WrenchStamped`` and, optionally, two encoders'
angles in one ``sensor_msgs/JointState`` and an accelerometer's samples in batches
(``sensor_msgs/PointCloud2``, float64 fields ``t`` and the channel); every message stamped at
the measurement and logged a little later, on the rig's own topic names. No topic of
sim_node, no gear_dynamics metadata.
"""

from __future__ import annotations

import pathlib

import numpy as np

#: Log time behind the stamp of each kind of message (transport), ns.
LATENCY_NS = {'speed': 200_000, 'torque': 300_000, 'encoders': 150_000, 'accel': 100_000}
SPEED_TOPIC, TORQUE_TOPIC, ENCODER_TOPIC = '/drive/joint_states', '/flange/wrench', '/rig/encoders'
ACCEL_TOPIC = '/rig/accel'
#: Samples per accelerometer batch message (a DAQ's buffer: 10 ms at 20 kHz).
ACCEL_BATCH = 200


def write_rig_bag(path, t_ns, speed, torque, *, encoders=None, storage='sqlite3',
                  joint='pinion', accel=None):
    """Write a rig bag at ``path``.

    ``t_ns``: stamps of the speed and torque measurements (int ns); ``speed`` (rad/s of
    ``joint``) and ``torque`` (N*m) at them. ``encoders``: (stamps ns, angles (n, 2) rad of the
    joints ``pinion`` and ``gear``), or None. ``accel``: (stamps ns, values, channel name): an
    accelerometer's samples, :data:`ACCEL_BATCH` a message, or None. ``storage``: 'sqlite3' or
    'mcap'.
    """
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import get_typestore, Stores
    store = get_typestore(Stores.ROS2_JAZZY)
    T = store.types
    plugin = StoragePlugin.SQLITE3 if storage == 'sqlite3' else StoragePlugin.MCAP

    def header(t):
        stamp = T['builtin_interfaces/msg/Time'](sec=int(t) // 10**9, nanosec=int(t) % 10**9)
        return T['std_msgs/msg/Header'](stamp=stamp, frame_id='')

    def joint_state(t, names, position, velocity):
        n = len(names)
        return store.serialize_cdr(T['sensor_msgs/msg/JointState'](
            header=header(t), name=list(names), position=np.asarray(position, float),
            velocity=np.asarray(velocity, float), effort=np.zeros(n)),
            'sensor_msgs/msg/JointState')

    v3 = T['geometry_msgs/msg/Vector3']
    messages = []
    for t, w, q in zip(t_ns, speed, torque):
        messages.append((int(t) + LATENCY_NS['speed'], 'speed',
                         joint_state(t, [joint], [0.0], [w])))
        wrench = T['geometry_msgs/msg/Wrench'](force=v3(x=0.0, y=0.0, z=0.0),
                                               torque=v3(x=float(q), y=0.0, z=0.0))
        messages.append((int(t) + LATENCY_NS['torque'], 'torque', store.serialize_cdr(
            T['geometry_msgs/msg/WrenchStamped'](header=header(t), wrench=wrench),
            'geometry_msgs/msg/WrenchStamped')))
    if encoders is not None:
        for t, a in zip(*encoders):
            messages.append((int(t) + LATENCY_NS['encoders'], 'encoders',
                             joint_state(t, ['pinion', 'gear'], a, [0.0, 0.0])))
    if accel is not None:
        a_ns, values, name = accel
        messages += _batches(store, header, a_ns, values, name, ACCEL_BATCH, 'accel')
    messages.sort(key=lambda m: m[0])
    with Writer(pathlib.Path(path), version=9, storage_plugin=plugin) as w:
        conns = {'speed': w.add_connection(SPEED_TOPIC, 'sensor_msgs/msg/JointState',
                                           typestore=store),
                 'torque': w.add_connection(TORQUE_TOPIC, 'geometry_msgs/msg/WrenchStamped',
                                            typestore=store)}
        if encoders is not None:
            conns['encoders'] = w.add_connection(ENCODER_TOPIC, 'sensor_msgs/msg/JointState',
                                                 typestore=store)
        if accel is not None:
            conns['accel'] = w.add_connection(ACCEL_TOPIC, 'sensor_msgs/msg/PointCloud2',
                                              typestore=store)
        for log, kind, data in messages:
            w.write(conns[kind], log, data)


def _rosbags(storage):
    """rosbags' Writer, the Jazzy type store and its types, the storage plugin, and the
    builders of a stamp and a header (frame ``rig``) at int ns."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import get_typestore, Stores
    store = get_typestore(Stores.ROS2_JAZZY)
    T = store.types
    plugin = StoragePlugin.SQLITE3 if storage == 'sqlite3' else StoragePlugin.MCAP

    def stamp(t):
        return T['builtin_interfaces/msg/Time'](sec=int(t) // 10**9, nanosec=int(t) % 10**9)

    def header(t):
        return T['std_msgs/msg/Header'](stamp=stamp(t), frame_id='rig')

    return Writer, store, T, plugin, stamp, header


def _batches(store, header, t_ns, values, channel, size, kind):
    """(log ns, kind, CDR) of ``values`` at ``t_ns`` in PointCloud2 batches of ``size``: float64
    fields ``t`` (s from the batch's stamp, its first sample's) and ``channel``."""
    T = store.types
    fields = [T['sensor_msgs/msg/PointField'](name=n, offset=8 * i, datatype=8, count=1)
              for i, n in enumerate(('t', channel))]
    out = []
    for i in range(0, len(t_ns), size):
        t = np.asarray(t_ns[i:i + size])
        points = np.empty((t.size, 2), '<f8')
        points[:, 0] = (t - t[0]) * 1e-9
        points[:, 1] = values[i:i + size]
        cloud = T['sensor_msgs/msg/PointCloud2'](
            header=header(t[0]), height=1, width=t.size, fields=fields, is_bigendian=False,
            point_step=16, row_step=16 * t.size,
            data=np.frombuffer(points.tobytes(), np.uint8), is_dense=True)
        out.append((int(t[-1]) + LATENCY_NS['accel'], kind,
                    store.serialize_cdr(cloud, 'sensor_msgs/msg/PointCloud2')))
    return out


#: The topics of :func:`write_mixed_rig_bag`: a rig's signals in the types rigs publish them.
MIXED_TOPICS = {
    '/drive/joint_states': 'sensor_msgs/msg/JointState',
    '/rig/speed': 'std_msgs/msg/Float64',
    '/flange/wrench': 'geometry_msgs/msg/WrenchStamped',
    '/rig/torque': 'std_msgs/msg/Float64',
    '/rig/imu': 'sensor_msgs/msg/Imu',
    '/rig/accel': 'geometry_msgs/msg/AccelStamped',
    '/rig/tach': 'sensor_msgs/msg/TimeReference',
}


def write_mixed_rig_bag(path, t_ns, speed, torque, *, storage='mcap', joint='pinion',
                        accel_ns=None, accel=None, pulses_ns=()):
    """A rig bag of every common type: what a new user's rig records, and nothing of the node.

    At each of ``t_ns``: ``speed`` (rad/s) as a JointState of ``joint`` and as a Float64, the
    ``torque`` (N*m) as a WrenchStamped and as a Float64; at each of ``accel_ns`` the
    acceleration ``accel`` (m/s^2) as an Imu (``linear_acceleration.x``) and an AccelStamped
    (``accel.linear.x``); a TimeReference per tachometer pulse at ``pulses_ns``.
    """
    Writer, store, T, plugin, stamp, header = _rosbags(storage)

    def v3(x=0.0):
        return T['geometry_msgs/msg/Vector3'](x=float(x), y=0.0, z=0.0)

    def ser(msg, topic):
        return store.serialize_cdr(msg, MIXED_TOPICS[topic])

    quat = T['geometry_msgs/msg/Quaternion'](x=0.0, y=0.0, z=0.0, w=1.0)
    cov = np.zeros(9)
    messages = []
    for t, w, q in zip(t_ns, speed, torque):
        t = int(t)
        messages += [
            (t + LATENCY_NS['speed'], '/drive/joint_states', ser(T['sensor_msgs/msg/JointState'](
                header=header(t), name=[joint], position=np.zeros(1),
                velocity=np.array([float(w)]), effort=np.zeros(1)), '/drive/joint_states')),
            (t + LATENCY_NS['speed'], '/rig/speed',
             ser(T['std_msgs/msg/Float64'](data=float(w)), '/rig/speed')),
            (t + LATENCY_NS['torque'], '/flange/wrench', ser(T['geometry_msgs/msg/WrenchStamped'](
                header=header(t), wrench=T['geometry_msgs/msg/Wrench'](force=v3(),
                                                                       torque=v3(q))),
                '/flange/wrench')),
            (t + LATENCY_NS['torque'], '/rig/torque',
             ser(T['std_msgs/msg/Float64'](data=float(q)), '/rig/torque'))]
    for t, a in zip(() if accel_ns is None else accel_ns, () if accel is None else accel):
        t = int(t)
        messages += [
            (t + LATENCY_NS['accel'], '/rig/imu', ser(T['sensor_msgs/msg/Imu'](
                header=header(t), orientation=quat, orientation_covariance=cov,
                angular_velocity=v3(), angular_velocity_covariance=cov,
                linear_acceleration=v3(a), linear_acceleration_covariance=cov), '/rig/imu')),
            (t + LATENCY_NS['accel'], '/rig/accel', ser(T['geometry_msgs/msg/AccelStamped'](
                header=header(t), accel=T['geometry_msgs/msg/Accel'](linear=v3(a),
                                                                     angular=v3())),
                '/rig/accel'))]
    for t in pulses_ns:
        t = int(t)
        messages.append((t + LATENCY_NS['encoders'], '/rig/tach',
                         ser(T['sensor_msgs/msg/TimeReference'](
                             header=header(t), time_ref=stamp(t), source='tach'), '/rig/tach')))
    messages.sort(key=lambda m: m[0])
    with Writer(pathlib.Path(path), version=9, storage_plugin=plugin) as w:
        conns = {topic: w.add_connection(topic, kind, typestore=store)
                 for topic, kind in MIXED_TOPICS.items()}
        for log, topic, data in messages:
            w.write(conns[topic], log, data)


#: The topics of :func:`write_condition_bag`: a rig watched for its gears' condition.
CONDITION_TOPICS = {'imu': ('/rig/imu', 'sensor_msgs/msg/Imu'),
                    'batch': ('/rig/daq', 'sensor_msgs/msg/PointCloud2'),
                    'tach': ('/rig/tach', 'sensor_msgs/msg/TimeReference'),
                    'speed': ('/drive/joint_states', 'sensor_msgs/msg/JointState'),
                    'torque': ('/flange/wrench', 'geometry_msgs/msg/WrenchStamped')}
#: Samples per batch of :func:`write_condition_bag` (a DAQ's buffer: 10 ms at 40 kHz).
CONDITION_BATCH = 400


def write_condition_bag(path, accel_ns, accel, pulses_ns, *, form='batch', storage='mcap',
                        channel='housing', encoder=None, torque=None):
    """A rig's condition-monitoring bag: its accelerometer, its tachometer, its drive.

    ``accel`` (m/s^2) at ``accel_ns`` as one ``sensor_msgs/Imu`` a sample
    (``linear_acceleration.z``, ``form='imu'``) or in batches of :data:`CONDITION_BATCH`
    (``PointCloud2``, float64 ``t`` and ``channel``); one ``TimeReference`` a pulse at
    ``pulses_ns``; ``encoder``: (stamps ns, angle rad, speed rad/s) of the pinion as a
    JointState (position, velocity), or None; ``torque``: (stamps ns, N*m) as a
    WrenchStamped, or None.
    """
    Writer, store, T, plugin, stamp, header = _rosbags(storage)

    def v3(x=0.0, z=0.0):
        return T['geometry_msgs/msg/Vector3'](x=float(x), y=0.0, z=float(z))

    kinds = {'tach', form} | ({'speed'} if encoder is not None else set()) | (
        {'torque'} if torque is not None else set())
    messages = []
    if form == 'imu':
        quat = T['geometry_msgs/msg/Quaternion'](x=0.0, y=0.0, z=0.0, w=1.0)
        cov = np.zeros(9)
        for t, a in zip(accel_ns, accel):
            messages.append((int(t) + LATENCY_NS['accel'], 'imu', store.serialize_cdr(
                T['sensor_msgs/msg/Imu'](
                    header=header(t), orientation=quat, orientation_covariance=cov,
                    angular_velocity=v3(), angular_velocity_covariance=cov,
                    linear_acceleration=v3(z=a), linear_acceleration_covariance=cov),
                'sensor_msgs/msg/Imu')))
    else:
        messages += _batches(store, header, accel_ns, accel, channel, CONDITION_BATCH, 'batch')
    for t in pulses_ns:
        messages.append((int(t) + LATENCY_NS['encoders'], 'tach', store.serialize_cdr(
            T['sensor_msgs/msg/TimeReference'](header=header(t), time_ref=stamp(t),
                                               source='tach'),
            'sensor_msgs/msg/TimeReference')))
    for t, a, w in zip(*(encoder if encoder is not None else ((), (), ()))):
        messages.append((int(t) + LATENCY_NS['speed'], 'speed', store.serialize_cdr(
            T['sensor_msgs/msg/JointState'](header=header(t), name=['pinion'],
                                            position=np.array([float(a)]),
                                            velocity=np.array([float(w)]), effort=np.zeros(1)),
            'sensor_msgs/msg/JointState')))
    for t, q in zip(*(torque if torque is not None else ((), ()))):
        messages.append((int(t) + LATENCY_NS['torque'], 'torque', store.serialize_cdr(
            T['geometry_msgs/msg/WrenchStamped'](header=header(t), wrench=T[
                'geometry_msgs/msg/Wrench'](force=v3(), torque=v3(q))),
            'geometry_msgs/msg/WrenchStamped')))
    messages.sort(key=lambda m: m[0])
    with Writer(pathlib.Path(path), version=9, storage_plugin=plugin) as w:
        conns = {k: w.add_connection(*CONDITION_TOPICS[k], typestore=store) for k in kinds}
        for log, kind, data in messages:
            w.write(conns[kind], log, data)
