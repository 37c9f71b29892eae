"""Replay a recording through rclpy with its original timing, for machines without rosbag2.

Raw CDR payloads are published as they were recorded (rclpy publishes serialized bytes), on the
recorded topics with the recorded types.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
import math
import os
import time
from typing import Any

import rclpy
from rclpy.duration import Duration
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.publisher import Publisher
from rclpy.signals import SignalHandlerOptions

from gear_dynamics.bag.layout import TOPIC_NAMES
from gear_dynamics.ros.messages import CLOCK_QOS, message_class, replayed_qos
from gear_dynamics.ros.signals import ShutdownRequest, SignalGate

#: Longest wait for subscribers to match before the clock starts, s (``--wait``).
DEFAULT_WAIT = 5.0
#: Once one publisher is matched, how long the graph must show no further unmatched subscriber
#: before the clock starts, s: endpoints of one participant match within a moment of each other.
SETTLE = 0.3

#: Longest wait at the end for the subscribers to acknowledge what was sent, per topic, s.
ACK_WAIT = 2.0

#: Topics left out unless asked for: the 20 kHz per-sample channel (one message per sample)
#: is what makes a replay fall behind; ``dte_samples`` carries the same samples in batches.
SKIPPED_BY_DEFAULT = (TOPIC_NAMES['dte_full'],)


@dataclass
class ReplayStats:
    """What a replay did.

    Attributes
    ----------
    sent : int
        Messages published.
    recorded_s : float
        Recorded time span replayed, s (log time).
    wall_s : float
        Wall time it took, s.
    interrupted : bool
        Ctrl-C (or a shutdown) ended the replay before its end.
    rate : float
        The requested rate.
    matched, publishers : int
        Publishers matched by a subscriber when the clock started, of all created.
    waited_s : float
        Wall time spent waiting for subscribers to match, s.
    """

    # What was sent, over how much of the recording, how fast, and whether it was cut short.
    sent: int = 0
    recorded_s: float = 0.0
    wall_s: float = 0.0
    interrupted: bool = False
    rate: float = 1.0
    # Who listened before the clock started, and how long that took.
    matched: int = 0
    publishers: int = 0
    waited_s: float = 0.0

    @property
    def achieved_rate(self) -> float:
        """Recorded seconds per wall second (nan before anything was sent)."""
        return self.recorded_s / self.wall_s if self.wall_s > 0 else math.nan

    @property
    def held(self) -> bool:
        """The requested rate was held within 1 %."""
        return not self.wall_s or abs(self.achieved_rate / self.rate - 1.0) <= 0.01


def run(path: str, rate: float = 1.0, loop: bool = False, delay: float = 0.5,
        topics: Sequence[str] | None = None, clock: bool = False,
        progress: Callable[[int], None] | None = None,
        args: list[str] | None = None, wait: float = DEFAULT_WAIT) -> ReplayStats:
    """The ``replay`` command's process: init rclpy, replay on a node of its own, shut down.

    Ctrl-C (or SIGTERM) ends the replay early. The signals are the process's, not rclpy's:
    rclpy's handler would shut the context down under a publish in progress, which then fails
    with rcl's "context is invalid" instead of ending the replay (seen under load).
    """
    gate = SignalGate()
    gate.arm()
    node = None
    try:
        rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
        node = rclpy.create_node('gear_dynamics_replay')
        return replay(node, path, rate=rate, loop=loop, delay=delay, topics=topics,
                      clock=clock, progress=progress, wait=wait)
    except ShutdownRequest:                # before the replay began
        return ReplayStats(rate=rate, interrupted=True)
    finally:
        gate.hold()                        # the clean-up runs to its end
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
        gate.restore()


def wait_for_subscribers(node: Node, pubs: Sequence[Publisher], wait: float,
                         settle: float = SETTLE) -> tuple[int, float]:
    """Wait (at most ``wait`` s of wall time) until the subscribers there are have matched.

    Ends early when every publisher is matched, or when at least one is and, for ``settle`` s,
    no topic has shown a subscriber in the graph that its publisher has not matched yet
    (discovery is done). Returns (matched publishers, seconds waited).
    """
    start = time.monotonic()
    end = start + max(wait, 0.0)
    quiet_since = None
    while True:
        now = time.monotonic()
        matched = [p.get_subscription_count() > 0 for p in pubs]
        if all(matched) or now >= end:
            break
        pending = any(not m and node.count_subscribers(p.topic_name) > 0
                      for p, m in zip(pubs, matched))
        if any(matched) and not pending:
            quiet_since = quiet_since or now
            if now - quiet_since >= settle:
                break
        else:
            quiet_since = None
        time.sleep(0.01)
    return sum(p.get_subscription_count() > 0 for p in pubs), time.monotonic() - start


def _selected(topic: str, topics: Sequence[str] | None) -> bool:
    if topics is None:
        return not any(topic.endswith('/' + t) for t in SKIPPED_BY_DEFAULT)
    return any(topic == t or topic.endswith('/' + t.lstrip('/')) for t in topics)


def replay(node: Node, path: str, rate: float = 1.0, loop: bool = False, delay: float = 0.5,
           topics: Sequence[str] | None = None, clock: bool = False,
           progress: Callable[[int], None] | None = None,
           wait: float = DEFAULT_WAIT) -> ReplayStats:
    """Republish the messages of ``path`` on ``node`` at ``rate`` times real time.

    All publishers are created first; the clock starts once the subscribers there are have
    matched them (:func:`wait_for_subscribers`, at most ``wait`` s), and no earlier than
    ``delay`` s (wall clock, as ``ros2 bag play --delay``): messages published before a
    subscriber matched would be lost to it. ``topics`` selects topics by name or suffix
    (default: all but :data:`SKIPPED_BY_DEFAULT`); ``clock`` also publishes ``/clock``
    (rosgraph_msgs/Clock, the recorded time) before every message whose time moved on, so that
    nodes with
    ``use_sim_time`` run on the recording's time. Returns what was sent and the rate achieved.
    """
    from mcap.reader import make_reader
    from rosgraph_msgs.msg import Clock

    from gear_dynamics.bag import bad_input_errors, bag_files
    from gear_dynamics.bag.reader import is_bad_input
    bad_input = bad_input_errors()
    files = bag_files(path) if os.path.isdir(path) else [path]
    stats = ReplayStats(rate=rate)
    clock_pub = node.create_publisher(Clock, '/clock', CLOCK_QOS) if clock else None
    try:
        pubs: dict[str, Publisher] = {}

        def publisher(schema_name: str, channel: Any) -> Publisher:
            # With the QoS the topic was recorded with (a rig's best-effort inputs stay so).
            topic = channel.topic
            if topic not in pubs:
                pubs[topic] = node.create_publisher(
                    message_class(schema_name), topic,
                    replayed_qos(channel.metadata.get('offered_qos_profiles')))
            return pubs[topic]

        for file in files:                 # publishers first, then time for discovery
            try:
                with open(file, 'rb') as f:
                    summary = make_reader(f).get_summary()
            except bad_input as e:
                if not is_bad_input(e):
                    raise
                summary = None             # a damaged file: publishers come with its messages
            if summary is not None:
                for channel in summary.channels.values():
                    if _selected(channel.topic, topics):
                        publisher(summary.schemas[channel.schema_id].name, channel)
        t_wait = time.monotonic()
        stats.publishers = len(pubs) + (clock_pub is not None)
        stats.matched, _ = wait_for_subscribers(
            node, [p for p in pubs.values()] + ([clock_pub] if clock_pub else []), wait)
        time.sleep(max(0.0, delay - (time.monotonic() - t_wait)))
        stats.waited_s = time.monotonic() - t_wait
        first_log = last_log = None
        done_s = 0.0                       # recorded seconds of the passes already finished
        first_wall = last_wall = time.monotonic()
        while True:
            start_log = start_wall = None
            clock_ns = -1
            for file in files:
                with open(file, 'rb') as f:
                    try:
                        for schema, channel, message in make_reader(f).iter_messages(
                                log_time_order=True):
                            if not _selected(channel.topic, topics):
                                continue
                            if start_log is None:
                                start_log, start_wall = message.log_time, time.monotonic()
                                if first_log is None:
                                    first_log, first_wall = start_log, start_wall
                            due = start_wall + (message.log_time - start_log) * 1e-9 / rate
                            wait = due - time.monotonic()
                            if wait > 0:
                                time.sleep(wait)
                            if clock_pub is not None and message.log_time > clock_ns:
                                clock_ns = message.log_time
                                msg = Clock()
                                msg.clock.sec, msg.clock.nanosec = divmod(clock_ns, 10**9)
                                clock_pub.publish(msg)
                            publisher(schema.name, channel).publish(message.data)
                            last_wall = time.monotonic()
                            stats.sent += 1
                            last_log = message.log_time
                            stats.recorded_s = done_s + (last_log - start_log) * 1e-9
                            if progress is not None:
                                progress(1)
                    except bad_input as e:
                        if not is_bad_input(e):
                            raise      # a bug, not damage
                        # a damaged file: what could be read went out
            done_s = stats.recorded_s
            if not loop:
                break
        # What was sent reaches every reliable subscriber before the process ends, and its
        # publishers with it (under load the last message was still in flight: one of 110
        # lost in a CI run).
        for pub in [*pubs.values(), *([clock_pub] if clock_pub else [])]:
            pub.wait_for_all_acked(Duration(seconds=ACK_WAIT))
    except (KeyboardInterrupt, ExternalShutdownException, ShutdownRequest):
        stats.interrupted = True
    # Up to the last message sent: reading the rest of a file after it is no part of the rate.
    stats.wall_s = last_wall - first_wall if first_log is not None else 0.0
    return stats
