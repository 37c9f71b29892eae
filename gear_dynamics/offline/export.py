"""A recording as tables: one CSV (and Parquet, with pyarrow) per topic, one column per field."""

from __future__ import annotations

from collections.abc import Callable
from concurrent.futures import Executor, Future, ThreadPoolExecutor
import csv
import json
import os
import shutil
from typing import Any

import numpy as np

from gear_dynamics.bag.layout import PointLayout, SAMPLES, TOPIC_NAMES
from gear_dynamics.bag.reader import Recording, SampleBlocks

#: Lists up to this long become one column per element; longer ones one JSON cell.
_LIST_COLUMNS = 64


def _fields(msg: Any) -> list[str]:
    return [f.lstrip('_') for f in getattr(msg, '__slots__', None) or []] or \
        [k for k in vars(msg) if not k.startswith('_')]


def _is_message(v: Any) -> bool:
    return hasattr(v, '__slots__') or hasattr(v, '__dict__') and not isinstance(v, (str, bytes))


def _flatten(msg: Any, prefix: str = '') -> dict[str, Any]:
    """One flat column per field of a decoded message.

    A message with a ``name`` list and arrays of its length (``sensor_msgs/JointState``, the
    node's ``order_amplitudes``) gives a column per name and field (``order_1.position``); other
    short lists a column per element (``covariance.0``); nested messages dotted names.
    """
    out: dict[str, Any] = {}
    fields = _fields(msg)
    names = getattr(msg, 'name', None) if 'name' in fields else None
    named = (isinstance(names, (list, tuple)) and names
             and all(isinstance(n, str) for n in names))
    for name in fields:
        v = getattr(msg, name)
        key = f'{prefix}{name}'
        if _is_message(v):
            out.update(_flatten(v, key + '.'))
        elif named and name == 'name':
            continue
        elif named and isinstance(v, (list, tuple)) and len(v) == len(names):
            for n, x in zip(names, v):
                out[f'{prefix}{n}.{name}'] = x
        elif isinstance(v, (bytes, bytearray)):
            out[key] = f'<{len(v)} bytes>'
        elif isinstance(v, (list, tuple)) and v and all(
                _is_message(x) and hasattr(x, 'key') and hasattr(x, 'value') for x in v):
            for kv in v:                  # diagnostic_msgs/KeyValue: a column per key
                out[f'{key}.{kv.key}'] = kv.value
        elif isinstance(v, (list, tuple)) and v and all(
                _is_message(x) and isinstance(getattr(x, 'name', None), str) for x in v) \
                and len({x.name for x in v}) == len(v):
            for x in v:                   # e.g. diagnostic statuses: columns per status name
                out.update(_flatten(x, f'{key}.{x.name}.'))
        elif isinstance(v, (list, tuple)) and v and _is_message(v[0]):
            out[key] = json.dumps([_flatten(x) for x in v])
        elif isinstance(v, (list, tuple)) and len(v) <= _LIST_COLUMNS and not named:
            for i, x in enumerate(v):
                out[f'{key}.{i}'] = x.item() if hasattr(x, 'item') else x
        elif isinstance(v, (list, tuple)) or hasattr(v, 'tolist'):
            out[key] = json.dumps(list(v.tolist() if hasattr(v, 'tolist') else v))
        else:
            out[key] = v
    return out


#: The per-sample channel: the samples of ``dte_samples`` once more, one message each.
PER_SAMPLE = TOPIC_NAMES['dte_full']


def reading_for_export(read: Callable[..., Recording], path: str) -> Recording:
    """The recording as :func:`export` needs it: every topic streamed, nothing decoded yet.

    ``read`` is :func:`gear_dynamics.bag.read` (or a caller's wrapper of it): it reads the
    counts, the types and the metadata; :func:`export` streams each topic's messages from the
    files one at a time.
    """
    return read(path, topics=set())


#: Columns of ``dte_samples.csv``: the full-rate samples in SI.
SAMPLE_COLUMNS = {'t_ns': 't_ns', 'dte_m': 'dte', 'dte_rate_m_s': 'dte_rate',
                  'mesh_force_n': 'mesh_force'}
#: Messages of a topic flattened and written at a time (memory stays this many rows, as Python
#: dicts, per topic) and samples written at a time (as arrays: 3.3 s at 20 kHz, 2 MB).
ROWS_PER_WRITE = 1 << 13
SAMPLES_PER_WRITE = 1 << 16


def _arrow() -> Any:
    """pyarrow, or None when it is not installed (CSV through the csv module, no Parquet)."""
    try:
        import pyarrow
        import pyarrow.csv  # noqa: F401
        import pyarrow.parquet  # noqa: F401
        return pyarrow
    except ImportError:
        return None


class _SampleTable:
    """Full-rate batches as one CSV (and Parquet) of a row per sample, block by block.

    ``columns`` (column name -> field of the unpacked samples, ``t_ns`` first):
    :data:`SAMPLE_COLUMNS` for ``dte_samples``, the batches' own fields for the others. 20 000
    rows a second: with pyarrow both files are written by its C++ writers (the CSV about 7x
    faster than the csv module here), without it through the csv module. ``writer``: where
    pyarrow's writes run (a thread beside the reading: they release the GIL), one block
    waiting at most; None: here.
    """

    def __init__(self, rec: Recording, path: str, pa: Any,
                 columns: dict[str, str] | None = None, layout: PointLayout = SAMPLES,
                 writer: Executor | None = None) -> None:
        self.path, self.pa, self.writer = path, pa, writer
        self._pending: Future | None = None
        self.columns = SAMPLE_COLUMNS if columns is None else columns
        self.files = [path] if pa is None else [path, path[:-4] + '.parquet']
        self._blocks = SampleBlocks(rec, SAMPLES_PER_WRITE, layout)
        if pa is None:
            self._file = open(path, 'w', newline='')
            self._csv = csv.writer(self._file)
            self._csv.writerow(self.columns)
            return
        self.schema = pa.schema([('t_ns', pa.int64())] + [(n, pa.float64())
                                                          for n in list(self.columns)[1:]])
        try:                # as the csv module writes them: no quotes, CRLF (RFC 4180)
            options = pa.csv.WriteOptions(quoting_style='none', quoting_header='none',
                                          eol='\r\n')
        except TypeError:   # pyarrow before 18: a quoted header
            options = pa.csv.WriteOptions(quoting_style='none')
        # No dictionary encoding: samples seldom repeat, and trying it cost 7x the write
        # (17.5 ms against 2.4 ms for 65 536 rows of four columns) for a larger file.
        self._writers = (pa.csv.CSVWriter(path, self.schema, write_options=options),
                         pa.parquet.ParquetWriter(self.files[1], self.schema,
                                                  use_dictionary=False))

    def add(self, msg: Any) -> None:
        """One ``dte_samples`` batch (a damaged one is left out: the reader says so)."""
        self._write(self._blocks.add(msg))

    def _write(self, s: dict[str, np.ndarray] | None) -> None:
        if s is None:
            return
        columns = {name: s[key] for name, key in self.columns.items()}
        if self.pa is None:
            self._csv.writerows(zip(*(c.tolist() for c in columns.values())))
            return
        table = self.pa.table(columns, schema=self.schema)
        self._wait()                    # the block before (its error, if any, raised here)
        if self.writer is None:
            self._put(table)
        else:
            self._pending = self.writer.submit(self._put, table)

    def _put(self, table: Any) -> None:
        for w in self._writers:
            w.write_table(table)

    def _wait(self) -> None:
        if self._pending is not None:
            pending, self._pending = self._pending, None
            pending.result()

    def close(self) -> list[str]:
        """Write what is held, close the files; returns them."""
        try:
            self._write(self._blocks.flush())
            self._wait()
        finally:
            if self.pa is None:
                self._file.close()
            else:
                for w in self._writers:
                    w.close()
        return self.files


class _TopicTable:
    """One topic's messages as a CSV (and Parquet), a column per flat field, streamed.

    Rows are written :data:`ROWS_PER_WRITE` at a time; a field that first appears later gets
    its column then (the header, written last, names them all; earlier rows leave it empty).
    The Parquet file is written at the end from Arrow tables (8 bytes a number, not a Python
    object).
    """

    def __init__(self, path: str, pa: Any) -> None:
        self.path, self.pa = path, pa
        self.keys: dict[str, None] = {}
        self.tables: list[Any] = []
        self.rows: list[dict[str, Any]] = []
        self._body = open(path + '.rows', 'w', newline='')

    def add(self, log_ns: int, publish_ns: int, msg: Any) -> None:
        """One message, logged and published at these times (ns)."""
        self.rows.append({'log_time_ns': log_ns, 'publish_time_ns': publish_ns, **_flatten(msg)})
        if len(self.rows) >= ROWS_PER_WRITE:
            self._flush()

    def _flush(self) -> None:
        if not self.rows:
            return
        here = list(dict.fromkeys(k for r in self.rows for k in r))
        self.keys.update(dict.fromkeys(here))
        csv.DictWriter(self._body, fieldnames=list(self.keys)).writerows(self.rows)
        if self.pa is not None:        # every key of the rows (from_pylist takes the first's)
            self.tables.append(self.pa.table({k: [r.get(k) for r in self.rows] for k in here}))
        self.rows = []

    def close(self) -> list[str]:
        """Write the header and what is held, close the files; returns them."""
        body = self._body.name
        try:
            self._flush()
            self._body.close()
            if not self.keys:
                return []
            with open(self.path, 'w', newline='') as out, open(body, newline='') as f:
                csv.writer(out).writerow(self.keys)
                shutil.copyfileobj(f, out, 1 << 20)
        finally:
            self._body.close()
            os.remove(body)
        if self.pa is None:
            return [self.path]
        table = self.pa.concat_tables(self.tables, promote_options='permissive')
        self.pa.parquet.write_table(table.select(list(self.keys)), self.path[:-4] + '.parquet')
        return [self.path, self.path[:-4] + '.parquet']


class _BatchTable:
    """A ``PointCloud2`` topic: a row per sample if it holds full-rate batches, else rows.

    Batches (:class:`gear_dynamics.bag.layout.PointLayout`: float64 fields, ``t`` first, one
    point per sample: ``bearing_samples``, ``accel_samples``, ``encoder_samples``,
    ``tachometer``, a rig's DAQ in that layout) become ``t_ns`` and a column per field;
    anything else (a point cloud of a scene) a row per message, as any topic.
    """

    def __init__(self, rec: Recording, path: str, pa: Any,
                 writer: Executor | None = None) -> None:
        self.rec, self.path, self.pa, self.writer = rec, path, pa, writer
        self.table: _SampleTable | _TopicTable | None = None

    def add(self, log_ns: int, publish_ns: int, msg: Any) -> None:
        if self.table is None:
            layout = PointLayout.of_message(msg)
            self.table = (_SampleTable(self.rec, self.path, self.pa,
                                       {'t_ns': 't_ns', **{n: n for n in layout.fields[1:]}},
                                       layout, self.writer)
                          if layout is not None else _TopicTable(self.path, self.pa))
        if isinstance(self.table, _SampleTable):
            self.table.add(msg)
        else:
            self.table.add(log_ns, publish_ns, msg)

    def close(self) -> list[str]:
        return [] if self.table is None else self.table.close()


def export(rec: Recording, directory: str,
           note: Callable[[str], None] | None = None) -> list[str]:
    """One CSV per topic (and Parquet too if pyarrow is installed); returns the files.

    The full-rate samples are written once, as ``dte_samples.csv`` (t_ns, dte_m, dte_rate_m_s,
    mesh_force_n): the per-sample ``dte_full`` channel holds the same samples and is left out.
    The other full-rate batches (bearing forces, accelerometers, encoders, tachometer pulses)
    get a row per sample too, ``t_ns`` and a column per field.
    Every topic is streamed from the files in one pass (:meth:`Recording.stream_topics`):
    memory does not grow with the recording. ``note`` is told what was left out and why (no
    pyarrow: no Parquet).
    """
    note = note or (lambda _line: None)
    os.makedirs(directory, exist_ok=True)
    pa = _arrow()
    if pa is None:
        note('no Parquet files: pyarrow is not installed (pip install pyarrow)')
    full = rec.topic_of(PER_SAMPLE)
    samples = rec.topic_of('dte_samples')
    has_samples = bool(samples and (rec.counts[samples].count or rec.messages.get(samples)))
    if full and has_samples and rec.counts[full].count:
        note(f'{full} left out: the same samples are in the dte_samples file')
    tables: dict[str, Any] = {}
    written: list[str] = []
    # pyarrow's writes of the full-rate tables run in a thread beside the decoding.
    with ThreadPoolExecutor(1, thread_name_prefix='export') as writer:
        for topic in rec.topics:
            if topic == full and has_samples or topic == samples and not has_samples:
                continue
            path = os.path.join(directory,
                                f"{topic.strip('/').replace('/', '__') or 'root'}.csv")
            tables[topic] = (_SampleTable(rec, path, pa, writer=writer) if topic == samples
                             else _BatchTable(rec, path, pa, writer)
                             if rec.topics[topic].endswith('PointCloud2')
                             else _TopicTable(path, pa))
        try:
            for topic, log, pub, msg in rec.stream_topics(list(tables)):
                if topic == samples:
                    tables[topic].add(msg)
                else:
                    tables[topic].add(log, pub, msg)
        finally:
            for table in tables.values():
                written += table.close()
    return written
