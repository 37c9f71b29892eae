"""A small MCAP writer whose hot path is numpy: a whole batch of fixed-size messages per call.

The recorder writes 20 000 per-sample messages a second. The reference Python writer
(``mcap.writer.Writer``) builds each record with a dozen Python calls, which cost a tenth of a
core at that rate; here a batch of equal-length payloads becomes one structured numpy array, its
message-index entries one more, and the chunk a ``bytearray`` extended once per batch.

What it writes follows the MCAP specification (https://mcap.dev/spec): magic, Header, Schema and
Channel records in the data section, chunks (``zstd``, ``lz4`` or uncompressed, each with its
uncompressed CRC) each followed by its Message Index records, Metadata records, Data End with the
data-section CRC, then the summary (schemas, channels, statistics, chunk and metadata indexes),
the summary offsets and the Footer with the summary CRC. Files are read back by the independent
readers (``mcap``, ``mcap-ros2-support``, ``rosbags``) in the tests.

A channel registered with ``own_chunks`` has chunks of its own beside the others', which may
overlap them in time (the specification allows it; readers in log-time order merge them): a
reader that skips the channel decompresses none of its bytes.
"""

from __future__ import annotations

from collections.abc import Sequence
import struct
from typing import BinaryIO
import zlib

import numpy as np

MAGIC = b'\x89MCAP0\r\n'
COMPRESSIONS = ('zstd', 'lz4', 'none')

# Record opcodes (MCAP specification, "Records").
_HEADER, _FOOTER, _SCHEMA, _CHANNEL, _MESSAGE, _CHUNK, _MESSAGE_INDEX, _CHUNK_INDEX = range(1, 9)
_STATISTICS, _METADATA, _METADATA_INDEX, _SUMMARY_OFFSET, _DATA_END = 0x0B, 0x0C, 0x0D, 0x0E, 0x0F

#: Bytes of a Message record before its payload: opcode, length, channel, sequence, two times.
MESSAGE_HEAD = 1 + 8 + 2 + 4 + 8 + 8


def _string(s: str) -> bytes:
    b = s.encode()
    return struct.pack('<I', len(b)) + b


def _string_map(m: dict[str, str]) -> bytes:
    body = b''.join(_string(k) + _string(v) for k, v in m.items())
    return struct.pack('<I', len(body)) + body


def _record(opcode: int, body: bytes) -> bytes:
    return struct.pack('<BQ', opcode, len(body)) + body


def _message_dtype(size: int) -> np.dtype:
    """A packed Message record with a ``size``-byte payload."""
    return np.dtype([('op', 'u1'), ('len', '<u8'), ('channel', '<u2'), ('seq', '<u4'),
                     ('log', '<u8'), ('pub', '<u8'), ('data', 'u1', (size,))])


def _compressor(compression: str):
    if compression == 'zstd':
        import zstandard
        return 'zstd', zstandard.ZstdCompressor().compress
    if compression == 'lz4':
        import lz4.frame
        return 'lz4', lz4.frame.compress
    if compression == 'none':
        return '', None
    raise ValueError(f'compression = {compression!r} is not allowed: one of '
                     + ', '.join(COMPRESSIONS))


class _OpenChunk:
    """The records of a chunk being filled, their message index entries and time span."""

    def __init__(self) -> None:
        self.records = bytearray()
        self.index: dict[int, list[np.ndarray]] = {}   # channel -> (log, offset) arrays
        self.singles: dict[int, list[int]] = {}        # channel -> log, offset, log, ...
        self.span: list[int] = []                       # [start, end] log times


class McapWriter:
    """Writes one MCAP file to a binary stream, chunked and indexed.

    Parameters
    ----------
    stream : binary file
        Where the file goes; written sequentially, never sought.
    chunk_size : int
        Uncompressed bytes of records after which a chunk is closed.
    compression : {'zstd', 'lz4', 'none'}
        Chunk compression.
    """

    def __init__(self, stream: BinaryIO, *, chunk_size: int = 1 << 20,
                 compression: str = 'zstd') -> None:
        self._out = stream
        self._chunk_size = int(chunk_size)
        self._compression, self._compress = _compressor(compression)
        self._pos = 0
        self._crc = 0
        # Open chunks by lane: 0 for the channels that share chunks, a channel's id + 1 for
        # one with chunks of its own.
        self._open: dict[int, _OpenChunk] = {0: _OpenChunk()}
        self._lane: dict[int, int] = {}
        self._schemas: list[bytes] = []
        self._channels: list[bytes] = []
        self._chunk_indexes: list[bytes] = []
        self._metadata_indexes: list[bytes] = []
        self._counts: dict[int, int] = {}
        self._span: list[int] = []
        self._chunks = 0

    # -- the data section ------------------------------------------------------------------
    def _emit(self, data: bytes) -> None:
        self._out.write(data)
        self._crc = zlib.crc32(data, self._crc)
        self._pos += len(data)

    def start(self, profile: str = 'ros2', library: str = '') -> None:
        """Magic and Header record."""
        self._emit(MAGIC)
        self._emit(_record(_HEADER, _string(profile) + _string(library)))

    def register_schema(self, name: str, encoding: str, data: bytes) -> int:
        """Add a Schema record; returns its id (1, 2, ...)."""
        sid = len(self._schemas) + 1
        rec = _record(_SCHEMA, struct.pack('<H', sid) + _string(name) + _string(encoding)
                      + struct.pack('<I', len(data)) + data)
        self._schemas.append(rec)
        self._emit(rec)
        return sid

    def register_channel(self, topic: str, message_encoding: str, schema_id: int,
                         metadata: dict[str, str] | None = None,
                         own_chunks: bool = False) -> int:
        """Add a Channel record; returns its id (0, 1, ...).

        ``own_chunks``: its messages go to chunks that hold no other channel's.
        """
        cid = len(self._channels)
        self._lane[cid] = cid + 1 if own_chunks else 0
        self._open.setdefault(self._lane[cid], _OpenChunk())
        rec = _record(_CHANNEL, struct.pack('<HH', cid, schema_id) + _string(topic)
                      + _string(message_encoding) + _string_map(metadata or {}))
        self._channels.append(rec)
        self._counts[cid] = 0
        self._emit(rec)   # before any chunk that can hold its messages
        return cid

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        """A Metadata record (written at once, outside the chunks)."""
        rec = _record(_METADATA, _string(name) + _string_map(data))
        self._metadata_indexes.append(_record(_METADATA_INDEX, struct.pack(
            '<QQ', self._pos, len(rec)) + _string(name)))
        self._emit(rec)

    def add_message(self, channel_id: int, log_time: int, data: bytes, publish_time: int,
                    sequence: int = 0) -> None:
        """One message of any length."""
        lane = self._lane[channel_id]
        chunk = self._open[lane]
        offset = len(chunk.records)
        chunk.records += struct.pack('<BQHIQQ', _MESSAGE, len(data) + 22, channel_id, sequence,
                                     log_time, publish_time)
        chunk.records += data
        # Single messages are indexed as a flat list, made an array once per chunk.
        single = chunk.singles.get(channel_id)
        if single is None:
            single = chunk.singles[channel_id] = []
        single += (log_time, offset)
        self._counts[channel_id] += 1
        span = chunk.span
        if span:
            if log_time < span[0]:
                span[0] = log_time
            elif log_time > span[1]:
                span[1] = log_time
        else:
            chunk.span = [log_time, log_time]
        if len(chunk.records) >= self._chunk_size:
            self._close_chunk(lane)

    def add_messages(self, channel_id: int, log_times: np.ndarray, payloads: np.ndarray,
                     publish_times: np.ndarray | None = None) -> None:
        """A batch of equal-length messages on one channel, in one numpy operation.

        Parameters
        ----------
        channel_id : int
            From :meth:`register_channel`.
        log_times, publish_times : array of int, shape (n,)
            ns; publish times default to the log times.
        payloads : array of uint8, shape (n, size)
            The serialized messages.
        """
        n, size = payloads.shape
        if n == 0:
            return
        log = np.asarray(log_times, np.uint64)
        rec = np.empty(n, _message_dtype(size))
        rec['op'] = _MESSAGE
        rec['len'] = size + 22
        rec['channel'] = channel_id
        rec['seq'] = 0
        rec['log'] = log
        rec['pub'] = log if publish_times is None else np.asarray(publish_times, np.uint64)
        rec['data'] = payloads
        lane = self._lane[channel_id]
        chunk = self._open[lane]
        index = np.empty((n, 2), np.uint64)
        index[:, 0] = log
        index[:, 1] = len(chunk.records) + rec.itemsize * np.arange(n, dtype=np.uint64)
        chunk.records += rec.tobytes()
        chunk.index.setdefault(channel_id, []).append(index)
        self._counts[channel_id] += n
        lo, hi = int(log.min()), int(log.max())
        span = chunk.span
        if span:
            span[0], span[1] = min(span[0], lo), max(span[1], hi)
        else:
            chunk.span = [lo, hi]
        if len(chunk.records) >= self._chunk_size:
            self._close_chunk(lane)

    def _close_chunk(self, lane: int) -> None:
        chunk = self._open[lane]
        if not chunk.records:
            return
        raw = bytes(chunk.records)
        data = self._compress(raw) if self._compress else raw
        start = self._pos
        lo, hi = chunk.span
        body = (struct.pack('<QQQI', lo, hi, len(raw), zlib.crc32(raw))
                + _string(self._compression) + struct.pack('<Q', len(data)) + data)
        self._emit(_record(_CHUNK, body))
        chunk_length = self._pos - start
        offsets = []
        for cid, flat in chunk.singles.items():
            chunk.index.setdefault(cid, []).append(np.array(flat, np.uint64).reshape(-1, 2))
        for cid, parts in chunk.index.items():
            index = np.concatenate(parts)
            index = index[np.argsort(index[:, 1], kind='stable')]      # in record order
            entries = index.astype('<u8').tobytes()
            offsets.append(struct.pack('<HQ', cid, self._pos))
            self._emit(_record(_MESSAGE_INDEX, struct.pack('<HI', cid, len(entries)) + entries))
        index_length = self._pos - start - chunk_length
        offset_map = b''.join(offsets)
        self._chunk_indexes.append(_record(_CHUNK_INDEX, struct.pack(
            '<QQQQ', lo, hi, start, chunk_length)
            + struct.pack('<I', len(offset_map)) + offset_map
            + struct.pack('<Q', index_length) + _string(self._compression)
            + struct.pack('<QQ', len(data), len(raw))))
        self._chunks += 1
        self._span = [min(self._span[0], lo), max(self._span[1], hi)] if self._span else [lo, hi]
        self._open[lane] = _OpenChunk()

    def _close_chunks(self) -> None:
        for lane in list(self._open):
            self._close_chunk(lane)

    def flush(self) -> None:
        """Close the open chunks and flush the stream: what is written so far is readable."""
        self._close_chunks()
        self._out.flush()

    # -- the summary -----------------------------------------------------------------------
    def finish(self) -> None:
        """Close the last chunks, write Data End, the summary, its offsets and the Footer."""
        self._close_chunks()
        self._emit(_record(_DATA_END, struct.pack('<I', self._crc)))
        summary_start = self._pos
        self._crc = 0   # from here on: the summary CRC
        counts = b''.join(struct.pack('<HQ', c, n) for c, n in self._counts.items())
        span = self._span or [0, 0]
        statistics = _record(_STATISTICS, struct.pack(
            '<QHIIIIQQ', sum(self._counts.values()), len(self._schemas), len(self._channels), 0,
            len(self._metadata_indexes), self._chunks, span[0], span[1])
            + struct.pack('<I', len(counts)) + counts)
        groups: list[tuple[int, Sequence[bytes]]] = [
            (_SCHEMA, self._schemas), (_CHANNEL, self._channels), (_STATISTICS, [statistics]),
            (_CHUNK_INDEX, self._chunk_indexes), (_METADATA_INDEX, self._metadata_indexes)]
        offsets = []
        for opcode, records in groups:
            if records:
                group_start = self._pos
                for rec in records:
                    self._emit(rec)
                offsets.append(_record(_SUMMARY_OFFSET, struct.pack(
                    '<BQQ', opcode, group_start, self._pos - group_start)))
        offset_start = self._pos
        for rec in offsets:
            self._emit(rec)
        footer = struct.pack('<BQQQ', _FOOTER, 20, summary_start, offset_start)
        crc = zlib.crc32(footer, self._crc)
        self._emit(footer + struct.pack('<I', crc))
        self._emit(MAGIC)
        self._out.flush()
