"""A finished MCAP file read through its index: counts in bulk, only the asked topics decoded.

A file with its summary (chunk indexes, and the message index that follows each chunk, as
rosbag2 and this package write them) says where every message of every channel lies and when
it was logged. Counts and first / last log times then come from the message indexes as numpy
arrays, and only the chunks that hold an asked-for topic are read, checked against their CRC
and decompressed; a message is parsed only if it is wanted. An hour of 20 kHz per-sample
messages costs nothing when they are not asked for.

:func:`read_indexed` returns None for a file it cannot take this way (no summary, no message
indexes, anything that does not add up): the streaming reader then reads it, damage and all.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
import struct
from typing import Any, BinaryIO
import zlib

import numpy as np

#: The MCAP opcodes read here (MCAP specification, "Records").
_CHUNK, _MESSAGE_INDEX, _MESSAGE = 0x06, 0x07, 0x05
_INDEX_ENTRY = np.dtype([('log', '<u8'), ('offset', '<u8')])


def _decompress(compression: str, data: bytes, size: int) -> bytes:
    if compression == '':
        return data
    if compression == 'zstd':
        import zstandard
        return zstandard.ZstdDecompressor().decompress(data, max_output_size=size)
    if compression == 'lz4':
        import lz4.frame
        return lz4.frame.decompress(data)
    raise ValueError(f'unknown chunk compression {compression!r}')


def _chunk_records(f: BinaryIO, offset: int, length: int) -> bytes:
    """The decompressed records of the Chunk record at ``offset``, its CRC checked."""
    f.seek(offset)
    raw = f.read(length)
    op, _ = struct.unpack_from('<BQ', raw)
    if op != _CHUNK:
        raise ValueError(f'no chunk at offset {offset}')
    # After the opcode and length: start and end time, uncompressed size, its CRC, then the
    # compression's name and the records, each with its length.
    _start, _end, size, crc, clen = struct.unpack_from('<QQQII', raw, 9)
    compression = raw[41:41 + clen].decode()
    (rlen,) = struct.unpack_from('<Q', raw, 41 + clen)
    body = raw[49 + clen:49 + clen + rlen]
    records = _decompress(compression, body, size)
    if len(records) != size or (crc and zlib.crc32(records) != crc):
        raise ValueError(f'chunk at offset {offset} fails its CRC')
    return records


def _message_indexes(f: BinaryIO, chunk_index: Any) -> dict[int, np.ndarray]:
    """Channel id -> the (log time, offset) entries of one chunk's message indexes."""
    out = {}
    for channel_id, offset in chunk_index.message_index_offsets.items():
        f.seek(offset)
        head = f.read(15)
        op, length, cid, nbytes = struct.unpack('<BQHI', head)
        if op != _MESSAGE_INDEX or cid != channel_id or nbytes != length - 6:
            raise ValueError(f'no message index of channel {channel_id} at offset {offset}')
        out[cid] = np.frombuffer(f.read(nbytes), _INDEX_ENTRY)
    return out


def read_indexed(f: BinaryIO, wanted: Callable[[str], bool]) -> dict[str, Any] | None:
    """Schemas, channels, metadata, per-topic counts and the wanted topics' raw messages.

    ``wanted(topic)`` says which topics' messages to return. Returns None when the file has no
    usable index (the caller streams it instead). The result: ``schemas`` and ``channels`` (by
    id, mcap records), ``metadata`` (name -> dict), ``counts`` (topic -> (count, first_ns,
    last_ns)) and ``messages`` (topic -> [(log_ns, publish_ns, payload)], in file order).
    """
    from mcap.reader import make_reader
    reader = make_reader(f)
    summary = _usable_summary(reader)
    if summary is None:
        return None
    channels, schemas = summary.channels, summary.schemas
    metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
    counts: dict[str, list[int]] = {}
    messages: dict[str, list[tuple[int, int, bytes]]] = {}

    def count(topic: str, entries: np.ndarray) -> None:
        if entries.size:
            c = counts.setdefault(topic, [0, int(entries['log'].min()),
                                          int(entries['log'].max())])
            c[0] += entries.size
            c[1] = min(c[1], int(entries['log'].min()))
            c[2] = max(c[2], int(entries['log'].max()))
    for topic, log, pub, payload in _messages(f, summary, wanted, count):
        messages.setdefault(topic, []).append((log, pub, payload))
    return {'schemas': schemas, 'channels': channels, 'metadata': metadata,
            'counts': {t: tuple(c) for t, c in counts.items()}, 'messages': messages}


def iter_indexed(f: BinaryIO, wanted: Callable[[str], bool]
                 ) -> Iterator[tuple[str, int, int, bytes]] | None:
    """The wanted topics' raw messages (topic, log_ns, publish_ns, payload), a chunk at a time.

    What :func:`read_indexed` returns as lists, as a generator: memory stays one chunk however
    long the file. None when the file has no usable index.
    """
    from mcap.reader import make_reader
    summary = _usable_summary(make_reader(f))
    if summary is None:
        return None
    return _messages(f, summary, wanted, None)


def _usable_summary(reader: Any) -> Any:
    """The file's summary if it indexes every chunk's messages, else None."""
    summary = reader.get_summary()
    if summary is None or not summary.chunk_indexes or any(
            not c.message_index_offsets for c in summary.chunk_indexes if c.message_end_time):
        return None
    return summary


def _messages(f: BinaryIO, summary: Any, wanted: Callable[[str], bool],
              count: Callable[[str, np.ndarray], None] | None
              ) -> Iterator[tuple[str, int, int, bytes]]:
    """Every wanted message chunk by chunk in file order; ``count`` sees every index."""
    channels = summary.channels
    for chunk in sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset):
        indexes = _message_indexes(f, chunk)
        records = None
        for cid, entries in indexes.items():
            topic = channels[cid].topic
            if count is not None:
                count(topic, entries)
            if not wanted(topic) or not entries.size:
                continue
            if records is None:
                records = _chunk_records(f, chunk.chunk_start_offset, chunk.chunk_length)
            for offset in np.sort(entries['offset']).tolist():
                op, length, mcid, _seq, log, pub = struct.unpack_from('<BQHIQQ', records, offset)
                if op != _MESSAGE or mcid != cid or offset + 9 + length > len(records):
                    raise ValueError(f'no message of channel {cid} at offset {offset}')
                yield topic, log, pub, records[offset + 31:offset + 9 + length]
