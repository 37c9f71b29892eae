"""MCAP files record by record: some topics' raw messages streamed, and why a file gave none."""

from __future__ import annotations

from collections.abc import Callable, Iterator
import os
from typing import Any

from gear_dynamics.bag.decoding import bad_input_errors, is_bad_input
from gear_dynamics.bag.mcap_writer import MAGIC


def mcap_records(f: Any) -> Iterator[Any]:
    """The records of an open MCAP file, CRCs checked, no record larger than the file."""
    from mcap.stream_reader import StreamReader
    # A corrupted length is damage, not a request for gigabytes (the reader's default limit is
    # 4 GiB); a flipped bit in a chunk stops reading there instead of giving a wrong sample.
    size = os.fstat(f.fileno()).st_size
    return StreamReader(f, skip_magic=False, validate_crcs=True,
                        record_size_limit=max(size, 1024)).records


def finished_file(f: Any) -> bool:
    """Whether an open MCAP file ends with the magic (is finished); leaves it at its start."""
    f.seek(0, os.SEEK_END)
    finished = f.tell() >= 2 * len(MAGIC)
    if finished:
        f.seek(-len(MAGIC), os.SEEK_END)
        finished = f.read() == MAGIC
    f.seek(0)
    return finished


def unreadable_reason(path: str) -> str:
    """Why an MCAP file gave nothing: cut short (it starts as one) or not MCAP at all."""
    with open(path, 'rb') as f:
        head = f.read(8)
    size = os.path.getsize(path)
    if len(head) == len(MAGIC) and head == MAGIC:
        return (f'not a complete recording: the MCAP file ends after {size} bytes, before its '
                'first message (cut short, or still being written)')
    return 'not a readable MCAP file'


def raw_messages(path: str, topics: set[str]) -> Iterator[tuple[str, int, int, bytes]]:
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
                found = iter_indexed(f, wanted) if finished_file(f) else None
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
    for record in mcap_records(f):
        if isinstance(record, Channel):
            if wanted(record.topic):
                topics[record.id] = record.topic
        elif isinstance(record, Message) and record.channel_id in topics:
            yield topics[record.channel_id], record.log_time, record.publish_time, record.data
