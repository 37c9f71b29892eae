"""Replay a recording through rclpy with its original timing, for machines without rosbag2.

Raw CDR payloads are published as they were recorded (rclpy publishes serialized bytes), on the
recorded topics with the recorded types.
"""

from __future__ import annotations

from collections.abc import Callable
import importlib
import os
import time

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy


def message_class(type_name: str) -> type:
    """The generated class of ``pkg/msg/Type``."""
    pkg, _, name = type_name.split('/')
    return getattr(importlib.import_module(f'{pkg}.msg'), name)


def run(path: str, rate: float = 1.0, loop: bool = False, delay: float = 0.5,
        progress: Callable[[int], None] | None = None, args: list[str] | None = None) -> int:
    """The ``replay`` command's process: init rclpy, replay on a node of its own, shut down.

    Returns the number of messages sent; Ctrl-C ends the replay early.
    """
    rclpy.init(args=args)
    node = rclpy.create_node('gear_dynamics_replay')
    try:
        return replay(node, path, rate=rate, loop=loop, delay=delay, progress=progress)
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


def replay(node: Node, path: str, rate: float = 1.0, loop: bool = False, delay: float = 0.5,
           progress: Callable[[int], None] | None = None) -> int:
    """Republish every message of ``path`` on ``node`` at ``rate`` times real time.

    All publishers are created first and ``delay`` seconds (wall clock) are left for discovery
    (as ``ros2 bag play --delay``): messages published before a subscriber matched would be
    lost. Returns the number of messages sent (fewer after Ctrl-C).
    """
    from mcap.reader import make_reader

    from gear_dynamics.bag import bad_input_errors, bag_files
    bad_input = bad_input_errors()
    files = bag_files(path) if os.path.isdir(path) else [path]
    sent = 0
    try:
        pubs: dict[str, object] = {}
        qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)

        def publisher(schema_name: str, topic: str) -> object:
            if topic not in pubs:
                pubs[topic] = node.create_publisher(message_class(schema_name), topic, qos)
            return pubs[topic]

        for file in files:                 # publishers first, then time for discovery
            try:
                with open(file, 'rb') as f:
                    summary = make_reader(f).get_summary()
            except bad_input:
                summary = None             # a damaged file: publishers come with its messages
            if summary is not None:
                for channel in summary.channels.values():
                    publisher(summary.schemas[channel.schema_id].name, channel.topic)
        time.sleep(delay)
        while True:
            start_log = start_wall = None
            for file in files:
                with open(file, 'rb') as f:
                    try:
                        for schema, channel, message in make_reader(f).iter_messages(
                                log_time_order=True):
                            if start_log is None:
                                start_log, start_wall = message.log_time, time.monotonic()
                            due = start_wall + (message.log_time - start_log) * 1e-9 / rate
                            wait = due - time.monotonic()
                            if wait > 0:
                                time.sleep(wait)
                            publisher(schema.name, channel.topic).publish(message.data)
                            sent += 1
                            if progress is not None:
                                progress(1)
                    except bad_input:
                        pass      # a damaged file: what could be read went out
            if not loop:
                break
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    return sent
