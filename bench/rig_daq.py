#!/usr/bin/env python3
"""A rig's DAQ bridge for the benchmarks: one accelerometer at 50 kHz and its tachometer.

Publishes, on the wall clock, a synthetic housing signal (the mesh order with a tooth's
modulation, noise) in batches of 10 ms (``sensor_msgs/PointCloud2``, float64 ``t`` and
``housing``, the node's layout) on ``/rig/daq``, and one ``sensor_msgs/TimeReference`` a pulse
of a 10-per-rev tachometer of the pinion at 350 rad/s (2 us of jitter) on ``/rig/tach``, best
effort, until SIGINT.
"""

import math
import time

import numpy as np
import rclpy
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import PointCloud2, PointField, TimeReference

RATE, BATCH, SPEED, Z1, PER_REV = 50000.0, 500, 350.0, 36, 10


def _stamp(msg, ns: int) -> None:
    msg.header.stamp.sec, msg.header.stamp.nanosec = ns // 10**9, ns % 10**9


def main() -> None:
    rclpy.init()
    node = rclpy.create_node('rig_daq')
    qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.BEST_EFFORT)
    daq = node.create_publisher(PointCloud2, '/rig/daq', qos)
    tach = node.create_publisher(TimeReference, '/rig/tach', qos)
    fields = [PointField(name=k, offset=8 * i, datatype=8, count=1)
              for i, k in enumerate(('t', 'housing'))]
    rng = np.random.default_rng(1)
    t0 = time.time_ns()
    k_next, i = 1, 0
    try:
        while rclpy.ok():
            t = (i + np.arange(BATCH)) / RATE
            theta = SPEED * t
            tooth = np.exp(-0.5 * ((np.mod(theta, 2 * np.pi) - 1.2) / 0.08) ** 2)
            x = 100 * np.cos(Z1 * theta) * (1 + 0.2 * tooth) + 2 * rng.standard_normal(BATCH)
            points = np.empty((BATCH, 2))
            points[:, 0], points[:, 1] = t - t[0], x
            msg = PointCloud2(height=1, width=BATCH, fields=fields, is_bigendian=False,
                              point_step=16, row_step=16 * BATCH, is_dense=True)
            msg.data = points.tobytes()
            _stamp(msg, t0 + int(t[0] * 1e9))
            last = int(theta[-1] / (2 * math.pi / PER_REV))
            for k in range(k_next, last + 1):
                pulse = TimeReference()
                at = 2 * math.pi * k / PER_REV / SPEED + rng.normal(0.0, 2e-6)
                _stamp(pulse, t0 + int(at * 1e9))
                tach.publish(pulse)
            k_next = last + 1
            daq.publish(msg)
            i += BATCH
            ahead = t0 + int(i / RATE * 1e9) - time.time_ns()
            if ahead > 0:
                time.sleep(ahead * 1e-9)
    except KeyboardInterrupt:
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == '__main__':
    main()
