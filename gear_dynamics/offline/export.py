"""A recording as tables: one CSV (and Parquet, with pyarrow) per topic, one column per field."""

from __future__ import annotations

from collections.abc import Callable
import csv
import json
import os
from typing import Any

from gear_dynamics.bag.layout import TOPIC_NAMES
from gear_dynamics.bag.reader import Recording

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
    """The recording as :func:`export` needs it: without decoding the per-sample messages.

    ``read`` is :func:`gear_dynamics.bag.read` (or a caller's wrapper of it). The per-sample
    channel is read only when there is no ``dte_samples`` to take the samples from.
    """
    rec = read(path, exclude={PER_SAMPLE})
    full = rec.topic_of(PER_SAMPLE)
    samples = rec.topic_of('dte_samples')
    if full and rec.counts[full].count and not (samples and rec.messages.get(samples)):
        rec = read(path)
    return rec


#: Columns of ``dte_samples.csv``: the full-rate samples in SI.
SAMPLE_COLUMNS = {'t_ns': 't_ns', 'dte_m': 'dte', 'dte_rate_m_s': 'dte_rate',
                  'mesh_force_n': 'mesh_force'}


def _write_samples(rec: Recording, path: str, have_arrow: bool) -> list[str]:
    """The full-rate samples as one CSV (and Parquet) of :data:`SAMPLE_COLUMNS`, column-wise.

    20 000 rows a second: written from the columns (one tuple per row, no dict), Parquet
    straight from the arrays.
    """
    s = rec.samples()
    columns = {name: s[key] for name, key in SAMPLE_COLUMNS.items()}
    with open(path, 'w', newline='') as f:
        w = csv.writer(f)
        w.writerow(columns)
        w.writerows(zip(*(c.tolist() for c in columns.values())))
    if not have_arrow:
        return [path]
    import pyarrow as pa
    import pyarrow.parquet as pq
    pq.write_table(pa.table(columns), path[:-4] + '.parquet')
    return [path, path[:-4] + '.parquet']


def export(rec: Recording, directory: str,
           note: Callable[[str], None] | None = None) -> list[str]:
    """One CSV per topic (and Parquet too if pyarrow is installed); returns the files.

    The full-rate samples are written once, as ``dte_samples.csv`` (t_ns, dte_m, dte_rate_m_s,
    mesh_force_n): the per-sample ``dte_full`` channel holds the same samples and is left out.
    ``note`` is told what was left out and why (no pyarrow: no Parquet).
    """
    note = note or (lambda _line: None)
    os.makedirs(directory, exist_ok=True)
    written = []
    try:
        import pyarrow  # noqa: F401
        have_arrow = True
    except ImportError:
        have_arrow = False
        note('no Parquet files: pyarrow is not installed (pip install pyarrow)')
    full = rec.topic_of(PER_SAMPLE)
    samples = rec.topic_of('dte_samples')
    has_samples = bool(samples and rec.messages.get(samples))
    if full and has_samples and rec.counts[full].count:
        note(f'{full} left out: the same samples are in the dte_samples file')
    for topic, msgs in rec.messages.items():
        if not msgs or (topic == full and has_samples):
            continue
        name = topic.strip('/').replace('/', '__') or 'root'
        path = os.path.join(directory, f'{name}.csv')
        if topic == samples:
            written += _write_samples(rec, path, have_arrow)
            continue
        rows = [{'log_time_ns': lt, 'publish_time_ns': pt, **_flatten(m)} for lt, pt, m in msgs]
        keys = list(dict.fromkeys(k for r in rows for k in r))
        with open(path, 'w', newline='') as f:
            w = csv.DictWriter(f, fieldnames=keys)
            w.writeheader()
            w.writerows(rows)
        written.append(path)
        if have_arrow:
            import pyarrow as pa
            import pyarrow.parquet as pq
            table = pa.Table.from_pylist([{k: r.get(k) for k in keys} for r in rows])
            pq.write_table(table, path[:-4] + '.parquet')
            written.append(path[:-4] + '.parquet')
    return written
