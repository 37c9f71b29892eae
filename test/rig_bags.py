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
        fields = [T['sensor_msgs/msg/PointField'](name=n, offset=8 * i, datatype=8, count=1)
                  for i, n in enumerate(('t', name))]
        for i in range(0, len(a_ns), ACCEL_BATCH):
            t, v = np.asarray(a_ns[i:i + ACCEL_BATCH]), np.asarray(values[i:i + ACCEL_BATCH])
            points = np.empty((t.size, 2), '<f8')
            points[:, 0] = (t - t[0]) * 1e-9
            points[:, 1] = v
            cloud = T['sensor_msgs/msg/PointCloud2'](
                header=header(t[0]), height=1, width=t.size, fields=fields, is_bigendian=False,
                point_step=16, row_step=16 * t.size,
                data=np.frombuffer(points.tobytes(), np.uint8), is_dense=True)
            messages.append((int(t[-1]) + LATENCY_NS['accel'], 'accel',
                             store.serialize_cdr(cloud, 'sensor_msgs/msg/PointCloud2')))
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
