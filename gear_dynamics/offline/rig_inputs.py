"""A rig bag's measured speed and torque, as the twin takes them.

One owner for what a rig's topic may be to drive the twin (its message type and the field read),
where each measurement's stamp comes from, and what the twin refuses (a speed below 0, a torque
beyond the limit): refused measurements are counted and said, never taken silently.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from gear_dynamics.bag.fields import header_ns
from gear_dynamics.bag.layout import TOPIC_NAMES
from gear_dynamics.bag.reader import Recording, RecordingError
from gear_dynamics.model.validation import ParameterError
from gear_dynamics.realtime.config import RealtimeConfig
from gear_dynamics.settings import params_file

#: The node's measured-input topics, which ``-r NAME:=TOPIC`` maps onto a rig bag's topics.
MEASURED_TOPICS = {'speed': TOPIC_NAMES['speed_measured'],
                   'torque': TOPIC_NAMES['torque_measured']}
#: The source value of ``inputs.<kind>_source`` that makes the input a measurement.
MEASURED_SOURCE = {'speed': 'joint_state', 'torque': 'wrench'}
#: Message types a measured input may have, with the field the value is read from (SI: rad/s
#: of the pinion, N*m). A ``std_msgs/Float64`` has no stamp: it is taken at its log time (the
#: bag's receive time), so the transport's latency counts as the sensor's.
ACCEPTED_TYPES = {
    'speed': {'sensor_msgs/msg/JointState': 'velocity of inputs.speed_joint',
              'std_msgs/msg/Float64': 'data'},
    'torque': {'geometry_msgs/msg/WrenchStamped': 'wrench.torque.x',
               'std_msgs/msg/Float64': 'data'},
}


@dataclass
class RigInputs:
    """The measurements of a rig bag the twin follows, and what was said about them.

    Attributes
    ----------
    measured : list of tuple
        (arrival ns, 'speed' or 'torque', stamp ns, value in rad/s or N*m), in arrival order;
        refused values left out.
    notes : list of str
        One line each: a refused share, a stamp taken from the log time.
    counts : dict
        Per kind: {'messages': n, 'taken': n, 'refused': n}.
    """

    measured: list[tuple[int, str, int, float]] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    counts: dict[str, dict[str, int]] = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.measured)


def _reason(kind: str, value: float, cfg: RealtimeConfig) -> str:
    try:
        if kind == 'torque':
            cfg.check_torque(value, 'torque_measured')
        else:
            cfg.check_speed(value, 'speed_measured', measured=True)
    except ParameterError as e:
        return f'{value:g}: {e.allowed}'
    return f'{value:g}'


def _values(rec: Recording, kind: str, topic: str, joint: str) -> tuple[list, int]:
    """(log, stamp, value) of the topic's messages, and how many had no value to give."""
    type_name = rec.topics.get(topic, '?')
    accepted = ACCEPTED_TYPES[kind]
    if type_name not in accepted:
        raise RecordingError(
            f'{rec.path}: {topic} is a {type_name}, not a measured {kind}; accepted: '
            + ', '.join(f'{t} ({f})' for t, f in accepted.items()))
    out, missing, joints = [], 0, set()
    for log, _, msg in rec.messages.get(topic, []):
        if type_name == 'std_msgs/msg/Float64':
            out.append((log, log, float(msg.data)))
        elif kind == 'torque':
            out.append((log, header_ns(msg), float(msg.wrench.torque.x)))
        else:
            names = list(msg.name)
            if joint in names and names.index(joint) < len(msg.velocity):
                out.append((log, header_ns(msg), float(msg.velocity[names.index(joint)])))
            else:
                missing += 1
                joints.update(names)
    if missing and not out:
        raise RecordingError(
            f"{rec.path}: no JointState on {topic} gives a velocity of {joint!r} "
            f"(inputs.speed_joint); its joints: {', '.join(sorted(joints)) or 'none'}")
    return out, missing


def input_topics(values: Mapping[str, Any], remaps: Mapping[str, str]) -> dict[str, str]:
    """The measured inputs of parameters ``values``: kind ('speed', 'torque') -> topic name.

    The node's ``speed_measured`` / ``torque_measured`` as ``remaps`` maps them (a name or a
    suffix), for each input whose source is a measurement: the topics a reader of a rig's bag
    decodes for the twin (and no other: a rig's accelerometers at 10 kHz are not its inputs).
    """
    return {kind: remaps.get(MEASURED_TOPICS[kind], MEASURED_TOPICS[kind])
            for kind, source in MEASURED_SOURCE.items()
            if values.get(f'inputs.{kind}_source', 'command') == source}


def rig_inputs(rec: Recording, values: Mapping[str, Any],
               remaps: Mapping[str, str]) -> RigInputs:
    """The measured inputs of a rig bag, as sim_node with parameters ``values`` takes them.

    For each input whose source (``inputs.speed_source``, ``inputs.torque_source``) is a
    measurement, the topic ``remaps`` maps the node's ``speed_measured`` / ``torque_measured``
    to, of a type in :data:`ACCEPTED_TYPES`; arrival is the log time, the stamp the message's
    ``header.stamp`` (its log time for a Float64). Measurements the twin refuses are left out,
    counted and said in ``notes``. Raises ParameterError for an input setting sim_node refuses,
    RecordingError (one line) for a missing topic, a wrong type, a joint no message names, or
    an input of which every measurement is refused.
    """
    params_file.input_config(values)     # a source sim_node refuses: ParameterError by name
    cfg = params_file.realtime_config(values)
    joint = values.get('inputs.speed_joint', 'pinion')
    out = RigInputs()
    for kind, name in input_topics(values, remaps).items():
        topic = rec.topic_of(name)
        if topic is None:
            raise RecordingError(f'{rec.path}: no topic {name!r} for the measured {kind} '
                                 f'(recorded: {", ".join(sorted(rec.topics))}); map it with '
                                 f'-r {MEASURED_TOPICS[kind]}:=TOPIC')
        taken, missing = _values(rec, kind, topic, joint)
        v = np.array([m[2] for m in taken], dtype=float)
        refused = (cfg.refused_torques(v) if kind == 'torque'
                   else cfg.refused_speeds(v, measured=True))
        n_bad = int(refused.sum())
        out.counts[kind] = {'messages': len(taken) + missing, 'taken': len(taken) - n_bad,
                            'refused': n_bad + missing}
        if n_bad:
            first = _reason(kind, float(v[np.argmax(refused)]), cfg)
            if n_bad == len(taken):
                raise RecordingError(f'{rec.path}: every measured {kind} on {topic} ({n_bad}) '
                                     f'is refused, as sim_node refuses it (first {first})')
            out.notes.append(f'{n_bad} of {len(taken)} measured {kind}s on {topic} refused, as '
                             f'sim_node refuses them (first {first}); the twin holds the last '
                             'value taken')
        if missing:
            out.notes.append(f'{missing} JointState messages on {topic} without a velocity of '
                             f'{joint!r} (inputs.speed_joint) left out')
        if rec.topics[topic] == 'std_msgs/msg/Float64':
            out.notes.append(f'{topic} (std_msgs/Float64) has no header: each {kind} is taken '
                             "at the bag's receive time")
        out.measured += [(log, kind, stamp, value) for (log, stamp, value), bad
                         in zip(taken, refused.tolist()) if not bad]
    out.measured.sort(key=lambda m: m[0])
    return out
