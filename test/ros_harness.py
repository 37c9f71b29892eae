"""In-process rclpy harness: sim_node and a probe node in their own context and executor,
driven by simulated time published on /clock, so every test is deterministic."""

from __future__ import annotations

import time

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray
from domains import domain
from geometry_msgs.msg import WrenchStamped
from rcl_interfaces.srv import SetParameters
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState, PointCloud2
from std_msgs.msg import Float64, String, UInt8
from std_srvs.srv import Trigger

from gear_dynamics.ros.messages import cloud_samples
from gear_dynamics.ros.sim_node import SimNode

DOMAIN_ID = domain(0)


class Harness:
    def __init__(self, overrides: dict | None = None, t0: float = 1000.0, namespace: str = ''):
        self.context = rclpy.Context()
        # A domain of this test process alone: concurrent test runs must not hear each other.
        rclpy.init(context=self.context, domain_id=DOMAIN_ID)
        params = [Parameter('use_sim_time', value=True)]
        params += [Parameter(k, value=v) for k, v in (overrides or {}).items()]
        # The probe shares the node's namespace, so relative names meet.
        try:
            self.node = SimNode(context=self.context, parameter_overrides=params,
                                namespace=namespace)
        except BaseException:          # a node that refuses to start: the context still ends
            self.context.try_shutdown()
            raise
        self.probe = rclpy.create_node('probe', context=self.context, namespace=namespace)
        fqn = self.node.get_fully_qualified_name()
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.executor.add_node(self.probe)
        qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
        self.clock_pub = self.probe.create_publisher(Clock, '/clock', 10)
        self.torque_pub = self.probe.create_publisher(Float64, 'torque_command', 10)
        self.speed_pub = self.probe.create_publisher(Float64, 'speed_command', 10)
        self.got = {k: [] for k in ('dte', 'p2p', 'force', 'impact', 'joints', 'samples', 'diag',
                                    'events')}
        for name, typ, topic in (('dte', Float64, 'dte'), ('p2p', Float64, 'dte_peak_to_peak'),
                                 ('events', String, f'{fqn}/events'),
                                 ('force', WrenchStamped, 'mesh_force'),
                                 ('impact', UInt8, 'impact_state'),
                                 ('joints', JointState, 'joint_states'),
                                 ('samples', PointCloud2, 'dte_samples'),
                                 ('diag', DiagnosticArray, '/diagnostics')):
            self.probe.create_subscription(typ, topic, self.got[name].append, qos)
        self.set_params_cli = self.probe.create_client(SetParameters, f'{fqn}/set_parameters')
        self.reset_cli = self.probe.create_client(Trigger, f'{fqn}/reset')
        self.now = t0
        self._wait_for_discovery()
        self.step(0.0)

    def _wait_for_discovery(self, timeout: float = 10.0):
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if (self.clock_pub.get_subscription_count()
                    and self.torque_pub.get_subscription_count()
                    and self.node.pubs['dte_samples'].get_subscription_count()):
                return
            self.executor.spin_once(timeout_sec=0.01)
        raise TimeoutError('nodes did not discover each other')

    def _publish_clock(self):
        ns = int(round(self.now * 1e9))
        self.clock_pub.publish(Clock(clock=Time(sec=ns // 10**9, nanosec=ns % 10**9)))

    def step(self, seconds: float, dt: float = 0.01):
        """Advance simulated time in ticks of dt, letting every callback run."""
        n = max(1, int(round(seconds / dt)))
        for _ in range(n):
            self.now += dt
            self._publish_clock()
            # The first tick only anchors the grid (it counts no tick): wait for the anchor.
            started = self.node.started
            target = self.node.stats.ticks + (1 if started else 0)
            end = time.monotonic() + 5.0
            while time.monotonic() < end:
                self.executor.spin_once(timeout_sec=0.005)
                if self.node.started and self.node.stats.ticks >= target and \
                        self.node.get_clock().now().nanoseconds >= int(self.now * 1e9) - 1000:
                    break
        self.drain()

    def drain(self, seconds: float = 0.05):
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.005)

    def wait_for(self, predicate, timeout: float = 5.0) -> bool:
        """Spin until predicate() holds (delivery through DDS takes a moment under load)."""
        end = time.monotonic() + timeout
        while not predicate():
            if time.monotonic() > end:
                return False
            self.executor.spin_once(timeout_sec=0.005)
        return True

    def send(self, pub, value: float):
        pub.publish(Float64(data=float(value)))
        self.drain()

    def call(self, client, request, timeout: float = 5.0):
        assert client.wait_for_service(timeout_sec=timeout)
        fut = client.call_async(request)
        end = time.monotonic() + timeout
        while not fut.done() and time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.01)
        return fut.result()

    def set_parameters(self, values: dict):
        req = SetParameters.Request(parameters=[
            Parameter(k, value=v).to_parameter_msg() for k, v in values.items()])
        return self.call(self.set_params_cli, req).results

    def samples(self):
        out = [cloud_samples(m) for m in self.got['samples']]
        return {k: __import__('numpy').concatenate([o[k] for o in out]) for k in out[0]}

    def close(self):
        self.executor.shutdown()
        self.node.destroy_node()
        self.probe.destroy_node()
        rclpy.shutdown(context=self.context)

