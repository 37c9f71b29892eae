"""Reading recordings: a rosbag2 bag directory or one MCAP file, tolerating damage.

No rclpy: files are read with the ``mcap`` stream reader and decoded with ``mcap-ros2-support``
from the schemas the file carries. A truncated or corrupt file yields whatever could be read,
with ``Recording.damage`` saying where reading stopped.
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
import functools
import json
import os
import re
from typing import Any

import numpy as np

from gear_dynamics.bag import cdr
from gear_dynamics.bag.fields import stamp_ns
from gear_dynamics.bag.layout import (
    BAG_FILE_PATTERN,
    BEARINGS,
    checked_metadata,
    METADATA_FILE,
    METADATA_NAME,
    physical_from_metadata,
    PointLayout,
    SAMPLE_FIELDS,
    SAMPLES,
    twin_from_metadata,
)
from gear_dynamics.bag.mcap_writer import MAGIC
from gear_dynamics.bag.writer import DefinitionNotFound, message_definition, PRIMITIVES
from gear_dynamics.model.params import PhysicalParams
from gear_dynamics.realtime import VirtualGearPair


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
                dec = _decoder_or_none(self, factory, channel, schema)
                if dec is not None:
                    streamed.add(topic)
                    decoders[topic] = dec
        if not streamed:
            return
        for path in self.files:
            for topic, log, pub, payload in _raw_messages(path, streamed):
                if (msg := _decoded(self, topic, decoders[topic], payload)) is not None:
                    yield topic, log, pub, msg

    def iter_samples(self, block: int = 1 << 16) -> Iterator[dict[str, np.ndarray]]:
        """The full-rate ``dte_samples`` in blocks of at least ``block`` samples (the last less).

        Each block as :meth:`samples` gives the whole: ``t_ns`` and the SI sample fields, in
        recorded order; memory stays a block however long the recording.
        """
        batches = SampleBlocks(self, block)
        for _, _, msg in self.stream('dte_samples'):
            if (out := batches.add(msg)) is not None:
                yield out
        if (out := batches.flush()) is not None:
            yield out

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
        blocks = None
        for _, _, msg in self.stream(topic):
            if blocks is None:
                names = tuple(f.name for f in msg.fields)
                blocks = SampleBlocks(self, block, PointLayout(names))
            if (out := blocks.add(msg)) is not None:
                yield out
        if blocks is not None and (out := blocks.flush()) is not None:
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


def _normalized(line: str, package: str) -> str:
    """One field or constant line in one spelling, whichever writer spelled it.

    ``Vector3 force`` in geometry_msgs is ``geometry_msgs/Vector3 force``; ``uint8 INT8 = 1``
    is ``uint8 INT8=1``; ``float64 w 1`` (a default, which is not on the wire) is
    ``float64 w``.
    """
    line = re.sub(r'\s*=\s*', '=', line)
    if '=' not in line:                   # a field: its default value is not on the wire
        line = ' '.join(line.split()[:2])
    kind, _, rest = line.partition(' ')
    base = re.split(r'[\[<]', kind, maxsplit=1)[0]
    suffix = kind[len(base):]
    if '/' in base:
        base = base.replace('/msg/', '/')
    elif base not in PRIMITIVES and package:
        base = f'{package}/{base}'
    return f'{base}{suffix} {rest}' if rest else base + suffix


def _definition(text: str, type_name: str = '') -> dict[str, tuple[str, ...]]:
    """A ``ros2msg`` text as {type: its field and constant lines}, in one spelling.

    Comments and spacing go, relative type names are qualified with their section's package,
    ``=`` of a constant loses its spaces: the installed ``.msg`` files and another writer's text
    (rosbags') give the same. The main type is ``''``; dependencies are named ``pkg/Type``
    however the writer spelled them (``pkg/msg/Type``).
    """
    sections: dict[str, tuple[str, ...]] = {}
    name: str | None = ''
    package = type_name.split('/', 1)[0] if '/' in type_name else ''
    lines: list[str] = []
    for raw in text.splitlines():
        if raw.startswith('===='):
            if name is not None:
                sections[name] = tuple(lines)
            name, lines = None, []
        elif name is None and raw.startswith('MSG:'):
            name = raw[4:].strip().replace('/msg/', '/')
            package = name.split('/', 1)[0]
        elif line := ' '.join(raw.split('#', 1)[0].split()):
            lines.append(_normalized(line, package))
    if name is not None:
        sections[name] = tuple(lines)
    return sections


@functools.cache
def _installed_definition(type_name: str) -> dict[str, tuple[str, ...]] | None:
    try:
        return _definition(message_definition(type_name), type_name)
    except (DefinitionNotFound, OSError):
        return None


#: Types decoded at struct speed (:mod:`gear_dynamics.bag.cdr`) when the file's schema is the
#: installed definition: the ones a node recording holds by the hundred a second.
FAST_DECODERS: dict[str, Callable[[bytes], Any]] = {
    'sensor_msgs/msg/PointCloud2': cdr.decode_point_cloud,
    'sensor_msgs/msg/JointState': cdr.decode_joint_state}


def _decoder(factory: Any, channel: Any, schema: Any) -> Any:
    """The channel's message decoder (None if there is none), built from its schema text.

    The schema text comes from the file: a damaged one makes the message-definition parser
    raise whatever its checks raise (TypeError, NameError, ...), or parse into messages without
    the fields the type has; for a type installed here, its fields must be the installed ones.
    Either is damaged input, reported as ValueError; the channel then gives no messages.
    """
    import contextlib
    import io
    name = getattr(schema, 'name', '?')
    if schema is not None and schema.encoding == 'ros2msg':
        installed = _installed_definition(schema.name)
        text = schema.data.decode('utf-8', 'replace')
        if installed is not None and _definition(text, schema.name) != installed:
            raise ValueError(f'damaged schema {name!r} (its fields differ from the installed '
                             'definition)')
        if installed is not None and channel.message_encoding == 'cdr' and \
                schema.name in FAST_DECODERS:
            return FAST_DECODERS[schema.name]
    try:
        # The parser prints what it could not parse before raising: the caller reports it.
        with contextlib.redirect_stderr(io.StringIO()):
            return factory.decoder_for(channel.message_encoding, schema)
    except Exception as e:  # noqa: BLE001 - any parse failure of untrusted schema text
        raise ValueError(f'damaged schema {name!r} ({type(e).__name__}: '
                         f'{str(e).splitlines()[0] if str(e) else ""})') from None


def bad_input_errors() -> tuple[type[BaseException], ...]:
    """The errors the MCAP and compression layers raise for damaged bytes in a file.

    mcap's readers: McapError (bad magic, opcodes, CRCs, lengths), struct.error and EOFError
    (truncation); a corrupt length: ValueError, OverflowError; a corrupt chunk: zstandard's
    ZstdError, and lz4.frame's plain RuntimeError (only that exact type counts:
    :func:`is_bad_input`). Anything else (an AttributeError, a TypeError) is a bug and
    propagates.
    """
    import struct

    from mcap.exceptions import McapError
    errors: list[type[BaseException]] = [McapError, struct.error, EOFError, ValueError,
                                         OverflowError, RuntimeError]
    try:
        import zstandard
        errors.append(zstandard.ZstdError)
    except ImportError:  # pragma: no cover - mcap requires it
        pass
    return tuple(errors)


def payload_errors() -> tuple[type[BaseException], ...]:
    """The errors mcap-ros2's CDR decoder raises for a damaged message payload.

    struct.error and EOFError (read past the end), ValueError (UnicodeDecodeError of a string),
    IndexError (a sequence length past the buffer), OverflowError (an absurd length).
    """
    import struct
    return (struct.error, EOFError, ValueError, IndexError, OverflowError)


def is_bad_input(e: BaseException) -> bool:
    """Whether an error caught as :func:`bad_input_errors` is damage (not a bug).

    A RuntimeError is damage only as lz4.frame raises it (the plain type); its subclasses
    (NotImplementedError, RecursionError) are not.
    """
    return not isinstance(e, RuntimeError) or type(e) is RuntimeError


def read(path: str, topics: set[str] | None = None, exclude: set[str] | None = None, *,
         indexed: bool = True) -> Recording:
    """Read a recording: a bag directory (every ``<bag>_<n>.mcap`` in order) or one MCAP file.

    Decodes messages of ``topics`` (name suffixes; all if None) but not of ``exclude``; every
    topic is counted (``Recording.counts``). A damaged file yields what could be read, with
    ``Recording.damage`` saying where reading stopped. Raises RecordingError only when nothing
    at all can be read. ``indexed=False`` reads every file record by record even when it is
    finished (what a damaged file gets anyway): slower, the same result.
    """
    if os.path.isdir(path):
        return read_bag(path, topics, exclude, indexed=indexed)
    return _read_file(path, topics, exclude, indexed)


#: The storage files this reader takes: MCAP, and rosbag2's sqlite3 (``.db3``).
STORAGE_SUFFIXES = ('.mcap', '.db3')


def bag_files(directory: str) -> list[str]:
    """The storage files of a bag directory in split order, as rosbag2's reindexer finds them.

    ``<bag>_<n>.mcap`` or ``<bag>_<n>.db3``; a bag whose files are named otherwise (other
    writers: ``<bag>.db3``) is found through the files its ``metadata.yaml`` lists.
    """
    found = []
    for name in os.listdir(directory):
        m = re.fullmatch(BAG_FILE_PATTERN, name)
        if m and name.endswith(STORAGE_SUFFIXES):
            found.append((int(m.group(1)), name))
    if not found:
        listed = _listed_files(os.path.join(directory, METADATA_FILE)) or []
        return [os.path.join(directory, n) for n in listed
                if n.endswith(STORAGE_SUFFIXES) and os.path.isfile(os.path.join(directory, n))]
    return [os.path.join(directory, n) for _, n in sorted(found)]


def read_bag(directory: str, topics: set[str] | None = None,
             exclude: set[str] | None = None, *, indexed: bool = True) -> Recording:
    """Read every file of a bag directory in order, and check its ``metadata.yaml``.

    ``topics``, ``exclude`` and ``indexed`` as for :func:`read`.
    """
    files = bag_files(directory)
    if not files:
        raise RecordingError(f'{directory}: no <name>_<n>.mcap (or .db3) files in this directory')
    rec = Recording(directory)
    rec.summary = True
    notes = []
    for path in files:
        try:
            part = _read_file(path, topics, exclude, indexed)
        except RecordingError as e:
            notes.append(str(e))
            rec.summary = False
            continue
        if not rec.metadata:
            rec.metadata = part.metadata
        rec.topics.update(part.topics)
        rec.decoded |= part.decoded
        for topic, pair in part._channels.items():
            rec._channels.setdefault(topic, pair)
        for topic, msgs in part.messages.items():
            rec.messages[topic].extend(msgs)
        for topic, c in part.counts.items():
            rec.counts[topic].merge(c)
        rec.summary = rec.summary and part.summary
        if part.damage:
            notes.append(f'{os.path.basename(path)}: {part.damage}')
    listed = _listed_files(os.path.join(directory, METADATA_FILE))
    names = [os.path.basename(f) for f in files]
    if listed is None:
        notes.append(f'no readable {METADATA_FILE} (the recording did not finish): '
                     f'`ros2 bag reindex {directory}` would write one from {len(names)} '
                     f'file(s)')
    elif listed != names:
        notes.append(f'{METADATA_FILE} lists {len(listed)} file(s), the directory holds '
                     f'{len(names)}: `ros2 bag reindex {directory}` would rebuild it')
    rec.files = files
    rec.damage = '; '.join(notes)
    return rec


def _listed_files(path: str) -> list[str] | None:
    import yaml
    try:
        with open(path) as f:
            doc = yaml.safe_load(f)
        return [str(p) for p in doc['rosbag2_bagfile_information']['relative_file_paths']]
    except (OSError, yaml.YAMLError, KeyError, TypeError):
        return None


def _wanted(topics: set[str] | None, exclude: set[str] | None) -> Callable[[str], bool]:
    """Whether a topic's messages are decoded: one of ``topics`` (all if None), not excluded."""
    def wanted(topic: str) -> bool:
        return (topics is None or any(topic.endswith(s) for s in topics)) and not any(
            topic.endswith(s) for s in exclude or ())
    return wanted


def _read_file(path: str, topics: set[str] | None = None, exclude: set[str] | None = None,
               indexed: bool = True) -> Recording:
    """Read one MCAP file: through its index if it is finished, else as far as it goes.

    A ``.db3`` file is rosbag2's sqlite3 storage (:mod:`gear_dynamics.bag.db3`).
    """
    if path.endswith('.db3'):
        return _read_db3_file(path, _wanted(topics, exclude))
    rec = _read_file_indexed(path, _wanted(topics, exclude)) if indexed else None
    return rec if rec is not None else _read_file_streaming(path, topics, exclude)


def _read_file_indexed(path: str, wanted: Callable[[str], bool]) -> Recording | None:
    """A finished file through its index (:mod:`gear_dynamics.bag.indexed`).

    None if it is not one, or if anything in it does not add up: the streaming reader then
    reads it and says what is damaged.
    """
    from mcap_ros2.decoder import DecoderFactory

    from gear_dynamics.bag.indexed import read_indexed
    try:
        with open(path, 'rb') as f:
            if not _finished(f):
                return None                    # not finished: no summary to trust
            found = read_indexed(f, wanted)
    except (OSError, KeyError, IndexError, UnicodeDecodeError, *bad_input_errors()) as e:
        if isinstance(e, RuntimeError) and not is_bad_input(e):
            raise
        return None
    if found is None:
        return None
    rec = Recording(path)
    rec.files, rec.summary = [path], True
    channels, schemas = found['channels'], found['schemas']
    for ch in channels.values():
        schema = schemas.get(ch.schema_id)
        rec.topics[ch.topic] = schema.name if schema else '?'
        rec._channels[ch.topic] = (ch, schema)
        if wanted(ch.topic):
            rec.decoded.add(ch.topic)
    meta = found['metadata'].get(METADATA_NAME)
    if meta is not None:
        rec.metadata, rec.damage = checked_metadata({k: decode_json(v) for k, v in meta.items()})
    for topic, (count, first, last) in found['counts'].items():
        rec.counts[topic] = TopicCount(count, first, last)
    factory = DecoderFactory()
    by_topic = {ch.topic: ch for ch in channels.values()}
    for topic, raw in found['messages'].items():
        ch = by_topic[topic]
        dec = _decoder_or_none(rec, factory, ch, schemas.get(ch.schema_id))
        _decode_into(rec, topic, raw, dec)
    return _checked_gear_set(rec)


def _decoder_or_none(rec: Recording, factory: Any, channel: Any, schema: Any) -> Any:
    """The channel's decoder, or None with the reason noted as damage."""
    try:
        dec = _decoder(factory, channel, schema)
        if dec is None:
            raise ValueError(f'no decoder for {channel.message_encoding!r}')
        return dec
    except payload_errors() as e:
        rec.damage = rec.damage or f'undecodable message on {channel.topic}: {e}'
        return None


def _decode_into(rec: Recording, topic: str, raw: list[tuple[int, int, bytes]],
                 dec: Any) -> None:
    """Decode a topic's raw messages into ``rec.messages``; an undecodable one is damage."""
    if dec is None:
        return
    out = rec.messages[topic]
    for log, pub, data in raw:
        if (msg := _decoded(rec, topic, dec, data)) is not None:
            out.append((log, pub, msg))


def _decoded(rec: Recording, topic: str, dec: Any, data: bytes) -> Any:
    """One payload decoded, or None with the reason noted as the recording's damage."""
    try:
        return dec(data)
    except payload_errors() as e:
        rec.damage = rec.damage or f'undecodable message on {topic}: {e}'
        return None


def _finished(f: Any) -> bool:
    """Whether an open MCAP file ends with the magic (is finished); leaves it at its start."""
    f.seek(0, os.SEEK_END)
    finished = f.tell() >= 2 * len(MAGIC)
    if finished:
        f.seek(-len(MAGIC), os.SEEK_END)
        finished = f.read() == MAGIC
    f.seek(0)
    return finished


def _records(f: Any) -> Iterator[Any]:
    """The records of an open MCAP file, CRCs checked, no record larger than the file."""
    from mcap.stream_reader import StreamReader
    # A corrupted length is damage, not a request for gigabytes (the reader's default limit is
    # 4 GiB); a flipped bit in a chunk stops reading there instead of giving a wrong sample.
    size = os.fstat(f.fileno()).st_size
    return StreamReader(f, skip_magic=False, validate_crcs=True,
                        record_size_limit=max(size, 1024)).records


def _installed_text(type_name: str) -> str | None:
    try:
        return message_definition(type_name)
    except (DefinitionNotFound, OSError):
        return None


def _read_db3_file(path: str, wanted: Callable[[str], bool]) -> Recording:
    """One file of rosbag2's sqlite3 storage (a database: complete, or not readable at all)."""
    from types import SimpleNamespace

    from mcap_ros2.decoder import DecoderFactory

    from gear_dynamics.bag.db3 import DB_ERRORS, read_db3
    if not os.path.isfile(path):
        raise RecordingError(f'{path}: no such file')
    try:
        found = read_db3(path, wanted, _installed_text)
    except DB_ERRORS as e:
        raise RecordingError(f'{path}: not a readable rosbag2 sqlite3 file '
                             f'({type(e).__name__}: {e})') from None
    rec = Recording(path)
    rec.files, rec.summary = [path], True
    rec.topics.update(found['topics'])
    for topic, (count, first, last) in found['counts'].items():
        rec.counts[topic] = TopicCount(count, first, last)
    for topic in rec.topics:
        rec._channels[topic] = (SimpleNamespace(topic=topic,
                                                message_encoding=found['encodings'][topic]),
                                found['schemas'].get(topic))
    rec.decoded = {topic for topic in rec.topics if wanted(topic)}
    factory = DecoderFactory()
    for topic, raw in found['messages'].items():
        schema = found['schemas'].get(topic)
        if schema is None:
            rec.damage = rec.damage or (f'{topic}: no definition of {rec.topics[topic]} in the '
                                        'bag nor installed here: not decoded')
            continue
        channel = SimpleNamespace(topic=topic, message_encoding=found['encodings'][topic])
        _decode_into(rec, topic, raw, _decoder_or_none(rec, factory, channel, schema))
    return rec


def _read_file_streaming(path: str, topics: set[str] | None = None,
                         exclude: set[str] | None = None) -> Recording:
    """Read one MCAP file record by record, as far as it goes."""
    from mcap.records import Channel, Footer, Message, Metadata, Schema
    from mcap_ros2.decoder import DecoderFactory

    bad_input = bad_input_errors()
    bad_payload = payload_errors()
    want = _wanted(topics, exclude)
    rec = Recording(path)
    rec.files = [path]
    try:
        f = open(path, 'rb')
    except OSError as e:
        raise RecordingError(f'{path}: {e.strerror}') from None
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    decoders: dict[int, Any] = {}
    factory = DecoderFactory()
    wanted: dict[int, bool] = {}
    count = 0
    with f:
        if os.fstat(f.fileno()).st_size == 0:
            raise RecordingError(f'{path}: empty file')
        try:
            for record in _records(f):
                if isinstance(record, Schema):
                    schemas[record.id] = record
                elif isinstance(record, Channel):
                    channels[record.id] = record
                    schema = schemas.get(record.schema_id)
                    rec.topics[record.topic] = schema.name if schema else '?'
                    wanted[record.id] = want(record.topic)
                    rec._channels.setdefault(record.topic, (record, schema))
                    if wanted[record.id]:
                        rec.decoded.add(record.topic)
                elif isinstance(record, Metadata) and record.name == METADATA_NAME:
                    rec.metadata, problem = checked_metadata(
                        {k: decode_json(v) for k, v in record.metadata.items()})
                    rec.damage = rec.damage or problem
                elif isinstance(record, Message):
                    count += 1
                    ch = channels.get(record.channel_id)
                    if ch is None:
                        continue
                    rec.counts[ch.topic].add(record.log_time)
                    if not wanted.get(ch.id):
                        continue
                    try:
                        if ch.id not in decoders:
                            decoders[ch.id] = None      # a schema that fails, fails once
                            decoders[ch.id] = _decoder(factory, ch, schemas.get(ch.schema_id))
                        dec = decoders[ch.id]
                        if dec is None:
                            raise ValueError(f'no decoder for {ch.message_encoding!r}')
                        msg = dec(record.data)
                    except bad_payload as e:        # a corrupt schema or payload: keep going
                        rec.damage = rec.damage or f'undecodable message on {ch.topic}: {e}'
                        continue
                    rec.messages[ch.topic].append((record.log_time, record.publish_time, msg))
                elif isinstance(record, Footer):
                    rec.summary = True
        except bad_input as e:
            if not is_bad_input(e):
                raise
            what = f'{type(e).__name__}{": " + str(e) if str(e) else ""}'
            if count == 0 and not rec.topics:
                raise RecordingError(f'{path}: {_unreadable(path)} ({what})') from None
            rec.damage = f'reading stopped after {count} messages ({what})'
    if not rec.summary and not rec.damage:
        rec.damage = 'no summary: the file was not finished (crash or still being written)'
    return _checked_gear_set(rec)


def _unreadable(path: str) -> str:
    """Why an MCAP file gave nothing: cut short (it starts as one) or not MCAP at all."""
    with open(path, 'rb') as f:
        head = f.read(8)
    size = os.path.getsize(path)
    if len(head) == len(MAGIC) and head == MAGIC:
        return (f'not a complete recording: the MCAP file ends after {size} bytes, before its '
                'first message (cut short, or still being written)')
    return 'not a readable MCAP file'


def _raw_messages(path: str, topics: set[str]) -> Iterator[tuple[str, int, int, bytes]]:
    """Some topics' raw (topic, log_ns, publish_ns, payload) in one storage file, streamed.

    Through the index of a finished MCAP file, row by row from a ``.db3``, record by record
    otherwise; damage ends the file's messages where it is (the reader has noted it).
    """
    from gear_dynamics.bag.db3 import DB_ERRORS, iter_db3
    from gear_dynamics.bag.indexed import iter_indexed
    wanted = topics.__contains__
    try:
        if path.endswith('.db3'):
            yield from iter_db3(path, wanted)
            return
        with open(path, 'rb') as f:
            try:
                found = iter_indexed(f, wanted) if _finished(f) else None
            except (KeyError, IndexError, UnicodeDecodeError, *bad_input_errors()) as e:
                if isinstance(e, RuntimeError) and not is_bad_input(e):
                    raise
                found = None
            if found is None:
                f.seek(0)
                found = _streamed_records(f, wanted)
            yield from found
    except (OSError, KeyError, IndexError, UnicodeDecodeError, *DB_ERRORS,
            *bad_input_errors()) as e:
        if isinstance(e, RuntimeError) and not is_bad_input(e):
            raise


def _streamed_records(f: Any, wanted: Callable[[str], bool]
                      ) -> Iterator[tuple[str, int, int, bytes]]:
    """The wanted topics' messages of an MCAP stream, record by record (a file not finished)."""
    from mcap.records import Channel, Message
    topics: dict[int, str] = {}
    for record in _records(f):
        if isinstance(record, Channel):
            if wanted(record.topic):
                topics[record.id] = record.topic
        elif isinstance(record, Message) and record.channel_id in topics:
            yield topics[record.channel_id], record.log_time, record.publish_time, record.data


def _checked_gear_set(rec: Recording) -> Recording:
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


def decode_json(text: str) -> Any:
    """A JSON value, or the text itself if it is not JSON (metadata values, event payloads)."""
    try:
        return json.loads(text)
    except (TypeError, ValueError):
        return text
