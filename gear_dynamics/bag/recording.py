"""What was read from a recording: topics, counts, decoded messages, metadata, damage.

:class:`Recording` and its views: streams of any topic, the full-rate sample blocks.
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass, field
import struct
from types import MappingProxyType
from typing import Any

import numpy as np

from gear_dynamics.bag import cdr
from gear_dynamics.bag.decoding import decode_payload, decoder_or_none, stamped_as_installed
from gear_dynamics.bag.fields import header_ns, stamp_ns
from gear_dynamics.bag.layout import (
    BEARINGS,
    physical_from_metadata,
    PointLayout,
    SAMPLE_FIELDS,
    SAMPLES,
    twin_from_metadata,
)
from gear_dynamics.bag.streaming import raw_messages
from gear_dynamics.model.params import PhysicalParams
from gear_dynamics.realtime import VirtualGearPair

#: Samples in a block of a full-rate topic read in blocks (one block of each in memory).
BLOCK = 1 << 16
#: The full-rate DTE samples' layout, whatever their batches declare (:meth:`Recording.
#: iter_samples`; a batch whose data does not hold its points is left out as damage).
SAMPLE_LAYOUT = MappingProxyType({'dte_samples': SAMPLES})


class RecordingError(Exception):
    """A file that is not a readable recording at all (one line for the user)."""


@dataclass
class TopicCount:
    """How many messages a topic has and when the first and last were logged (ns).

    Counted for every topic, decoded or not: a reader asked for a few topics still knows the
    whole file's counts and rates.
    """

    count: int = 0
    first_ns: int = 0
    last_ns: int = 0

    def add(self, log_time_ns: int) -> None:
        """Count one message logged at ``log_time_ns``."""
        if self.count == 0 or log_time_ns < self.first_ns:
            self.first_ns = log_time_ns
        self.last_ns = max(self.last_ns, log_time_ns) if self.count else log_time_ns
        self.count += 1

    def merge(self, other: TopicCount) -> None:
        """Add the counts of another file of the same bag."""
        if other.count:
            self.first_ns = min(self.first_ns, other.first_ns) if self.count else other.first_ns
            self.last_ns = max(self.last_ns, other.last_ns)
            self.count += other.count

    @property
    def rate_hz(self) -> float | None:
        """Mean message rate over the topic's span, Hz (None for fewer than two in no time)."""
        span = (self.last_ns - self.first_ns) * 1e-9
        return (self.count - 1) / span if span > 0 else None


@dataclass
class Recording:
    """What could be read from one MCAP file.

    Attributes
    ----------
    path : str
        The file, or the bag directory.
    metadata : dict
        The ``gear_dynamics`` metadata record, JSON values decoded ({} if absent).
    topics : dict
        topic -> message type name.
    messages : dict
        topic -> list of (log_time_ns, publish_time_ns, decoded message).
    damage : str
        '' for a complete file, else why and where reading stopped.
    summary : bool
        Whether every file has its summary (it was finished cleanly).
    files : list of str
        The MCAP files read, in order.
    counts : dict
        topic -> :class:`TopicCount` of every message in the file, decoded or not.
    decoded : set of str
        The topics whose messages the reader decoded into ``messages``; the others are
        streamed from the files when asked for (:meth:`stream`).
    """

    path: str
    metadata: dict[str, Any] = field(default_factory=dict)
    topics: dict[str, str] = field(default_factory=dict)
    messages: dict[str, list] = field(default_factory=lambda: defaultdict(list))
    damage: str = ''
    summary: bool = False
    files: list[str] = field(default_factory=list)
    counts: dict[str, TopicCount] = field(default_factory=lambda: defaultdict(TopicCount))
    decoded: set[str] = field(default_factory=set)
    #: topic -> (channel, schema) as the first file holds them: what a stream decodes with.
    _channels: dict[str, tuple[Any, Any]] = field(default_factory=dict, repr=False)

    def topic_of(self, suffix: str) -> str | None:
        """The recorded topic whose name ends with ``suffix`` (namespaces vary)."""
        for t in self.topics:
            if t == suffix or t.endswith('/' + suffix.lstrip('/')):
                return t
        return None

    def stream(self, suffix: str) -> Iterator[tuple[int, int, Any]]:
        """Every (log_time_ns, publish_time_ns, message) of the topic ending in ``suffix``.

        In file order. From ``messages`` if the reader decoded the topic (or it was filled in
        memory), else decoded one at a time from the files, so that an hour's topic costs one
        message of memory: what :meth:`iter_samples` and the offline analysis read. A damaged
        message is left out and noted in ``damage``.
        """
        topic = self.topic_of(suffix)
        if topic is not None:
            for _, log, pub, msg in self.stream_topics([topic]):
                yield log, pub, msg

    def stream_topics(self, topics: Iterable[str]) -> Iterator[tuple[str, int, int, Any]]:
        """(topic, log_time_ns, publish_time_ns, message) of several topics in one pass.

        ``topics`` are full names. Those in memory (decoded, or filled in) come first, topic by
        topic; the others are decoded from the files in one reading, in file order.
        """
        from mcap_ros2.decoder import DecoderFactory
        streamed, decoders = set(), {}
        factory = DecoderFactory()
        for topic in topics:
            if topic in self.decoded or self.messages.get(topic) or not self.files:
                for log, pub, msg in self.messages.get(topic, []):
                    yield topic, log, pub, msg
            elif topic in self._channels:
                channel, schema = self._channels[topic]
                dec = decoder_or_none(self, factory, channel, schema)
                if dec is not None:
                    streamed.add(topic)
                    decoders[topic] = dec
        if not streamed:
            return
        for path in self.files:
            for topic, log, pub, payload in raw_messages(path, streamed):
                if (msg := decode_payload(self, topic, decoders[topic], payload)) is not None:
                    yield topic, log, pub, msg

    def header_stamps(self, suffix: str) -> np.ndarray:
        """Every message's ``header.stamp`` (int ns) of a topic of a stamped type, in file order.

        Read from the payloads' bytes where the topic is streamed from files in CDR with the
        installed definition (no message is decoded: a tachometer's thousands of pulses a
        second), else from the decoded messages. A damaged payload is left out and noted.
        """
        topic = self.topic_of(suffix)
        if topic is None:
            return np.empty(0, np.int64)
        channel, schema = self._channels.get(topic, (None, None))
        fast = (self.files and topic not in self.decoded and not self.messages.get(topic)
                and channel is not None and channel.message_encoding == 'cdr'
                and stamped_as_installed(schema))
        if not fast:
            return np.array([header_ns(m) for _, _, m in self.stream(topic)], np.int64)
        out = []
        for path in self.files:
            for _, _, _, payload in raw_messages(path, {topic}):
                try:
                    out.append(cdr.header_stamp_ns(payload))
                except struct.error:
                    self.damage = self.damage or f'{topic}: a damaged message left out'
        return np.array(out, np.int64)

    def iter_samples(self, block: int = BLOCK) -> Iterator[dict[str, np.ndarray]]:
        """The full-rate ``dte_samples`` in blocks of at least ``block`` samples (the last less).

        Each block as :meth:`samples` gives the whole: ``t_ns`` and the SI sample fields, in
        recorded order; memory stays a block however long the recording.
        """
        for _, _, out in self.stream_blocks({'dte_samples': block}, layouts=SAMPLE_LAYOUT):
            yield out

    def stream_blocks(self, batches: Mapping[str, int], topics: Iterable[str] = (),
                      layouts: Mapping[str, PointLayout] | None = None
                      ) -> Iterator[tuple[str, int, Any]]:
        """Topics of full-rate batches in blocks, and other topics' messages, in one pass.

        What an analysis of several topics reads: the files once (each chunk decompressed
        once, however many topics it holds), not once per topic.

        Parameters
        ----------
        batches : mapping
            Name suffix -> the least samples in a block (the same blocks as
            :meth:`point_samples` gives of the topic alone).
        topics : iterable of str
            Name suffixes of other topics, given message by message.
        layouts : mapping, optional
            Suffix -> the layout a batch topic is read in (:data:`SAMPLE_LAYOUT`: what
            :meth:`iter_samples` reads); else the batches' own.

        Yields
        ------
        (suffix, log_ns, item)
            In file order: a topic's message (decoded) or a batch topic's block once it holds
            enough samples (log_ns: of the batch that filled it; 0 for each topic's rest, given
            at the end). A topic the recording does not have gives nothing.
        """
        wanted = {self.topic_of(s): s for s in [*batches, *topics]}
        wanted.pop(None, None)
        blocks: dict[str, SampleBlocks] = {}
        for topic, log, _, msg in self.stream_topics(list(wanted)):
            suffix = wanted[topic]
            if suffix not in batches:
                yield suffix, log, msg
                continue
            held = blocks.get(suffix)
            if held is None:
                layout = (layouts or {}).get(suffix) or PointLayout.of_message(msg)
                if layout is None:
                    raise RecordingError(
                        f'{self.path}: {suffix} is not a topic of full-rate batches (a '
                        'PointCloud2 of height 1, float64 fields, the first t)')
                held = blocks[suffix] = SampleBlocks(self, batches[suffix], layout)
            if (out := held.add(msg)) is not None:
                yield suffix, log, out
        for suffix, held in blocks.items():
            if (out := held.flush()) is not None:
                yield suffix, 0, out

    def samples(self) -> dict[str, np.ndarray]:
        """The full-rate samples from ``dte_samples``: t_ns, dte, dte_rate, mesh_force."""
        keys = ['t_ns', *SAMPLE_FIELDS[1:]]
        parts = list(self.iter_samples())
        if not parts:
            return {k: np.empty(0, np.int64 if k == 't_ns' else float) for k in keys}
        if len(parts) == 1:
            return parts[0]
        return {k: np.concatenate([p[k] for p in parts]) for k in keys}

    def bearing_samples(self) -> dict[str, np.ndarray]:
        """The full-rate bearing forces of ``bearing_samples``, N, and their ``t_ns``.

        Per body and axis (``pinion_x`` .. ``gear_z``); empty arrays for a recording without
        them.
        """
        blocks = SampleBlocks(self, 1 << 62, BEARINGS)
        for _, _, msg in self.stream('bearing_samples'):
            blocks.add(msg)
        out = blocks.flush()
        if out is None:
            return {k: np.empty(0, np.int64 if k == 't_ns' else float)
                    for k in ('t_ns', *BEARINGS.fields[1:])}
        return out

    def accelerometer_samples(self, block: int = 1 << 62, topic: str = 'accel_samples'
                              ) -> Iterator[dict[str, np.ndarray]]:
        """The full-rate accelerometer channels of ``accel_samples``, in blocks.

        Each block: ``t_ns`` and one array per channel, named after it (m/s^2, or V for a
        channel with a sensitivity), at least ``block`` samples (the last less). Nothing for a
        recording without them. ``topic``: another topic (a name suffix) of batches in that
        layout (:meth:`point_samples`).
        """
        return self.point_samples(topic, block)

    def point_samples(self, topic: str, block: int = 1 << 62
                      ) -> Iterator[dict[str, np.ndarray]]:
        """A topic of full-rate batches (``PointCloud2``, float64 fields, ``t`` first), in blocks.

        ``topic`` a name suffix; each block ``t_ns`` and one array per field, the layout the
        batches' own (``accel_samples``, ``encoder_samples``, ``tachometer``, a rig's).
        """
        for _, _, out in self.stream_blocks({topic: block}):
            yield out

    def gear_set(self) -> PhysicalParams:
        """The recorded SI gear set, or the default one if missing or damaged (see damage)."""
        try:
            return physical_from_metadata(self.metadata)
        except ValueError:          # the reader has said so in damage
            return PhysicalParams()

    def twin(self, unknown: str = 'not recorded by sim_node') -> VirtualGearPair:
        """The real-time core as the recording started (gear set, settings, start state).

        Raises RecordingError, ending in ``unknown`` when there is no ``gear_dynamics``
        metadata, or saying what is damaged.
        """
        if not self.metadata:
            raise RecordingError(f'{self.path}: no gear_dynamics metadata ({unknown})')
        try:
            return twin_from_metadata(self.metadata)
        except ValueError as e:
            raise RecordingError(f'{self.path}: damaged gear_dynamics metadata: {e}') from None


class SampleBlocks:
    """Full-rate batches (``dte_samples``, or another ``layout``) gathered into blocks.

    :meth:`add` takes one decoded batch and returns a block of at least ``block`` samples
    (``t_ns`` and the SI fields, :meth:`gear_dynamics.bag.layout.PointLayout.unpack`) once
    enough are held; :meth:`flush` returns the rest. A batch whose data does not hold its
    points is left out and noted in the recording's ``damage``.
    """

    def __init__(self, rec: Recording, block: int = 1 << 16,
                 layout: PointLayout = SAMPLES) -> None:
        self.rec, self.block, self.layout = rec, block, layout
        self._stamps: list[int] = []
        self._widths: list[int] = []
        self._data: list[bytes] = []
        self._held = 0

    def add(self, msg: Any) -> dict[str, np.ndarray] | None:
        """One batch; a block when at least ``block`` samples are held, else None."""
        if len(msg.data) != msg.width * self.layout.point_step:
            self.rec.damage = self.rec.damage or 'a sample batch with less data than points'
            return None
        self._stamps.append(stamp_ns(msg.header.stamp))
        self._widths.append(msg.width)
        self._data.append(msg.data if isinstance(msg.data, bytes) else bytes(msg.data))
        self._held += msg.width
        return self.flush() if self._held >= self.block else None

    def flush(self) -> dict[str, np.ndarray] | None:
        """The samples held (None if there are none)."""
        if not self._stamps:
            return None
        out = self.layout.unpack(self._stamps, self._widths, self._data)
        self._stamps, self._widths, self._data, self._held = [], [], [], 0
        return out


def checked_gear_set(rec: Recording) -> Recording:
    """Note a gear set that is there but does not validate as damage."""
    # A recording without a gear set (a rig's, or the core's alone) is not damaged; one whose
    # gear set is there but does not validate is (a wrong JSON type was noted when read).
    if 'params_si' in rec.metadata:
        try:
            physical_from_metadata(rec.metadata)
        except ValueError as e:
            note = f'damaged gear set in the metadata ({e}): the default one is used'
            rec.damage = f'{rec.damage}; {note}' if rec.damage else note
    return rec
