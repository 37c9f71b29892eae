"""Replay a recording through rclpy with its original timing, for machines without rosbag2.

Raw CDR payloads are published as they were recorded (rclpy publishes serialized bytes), on the
recorded topics with the recorded types.
"""

from __future__ import annotations

from collections.abc import Callable
import importlib
import time

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.qos import QoSProfile, ReliabilityPolicy


def message_class(type_name: str) -> type:
    """The generated class of ``pkg/msg/Type``."""
    pkg, _, name = type_name.split('/')
    return getattr(importlib.import_module(f'{pkg}.msg'), name)


def replay(path: str, rate: float = 1.0, loop: bool = False, delay: float = 0.5,
           progress: Callable[[int], None] | None = None, args: list[str] | None = None) -> int:
    """Republish every message of ``path`` at ``rate`` times real time; returns messages sent.

    All publishers are created first and ``delay`` seconds are left for discovery (as
    ``ros2 bag play --delay``): messages published before a subscriber matched would be lost.
    """
    from mcap.exceptions import McapError
    from mcap.reader import make_reader

    rclpy.init(args=args)
    node = rclpy.create_node('gear_dynamics_replay')
    sent = 0
    try:
        pubs: dict[int, object] = {}
        with open(path, 'rb') as f:
            summary = make_reader(f).get_summary()
        if summary is not None:
            for channel in summary.channels.values():
                schema = summary.schemas[channel.schema_id]
                pubs[channel.id] = node.create_publisher(
                    message_class(schema.name), channel.topic,
                    QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE))
        time.sleep(delay)
        while True:
            with open(path, 'rb') as f:
                reader = make_reader(f)
                start_log = start_wall = None
                try:
                    for schema, channel, message in reader.iter_messages(log_time_order=True):
                        if channel.id not in pubs:
                            cls = message_class(schema.name)
                            pubs[channel.id] = node.create_publisher(
                                cls, channel.topic, QoSProfile(
                                    depth=100, reliability=ReliabilityPolicy.RELIABLE))
                        if start_log is None:
                            start_log, start_wall = message.log_time, time.monotonic()
                        due = start_wall + (message.log_time - start_log) * 1e-9 / rate
                        delay = due - time.monotonic()
                        if delay > 0:
                            time.sleep(delay)
                        pubs[channel.id].publish(message.data)
                        sent += 1
                        if progress is not None:
                            progress(1)
                except McapError:
                    pass      # a truncated file: what was read went out
            if not loop:
                break
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return sent
