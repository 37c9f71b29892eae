#!/usr/bin/env python3
"""MCAP writer throughput (target: >= 50 000 messages per second), measured in one run.

Writes the node's per-sample channel (Vector3Stamped, encoded in batches with numpy, as sim_node
does) and, apart, single small messages one call each, with zstd, lz4 and no compression.
"""

from __future__ import annotations

import os
import sys
import tempfile
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from gear_dynamics.bag import cdr  # noqa: E402
from gear_dynamics.bag import writer as recording  # noqa: E402


def run(compression: str, n: int = 400_000, batch: int = 200) -> tuple[float, float, int]:
    with tempfile.TemporaryDirectory() as d:
        rec = recording.McapRecorder(d, {'bench': 'true'}, compression=compression)
        h = rec.channel(recording.ChannelSpec('/dte_full', 'geometry_msgs/msg/Vector3Stamped'))
        t_ns = 1_797_000_000_000_000_000 + 50_000 * np.arange(n, dtype=np.int64)
        x = np.sin(np.arange(n) * 1e-3) * 4e-5
        t = time.perf_counter()
        for i in range(0, n, batch):
            sl = slice(i, i + batch)
            payloads = cdr.vector3_stamped_batch(t_ns[sl], x[sl], x[sl], x[sl], 'gear_mesh')
            rec.write_many(h, t_ns[sl], payloads)
        rec.close()
        batched = n / (time.perf_counter() - t)
        size = os.path.getsize(rec.path)
        rec = recording.McapRecorder(d, {'bench': 'true'}, compression=compression)
        h = rec.channel(recording.ChannelSpec('/dte', 'std_msgs/msg/Float64'))
        payload = bytes(12)
        m = n // 4
        t = time.perf_counter()
        for i in range(m):
            rec.write(h, int(t_ns[i]), payload)
        rec.close()
        single = m / (time.perf_counter() - t)
        assert not rec.error
        reference = reference_writer(compression, t_ns, x, batch)
        return batched, single, size, reference


def reference_writer(compression: str, t_ns: np.ndarray, x: np.ndarray, batch: int) -> float:
    """The same batches through the mcap package's Writer, one add_message per sample."""
    from mcap.writer import CompressionType, Writer
    comp = {'zstd': CompressionType.ZSTD, 'lz4': CompressionType.LZ4,
            'none': CompressionType.NONE}[compression]
    with tempfile.TemporaryFile() as f:
        w = Writer(f, compression=comp)
        w.start(profile='ros2', library='bench')
        sid = w.register_schema(name='geometry_msgs/msg/Vector3Stamped', encoding='ros2msg',
                                data=recording.message_definition('geometry_msgs/msg/Vector3Stamped')
                                .encode())
        cid = w.register_channel(topic='/dte_full', message_encoding='cdr', schema_id=sid)
        t = time.perf_counter()
        for i in range(0, t_ns.size, batch):
            sl = slice(i, i + batch)
            for ti, row in zip(t_ns[sl].tolist(), cdr.vector3_stamped_batch(
                    t_ns[sl], x[sl], x[sl], x[sl], 'gear_mesh')):
                w.add_message(cid, ti, row.tobytes(), ti)
        w.finish()
        return t_ns.size / (time.perf_counter() - t)


def main() -> None:
    print('# MCAP writer throughput (messages per second, one core)')
    for comp in ('zstd', 'lz4', 'none'):
        batched, single, size, reference = run(comp)
        print(f'{comp:>5}: batches of 200 Vector3Stamped {batched:,.0f} msg/s '
              f'({size / 400_000:.1f} B/msg on disk) = {batched / reference:.1f}x the mcap '
              f"package's Writer ({reference:,.0f} msg/s); single Float64 calls "
              f'{single:,.0f} msg/s (target >= 50,000)')


if __name__ == '__main__':
    main()
