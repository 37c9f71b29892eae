"""The recording format and the offline tools without rclpy: the core writes a bag, reads it back.

Payloads are encoded with mcap-ros2-support's serializer from the schemas the writer stores, so
nothing here imports rclpy (the ROS glue is tested in test_recording.py).
"""

import os
import sys

import numpy as np
import pytest
import yaml

from gear_dynamics import bag, offline
from gear_dynamics.bag.writer import ChannelSpec, McapRecorder, message_definition
from gear_dynamics.model.params import PhysicalParams
from gear_dynamics.realtime import VirtualGearPair


@pytest.fixture
def no_rclpy(monkeypatch):
    monkeypatch.setitem(sys.modules, 'rclpy', None)       # any import of rclpy now fails


def encoder(type_name):
    from mcap_ros2._dynamic import serialize_dynamic
    return serialize_dynamic(type_name, message_definition(type_name))[type_name]


def test_core_writes_a_split_bag_that_the_offline_tools_read(tmp_path, no_rclpy):
    v = VirtualGearPair(PhysicalParams(), 392.7)
    rec = McapRecorder(str(tmp_path), {'package': 'gear_dynamics'}, split_size=40000,
                       chunk_size=8192)
    cloud = rec.channel(ChannelSpec('/dte_samples', 'sensor_msgs/msg/PointCloud2'))
    enc = encoder('sensor_msgs/msg/PointCloud2')
    fields = [{'name': n, 'offset': 8 * i, 'datatype': 8, 'count': 1}
              for i, n in enumerate(('t', 'dte', 'dte_rate', 'mesh_force'))]
    total = 0
    for k in range(1, 31):
        b = v.advance_to_index(200 * k)
        data = np.column_stack([(b.t_ns - b.t_ns[0]) * 1e-9, b.dte, b.dte_rate, b.mesh_force])
        msg = {'header': {'stamp': {'sec': int(b.t_ns[0]) // 10**9,
                                    'nanosec': int(b.t_ns[0]) % 10**9}, 'frame_id': 'gear_mesh'},
               'height': 1, 'width': b.t.size, 'fields': fields, 'is_bigendian': False,
               'point_step': 32, 'row_step': 32 * b.t.size,
               'data': data.astype('<f8').tobytes(), 'is_dense': True}
        rec.write(cloud, int(b.t_ns[0]), enc(msg))
        total += b.t.size
    rec.close()
    assert not rec.error, rec.error
    files = bag.bag_files(rec.bag)
    assert len(files) >= 2 and [os.path.basename(f) for f in files] == [
        f'{rec.name}_{i}.mcap' for i in range(len(files))]
    with open(os.path.join(rec.bag, 'metadata.yaml')) as f:
        info = yaml.safe_load(f)['rosbag2_bagfile_information']
    assert info['message_count'] == 30 and info['relative_file_paths'] == [
        os.path.basename(f) for f in files]
    got = bag.read(rec.bag)
    assert got.summary and not got.damage, got.damage
    s = got.samples()
    assert s['dte'].size == total and np.all(np.diff(s['t_ns']) == 50000)
    result = offline.analyze(got, 0.05)
    assert result['samples'] == total and len(result['windows']) == total // 1000
    # The bag without its metadata.yaml (a crash): still read, and reindex is named.
    os.remove(os.path.join(rec.bag, 'metadata.yaml'))
    again = bag.read(rec.bag)
    assert again.samples()['dte'].size == total
    assert 'ros2 bag reindex' in again.damage
