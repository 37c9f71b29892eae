"""The numpy MCAP writer against the specification and against the mcap package's own writer."""

import io
import struct
import zlib

import numpy as np
import pytest

from gear_dynamics.bag.mcap_writer import MAGIC, McapWriter

mcap_reader = pytest.importorskip('mcap.reader')
stream_reader = pytest.importorskip('mcap.stream_reader')
records = pytest.importorskip('mcap.records')


def _write(writer, rng: np.random.Generator,
           own_chunks: bool = False) -> list[tuple[int, int, int, bytes]]:
    """Mixed single and batched messages on two channels; returns what went in.

    ``own_chunks``: the batched channel /a in chunks of its own.
    """
    writer.start(profile='ros2', library='test')
    sid = writer.register_schema('pkg/msg/A', 'ros2msg', b'float64 x\n')
    a = writer.register_channel('/a', 'cdr', sid, {'k': 'v'}, own_chunks=own_chunks)
    writer.add_metadata('first', {'x': '1'})
    b = writer.register_channel('/b', 'cdr', sid)
    sent = []
    t = 1_000_000_000_000
    for batch in range(40):
        n = int(rng.integers(1, 300))
        times = t + 50_000 * np.arange(n, dtype=np.int64)
        payloads = rng.integers(0, 256, size=(n, 24), dtype=np.uint8)
        writer.add_messages(a, times, payloads)
        sent += [(a, int(ti), int(ti), p.tobytes()) for ti, p in zip(times, payloads)]
        t += 50_000 * n
        data = rng.bytes(int(rng.integers(0, 40)))
        writer.add_message(b, t - 7, data, t + 3)   # out of order with /a's next batch
        sent.append((b, t - 7, t + 3, data))
        if batch == 17:
            writer.flush()
    writer.add_metadata('last', {'y': '2'})
    writer.finish()
    return sent


@pytest.mark.parametrize('compression,own_chunks', [('zstd', False), ('lz4', False),
                                                    ('none', False), ('zstd', True)])
def test_file_follows_the_specification(compression, own_chunks):
    """Every record as the specification has it; with ``own_chunks`` (/a's chunks hold no other
    channel, and overlap /b's in time) a reader in log-time order still gets every message in
    time order, one in file order every message."""
    buf = io.BytesIO()
    sent = _write(McapWriter(buf, chunk_size=4096, compression=compression),
                  np.random.default_rng(1), own_chunks)
    raw = buf.getvalue()
    assert raw.startswith(MAGIC) and raw.endswith(MAGIC)

    # Every record in order, chunk CRCs checked by the mcap package.
    recs = list(stream_reader.StreamReader(io.BytesIO(raw), validate_crcs=True,
                                            emit_chunks=True).records)
    chunks = [r for r in recs if isinstance(r, records.Chunk)]
    assert len(chunks) > 10

    # Footer: the summary CRC covers the summary up to the footer's own CRC field.
    footer_at = len(raw) - len(MAGIC) - (1 + 8 + 20)
    op, length, summary_start, offset_start, crc = struct.unpack_from('<BQQQI', raw, footer_at)
    assert (op, length) == (0x02, 20)
    assert crc == zlib.crc32(raw[summary_start:footer_at + 1 + 8 + 16])
    # Data End: the CRC of everything before it.
    assert raw[summary_start - 13] == 0x0F
    assert struct.unpack_from('<I', raw, summary_start - 4)[0] == zlib.crc32(
        raw[:summary_start - 13])
    # Summary offsets name the groups that are there, and each group starts with its opcode.
    groups = {}
    pos = offset_start
    while pos < footer_at:
        group, start, size = struct.unpack_from('<BQQ', raw, pos + 9)
        groups[group] = (start, size)
        assert raw[start] == group
        pos += 9 + 17
    assert set(groups) == {0x03, 0x04, 0x0B, 0x08, 0x0D}

    # The message index of each chunk points at its messages, with their log times.
    reader = mcap_reader.make_reader(io.BytesIO(raw), validate_crcs=True)
    summary = reader.get_summary()
    assert len(summary.chunk_indexes) == len(chunks)
    decompress = {'zstd': lambda d, n: __import__('zstandard').ZstdDecompressor().decompress(
        d, max_output_size=n), 'lz4': lambda d, n: __import__('lz4.frame').frame.decompress(d),
        '': lambda d, n: d}
    seen = 0
    lanes = {frozenset(ci.message_index_offsets) for ci in summary.chunk_indexes}
    assert (frozenset({0, 1}) in lanes) is not own_chunks
    for ci in summary.chunk_indexes:
        chunk = raw[ci.chunk_start_offset:ci.chunk_start_offset + ci.chunk_length]
        assert chunk[0] == 0x06
        (clen,) = struct.unpack_from('<Q', chunk, 1)
        assert clen + 9 == ci.chunk_length
        start, end, usize, ucrc = struct.unpack_from('<QQQI', chunk, 9)
        (nlen,) = struct.unpack_from('<I', chunk, 37)
        (dlen,) = struct.unpack_from('<Q', chunk, 41 + nlen)
        body = decompress[ci.compression](chunk[49 + nlen:49 + nlen + dlen], usize)
        assert len(body) == usize == ci.uncompressed_size and zlib.crc32(body) == ucrc
        for cid, at in ci.message_index_offsets.items():
            op, _, ch, nbytes = struct.unpack_from('<BQHI', raw, at)
            assert (op, ch) == (0x07, cid)
            entries = np.frombuffer(raw, '<u8', nbytes // 8, at + 15).reshape(-1, 2)
            for log, off in entries:
                mop, _, mch, _, mlog = struct.unpack_from('<BQHIQ', body, int(off))
                assert (mop, mch, mlog) == (0x05, cid, log)
                assert start <= log <= end
            seen += len(entries)
    assert seen == len(sent)

    # Statistics and what a reader gets back.
    st = summary.statistics
    assert st.message_count == len(sent) and st.chunk_count == len(chunks)
    assert st.metadata_count == 2 and st.channel_count == 2 and st.schema_count == 1
    assert st.message_start_time == min(s[1] for s in sent)
    assert st.message_end_time == max(s[1] for s in sent)
    got = [(m.channel_id, m.log_time, m.publish_time, m.data)
           for _, _, m in reader.iter_messages(log_time_order=False)]
    assert got == sent if not own_chunks else sorted(got) == sorted(sent)
    in_time = [m.log_time for _, _, m in reader.iter_messages(log_time_order=True)]
    assert in_time == sorted(s[1] for s in sent)
    assert [m.name for m in reader.iter_metadata()] == ['first', 'last']


def test_same_messages_as_the_mcap_packages_writer():
    from mcap.writer import CompressionType, Writer
    ours, theirs = io.BytesIO(), io.BytesIO()
    sent = _write(McapWriter(ours, chunk_size=8192), np.random.default_rng(2))
    w = Writer(theirs, chunk_size=8192, compression=CompressionType.ZSTD)
    w.start(profile='ros2', library='reference')
    sid = w.register_schema(name='pkg/msg/A', encoding='ros2msg', data=b'float64 x\n')
    ids = {0: w.register_channel(topic='/a', message_encoding='cdr', schema_id=sid),
           1: w.register_channel(topic='/b', message_encoding='cdr', schema_id=sid)}
    for cid, log, pub, data in sent:
        w.add_message(ids[cid], log, data, pub)
    w.finish()

    def messages(buf):
        r = mcap_reader.make_reader(io.BytesIO(buf.getvalue()))
        return [(c.topic, s.name, m.log_time, m.publish_time, m.data)
                for s, c, m in r.iter_messages(log_time_order=True)]

    assert messages(ours) == messages(theirs)


def test_an_empty_file_is_valid():
    buf = io.BytesIO()
    w = McapWriter(buf)
    w.start()
    w.finish()
    summary = mcap_reader.make_reader(io.BytesIO(buf.getvalue())).get_summary()
    assert summary.statistics.message_count == 0 and summary.chunk_indexes == []
