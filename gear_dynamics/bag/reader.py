"""Reading recordings: a rosbag2 bag directory or one MCAP file, tolerating damage.

No rclpy: files are read with the ``mcap`` stream reader and decoded with ``mcap-ros2-support``
from the schemas the file carries. A truncated or corrupt file yields whatever could be read,
with ``Recording.damage`` saying where reading stopped.

The layers under it: :mod:`~gear_dynamics.bag.recording` (what was read),
:mod:`~gear_dynamics.bag.decoding` (schemas, decoders, damage),
:mod:`~gear_dynamics.bag.streaming` (MCAP records streamed); the names their readers use are
re-exported here.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from contextlib import contextmanager
import gc
import os
import re
from typing import Any

from gear_dynamics.bag.decoding import (
    bad_input_errors,
    decode_json,
    decode_payload,
    decoder_or_none,
    installed_text,
    is_bad_input,
    payload_errors,
    schema_decoder,
)
from gear_dynamics.bag.layout import (
    BAG_FILE_PATTERN,
    checked_metadata,
    METADATA_FILE,
    METADATA_NAME,
)
from gear_dynamics.bag.recording import (  # noqa: F401 - re-exported
    checked_gear_set,
    Recording,
    RecordingError,
    SampleBlocks,
    TopicCount,
)
from gear_dynamics.bag.streaming import finished_file, mcap_records, unreadable_reason


def read(path: str, topics: set[str] | None = None, exclude: set[str] | None = None, *,
         indexed: bool = True) -> Recording:
    """Read a recording: a bag directory (every ``<bag>_<n>.mcap`` in order) or one MCAP file.

    Decodes messages of ``topics`` (name suffixes; all if None) but not of ``exclude``; every
    topic is counted (``Recording.counts``). A damaged file yields what could be read, with
    ``Recording.damage`` saying where reading stopped. Raises RecordingError only when nothing
    at all can be read. ``indexed=False`` reads every file record by record even when it is
    finished (what a damaged file gets anyway): slower, the same result.
    """
    with gc_paused():
        if os.path.isdir(path):
            return read_bag(path, topics, exclude, indexed=indexed)
        return _read_file(path, topics, exclude, indexed)


@contextmanager
def gc_paused() -> Iterator[None]:
    """Python's cyclic garbage collector paused while messages are decoded by the thousand.

    Every decoded message is a few new tracked objects, none in a cycle; with the collector
    on, its passes over the growing heap cost twice the decoding itself (a 60 s rig bag, 120 000
    JointState and WrenchStamped at 1 kHz: 3.1-4.4 s against 1.0-1.3 s read with it paused).
    It runs again afterwards (if it was on), whatever happens.
    """
    was = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if was:
            gc.enable()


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
            if not finished_file(f):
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
        dec = decoder_or_none(rec, factory, ch, schemas.get(ch.schema_id))
        _decode_into(rec, topic, raw, dec)
    return checked_gear_set(rec)


def _decode_into(rec: Recording, topic: str, raw: list[tuple[int, int, bytes]],
                 dec: Any) -> None:
    """Decode a topic's raw messages into ``rec.messages``; an undecodable one is damage."""
    if dec is None:
        return
    out = rec.messages[topic]
    for log, pub, data in raw:
        if (msg := decode_payload(rec, topic, dec, data)) is not None:
            out.append((log, pub, msg))


def _read_db3_file(path: str, wanted: Callable[[str], bool]) -> Recording:
    """One file of rosbag2's sqlite3 storage (a database: complete, or not readable at all)."""
    from types import SimpleNamespace

    from mcap_ros2.decoder import DecoderFactory

    from gear_dynamics.bag.db3 import DB_ERRORS, read_db3
    if not os.path.isfile(path):
        raise RecordingError(f'{path}: no such file')
    try:
        found = read_db3(path, wanted, installed_text)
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
        _decode_into(rec, topic, raw, decoder_or_none(rec, factory, channel, schema))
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
            for record in mcap_records(f):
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
                            decoders[ch.id] = schema_decoder(factory, ch,
                                                             schemas.get(ch.schema_id))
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
                raise RecordingError(f'{path}: {unreadable_reason(path)} ({what})') from None
            rec.damage = f'reading stopped after {count} messages ({what})'
    if not rec.summary and not rec.damage:
        rec.damage = 'no summary: the file was not finished (crash or still being written)'
    return checked_gear_set(rec)
