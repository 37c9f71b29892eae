"""sim_node's recording: when it records, and the glue that hands CDR bytes to the core writer.

:class:`RecordingControl` is the lifecycle (``record.enabled``, ``~/set_recording``, a failed
start, the bag finished on stop); :class:`NodeRecorder` serializes with rclpy and writes.

Recording inside the node means nothing is lost to the middleware: every message the node
publishes is written with its own time, the full-rate samples go in as one stamped message each
(``dte_full``), and every accepted command is written on its command topic with the time it took
effect (log time) and the time it arrived (publish time).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

import numpy as np
from rclpy.serialization import serialize_message

from gear_dynamics.bag.cdr import vector3_stamped_batch
from gear_dynamics.bag.layout import FRAME_ID, TOPICS
from gear_dynamics.bag.writer import ChannelSpec, McapRecorder, qos_profile


def type_name(msg_class: type) -> str:
    """``pkg/msg/Type`` of a generated message class."""
    return f"{msg_class.__module__.split('.')[0]}/msg/{msg_class.__name__}"


class NodeRecorder:
    """Records the node's topics into an :class:`McapRecorder`.

    Parameters
    ----------
    recorder : McapRecorder
        The open core writer.
    publishers : dict
        topic key -> (resolved topic name, message class, QoS in the bag's form) of every
        topic the node publishes or subscribes to (:func:`messages.recorded_qos`).
    full_topic : str or None
        Resolved name of the per-sample channel (``.../dte_full``); None to leave it out.
    """

    def __init__(self, recorder: McapRecorder,
                 publishers: dict[str, tuple[str, type, dict[str, Any]]],
                 full_topic: str | None) -> None:
        self.core = recorder
        self.handles = {key: recorder.channel(ChannelSpec(topic, type_name(cls), (qos,)))
                        for key, (topic, cls, qos) in publishers.items()}
        full = TOPICS['dte_full']
        self.full = (recorder.channel(ChannelSpec(full_topic, full.type,
                                                  (qos_profile(full.reliable, full.depth),),
                                                  full.own_chunks))
                     if full_topic else None)

    def add_topic(self, key: str, topic: str, type_name: str, qos: dict[str, Any]) -> None:
        """A further channel (a rig's topic): ``type_name`` ``pkg/msg/Type``, its offered QoS."""
        self.handles[key] = self.core.channel(ChannelSpec(topic, type_name, (qos,)))

    def write_raw(self, key: str, data: bytes, t_ns: int, publish_ns: int | None = None) -> None:
        """Write CDR bytes as they arrived, at log time ``t_ns`` (publish time: the same)."""
        if key in self.handles:
            self.core.write(self.handles[key], t_ns, data, t_ns if publish_ns is None
                            else publish_ns)

    def write(self, key: str, msg: Any, t_ns: int, publish_ns: int | None = None) -> None:
        """Serialize and write one message of a recorded topic."""
        if key in self.handles:
            self.core.write(self.handles[key], t_ns, serialize_message(msg), publish_ns)

    def write_samples(self, t_ns: np.ndarray, dte: np.ndarray, rate: np.ndarray,
                      force: np.ndarray) -> None:
        """The full-rate samples, one stamped message each."""
        if self.full is not None and t_ns.size:
            self.core.write_many(self.full, t_ns, vector3_stamped_batch(t_ns, dte, rate, force,
                                                                      FRAME_ID))

    def status(self) -> dict[str, Any]:
        """Key values for the diagnostics."""
        s = self.core.stats
        return {'recording': self.core.bag, 'recording_messages': s.messages,
                'recording_files': len(s.files), 'recording_error': self.core.error or 'none'}

    def close(self) -> None:
        """Finish the file."""
        self.core.close()


class RecordingControl:
    """Whether the node records, the recording open now, and why the last start failed.

    Parameters
    ----------
    wanted : bool
        ``record.enabled``: record from the first tick on.
    logger : object
        Where the start, the end and a failure are logged (the node's rclpy logger).
    """

    def __init__(self, wanted: bool, logger: Any) -> None:
        self.wanted = wanted
        self.recorder: NodeRecorder | None = None
        self.failure = ''
        self._log = logger

    @property
    def error(self) -> str:
        """Why recording stopped or could not start ('' while it works)."""
        return self.recorder.core.error if self.recorder is not None else self.failure

    def start(self, settings: Mapping[str, Any], metadata: Callable[[], dict[str, Any]],
              publishers: dict[str, tuple[str, type, int]], full_topic: str | None) -> str:
        """Open a new bag, unless one is open; returns its directory ('' if it failed).

        ``settings`` are the node's ``record.*`` values (path, compression, chunk and split
        sizes in bytes, split duration in s); ``metadata`` makes the bag's ``gear_dynamics``
        record (the run as it is now).
        """
        if self.recorder is not None:
            return self.recorder.core.bag
        try:
            core = McapRecorder(settings['record.path'], metadata(),
                                compression=settings['record.compression'],
                                chunk_size=settings['record.chunk_size'],
                                split_size=settings['record.split_size'],
                                split_duration=settings['record.split_duration'])
        except ValueError as e:
            self.failure = str(e)
            return ''
        self.recorder = NodeRecorder(core, publishers, full_topic)
        if not core.ok:
            self._log.error(f'recording failed: {core.error}')
        else:
            self._log.info(f'recording to {core.bag}')
        return core.bag

    def stop(self) -> str:
        """Finish the bag (every file's summary and index, metadata.yaml); returns its path."""
        rec, self.recorder = self.recorder, None
        if rec is None:
            return ''
        rec.close()
        self._log.info(f'recording finished: {rec.core.bag} ({rec.core.stats.messages} messages)')
        return rec.core.bag

    def status(self) -> dict[str, Any]:
        """The recorder's key values for the diagnostics ({} when not recording)."""
        return self.recorder.status() if self.recorder is not None else {}
