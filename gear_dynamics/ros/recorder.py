"""sim_node's recorder glue: serializes with rclpy and hands CDR bytes to the core MCAP writer.

Recording inside the node means nothing is lost to the middleware: every message the node
publishes is written with its own time, the full-rate samples go in as one stamped message each
(``dte_full``), and every accepted command is written on its command topic with the time it took
effect (log time) and the time it arrived (publish time).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from rclpy.serialization import serialize_message

from gear_dynamics.bag.layout import FRAME_ID
from gear_dynamics.bag.writer import ChannelSpec, McapRecorder, qos_profile, vector3_stamped_cdr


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
        topic key -> (resolved topic name, message class, depth) of every published topic.
    full_topic : str or None
        Resolved name of the per-sample channel (``.../dte_full``); None to leave it out.
    """

    def __init__(self, recorder: McapRecorder, publishers: dict[str, tuple[str, type, int]],
                 full_topic: str | None) -> None:
        self.core = recorder
        self.handles = {key: recorder.channel(ChannelSpec(topic, type_name(cls),
                                                          (qos_profile(depth=depth),)))
                        for key, (topic, cls, depth) in publishers.items()}
        self.full = (recorder.channel(ChannelSpec(full_topic, 'geometry_msgs/msg/Vector3Stamped',
                                                  (qos_profile(depth=100),)))
                     if full_topic else None)

    def write(self, key: str, msg: Any, t_ns: int, publish_ns: int | None = None) -> None:
        """Serialize and write one message of a recorded topic."""
        if key in self.handles:
            self.core.write(self.handles[key], t_ns, serialize_message(msg), publish_ns)

    def write_samples(self, t_ns: np.ndarray, dte: np.ndarray, rate: np.ndarray,
                      force: np.ndarray) -> None:
        """The full-rate samples, one stamped message each."""
        if self.full is not None and t_ns.size:
            self.core.write_many(self.full, t_ns, vector3_stamped_cdr(t_ns, dte, rate, force,
                                                                      FRAME_ID))

    def status(self) -> dict[str, Any]:
        """Key values for the diagnostics."""
        s = self.core.stats
        return {'recording': self.core.bag, 'recording_messages': s.messages,
                'recording_files': len(s.files), 'recording_error': self.core.error or 'none'}

    def close(self) -> None:
        """Finish the file."""
        self.core.close()

