"""A node beside a rig runs for days: what it keeps must not grow with run time.

sim_node is driven in-process, on simulated time set directly on its clock (no DDS, no
executor), with stamped speed and torque measurements at 1 kHz each and recording on: the fast
version of a day of endurance testing. bench/bench_node_memory.py runs the real node process for
ten minutes and reports its resident memory.
"""

import gc

from domains import domain  # noqa: E402
import pytest

pytest.importorskip('rclpy')

from builtin_interfaces.msg import Time  # noqa: E402
from geometry_msgs.msg import WrenchStamped  # noqa: E402
import rclpy  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rclpy.time import Time as RclTime  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402

from gear_dynamics.realtime import measured  # noqa: E402
from gear_dynamics.ros.sim_node import EVENT_LOG_LENGTH, SimNode  # noqa: E402

pytestmark = pytest.mark.ros

T0_NS = 1_000 * 10**9


def _measurements(t_ns: int) -> tuple[JointState, WrenchStamped]:
    stamp = Time(sec=t_ns // 10**9, nanosec=t_ns % 10**9)
    js = JointState(name=['pinion'], velocity=[392.7 + 5.0 * ((t_ns // 10**6) % 7)])
    js.header.stamp = stamp
    w = WrenchStamped()
    w.header.stamp = stamp
    w.wrench.torque.x = 96.25 + (t_ns // 10**6) % 5
    return js, w


class _Rig:
    """sim_node on a clock this test sets, fed 1 kHz measurements of both inputs."""

    def __init__(self, tmp_path):
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain(30))
        params = {'use_sim_time': True, 'inputs.speed_source': 'joint_state',
                  'inputs.torque_source': 'wrench', 'record.enabled': True,
                  'record.path': str(tmp_path), 'record.per_sample': False,
                  'record.split_size': 4 << 20}
        self.node = SimNode(context=self.context, parameter_overrides=[
            Parameter(k, value=v) for k, v in params.items()])
        self.clock = self.node.get_clock()
        self.now_ns = T0_NS
        self._set_clock()
        self.node._tick()                  # the first tick anchors the grid, starts recording

    def _set_clock(self):
        self.clock.set_ros_time_override(RclTime(nanoseconds=self.now_ns))

    def run(self, seconds: float):
        """``seconds`` of simulated time: a 100 Hz tick, ten measurements of each between."""
        for _ in range(int(round(seconds * 100))):
            for _ in range(10):
                self.now_ns += 10**6
                js, w = _measurements(self.now_ns)
                self.node._on_measured('speed', js)
                self.node._on_measured('torque', w)
            self._set_clock()
            self.node._tick()

    def close(self):
        self.node.destroy_node()
        rclpy.shutdown(context=self.context)


def _objects() -> int:
    gc.collect()
    return len(gc.get_objects())


def test_measured_inputs_for_a_long_run_keep_a_bounded_number_of_objects(tmp_path):
    rig = _Rig(tmp_path)
    try:
        rig.run(5.0)                       # warm: every cache and buffer has its size
        before = _objects()
        rig.run(25.0)                      # 25 000 measurements of each input
        grown = _objects() - before
        node = rig.node
        assert node.sim.speed_input.received == node.sim.torque_input.received == 30_000
        assert node.sim.speed_input.late == node.sim.torque_input.late == 0
        assert len(node.event_log) == EVENT_LOG_LENGTH
        assert node.recorder is not None and node.recorder.core.ok
        assert len(node.recorder.core.stats.files) > 1          # split files come and go
        # Before the event log was bounded, 50 000 events (and their dicts) stayed here.
        assert grown < 2000, grown
    finally:
        rig.close()


def test_measurements_far_ahead_of_a_stopped_clock_are_refused_not_queued(tmp_path,
                                                                          monkeypatch):
    monkeypatch.setattr(measured, 'PENDING_MAX', 50)
    rig = _Rig(tmp_path)
    try:
        node = rig.node
        for i in range(1, 201):           # the clock stands still: none of them comes due
            js, w = _measurements(T0_NS + i * 10**8)
            node._on_measured('speed', js)
            node._on_measured('torque', w)
        assert node.sim.pending_measurements == (50, 50)
        assert node.rejected['speed_measured'] == node.rejected['torque_measured'] == 150
        # The clock moves on by 30 s: the model skips ahead (beyond limits.max_lag), and the
        # queued measurements, all in the past now, apply at the next samples, late.
        for step_ns in (30 * 10**9, 10**7, 10**7):
            rig.now_ns += step_ns
            rig._set_clock()
            node._tick()
        assert node.sim.pending_measurements == (0, 0)
        assert node.sim.torque_input.late == 50 and node.sim.torque == pytest.approx(
            _measurements(T0_NS + 50 * 10**8)[1].wrench.torque.x)
    finally:
        rig.close()
