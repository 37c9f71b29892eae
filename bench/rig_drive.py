#!/usr/bin/env python3
"""A rig's drive and shaft encoders for the benchmarks, on the wall clock, beside a sim_node.

The gear pair is a twin of its own (the real-time core, the default set, optionally khm1 10 %
down from ``--step-at`` s): it waits for the node's ``t0_ns`` on ``/diagnostics`` and starts
at the same sample 0 and operating point, so that both run the same mesh phase. Every 10 ms
it publishes the last 10 ms of a measured pinion speed (350 rad/s, +-3 % over 7 s, 0.3 rad/s of
noise) and torque (96.25 N*m, 1 N*m of noise) at 1 kHz, stamped when taken (``JointState`` on
``speed_measured``, ``WrenchStamped`` on ``torque_measured``), applies them to itself as the
node does (at their stamp plus ``inputs.delay``, ``--delay``: 20 ms unless told; they go out
10 ms at a time, so a node that takes them later than that applies them late), and
publishes what its two 2^20-count encoders read at 10 kHz (20 nm of noise), 30 ms behind, in
batches on ``/rig/encoders`` (``PointCloud2`` of ``t``, ``pinion``, ``gear``). Until SIGINT.
"""

from __future__ import annotations

import argparse
import math
import time

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import WrenchStamped
import numpy as np
import rclpy
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState, PointCloud2, PointField

from gear_dynamics.model.params import PhysicalParams
from gear_dynamics.realtime import VirtualGearPair
from gear_dynamics.realtime.inputs import InputConfig
from gear_dynamics.settings.fit_keys import with_values

COUNTS, NOISE, ZERO, ENC_STEP = 2 ** 20, 2e-8, 0.3, 2          # every 2nd 20 kHz sample
BEHIND_NS = 30_000_000
#: The node's inputs.delay to run with: the measurements go out every 10 ms, the oldest 10 ms
#: after it was taken, so a delay below that makes them late (acting after their sample).
DELAY = 0.02


def _stamp(msg, ns: int) -> None:
    msg.header.stamp.sec, msg.header.stamp.nanosec = ns // 10**9, ns % 10**9


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--step-at', type=float, default=0.0, help='s after the start (0: none)')
    ap.add_argument('--delay', type=float, default=DELAY,
                    help="the node's inputs.delay, s (the rig's twin applies them the same)")
    args = ap.parse_args()
    rclpy.init()
    node = rclpy.create_node('rig_drive')
    t0 = []

    def on_diag(msg):
        for s in msg.status:
            if s.name.endswith('gear model') and not t0:
                t0.extend(int(kv.value) for kv in s.values if kv.key == 't0_ns')
    node.create_subscription(DiagnosticArray, '/diagnostics', on_diag, 10)
    while rclpy.ok() and not t0:
        rclpy.spin_once(node, timeout_sec=0.1)
    qos = QoSProfile(depth=200, reliability=ReliabilityPolicy.BEST_EFFORT)
    speed_pub = node.create_publisher(JointState, 'speed_measured', qos)
    torque_pub = node.create_publisher(WrenchStamped, 'torque_measured', qos)
    enc_pub = node.create_publisher(PointCloud2, '/rig/encoders',
                                    QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE))
    phys = PhysicalParams()
    truth = VirtualGearPair(phys, 350.0, torque=96.25, inputs=InputConfig(delay=args.delay))
    truth.anchor(t0[0])
    fields = [PointField(name=k, offset=8 * i, datatype=8, count=1)
              for i, k in enumerate(('t', 'pinion', 'gear'))]
    rng = np.random.default_rng(2)
    g = phys.geometry
    q = 2 * math.pi / COUNTS
    start = time.time_ns()
    next_ms = start // 1_000_000 + 1
    stepped = False
    try:
        while rclpy.ok():
            now = time.time_ns()
            while next_ms * 1_000_000 <= now:
                st = next_ms * 1_000_000
                s = (st - start) * 1e-9
                w = 350.0 * (1 + 0.03 * math.sin(2 * math.pi * s / 7.0)) + 0.3 * rng.normal()
                tq = 96.25 + rng.normal()
                js = JointState(name=['pinion'], position=[0.0], velocity=[w], effort=[0.0])
                _stamp(js, st)
                wr = WrenchStamped()
                wr.wrench.torque.x = tq
                _stamp(wr, st)
                speed_pub.publish(js)
                torque_pub.publish(wr)
                truth.measure_speed(st, w)
                truth.measure_torque(st, tq)
                next_ms += 1
            if args.step_at and not stepped and (now - start) * 1e-9 >= args.step_at:
                truth.set_physical(with_values(phys, ['khm1'], [0.9 * phys.khm1]))
                stepped = True
            out = truth.advance_to_index(truth.grid.last_at_or_before_ns(now - BEHIND_NS),
                                         catch_up=False)
            if out.t_ns.size >= ENC_STEP:
                keep = slice(None, None, ENC_STEP)
                t_ns, te, ph = out.t_ns[keep], out.rotation_te[keep], out.mesh_phase[keep]
                theta = np.column_stack([ph / g.z1 + te / phys.rm1 + ZERO, ph / g.z2])
                theta[:, 0] += NOISE / phys.rm1 * rng.standard_normal(t_ns.size)
                angles = np.round(np.mod(theta, 2 * math.pi) / q) * q
                points = np.empty((t_ns.size, 3))
                points[:, 0] = (t_ns - t_ns[0]) * 1e-9
                points[:, 1:] = angles
                msg = PointCloud2(height=1, width=t_ns.size, fields=fields, is_bigendian=False,
                                  point_step=24, row_step=24 * t_ns.size, is_dense=True)
                msg.data = points.tobytes()
                _stamp(msg, int(t_ns[0]))
                enc_pub.publish(msg)
            rclpy.spin_once(node, timeout_sec=0.0)
            time.sleep(max(0.0, 0.01 - (time.time_ns() - now) * 1e-9))
    except KeyboardInterrupt:
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == '__main__':
    main()
