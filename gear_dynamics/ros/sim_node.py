"""sim_node: the gear pair as a real-time ROS 2 virtual sensor.

Thin glue: messages, parameters, timers and services in; :class:`VirtualGearPair` calls out. Topics
and parameters are listed in the README; units are SI (REP 103).
"""

from __future__ import annotations

from dataclasses import dataclass
import math
import signal
import sys
import time

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Vector3Stamped, WrenchStamped
import numpy as np
from rcl_interfaces.msg import SetParametersResult
import rclpy
from rclpy.exceptions import ParameterNotDeclaredException
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from sensor_msgs.msg import JointState, PointCloud2
from std_msgs.msg import Float64, Header, UInt8
from std_srvs.srv import SetBool, Trigger

from gear_dynamics import __version__
from gear_dynamics.params import ParameterError
from gear_dynamics.realtime import Batch, check_step, VirtualGearPair
from gear_dynamics.recording import COMPRESSIONS, McapRecorder
from gear_dynamics.ros import messages as M
from gear_dynamics.ros.parameters import (
    config_from,
    declarations,
    GEAR_PREFIX,
    physical_from,
    physical_to,
    preset_physical,
)
from gear_dynamics.ros.recorder import metadata, NodeRecorder

# Outputs: reliable, keep the last 10 (what `ros2 topic echo` and rosbag2 expect by default).
OUTPUT_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                        reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.VOLATILE)
# Sample batches: a deeper queue, so a slow subscriber does not lose samples to a short burst.
SAMPLES_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                         reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.VOLATILE)
COMMAND_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                         reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.VOLATILE)


@dataclass
class TickStats:
    """Timing counters of the timer callback since start, and since the last diagnostics."""

    ticks: int = 0
    missed_deadlines: int = 0
    skips: int = 0
    clock_jumps: int = 0
    compute_sum: float = 0.0
    compute_max: float = 0.0
    interval_ticks: int = 0
    interval_sim: float = 0.0
    interval_wall_start: float = 0.0
    interval_resets: int = 0
    interval_missed: int = 0
    interval_rejected: int = 0
    lag: float = 0.0


class SimNode(Node):
    """Steps the gear model in real time and publishes DTE, mesh force and impact state."""

    def __init__(self, **kwargs) -> None:  # noqa: ANN003 - forwarded to Node
        super().__init__('sim_node', **kwargs)
        decls = declarations()
        for name, default, descriptor in decls:
            self.declare_parameter(name, default, descriptor)
        self._names = [d[0] for d in decls]
        values = self._values()
        speed = values['operating_point.speed']
        torque = values['operating_point.torque']
        if values['preset.name']:
            phys = preset_physical(values['preset.name'], values['preset.omega_n'])
            speed = phys.scaling.pinion_speed(values['preset.omega_h'])
            torque = phys.T1m
            self.set_parameters([Parameter(k, value=v) for k, v in physical_to(phys).items()] + [
                Parameter('operating_point.speed', value=speed),
                Parameter('operating_point.torque', value=torque)])
            self.get_logger().info(f"preset {values['preset.name']}: omega_n = "
                                   f"{values['preset.omega_n']:g} rad/s, gear.* set from it")
            values = self._values()
        self._period = 1.0 / values['rates.publish_rate']
        self._max_lag = values['limits.max_lag']
        self._per_sample = bool(values['full_rate.per_sample_topic'])
        cfg = config_from(values)
        phys = physical_from(values)
        self.sim = VirtualGearPair(phys, speed, cfg)
        self.sim.command_torque(torque)
        self.sim.reset()
        self.rejected = {'torque_command': 0, 'speed_command': 0, 'parameters': 0}
        # Accepted commands with the sample index they take effect at: replaying them on a
        # VirtualGearPair reproduces the run exactly.
        self.command_log: list[tuple[int, str, float]] = []
        self.stats = TickStats(interval_wall_start=time.monotonic())
        self._started = False
        self._t0_ns = 0                  # integer-ns origin of the sample grid
        self._ns_per_sample = 1e9 / cfg.sample_rate
        self.recorder: NodeRecorder | None = None
        self._record_wanted = bool(values['record.enabled'])

        self.pub_dte = self.create_publisher(Float64, 'dte', OUTPUT_QOS)
        self.pub_force = self.create_publisher(WrenchStamped, 'mesh_force', OUTPUT_QOS)
        self.pub_impact = self.create_publisher(UInt8, 'impact_state', OUTPUT_QOS)
        self.pub_joints = self.create_publisher(JointState, 'joint_states', OUTPUT_QOS)
        self.pub_samples = self.create_publisher(PointCloud2, 'dte_samples', SAMPLES_QOS)
        self.pub_full = (self.create_publisher(Vector3Stamped, 'dte_full', SAMPLES_QOS)
                         if self._per_sample else None)
        self.pub_diag = self.create_publisher(DiagnosticArray, '/diagnostics', OUTPUT_QOS)
        self._command_topics = {}
        for kind in ('torque', 'speed'):
            sub = self.create_subscription(Float64, f'{kind}_command',
                                           lambda msg, k=kind: self._on_command(k, msg),
                                           COMMAND_QOS)
            self._command_topics[kind] = sub
        self.create_service(Trigger, '~/reset', self._on_reset)
        self.create_service(SetBool, '~/set_recording', self._on_set_recording)
        self.add_on_set_parameters_callback(self._validate_parameters)
        self.add_post_set_parameters_callback(self._apply_parameters)
        self.create_timer(self._period, self._tick)
        self.create_timer(1.0 / values['rates.diagnostics_rate'], self._publish_diagnostics)
        self.get_logger().info(
            f'gear_dynamics {__version__}: {cfg.sample_rate:g} Hz samples, {cfg.substeps} '
            f'steps each, publishing at {1 / self._period:g} Hz; omega_n = '
            f'{self.sim.scaling.omega_n:.1f} rad/s, pinion {speed:g} rad/s, {torque:g} N*m')

    # ---------------------------------------------------------------- inputs

    def _values(self) -> dict:
        return {n: self.get_parameter(n).value for n in self._names}

    def _reject(self, source: str, value: object, reason: str) -> None:
        self.rejected[source] += 1
        self.stats.interval_rejected += 1
        self.get_logger().warning(f'rejected {source} {value!r}: {reason}',
                                  throttle_duration_sec=1.0)

    def _on_command(self, kind: str, msg: Float64) -> None:
        apply = self.sim.command_torque if kind == 'torque' else self.sim.command_speed
        try:
            apply(msg.data)
        except ParameterError as e:
            self._reject(f'{kind}_command', msg.data, e.allowed)
        else:
            index = self.sim.sample_index
            self.command_log.append((index, kind, float(msg.data)))
            if self.recorder is not None:
                self.recorder.write(f'{kind}_command', msg, self._sample_ns(index),
                                    self.get_clock().now().nanoseconds)

    # ---------------------------------------------------------------- recording

    def _sample_ns(self, index: int | np.ndarray):
        """Exact time of sample ``index``, integer ns on the node clock."""
        return self._t0_ns + np.round(np.asarray(index) * self._ns_per_sample).astype(np.int64)

    def start_recording(self) -> str:
        """Open a new MCAP file; returns its path ('' and an ERROR diagnostic on failure)."""
        if self.recorder is not None:
            return self.recorder.core.path
        v = self._values()
        try:
            core = McapRecorder(v['record.path'], metadata(self.get_fully_qualified_name(),
                                                           self.sim, int(self._t0_ns)),
                                compression=v['record.compression'],
                                chunk_size=v['record.chunk_size'],
                                split_size=v['record.split_size'],
                                split_duration=v['record.split_duration'])
        except ValueError as e:
            self._record_error = str(e)
            return ''
        pubs = {key: (pub.topic_name, pub.msg_type, pub.qos_profile.depth)
                for key, pub in self._recorded_publishers().items()}
        full = self.resolve_topic_name('dte_full') if v['record.per_sample'] else None
        self.recorder = NodeRecorder(core, pubs, full)
        if not core.ok:
            self.get_logger().error(f'recording failed: {core.error}')
        else:
            self.get_logger().info(f'recording to {core.path}')
        return core.path

    def stop_recording(self) -> None:
        """Finish the MCAP file (summary and index written)."""
        if self.recorder is not None:
            self.recorder.close()
            self.get_logger().info(f'recording finished: {self.recorder.core.path} '
                                   f'({self.recorder.core.stats.messages} messages)')
            self.recorder = None

    def _recorded_publishers(self) -> dict:
        pubs = {'dte': self.pub_dte, 'mesh_force': self.pub_force,
                'impact_state': self.pub_impact, 'joint_states': self.pub_joints,
                'dte_samples': self.pub_samples, 'diagnostics': self.pub_diag,
                'torque_command': self._command_topics['torque'],
                'speed_command': self._command_topics['speed']}
        return pubs

    def _on_set_recording(self, request: SetBool.Request,
                          response: SetBool.Response) -> SetBool.Response:
        if request.data:
            self._record_wanted = True
            path = self.start_recording() if self._started else ''
            ok = bool(path) and self.recorder is not None and self.recorder.core.ok
            response.success = ok or not self._started
            response.message = path if ok else (
                'starts with the clock' if not self._started else
                f'recording failed: {self.recorder.core.error if self.recorder else ""}')
        else:
            self._record_wanted = False
            path = self.recorder.core.path if self.recorder else ''
            self.stop_recording()
            response.success = True
            response.message = f'stopped: {path}' if path else 'was not recording'
        return response

    def destroy_node(self) -> None:
        """Finish the recording, then destroy the node."""
        self.stop_recording()
        super().destroy_node()

    def _on_reset(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        self.sim.reset()
        response.success = True
        response.message = (f'reset to the static equilibrium at {self.sim.speed_target:g} rad/s, '
                            f'{self.sim.torque_target:g} N*m')
        return response

    def _validate_parameters(self, params: list[Parameter]) -> SetParametersResult:
        values = self._values()
        values.update({p.name: p.value for p in params})
        try:
            cfg = config_from(values)
            if any(p.name.startswith(GEAR_PREFIX) for p in params):
                check_step(physical_from(values), cfg)
            cfg_torque = values['operating_point.torque']
            if abs(cfg_torque) > cfg.torque_limit:
                raise ParameterError('operating_point.torque', cfg_torque,
                                     f'|torque| <= limits.torque_max = {cfg.torque_limit:g}')
            if values['record.compression'] not in COMPRESSIONS:
                raise ParameterError('record.compression', values['record.compression'],
                                     'one of ' + ', '.join(COMPRESSIONS))
            speed = values['operating_point.speed']
            if not cfg.speed_min <= speed <= cfg.speed_max:
                raise ParameterError('operating_point.speed', speed,
                                     f'within [{cfg.speed_min:g}, {cfg.speed_max:g}] rad/s')
        except (ParameterError, TypeError, ValueError) as e:
            return SetParametersResult(successful=False, reason=str(e))
        return SetParametersResult(successful=True)

    def set_parameters_atomically(self, parameter_list: list[Parameter]) -> SetParametersResult:
        """Count every refused change (range, read-only, type, undeclared, or our checks).

        The parameter services call this; rclpy refuses descriptor violations before the
        on-set callback runs, so the count lives here.
        """
        try:
            result = super().set_parameters_atomically(parameter_list)
        except ParameterNotDeclaredException:
            self._count_rejected_parameter()
            raise
        if not result.successful:
            self._count_rejected_parameter()
            self.get_logger().warning(f'refused parameters: {result.reason}',
                                      throttle_duration_sec=1.0)
        return result

    def _count_rejected_parameter(self) -> None:
        self.rejected['parameters'] += 1
        self.stats.interval_rejected += 1

    def _apply_parameters(self, params: list[Parameter]) -> None:
        values = self._values()
        names = {p.name for p in params}
        self._max_lag = values['limits.max_lag']
        self.sim.config = config_from(values)
        if any(n.startswith(GEAR_PREFIX) for n in names):
            self.sim.set_physical(physical_from(values))
        if 'operating_point.torque' in names:
            self.sim.command_torque(values['operating_point.torque'])
        if 'operating_point.speed' in names:
            self.sim.command_speed(values['operating_point.speed'])
        if 'record.enabled' in names:
            self._record_wanted = bool(values['record.enabled'])
            if not self._record_wanted:
                self.stop_recording()
            elif self._started:
                self.start_recording()

    # ---------------------------------------------------------------- the real-time loop

    def _tick(self) -> None:
        wall = time.perf_counter()
        now_ns = self.get_clock().now().nanoseconds
        now = now_ns * 1e-9
        st = self.stats
        if not self._started:
            self._anchor(now_ns)
            self._started = True
            if self._record_wanted:
                self.start_recording()
            return
        if now < self.sim.time - self._period:
            # The clock went back (a bag or simulator restarted): re-anchor the time grid.
            st.clock_jumps += 1
            self._anchor(now_ns)
            return
        if now - self.sim.time > self._max_lag:
            st.skips += 1
            self._t0_ns += int(round(self.sim.skip_to(now) * self._ns_per_sample))
        sim_before = self.sim.time
        batch = self.sim.advance_to(now)
        self._publish(batch)
        st.ticks += 1
        st.interval_ticks += 1
        st.interval_sim += self.sim.time - sim_before
        st.lag = batch.lag
        if batch.reset:
            st.interval_resets += 1
            self.get_logger().error(f'integrator reset: {self.sim.health.last_reset_reason}',
                                    throttle_duration_sec=1.0)
        compute = time.perf_counter() - wall
        st.compute_sum += compute
        st.compute_max = max(st.compute_max, compute)
        # A deadline is missed when the model ends a tick more than one timer period behind the
        # clock (wall-clock compute time is reported apart: under use_sim_time it is no measure).
        if batch.lag > self._period:
            st.missed_deadlines += 1
            st.interval_missed += 1

    def _anchor(self, now_ns: int) -> None:
        """Start the sample grid at now_ns (integer ns on the node clock)."""
        self._t0_ns = now_ns
        self.sim.restart_clock(now_ns * 1e-9)

    def _publish(self, batch: Batch) -> None:
        if batch.t.size == 0:
            return
        sim = self.sim
        t_ns = self._sample_ns(batch.index)
        t = int(t_ns[-1])
        force = float(batch.mesh_force[-1])
        regime, _ = sim.window_summary()
        phase = float(batch.mesh_phase[-1])
        z1, z2 = sim.phys.geometry.z1, sim.phys.geometry.z2
        speed = batch.pinion_speed
        out = (
            ('dte', self.pub_dte, Float64(data=float(batch.dte[-1])), t),
            ('mesh_force', self.pub_force,
             M.wrench(t, sim.force_components(force), sim.mesh_moment(force)), t),
            ('impact_state', self.pub_impact, UInt8(data=int(regime)), t),
            ('joint_states', self.pub_joints, M.joint_state(
                t, (phase / z1, phase / z2), (speed, speed * z1 / z2),
                (batch.torque, batch.torque * sim.phys.rm2 / sim.phys.rm1)), t),
            ('dte_samples', self.pub_samples, M.samples_cloud(
                t_ns, batch.dte, batch.dte_rate, batch.mesh_force), int(t_ns[0])),
        )
        rec = self.recorder
        for key, pub, msg, log_ns in out:
            pub.publish(msg)
            if rec is not None:
                rec.write(key, msg, log_ns)
        if rec is not None:
            rec.write_samples(t_ns, batch.dte, batch.dte_rate, batch.mesh_force)
        if self.pub_full is not None:
            for i in range(batch.t.size):
                self.pub_full.publish(M.per_sample(int(t_ns[i]), batch.dte[i],
                                                   batch.dte_rate[i], batch.mesh_force[i]))

    # ---------------------------------------------------------------- diagnostics

    def diagnostics(self) -> M.DiagnosticStatus:
        """The node's status now (also published on /diagnostics)."""
        st = self.stats
        wall = time.monotonic()
        span = max(wall - st.interval_wall_start, 1e-9)
        regime, amplitude = self.sim.window_summary()
        level, msg = 'OK', 'running'
        rec_error = (self.recorder.core.error if self.recorder is not None
                     else getattr(self, '_record_error', ''))
        if rec_error:
            level, msg = 'ERROR', f'recording: {rec_error}'
        elif st.interval_resets:
            level, msg = 'ERROR', f'integrator reset: {self.sim.health.last_reset_reason}'
        elif st.interval_missed:
            level, msg = 'WARN', f'{st.interval_missed} missed deadlines'
        elif st.interval_rejected:
            level, msg = 'WARN', f'{st.interval_rejected} rejected inputs'
        mesh_steps = (self.sim.config.sample_rate * self.sim.config.substeps
                      / max(self.sim.scaling.z1 * self.sim.pinion_speed / (2 * math.pi), 1e-9))
        values = {
            'real_time_factor': st.interval_sim / span,
            'tick_compute_mean_ms': 1e3 * st.compute_sum / max(st.ticks, 1),
            'tick_compute_max_ms': 1e3 * st.compute_max,
            'lag_ms': 1e3 * st.lag,
            'ticks': st.ticks,
            'missed_deadlines': st.missed_deadlines,
            'skips': st.skips,
            'clock_jumps': st.clock_jumps,
            'rejected_torque_commands': self.rejected['torque_command'],
            'rejected_speed_commands': self.rejected['speed_command'],
            'rejected_parameters': self.rejected['parameters'],
            'rejected_inputs': sum(self.rejected.values()),
            'regime': regime.label,
            'A_m': amplitude,
            'integrator_resets': self.sim.health.resets,
            'last_reset_reason': self.sim.health.last_reset_reason or 'none',
            'steps_per_mesh_period': mesh_steps,
            'pinion_speed_rad_s': self.sim.pinion_speed,
            'torque_nm': self.sim.torque,
            'sample_index': self.sim.sample_index,
        }
        if self.recorder is not None:
            values.update(self.recorder.status())
        else:
            values['recording'] = 'off'
            values['recording_error'] = rec_error or 'none'
        st.interval_wall_start = wall
        st.interval_sim = 0.0
        st.interval_ticks = st.interval_resets = st.interval_missed = st.interval_rejected = 0
        return M.status(f'{self.get_name()}: gear model', level, msg, values)

    def _publish_diagnostics(self) -> None:
        arr = DiagnosticArray()
        now = self.get_clock().now()
        arr.header = Header(stamp=now.to_msg())
        arr.status = [self.diagnostics()]
        self.pub_diag.publish(arr)
        if self.recorder is not None:
            self.recorder.write('diagnostics', arr, now.nanoseconds)


def _raise_shutdown(signum: int, frame: object) -> None:
    raise ExternalShutdownException(f'signal {signum}')


def main(args: list[str] | None = None) -> int:
    """Run sim_node until SIGINT or SIGTERM; returns the exit code."""
    try:
        # rclpy's own SIGTERM handling shuts the context down under the executor's wait set
        # (an RCLError out of spin); raising from a Python handler ends spin() cleanly instead.
        rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.SIGINT)
        signal.signal(signal.SIGTERM, _raise_shutdown)
    except Exception as e:  # rcl's own argument or parameter-file errors  # noqa: BLE001
        print(f'sim_node: error: {str(e).splitlines()[0]}', file=sys.stderr)
        return 2
    node = None
    try:
        node = SimNode()
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except ParameterError as e:
        print(f'sim_node: error: {e}', file=sys.stderr)
        return 2
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
