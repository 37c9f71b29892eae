"""The rig's own topics recorded in the node's bag beside the twin's (``record.topics``).

Encoders, a transmission-error sensor, accelerometers, the bench's setpoints: any installed
message type. While a recording runs, every named topic is looked up in the graph (its type
from the first publisher seen), subscribed to raw (the CDR bytes go to the bag as they came,
nothing is decoded) with a QoS its publishers can serve, and recorded with the node clock's
time of arrival. A topic that has not appeared is looked for again once a second and named on
``/diagnostics``. Nothing of it reaches the model: the twin's run, and its re-simulation, are
the same with or without them.
"""

from __future__ import annotations

from typing import Any

from rclpy.node import Node
from rclpy.subscription import Subscription

from gear_dynamics.bag.writer import DefinitionNotFound, message_definition
from gear_dynamics.ros.executors import drained
from gear_dynamics.ros.messages import message_class, recorded_qos, subscription_qos
from gear_dynamics.ros.recorder import NodeRecorder


class RigTopics:
    """The ``record.topics`` of a node: found, subscribed and recorded while it records.

    Parameters
    ----------
    node : rclpy.node.Node
        The node that records (its graph, clock and logger).
    names : list of str
        The topics, as given (relative names resolve in the node's namespace); '' is none.
    own : set of str
        The node's own recorded topics (resolved): recorded already, so not again.
    """

    def __init__(self, node: Node, names: list[str], own: set[str] = frozenset()) -> None:
        self._node = node
        resolved = [node.resolve_topic_name(n.strip()) for n in dict.fromkeys(names)
                    if n.strip()]
        self.names = [n for n in dict.fromkeys(resolved) if n not in own]
        self.ignored = [n for n in resolved if n in own]
        self._subs: dict[str, Subscription] = {}
        self.types: dict[str, str] = {}
        self.received: dict[str, int] = dict.fromkeys(self.names, 0)
        #: topic -> why it is not recorded ('' once it is).
        self.problems: dict[str, str] = dict.fromkeys(self.names, 'not recording')
        self._recorder: NodeRecorder | None = None

    def start(self, recorder: NodeRecorder) -> None:
        """Record into ``recorder`` from now on: subscribe to what the graph has."""
        self._recorder = recorder
        self.types.clear()
        for name in self.names:
            self.problems[name] = 'not published (yet)'
        self.discover()

    def stop(self) -> None:
        """Stop recording: the subscriptions go (no cost between recordings)."""
        for sub in self._subs.values():
            self._node.destroy_subscription(sub)
        self._subs.clear()
        self._recorder = None
        for name in self.names:
            self.problems[name] = 'not recording'

    def discover(self) -> None:
        """Subscribe to every named topic the graph now has a publisher on."""
        if self._recorder is None or len(self._subs) == len(self.names):
            return
        graph = dict(self._node.get_topic_names_and_types())
        for name in self.names:
            if name in self._subs or name not in graph:
                continue
            type_name = graph[name][0]
            try:
                message_definition(type_name)
                msg_class = message_class(type_name)
            except (DefinitionNotFound, ImportError, AttributeError, ValueError):
                self.problems[name] = f'{type_name} is not installed here: not recorded'
                continue
            publishers = [i.qos_profile for i in
                          self._node.get_publishers_info_by_topic(name)]
            qos = subscription_qos(publishers)
            self._recorder.add_topic(name, name, type_name, recorded_qos(qos))
            self._subs[name] = drained(self._node.create_subscription(
                msg_class, name, lambda data, n=name: self._on_message(n, data), qos, raw=True))
            self.types[name] = type_name
            self.problems[name] = ''
            self._node.get_logger().info(f'recording {name} ({type_name})')

    def _on_message(self, name: str, data: bytes) -> None:
        self.received[name] += 1
        if self._recorder is not None:
            self._recorder.write_raw(name, data, self._node.get_clock().now().nanoseconds)

    def status(self) -> dict[str, Any]:
        """Key values for the diagnostics: what is recorded, what is missing and why."""
        if not self.names:
            return {}
        return {'rig_topics_recorded': ', '.join(f'{n} ({self.received[n]})' for n in self.names
                                                 if not self.problems[n]) or 'none',
                'rig_topics_missing': '; '.join(f'{n}: {self.problems[n]}' for n in self.names
                                                if self.problems[n]) or 'none'}
