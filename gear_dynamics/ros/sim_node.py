"""sim_node: the gear pair as a real-time ROS 2 virtual sensor.

Thin glue: messages, parameters, timers and services in; :class:`VirtualGearPair` calls out. Topics
and parameters are listed in the README; units are SI (REP 103).
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable
import json
import os
import struct
import sys
import time

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import WrenchStamped
import rclpy
from rclpy.event_handler import PublisherEventCallbacks
from rclpy.exceptions import InvalidParameterValueException
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.publisher import Publisher
from rclpy.serialization import serialize_message
from rclpy.signals import SignalHandlerOptions
from rclpy.subscription import Subscription
from rclpy.utilities import remove_ros_args
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64, Header, String
from std_srvs.srv import SetBool, Trigger

from gear_dynamics import __version__
from gear_dynamics.bag import cdr
from gear_dynamics.bag.layout import (
    run_metadata,
    TOPIC_NAMES,
    TOPICS,
)
from gear_dynamics.bag.payloads import per_sample_payloads, TickPayloads
from gear_dynamics.model.engine import KernelLoad
from gear_dynamics.model.faults import FAULT_PREFIX
from gear_dynamics.model.presets import PRESETS
from gear_dynamics.model.validation import ParameterError
from gear_dynamics.realtime import (
    Batch,
    compile_kernels,
    RunEvent,
    VirtualGearPair,
)
from gear_dynamics.realtime.condition import ConditionMonitor
from gear_dynamics.realtime.inputs import MeasuredInput
from gear_dynamics.ros import messages as M
from gear_dynamics.ros import rig_condition, tracking
from gear_dynamics.ros.diagnostics import (
    CONDITION_STATUS,
    condition_summary,
    gear_status,
    InputState,
    NODE_STATUS,
    TickStats,
)
from gear_dynamics.ros.executors import DEFAULT_EXECUTOR, drained, make_executor, spin_until_signal
from gear_dynamics.ros.node_parameters import (  # noqa: F401 - StartupError re-exported
    MEASURED,
    ParameterChecks,
    REDUCTIONS,
    StartupError,
)
from gear_dynamics.ros.parameters import (
    declarations,
    declared_type,
    parameter_overrides,
    params_file_warnings,
    preset_physical,
    refusal,
    ros_args_files,
    ros_words,
)
from gear_dynamics.ros.recorder import NodeRecorder, RecordingControl
from gear_dynamics.ros.rig_topics import RigTopics
from gear_dynamics.ros.signals import ShutdownRequest, SignalGate
from gear_dynamics.sensors import AccelerometerBank, Tachometer
from gear_dynamics.settings.params_file import (
    ACCEL_PREFIX,
    accelerometer_channels,
    GEAR_PREFIX,
    gear_set,
    gear_values,
    input_config,
    realtime_config,
    tachometer_spec,
)

#: The outputs' publishers without rclpy's default QoS-event handler (the incompatible-QoS
#: warning): each is a waitable the single-threaded executor rebuilds into its wait set on
#: every wake, 16 of them at the defaults; without them the node costs 5-7 % of a core less
#: (43-45 % -> 36-39 %, three interleaved rounds, 2 AMD EPYC cores). A subscriber asking for an
#: incompatible QoS is still told, by its own side's handler (rclpy's and rclcpp's default).
NO_PUBLISHER_EVENTS = PublisherEventCallbacks(use_default_callbacks=False)
#: The measured inputs' topic keys.
MEASURED_KEYS = tuple(key for _, _, key in MEASURED.values())
#: The topics the node subscribes to (keys of :data:`TOPICS`); it publishes all the others.
SUBSCRIBED = ('torque_command', 'speed_command', 'speed_measured', 'torque_measured')
#: Output topics that exist only with a setting on: key -> the setting (``full_rate.*``, a
#: channel or the tachometer configured).
OPTIONAL = {'pinion_bearing': 'bearings', 'gear_bearing': 'bearings',
            'bearing_samples': 'bearings', 'accel_samples': 'accelerometers',
            'accel_rms': 'accelerometers', 'tachometer': 'tachometer',
            'encoder_samples': 'encoders', 'dte_full': 'per_sample', 'track': 'tracking'}


#: How many of the newest run events the node keeps in memory (``SimNode.event_log``).
EVENT_LOG_LENGTH = 1000

class SimNode(ParameterChecks, Node):
    """Steps the gear model in real time and publishes DTE, mesh force and impact state.

    Parameters
    ----------
    params_files : sequence of str
        The ``--params-file`` arguments (to warn about a file with no section for this node).
    load_kernels : callable
        Makes the numba kernels ready, after the parameters are checked and before the timers
        start (``main`` defers signals around it).
    **kwargs
        Forwarded to :class:`rclpy.node.Node` (context, namespace, parameter_overrides).
    """

    def __init__(self, params_files: list[str] | tuple[str, ...] = (),
                 load_kernels: Callable[[], KernelLoad] = compile_kernels,
                 **kwargs) -> None:  # noqa: ANN003 - forwarded to Node
        super().__init__('sim_node', **kwargs)
        for warning in params_file_warnings(params_files, self.get_fully_qualified_name()):
            self.get_logger().warning(warning)
        # The channels' own parameters are declared for the names given (parameter file or
        # command line): rclpy holds the overrides until a declaration reads them.
        overrides = parameter_overrides(self)
        names = overrides.get(ACCEL_PREFIX + 'names')
        decls = declarations(None if names is None else list(names.value))
        self._names = [d[0] for d in decls]
        self._types = {name: declared_type(default, d) for name, default, d in decls}
        self._descriptors = {name: d for name, _, d in decls}
        given = [n for n in overrides if n in self._types]
        self._check_overrides()
        for name, default, descriptor in decls:
            try:
                self.declare_parameter(name, default, descriptor)
            except InvalidParameterValueException as e:   # what _check_overrides missed
                raise StartupError(f'{name}: {str(e).splitlines()[0]}') from None
        values = self._values()
        speed = values['operating_point.speed']
        torque = values['operating_point.torque']
        if values['preset.name']:
            try:
                phys = preset_physical(values['preset.name'], values['preset.omega_n'])
            except ParameterError as e:
                raise StartupError(refusal(e)) from None
            speed = phys.scaling.pinion_speed(values['preset.omega_h'])
            torque = phys.scaling.torque(PRESETS[values['preset.name']].f_1m)
            self.set_parameters([Parameter(k, value=v) for k, v in gear_values(phys).items()] + [
                Parameter('operating_point.speed', value=speed),
                Parameter('operating_point.torque', value=torque)])
            self.get_logger().info(f"preset {values['preset.name']}: omega_n = "
                                   f"{values['preset.omega_n']:g} rad/s, gear.* set from it")
            values = self._values()
        reason = self._refusal(values, given or self._names)
        if reason:
            raise StartupError(reason)
        # Compile (or load) every kernel once the parameters are known to be good, before
        # anything calls one (the gear pair below) and before the time grid and the timers
        # start, so that no compilation lands in a tick; said before, since a first start waits.
        self.get_logger().info(
            'loading the numba kernels before the time grid starts: from the cache in under a '
            'second; the first start after an install compiles them once (about 20-26 s on two '
            'cores; make venv and colcon build do it beforehand)')
        load = load_kernels()
        self._period = 1.0 / values['rates.publish_rate']
        self._max_lag = values['limits.max_lag']
        self._per_sample = bool(values['full_rate.per_sample_topic'])
        self._bearings = bool(values['full_rate.bearings'])
        self._reduction = values['publish.reduction']
        cfg = realtime_config(values)
        self.sources = {kind: values[param] for kind, (param, _, _) in MEASURED.items()}
        self.sim = VirtualGearPair(gear_set(values), speed, torque=torque, config=cfg,
                                   inputs=input_config(values))
        try:
            channels, seed = accelerometer_channels(values)
            self.accelerometers = AccelerometerBank(channels, self.sim.phys, cfg.sample_rate,
                                                    seed)
            tach = tachometer_spec(values)
        except ParameterError as e:
            raise StartupError(refusal(e)) from None
        self.tachometer = None if tach is None else Tachometer(tach, self.sim.phys)
        self._encoders = bool(values['full_rate.encoders'])
        self.condition = (ConditionMonitor(self.sim.phys, values['condition.record_s'])
                          if values['condition.enabled'] else None)
        try:
            self.rig_condition = rig_condition.from_values(self, values, self.sim.phys)
        except ValueError as e:
            raise StartupError(str(e)) from None
        #: ``tracking_error``: why track.* could not start ('' if it did or is off).
        self.tracking, self.tracking_error = tracking.start(self, values, self.sim)
        self._speed_joint = values['inputs.speed_joint']
        self._at_standstill = False
        self.rejected = {'torque_command': 0, 'speed_command': 0, 'speed_measured': 0,
                         'torque_measured': 0, 'parameters': 0}
        # The newest events the run received or did, with their samples (for introspection).
        # Bounded: a rig streaming measured inputs makes two events per measurement pair, for
        # days. The whole log, which VirtualGearPair.replay reproduces the run from, is the
        # recording's events channel (~/events carries all but the measured inputs' events).
        self.event_log: deque[RunEvent] = deque(maxlen=EVENT_LOG_LENGTH)
        self.stats = TickStats(interval_wall_start=time.monotonic())
        # Each input's missing count when the diagnostics interval began (its WARN is per
        # interval; the whole run's count is a key value).
        self._missing_before = dict.fromkeys(MEASURED, 0)
        self._started = False
        self.recording = RecordingControl(bool(values['record.enabled']), self.get_logger())

        on = {'bearings': self._bearings, 'accelerometers': bool(self.accelerometers.channels),
              'tachometer': self.tachometer is not None, 'encoders': self._encoders,
              'per_sample': self._per_sample, 'tracking': self.tracking is not None}
        #: Every output topic the node publishes now: key of :data:`TOPICS` -> its publisher.
        self.pubs: dict[str, Publisher] = {
            key: self.create_publisher(M.message_class(topic.type), topic.name, M.qos(topic),
                                       event_callbacks=NO_PUBLISHER_EVENTS)
            for key, topic in TOPICS.items()
            if key not in SUBSCRIBED and on.get(OPTIONAL.get(key, ''), True)}
        self._payloads = TickPayloads(self.pubs, self.accelerometers, self.tachometer)
        callbacks = {'torque_command': lambda msg: self._on_command('torque', msg),
                     'speed_command': lambda msg: self._on_command('speed', msg),
                     'speed_measured': lambda data: self._on_measured_raw('speed', data),
                     'torque_measured': lambda data: self._on_measured_raw('torque', data)}
        #: Every input topic: key -> its subscription. The measured inputs come raw (CDR
        #: bytes): a rig's 1 kHz streams cost no message objects (README: Executor).
        self.subs: dict[str, Subscription] = {
            key: self.create_subscription(M.message_class(TOPICS[key].type), TOPICS[key].name,
                                          callbacks[key], M.qos(TOPICS[key]),
                                          raw=key in MEASURED_KEYS)
            for key in SUBSCRIBED}
        for key in MEASURED_KEYS:       # a rig's 1 kHz streams: one wake takes what queued
            drained(self.subs[key])
        self.rig_topics = self._rig_topics(values['record.topics'])
        self.create_service(Trigger, '~/reset', self._on_reset)
        self.create_service(SetBool, '~/set_recording', self._on_set_recording)
        self.add_on_set_parameters_callback(self._validate_parameters)
        self.add_post_set_parameters_callback(self._apply_parameters)
        self.get_logger().info(
            'kernels ' + ('loaded from the numba cache' if load.from_cache else
                          'compiled (first start after an install; cached from now on)'
                          if load.jit else 'running without JIT (GEAR_DYNAMICS_NO_JIT)')
            + f' in {load.seconds:.2f} s')
        self.create_timer(self._period, self._tick)
        self.create_timer(1.0 / values['rates.diagnostics_rate'], self._publish_diagnostics)
        self.create_timer(1.0 / values['rates.orders_rate'], self._publish_orders)
        self.get_logger().info(
            f'gear_dynamics {__version__}: {cfg.sample_rate:g} Hz samples, {cfg.substeps} '
            f'steps each, publishing at {1 / self._period:g} Hz ({self._reduction} per tick); '
            f'omega_n = {self.sim.scaling.omega_n:.1f} rad/s, pinion {speed:g} rad/s, '
            f'{torque:g} N*m; speed from {self._source_topic("speed")}, torque from '
            f'{self._source_topic("torque")}')

    # ---------------------------------------------------------------- parameters

    @property
    def started(self) -> bool:
        """Whether the first timer tick has anchored the time grid."""
        return self._started

    def _apply_parameters(self, params: list[Parameter]) -> None:
        values = self._values()
        names = {p.name for p in params}
        self._max_lag = values['limits.max_lag']
        self._reduction = values['publish.reduction']
        self.sim.set_config(realtime_config(values))
        self.sim.set_inputs(input_config(values))
        self._speed_joint = values['inputs.speed_joint']
        if any(n.startswith((GEAR_PREFIX, FAULT_PREFIX)) for n in names):
            self.sim.set_physical(gear_set(values))   # a 'gear' event: the faults with it
            self.accelerometers.phys = self.sim.phys
            if self.condition is not None:
                self.condition.set_physical(self.sim.phys)
            if self.tachometer is not None:
                self.tachometer.phys = self.sim.phys
        if 'operating_point.torque' in names:
            self._accept('torque', values['operating_point.torque'])
        if 'operating_point.speed' in names:
            self._accept('speed', values['operating_point.speed'])
        if 'record.topics' in names:             # from the next discovery on
            self.rig_topics.stop()
            self.rig_topics = self._rig_topics(values['record.topics'])
            if self.recorder is not None and self.recorder.core.ok:
                self.rig_topics.start(self.recorder)
        if 'record.enabled' in names:
            self.recording.wanted = bool(values['record.enabled'])
            if not self.recording.wanted:
                self.stop_recording()
            elif self._started:
                self.start_recording()

    # ---------------------------------------------------------------- inputs

    def _reject(self, source: str, value: object, reason: str) -> None:
        self.rejected[source] += 1
        self.stats.interval_rejected += 1
        self.get_logger().warning(f'rejected {source} {value!r}: {reason}',
                                  throttle_duration_sec=1.0)

    def _accept(self, kind: str, value: float) -> None:
        """Apply a torque or speed command (the core logs it with its sample)."""
        (self.sim.command_torque if kind == 'torque' else self.sim.command_speed)(value)
        self._flush_events()

    def _source_topic(self, kind: str) -> str:
        """The topic that drives ``kind`` ('speed' or 'torque'), resolved."""
        key = MEASURED[kind][2] if self.sources[kind] != 'command' else f'{kind}_command'
        return self.resolve_topic_name(TOPIC_NAMES[key])

    def _two_sources(self, kind: str, what: str) -> str:
        """Why an input from ``what`` is refused: the other source drives ``kind``."""
        param = MEASURED[kind][0]
        return (f'{what} refused: the {kind} follows {self._source_topic(kind)} '
                f"({param} = '{self.sources[kind]}'); one source at a time")

    def _on_command(self, kind: str, msg: Float64) -> None:
        if self.sources[kind] != 'command':
            self._reject(f'{kind}_command', msg.data, self._two_sources(kind, f'{kind}_command'))
            return
        try:
            self._accept(kind, msg.data)
        except ParameterError as e:
            self._reject(f'{kind}_command', msg.data, ros_words(e.allowed))
        else:
            if self.recorder is not None:
                self.recorder.write(f'{kind}_command', msg,
                                    self.sim.sample_ns(self.sim.sample_index),
                                    self.get_clock().now().nanoseconds)

    def _measured(self, kind: str, data: bytes) -> tuple[int, float] | None:
        """(stamp ns, value) of a measured input's CDR payload, or None (rejected, said why).

        Taken from the bytes (:mod:`gear_dynamics.bag.cdr`) without a message object: a rig
        sends a thousand of each a second.
        """
        key = MEASURED[kind][2]
        if self.sources[kind] != MEASURED[kind][1]:
            self._reject(key, TOPICS[key].type, self._two_sources(kind, key))
            return None
        try:
            if kind == 'torque':
                return cdr.wrench_torque_x(data)
            msg = cdr.decode_joint_state(data)
        except (struct.error, UnicodeDecodeError) as e:
            self._reject(key, f'{len(data)} bytes', f'a {TOPICS[key].type} ({e})')
            return None
        if self._speed_joint not in msg.name:
            self._reject(key, list(msg.name), f"a JointState naming '{self._speed_joint}' "
                         '(inputs.speed_joint)')
            return None
        i = msg.name.index(self._speed_joint)
        if i >= len(msg.velocity):
            self._reject(key, list(msg.velocity), f"a velocity for '{self._speed_joint}'")
            return None
        return M.nanoseconds(msg.header.stamp), msg.velocity[i]

    def _on_measured(self, kind: str, msg: JointState | WrenchStamped) -> None:
        """A measured input as a message object (what a caller in this process has)."""
        self._on_measured_raw(kind, serialize_message(msg))

    def _on_measured_raw(self, kind: str, data: bytes) -> None:
        taken = self._measured(kind, data)
        if taken is None:
            return
        stamp_ns, value = taken
        key = MEASURED[kind][2]
        if stamp_ns == 0:
            self._reject(key, value, 'a stamped measurement (header.stamp is 0)')
            return
        try:
            (self.sim.measure_speed if kind == 'speed' else self.sim.measure_torque)(
                stamp_ns, value)
        except ParameterError as e:
            self._reject(key, value, ros_words(e.allowed))
            return
        if self.recorder is not None:
            # The bytes as they came: recorded without a second serialisation.
            self.recorder.write_raw(key, data, stamp_ns + int(round(self.sim.inputs.delay * 1e9)),
                                    self.get_clock().now().nanoseconds)

    def _measurement_event(self, ev: RunEvent) -> bool:
        """Whether an event is what the core did with one measured input.

        One source drives each input at a time: with a measured source, every ``torque`` or
        ``speed`` event (and every ``speed_ramp``) comes from a measurement.
        """
        return ev.kind == 'speed_ramp' or (ev.kind in MEASURED
                                           and self.sources[ev.kind] != 'command')

    def _flush_events(self) -> None:
        """Publish and record the core's new events: commands, resets, skips, clock jumps.

        The events of measured inputs (one per measurement, thousands a second from a rig)
        are recorded, where ``resimulate`` reads them, but not published on ~/events: the
        measured messages themselves are on their topics, and a JSON string per measurement
        costs the tick a serialisation and a publish each.
        """
        events = self.sim.take_events()
        if self.tracking is not None and self._started:
            self.tracking.feed(events, self.sim.sample_index)
        for ev in events:
            self.event_log.append(ev)
            measured = self._measurement_event(ev)
            if measured and self.recorder is None:
                continue
            text = json.dumps(ev.to_dict())
            if not measured:
                self.pubs['events'].publish(String(data=text))
            if self.recorder is not None:    # std_msgs/String encoded by the core: no object
                self.recorder.write_raw('events', cdr.string(text),
                                        self.sim.sample_ns(ev.sample_index))

    # ---------------------------------------------------------------- recording

    @property
    def recorder(self) -> NodeRecorder | None:
        """The recording open now (None when not recording)."""
        return self.recording.recorder

    def start_recording(self) -> str:
        """Open a new bag; returns its directory ('' and an ERROR diagnostic on failure)."""
        v = self._values()
        pubs = {key: (pub.topic_name, pub.msg_type, M.recorded_qos(pub.qos_profile))
                for key, pub in self.recorded_endpoints().items()}
        full = self.resolve_topic_name(TOPIC_NAMES['dte_full']) if v['record.per_sample'] else None
        bag = self.recording.start(
            v, lambda: run_metadata(self.get_fully_qualified_name(), self.sim,
                                    self.accelerometers,
                                    self.tachometer.spec if self.tachometer else None),
            pubs, full)
        if self.recorder is not None and self.recorder.core.ok:
            self.rig_topics.start(self.recorder)
        return bag

    def stop_recording(self) -> None:
        """Finish the bag (every file's summary and index, metadata.yaml)."""
        self.rig_topics.stop()
        self.recording.stop()

    def _rig_topics(self, names: list[str]) -> RigTopics:
        own = {e.topic_name for e in self.recorded_endpoints().values()}
        own.add(self.resolve_topic_name(TOPIC_NAMES['dte_full']))
        rig = RigTopics(self, list(names), own)
        for name in rig.ignored:
            self.get_logger().warning(f"record.topics: {name} is one of the node's own topics "
                                      '(recorded already)')
        return rig

    def recorded_endpoints(self) -> dict[str, Publisher | Subscription]:
        """Topic key -> the publisher or subscription of every topic a recording holds.

        Every topic but ``dte_full``, which the recorder writes from the batch itself when
        ``record.per_sample`` is on.
        """
        return {**{k: p for k, p in self.pubs.items() if k != 'dte_full'}, **self.subs}

    def _on_set_recording(self, request: SetBool.Request,
                          response: SetBool.Response) -> SetBool.Response:
        path = self.recorder.core.bag if self.recorder else ''
        # Through the parameter, so that record.enabled always says what the node does.
        result = self.set_parameters([Parameter('record.enabled', value=bool(request.data))])[0]
        if not result.successful:
            response.success, response.message = False, result.reason
        elif request.data:
            rec = self.recorder
            ok = rec is not None and rec.core.ok
            response.success = ok or not self._started
            error = self.recording.error
            response.message = (rec.core.bag if ok else 'starts with the clock'
                                if not self._started else f'recording failed: {error}')
        else:
            response.success = True
            response.message = f'stopped: {path}' if path else 'was not recording'
        return response

    def destroy_node(self) -> None:
        """Finish the recording and the tracker's worker, then destroy the node."""
        if self.tracking is not None:
            self.tracking.stop()
        self.stop_recording()
        super().destroy_node()

    def _on_reset(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        self.sim.reset()
        self._flush_events()
        response.success = True
        response.message = (f'reset to the static equilibrium at {self.sim.speed_target:g} rad/s, '
                            f'{self.sim.torque_target:g} N*m')
        return response

    # ---------------------------------------------------------------- the real-time loop

    def _tick(self) -> None:
        wall = time.perf_counter()
        now_ns = self.get_clock().now().nanoseconds
        now = now_ns * 1e-9
        st = self.stats
        if not self._started:
            self.sim.anchor(now_ns)
            self._started = True
            if self.tracking is not None:
                self.tracking.start(self.sim)
            if self.recording.wanted:
                self.start_recording()
            return
        if now < self.sim.time - self._period:
            # The clock went back (a bag or simulator restarted): re-anchor the time grid.
            st.clock_jumps += 1
            self.sim.restart_clock(now_ns)
            self._flush_events()
            return
        if now - self.sim.time > self._max_lag:
            st.skips += 1
            self.sim.skip_to(now)
        for kind in self.sim.check_inputs(now_ns):
            self.get_logger().warning(f'{kind} input stale: no measurement on '
                                      f'{self._source_topic(kind)} for over '
                                      f'{self.sim.inputs.stale_after:g} s; holding the last '
                                      'value')
        sim_before = self.sim.time
        batch = self.sim.advance_to(now)
        self._flush_events()
        self._publish(batch)
        if self.condition is not None:
            self.condition.feed(batch)                 # /diagnostics carries its last record
        if self.rig_condition is not None:            # the rig's signal, a block at a time
            self.rig_condition.step(self.condition.latest if self.condition else None)
        if self.tracking is not None:                 # the worker's finished windows
            self.tracking.publish(self.pubs['track'], self.recorder, self.get_clock())
        standstill = self.sim.pinion_speed == 0.0
        if standstill != self._at_standstill:
            self._at_standstill = standstill
            self.get_logger().info(
                f'standstill (below limits.standstill_speed = '
                f'{self.sim.config.standstill_speed:g} rad/s): the mesh phase holds and the '
                'model settles to the static equilibrium of the load' if standstill else
                f'rotating again at {self.sim.pinion_speed:g} rad/s')
        if batch.reset:
            self.get_logger().error(f'integrator reset: {self.sim.health.last_reset_reason}',
                                    throttle_duration_sec=1.0)
        st.count_tick(self.sim.time - sim_before, batch.lag, time.perf_counter() - wall,
                      self._period, batch.reset)

    def _publish(self, batch: Batch) -> None:
        """A tick's outputs: CDR payloads built once, published and recorded as they are."""
        if batch.index.size == 0:
            return
        rec = self.recorder
        for key, data, log_ns in self._payloads.of(self.sim, batch, self._reduction):
            self.pubs[key].publish(data)
            if rec is not None:
                rec.write_raw(key, data, log_ns)
        if rec is not None:
            rec.write_samples(batch.t_ns, batch.dte, batch.dte_rate, batch.mesh_force)
        full = self.pubs.get('dte_full')
        if full is not None:
            for row in per_sample_payloads(batch):
                full.publish(row.tobytes())

    # ---------------------------------------------------------------- diagnostics

    def diagnostics(self) -> M.DiagnosticStatus:
        """The node's status over the current diagnostics interval (no side effects)."""
        pending = dict(zip(MEASURED, self.sim.pending_measurements))
        inputs = [InputState(kind, self._source_topic(kind), self.sources[kind] != 'command',
                             self._input_stale(kind), self._measured_input(kind), pending[kind],
                             self._measured_input(kind).missing - self._missing_before[kind])
                  for kind in MEASURED]
        level, msg, values = gear_status(
            self.sim, self.stats, time.monotonic() - self.stats.interval_wall_start,
            self.rejected, inputs, self.recording.status(), self.recording.error)
        values.update(self.rig_topics.status())
        # Named by the fully qualified node name, as ROS drivers do: two rigs, or a twin beside a
        # replayed recording, publish on the one /diagnostics and must be told apart there.
        return M.status(f'{self.get_fully_qualified_name()}: {NODE_STATUS}', level, msg, values)

    def _measured_input(self, kind: str) -> MeasuredInput:
        return self.sim.speed_input if kind == 'speed' else self.sim.torque_input

    def _input_stale(self, kind: str) -> bool:
        """Stale, or no measurement yet after ``stale_after`` of running."""
        m = self._measured_input(kind)
        if m.last_stamp_ns is None:
            return self._started and self.sim.time - self.sim.t0_ns * 1e-9 \
                > self.sim.inputs.stale_after
        return m.stale

    def _publish_orders(self) -> None:
        """The window's DTE orders (amplitude m, frequency Hz, phase rad) and A."""
        if not self._started or self.sim.sample_index == 0:
            return
        orders = self.sim.order_amplitudes()
        if orders is None:
            return
        _, a_pp = self.sim.window_summary()
        msg = M.order_amplitudes(self.sim.sample_ns(self.sim.sample_index), orders.amplitude,
                                 orders.phase, orders.mesh_hz, a_pp)
        self.pubs['order_amplitudes'].publish(msg)
        if self.recorder is not None:
            self.recorder.write('order_amplitudes', msg, M.nanoseconds(msg.header.stamp))

    def condition_status(self) -> M.DiagnosticStatus | None:
        """The last condition record's indicators as a status (None before the first)."""
        record = None if self.condition is None else self.condition.latest
        if record is None:
            return None
        return M.status(f'{self.get_fully_qualified_name()}: {CONDITION_STATUS}',
                        *condition_summary(record))

    def _publish_diagnostics(self) -> None:
        self.rig_topics.discover()                # a rig topic that appeared since
        arr = DiagnosticArray()
        now = self.get_clock().now()
        arr.header = Header(stamp=now.to_msg())
        # The node's status first (what a reader of one status takes), then the condition's.
        arr.status = [self.diagnostics()] + [s for s in (self.condition_status(),) if s]
        if self.rig_condition is not None:
            self.rig_condition.discover()        # the rig's topics, once they appear
            arr.status.append(self.rig_condition.status(
                self.get_fully_qualified_name(),
                self.condition.latest if self.condition else None))
        status = tracking.diagnostic(self.tracking, self.tracking_error,
                                     self.get_fully_qualified_name())
        arr.status += [status] if status is not None else []
        self.stats.new_interval(time.monotonic())
        self._missing_before = {kind: self._measured_input(kind).missing for kind in MEASURED}
        self.pubs['diagnostics'].publish(arr)
        if self.recorder is not None:
            self.recorder.write('diagnostics', arr, now.nanoseconds)


def main(args: list[str] | None = None, gate: SignalGate | None = None) -> int:
    """Run sim_node until SIGINT or SIGTERM; returns the exit code.

    ``gate`` is the signal handling installed by the entry point before the imports
    (:mod:`gear_dynamics.ros.run`); a new one is installed if None.
    """
    gate = gate or SignalGate()
    node = None
    executor = None
    try:
        gate.arm()                       # a signal now (or one during the imports) ends the start
        try:
            # rclpy's own handlers would shut the context down under the node (no rosout, no
            # clean end of the recording): the gate handles both signals instead.
            rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
        # rcl's argument and parameter-file errors: rclpy raises its RCLError, a RuntimeError
        # whose class is not public API (rclpy._rclpy_pybind11).
        except (ValueError, RuntimeError) as e:
            print(f'sim_node: error: {str(e).splitlines()[0]}', file=sys.stderr)
            return 2
        argv = list(sys.argv if args is None else args)
        extra = remove_ros_args(argv)[1:]
        if extra:
            print(f"sim_node: error: unknown argument(s) {' '.join(extra)} (ROS arguments go "
                  'after --ros-args, e.g. --ros-args -p gear.khm1:=3.0e+8)', file=sys.stderr)
            return 2
        def load_kernels() -> KernelLoad:
            with gate.deferred():        # numba's LLVM callbacks would drop a raised signal
                return compile_kernels()

        node = SimNode(params_files=ros_args_files(argv), load_kernels=load_kernels)
        executor = make_executor(os.environ.get('GEAR_DYNAMICS_EXECUTOR', DEFAULT_EXECUTOR))
        executor.add_node(node)
        spin_until_signal(executor, gate)
    except ShutdownRequest:
        pass
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except (StartupError, ParameterError) as e:
        print(f'sim_node: error: {e}', file=sys.stderr)
        return 2
    finally:
        # The recording is finished and logged while the context is still valid; a second
        # signal now is only recorded, so the clean-up runs to its end.
        gate.hold()
        if executor is not None:
            executor.shutdown(timeout_sec=0.5)
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
        gate.restore()
    return 0


if __name__ == '__main__':
    sys.exit(main())
