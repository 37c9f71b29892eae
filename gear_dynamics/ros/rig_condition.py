"""sim_node's live condition of a rig's own signal (``condition.rig.*``): thin glue.

The rig's accelerometer topic and its angle reference (tachometer or encoder), each found in
the graph (its type from the first publisher, which must be one the core reads:
:mod:`gear_dynamics.bag.rig_messages`), subscribed with a QoS its publishers can serve and
drained a wake at a time; each message becomes samples, pulses or angles for
:class:`gear_dynamics.realtime.rig_condition.RigConditionMonitor`, which the node's tick steps a
block at a time (the averaging off the critical path, as the twin's monitor does). Each
record's indicators go to ``/diagnostics`` (and so to the recording) beside the twin's own for
the latest record, with a WARN / ERROR of :class:`~gear_dynamics.realtime.rig_condition.
ConditionAlarm` naming the shaft, the indicator, the value and the tooth.
"""

from __future__ import annotations

import struct
from typing import Any

import numpy as np
from rclpy.node import Node
from rclpy.subscription import Subscription

from gear_dynamics.bag import cdr
from gear_dynamics.bag.fields import header_ns
from gear_dynamics.bag.rig_messages import (
    ACCEL_FIELDS,
    ENCODER_TYPES,
    joint_angle,
    message_samples,
    POINT_CLOUD,
    pulse_times,
    TACH_TYPES,
)
from gear_dynamics.model.params import PhysicalParams
from gear_dynamics.realtime.rig_condition import (
    ALARM_LEVELS,
    AngleSpec,
    ConditionAlarm,
    RigConditionMonitor,
    RigRecord,
    SignalSpec,
)
from gear_dynamics.ros import messages as M
from gear_dynamics.ros.diagnostics import RIG_CONDITION_STATUS
from gear_dynamics.ros.executors import drained

#: The indicators the status message names, in order.
SHOWN = ('fm4', 'na4', 'ser')
#: Pending samples the tick waits for before it steps the monitor (a block of work).
STEP_AFTER_S = 0.1


class RigCondition:
    """The ``condition.rig.*`` of a node: subscriptions, the monitor, the alarm, the status.

    Parameters
    ----------
    node : rclpy.node.Node
        The node (its graph, clock and logger).
    signal, angle : str
        ``condition.rig.signal`` and ``condition.rig.angle`` (ValueError, one line, if
        malformed).
    phys : PhysicalParams
        The gear set (tooth numbers).
    record_s, speed_band : float
        Seconds of a record, s; the speed band of a steady record (relative).
    alarms : dict
        indicator -> (warn, error); ``hysteresis`` relative.
    """

    def __init__(self, node: Node, signal: str, angle: str, phys: PhysicalParams, *,
                 record_s: float, speed_band: float, alarms: dict[str, tuple[float, float]],
                 hysteresis: float) -> None:
        self._node = node
        self.signal = SignalSpec.parse(signal)
        self.angle = AngleSpec.parse(angle)
        if self.angle.kind == 'tach' and self.angle.per_rev is None:
            raise ValueError(f'{angle}: how many pulses a revolution? '
                             f'tach:{self.angle.topic}:N[:SHAFT]')
        self.monitor = RigConditionMonitor(
            phys, self.angle.shaft or 'pinion',
            self.angle.per_rev if self.angle.kind == 'tach' else None, record_s=record_s,
            speed_band=speed_band)
        self.alarm = ConditionAlarm(alarms, hysteresis)
        self.alarms: list[tuple[int, str, str, float]] = []
        self.topics = {'signal': node.resolve_topic_name(self.signal.topic),
                       'angle': node.resolve_topic_name(self.angle.topic)}
        self.problems = dict.fromkeys(self.topics, 'not published (yet)')
        self._subs: dict[str, Subscription] = {}
        self._field = self.signal.field
        self._pulses: list[int] = []                   # pulse stamps since the last step, ns
        self._pulse_blocks: list[np.ndarray] = []
        self.discover()

    def discover(self) -> None:
        """Subscribe to the signal and the angle topics once the graph has them."""
        if len(self._subs) == len(self.topics):
            return
        graph = dict(self._node.get_topic_names_and_types())
        accepted = {'signal': {**ACCEL_FIELDS, POINT_CLOUD: 'CHANNEL'},
                    'angle': TACH_TYPES if self.angle.kind == 'tach' else ENCODER_TYPES}
        for role, topic in self.topics.items():
            if role in self._subs or topic not in graph:
                continue
            type_name = graph[topic][0]
            if type_name not in accepted[role]:
                self.problems[role] = (f'{topic} is a {type_name}; accepted: '
                                       + ', '.join(accepted[role]))
                continue
            if role == 'signal' and not self._field:
                self._field = ('data' if type_name == 'std_msgs/msg/Float64' else '')
                if not self._field:
                    self.problems[role] = (f'{topic} ({type_name}): name the field, '
                                           f'accel:{topic}.{accepted[role][type_name]}')
                    continue
            qos = M.subscription_qos([i.qos_profile for i in
                                      self._node.get_publishers_info_by_topic(topic)])
            callback = self._on_signal if role == 'signal' else (
                self._on_pulses if self.angle.kind == 'tach' else self._on_encoder)
            # A pulse a message, hundreds a second: its stamp straight from the CDR bytes, no
            # message object (as the measured inputs are taken).
            raw = role == 'angle' and type_name == 'sensor_msgs/msg/TimeReference'
            if raw:
                callback = self._on_pulse_bytes
            self._subs[role] = drained(self._node.create_subscription(
                M.message_class(type_name), topic, callback, qos, raw=raw))
            self.problems[role] = ''
            self._node.get_logger().info(f'condition of the rig: {role} {topic} ({type_name})')

    def _now_ns(self) -> int:
        return self._node.get_clock().now().nanoseconds

    def _on_signal(self, msg: Any) -> None:
        try:
            t, x = message_samples(msg, self._field, self._now_ns())
        except (AttributeError, IndexError, KeyError, TypeError, ValueError):
            self.problems['signal'] = f'a message without {self._field!r}: left out'
            return
        self.monitor.add_samples(t, x)

    def _on_pulses(self, msg: Any) -> None:
        # Held until the tick: a pulse a message, hundreds a second, cleaned in one call.
        stamp = header_ns(msg) if not hasattr(msg, 'point_step') else None
        if stamp is not None:
            self._pulses.append(stamp)
        else:
            self._pulse_blocks.append(pulse_times(msg))

    def _on_pulse_bytes(self, data: bytes) -> None:
        try:
            self._pulses.append(cdr.header_stamp_ns(data))
        except struct.error:
            self.problems['angle'] = 'a damaged pulse message: left out'

    def _on_encoder(self, msg: Any) -> None:
        self.monitor.add_angles(*joint_angle(msg, self.angle.joint))

    def _take_pulses(self) -> None:
        if self._pulses:
            self._pulse_blocks.append(np.array(self._pulses, np.int64))
            self._pulses = []
        if self._pulse_blocks:
            self.monitor.add_pulses(np.sort(np.concatenate(self._pulse_blocks)))
            self._pulse_blocks = []

    def step(self, twin: Any = None) -> RigRecord | None:
        """A tick's share: a block of samples once enough wait; the newest record, if any."""
        if len(self._pulses) > 4096:                   # no samples come: pulses stay bounded
            self._take_pulses()
            self.monitor.step()
        if self.monitor.pending_s < STEP_AFTER_S:
            return None
        self._take_pulses()
        # Where the rig's noise hides the pair's period, the twin's at its speed stands in.
        self.monitor.period_hint = twin.response_period if twin is not None else 0
        records = self.monitor.step()
        log = self._node.get_logger()
        for record in records:
            before = dict(self.alarm.state)
            self.alarms = self.alarm.update(record)
            # Logged when a level changes, not every record: a node beside a rig runs for days
            # (/diagnostics carries the level every second).
            for level, shaft, key, value in self.alarms:
                if level != before.get((shaft, key), 0):
                    text = self._alarm_text(record, level, shaft, key, value, twin)
                    # One call site a severity: rclpy refuses a site whose severity changes
                    # ("Logger severity cannot be changed between calls"), in the tick.
                    if level == 2:
                        log.error(text)
                    else:
                        log.warning(text)
            for (shaft, key), was in before.items():
                if was and not self.alarm.state.get((shaft, key)):
                    log.info(f'{shaft} {key.upper()} back below its levels: OK')
        return records[-1] if records else None

    def _alarm_text(self, record: RigRecord, level: int, shaft: str, key: str, value: float,
                    twin: Any) -> str:
        ind = record.shafts[shaft]
        beside = ''
        if twin is not None and shaft in twin.shafts:
            beside = f', twin {getattr(twin.shafts[shaft], key):.3g}'
        warn, error = self.alarm.levels[key]
        return (f'{shaft} {key.upper()} {value:.3g}{beside} (tooth {ind.tsa_peak_tooth}): '
                f'{ALARM_LEVELS[level]} above {error if level == 2 else warn:g}')

    def status(self, fqn: str, twin: Any = None) -> Any:
        """The ``rig condition`` DiagnosticStatus: the last record beside the twin's."""
        record = self.monitor.latest
        values: dict[str, Any] = {f'rig.{k}': v for k, v in self.monitor.status().items()}
        values.update({f'rig.{role}_topic': t for role, t in self.topics.items()})
        problems = '; '.join(p for p in self.problems.values() if p)
        if record is None:
            return M.status(f'{fqn}: {RIG_CONDITION_STATUS}', 'WARN' if problems else 'OK',
                            problems or 'no record yet (waiting for a steady record of '
                            'both shafts)', values)
        values.update(record.key_values('measured.'))
        if twin is not None:
            values.update(twin.key_values('twin.'))
        parts = []
        for shaft, ind in record.shafts.items():
            shown = []
            for key in SHOWN:
                text = f'{key.upper()} {getattr(ind, key):.3g}'
                if twin is not None and shaft in twin.shafts:
                    text += f' (twin {getattr(twin.shafts[shaft], key):.3g})'
                shown.append(text)
            parts.append(f'{shaft}: measured ' + ', '.join(shown)
                         + f', tooth {ind.tsa_peak_tooth}')
        level = self.alarm.level
        alarms = [self._alarm_text(record, lv, s, k, v, twin) for lv, s, k, v in self.alarms]
        message = '; '.join(alarms or parts) + (f'; {problems}' if problems else '')
        shown = ALARM_LEVELS[level] if level or not problems else 'WARN'
        return M.status(f'{fqn}: {RIG_CONDITION_STATUS}', shown, message, values)


#: The indicators with alarm levels among the parameters (``condition.alarm.<key>``).
ALARMED = ('fm4', 'na4', 'ser')


def from_values(node: Node, values: dict[str, Any], phys: PhysicalParams
                ) -> RigCondition | None:
    """The node's rig condition from its parameter values (None without a signal).

    Raises ValueError (one line naming the parameter) for a malformed spec or alarm level.
    """
    signal, angle = values['condition.rig.signal'].strip(), values['condition.rig.angle'].strip()
    if not signal and not angle:
        return None
    if not (signal and angle):
        raise ValueError('condition.rig.signal and condition.rig.angle go together: the '
                         "rig's accelerometer and its shaft angle")
    alarms = {}
    for key in ALARMED:
        name = f'condition.alarm.{key}'
        levels = [float(v) for v in values[name]]
        if len(levels) != 2 or min(levels) < 0 or (levels[0] and levels[1] and
                                                    levels[1] < levels[0]):
            raise ValueError(f'{name} = {levels}: [WARN, ERROR], each >= 0 (0: none), ERROR '
                             'not below WARN')
        alarms[key] = (levels[0], levels[1])
    try:
        return RigCondition(node, signal, angle, phys, record_s=values['condition.record_s'],
                            speed_band=values['condition.rig.speed_band'], alarms=alarms,
                            hysteresis=values['condition.alarm.hysteresis'])
    except ValueError as e:
        raise ValueError(f'condition.rig: {e}') from None
