"""sim_node's online tracking (``track.*``): thin glue around the core's tracker.

The rig's encoder topic (``track.signal``: a ``JointState`` naming both joints, or batches) is
found in the graph and subscribed with a QoS its publishers can serve, drained a wake at a
time; each message's angles, and every tick the twin's new events, go to a worker thread that
owns the :class:`~gear_dynamics.tracking.Tracker` (the windows' runs are compiled code that
releases the GIL: the tick keeps its deadlines). The tick takes the finished records: published
on ``track`` (:func:`gear_dynamics.ros.messages.track_message`), recorded, shown on
``/diagnostics`` with the alarm (``gear.khm1 -10.4 % +- 1.2 % since 31.2 s``), and logged when
an alarm's level changes.
"""

from __future__ import annotations

from collections import deque
import queue
import threading
from typing import Any

from rclpy.node import Node
from rclpy.subscription import Subscription

from gear_dynamics.bag.rig_messages import ENCODER_TYPES, joint_angles
from gear_dynamics.model.validation import ParameterError
from gear_dynamics.realtime import RunEvent, VirtualGearPair
from gear_dynamics.realtime.rig_condition import ALARM_LEVELS
from gear_dynamics.ros import messages as M
from gear_dynamics.ros.diagnostics import TRACKING_STATUS
from gear_dynamics.ros.executors import drained
from gear_dynamics.ros.parameters import refusal
from gear_dynamics.tracking import EncoderTE, Tracker, TrackRecord, TrackSettings
from gear_dynamics.tracking.settings import EncoderSpec

#: Records kept for the tick to take (a tick takes them all; bounded if it stalls).
OUTBOX = 256
#: Items queued for the worker before the oldest signal is dropped (a worker far behind).
INBOX_MAX = 20_000


class LiveTracker:
    """The ``track.*`` of a node: the signal's subscription, the worker, the alarm's log.

    Parameters
    ----------
    node : rclpy.node.Node
        The node (its graph, clock and logger).
    settings : TrackSettings
        What is tracked and how.
    signal : str
        ``track.signal``: ``encoders:TOPIC[:PINION,GEAR]`` (ParameterError, one line, if not).
    """

    def __init__(self, node: Node, settings: TrackSettings, signal: str) -> None:
        self._node = node
        self.settings = settings
        self.spec = EncoderSpec.parse(signal)
        self.topic = node.resolve_topic_name(self.spec.topic)
        self.problem = 'not published (yet)'
        self._sub: Subscription | None = None
        self._inbox: queue.SimpleQueue = queue.SimpleQueue()
        self._outbox: deque[TrackRecord] = deque(maxlen=OUTBOX)
        self._lock = threading.Lock()
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self.tracker: Tracker | None = None
        self.latest: TrackRecord | None = None
        self.error = ''
        self.received = 0
        self.dropped = 0
        self._levels: dict[str, int] = {}
        self._t0_ns = 0
        self.discover()

    def check(self, sim: VirtualGearPair) -> None:
        """Refuse, before the node starts, what the tracker would refuse (ParameterError)."""
        Tracker(self.settings, sim.phys, sim.config, sim.snapshot())

    def start(self, sim: VirtualGearPair) -> None:
        """The tracker from the twin as it starts (its grid anchored); the worker runs."""
        self.tracker = Tracker(self.settings, sim.phys, sim.config, sim.snapshot())
        self._convert = EncoderTE(sim.phys)
        self._t0_ns = sim.t0_ns
        self._thread = threading.Thread(target=self._work, name='gear_dynamics track',
                                        daemon=True)
        self._thread.start()

    def stop(self) -> None:
        """End the worker (it finishes the window it is on)."""
        self._stop.set()
        self._inbox.put(None)
        if self._thread is not None:
            self._thread.join(timeout=5.0)

    def discover(self) -> None:
        """Subscribe to the encoder topic once the graph has it."""
        if self._sub is not None:
            return
        graph = dict(self._node.get_topic_names_and_types())
        if self.topic not in graph:
            return
        type_name = graph[self.topic][0]
        if type_name not in ENCODER_TYPES:
            self.problem = (f'{self.topic} is a {type_name}; the encoders are a '
                            'sensor_msgs/JointState naming both joints or PointCloud2 batches')
            return
        qos = M.subscription_qos([i.qos_profile for i in
                                  self._node.get_publishers_info_by_topic(self.topic)])
        self._sub = drained(self._node.create_subscription(
            M.message_class(type_name), self.topic, self._on_signal, qos))
        self.problem = ''
        self._node.get_logger().info(f'tracking {", ".join(self.settings.names)} on '
                                     f'{self.topic} ({type_name})')

    def _on_signal(self, msg: Any) -> None:
        try:
            t_ns, angles = joint_angles(msg, self.spec.joints)
        except (KeyError, AttributeError, TypeError, ValueError) as e:
            self.problem = f'{self.topic}: a message left out: {e}'
            return
        self.received += t_ns.size
        self._put(('signal', t_ns, angles))

    def feed(self, events: list[RunEvent], known: int) -> None:
        """The twin's new events (every kind) and the sample it has run to (the tick's)."""
        if self.tracker is not None:
            self._put(('events', events, known))

    def _put(self, item: tuple) -> None:
        if self._inbox.qsize() > INBOX_MAX and item[0] == 'signal':
            self.dropped += item[1].size               # far behind: the newest matter more
            return
        self._inbox.put(item)

    def _work(self) -> None:
        tracker = self.tracker
        while not self._stop.is_set():
            item = self._inbox.get()
            try:
                while item is not None:
                    if item[0] == 'signal':
                        tracker.add_signal(item[1], self._convert.convert(item[2]))
                    else:
                        tracker.add_events(item[1], item[2])
                    try:
                        item = self._inbox.get_nowait()
                    except queue.Empty:
                        item = None
                for record in tracker.step():
                    with self._lock:
                        self._outbox.append(record)
            except (ParameterError, ValueError, FloatingPointError) as e:   # said, not fatal
                self.error = f'{type(e).__name__}: {e}'

    def take(self) -> list[TrackRecord]:
        """The records finished since the last call (the tick publishes them)."""
        with self._lock:
            out = list(self._outbox)
            self._outbox.clear()
        if out:
            self.latest = out[-1]
        log = self._node.get_logger()
        for record in out:
            now = {a.name: a for a in record.alarms}
            for name in record.names:
                level = now[name].level if name in now else 0
                if level != self._levels.get(name, 0):
                    text = f'{ALARM_LEVELS[level]}: {now[name].text(self._t0_ns)}' if level else ''
                    # One call site a severity: rclpy refuses a site whose severity changes.
                    if level == 2:
                        log.error(text)
                    elif level == 1:
                        log.warning(text)
                    else:
                        log.info(f'{name} back within its levels: OK')
                self._levels[name] = level
        return out

    def publish(self, pub: Any, recorder: Any, clock: Any) -> None:
        """Publish (and record, ``recorder`` not None) the windows the worker finished."""
        for record in self.take():
            msg = M.track_message(record)
            pub.publish(msg)
            if recorder is not None:
                recorder.write('track', msg, clock.now().nanoseconds)

    def status(self, fqn: str) -> Any:
        """The ``tracking`` DiagnosticStatus: the estimates, the alarm, what is missing."""
        r = self.latest
        values: dict[str, Any] = {'track.topic': self.topic, 'track.received': self.received,
                                  'track.threshold': self.settings.threshold}
        if self.tracker is not None:
            values['track.windows'] = self.tracker.windows
            values['track.behind_s'] = self.tracker.pending_s
            values['track.skipped'] = self.tracker.skipped
        if self.dropped:
            values['track.dropped'] = self.dropped
        problems = '; '.join(p for p in (self.problem, self.error) if p)
        if r is None:
            return M.status(f'{fqn}: {TRACKING_STATUS}', 'WARN' if problems else 'OK',
                            problems or f'waiting for the first window '
                            f'({self.settings.window + self.settings.skip:g} s of signal)',
                            values)
        values.update(r.key_values())
        parts = [f'{n} {100 * c:+.2f} % +- {100 * s:.2f} %' + ('' if d else ' (held)')
                 for n, c, s, d in zip(r.names, r.change, r.change_se, r.determined)]
        alarms = [a.text(self._t0_ns) for a in r.alarms]
        message = '; '.join(alarms or parts)
        if r.note:
            message += f'; {r.note}'
        if problems:
            message += f'; {problems}'
        level = r.level if r.level or not (problems or r.note.startswith('no measured')) \
            else 1
        return M.status(f'{fqn}: {TRACKING_STATUS}', ALARM_LEVELS[level], message, values)


def from_values(node: Node, values: dict[str, Any]) -> LiveTracker | None:
    """The node's tracking from its parameter values (None unless ``track.enabled``).

    Raises ParameterError (one line naming the ``track.*`` parameter) for a bad setting.
    """
    if not values['track.enabled']:
        return None
    settings = TrackSettings.from_values(values)
    signal = values['track.signal'].strip()
    if not signal:
        raise ParameterError('track.signal', signal, "the rig's encoders, "
                             'encoders:TOPIC[:PINION,GEAR], when track.enabled')
    return LiveTracker(node, settings, signal)


def start(node: Node, values: dict[str, Any], sim: VirtualGearPair
          ) -> tuple[LiveTracker | None, str]:
    """The node's tracking, or None and why not ('' when it is off).

    A bad ``track.*`` setting is one ERROR line, and the twin runs on without it.
    """
    try:
        live = from_values(node, values)
        if live is not None:
            live.check(sim)
        return live, ''
    except ParameterError as e:
        error = refusal(e)
        node.get_logger().error(f'tracking off: {error}')
        return None, error


def diagnostic(live: LiveTracker | None, error: str, fqn: str) -> Any:
    """The ``tracking`` status of a diagnostics round (None when tracking is off and fine).

    Looks for the rig's encoders first, if they have not appeared yet.
    """
    if live is not None:
        live.discover()
        return live.status(fqn)
    if error:
        return M.status(f'{fqn}: {TRACKING_STATUS}', 'ERROR', f'tracking off: {error}', {})
    return None

