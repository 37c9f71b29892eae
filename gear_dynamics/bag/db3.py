"""rosbag2's sqlite3 storage (``.db3``), read with the standard library.

What ``ros2 bag record`` writes with ``-s sqlite3`` (the default before Iron) and what other
rosbag2 writers write: a ``topics`` table (name, type, serialization format, offered QoS), a
``messages`` table (topic, receive time in ns, CDR bytes) and, from Iron on, the
``message_definitions`` of the types. Counts come from one SQL aggregate; only the asked
topics' messages are fetched, in time order, and decoded as an MCAP file's are (the same
decoder, fed the bag's own definition, or the installed one for an older bag without them).
The log time and the publish time of a message are both its receive time (sqlite3 keeps one).
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
import sqlite3
from types import SimpleNamespace
from typing import Any

#: What a damaged or foreign database raises (a file that is no database, a missing table).
DB_ERRORS = (sqlite3.DatabaseError,)


def _definitions(con: sqlite3.Connection) -> dict[str, tuple[str, str]]:
    """Type name -> (encoding, definition text) from ``message_definitions``, if the bag has it."""
    try:
        rows = con.execute('SELECT topic_type, encoding, encoded_message_definition '
                           'FROM message_definitions').fetchall()
    except sqlite3.OperationalError:          # a bag from before Iron: no such table
        return {}
    return {str(t): (str(e), str(d)) for t, e, d in rows if d}


def _topics(con: sqlite3.Connection) -> dict[int, tuple[str, str, str]]:
    """Topic id -> (name, type, serialization format)."""
    return {int(i): (str(n), str(t), str(f)) for i, n, t, f in con.execute(
        'SELECT id, name, type, serialization_format FROM topics')}


def _rows(con: sqlite3.Connection, topics: dict[int, tuple[str, str, str]],
          wanted: Callable[[str], bool]) -> Iterator[tuple[str, int, bytes]]:
    """The wanted topics' (name, receive time ns, payload) in time order, row by row."""
    ids = [i for i, (name, _, _) in topics.items() if wanted(name)]
    if not ids:
        return
    marks = ','.join('?' * len(ids))
    for topic_id, t, data in con.execute(
            f'SELECT topic_id, timestamp, data FROM messages WHERE topic_id IN ({marks}) '
            'ORDER BY timestamp, id', ids):
        yield topics[topic_id][0], int(t), bytes(data)


def iter_db3(path: str, wanted: Callable[[str], bool]) -> Iterator[tuple[str, int, int, bytes]]:
    """The wanted topics' raw messages (topic, log_ns, publish_ns, payload) in time order.

    What :func:`read_db3` returns as lists, fetched row by row (memory stays flat). Raises
    sqlite3.DatabaseError for a file that is not a readable rosbag2 database.
    """
    con = sqlite3.connect(f'file:{path}?mode=ro', uri=True)
    try:
        for name, t, data in _rows(con, _topics(con), wanted):
            yield name, t, t, data
    finally:
        con.close()


def read_db3(path: str, wanted: Callable[[str], bool],
             installed: Callable[[str], str | None]) -> dict[str, Any]:
    """Topics, counts and the wanted topics' raw messages of one ``.db3`` file.

    ``installed(type_name)`` gives the installed definition text (None if there is none), for
    a bag that does not carry its own. Returns ``topics`` (name -> type), ``schemas`` (topic ->
    an object with ``name``, ``encoding``, ``data`` as an MCAP Schema has them, or None),
    ``encodings`` (topic -> serialization format), ``counts`` (topic -> (count, first_ns,
    last_ns)) and ``messages`` (topic -> [(log_ns, publish_ns, payload)]). Raises
    sqlite3.DatabaseError for a file that is not a readable rosbag2 database.
    """
    con = sqlite3.connect(f'file:{path}?mode=ro', uri=True)
    try:
        topics = _topics(con)
        own = _definitions(con)
        counts = {}
        for topic_id, n, first, last in con.execute(
                'SELECT topic_id, COUNT(*), MIN(timestamp), MAX(timestamp) FROM messages '
                'GROUP BY topic_id'):
            if topic_id in topics:
                counts[topics[topic_id][0]] = (int(n), int(first), int(last))
        schemas: dict[str, Any] = {}
        for topic_id, (name, type_name, _) in topics.items():
            encoding, text = own.get(type_name, ('ros2msg', installed(type_name) or ''))
            # As an MCAP Schema record: the decoder factory keeps its decoders by id.
            schemas[name] = SimpleNamespace(id=topic_id, name=type_name, encoding=encoding,
                                            data=text.encode()) if text else None
        messages: dict[str, list[tuple[int, int, bytes]]] = {}
        for name, t, data in _rows(con, topics, wanted):
            messages.setdefault(name, []).append((t, t, data))
        return {'topics': {n: t for n, t, _ in topics.values()}, 'schemas': schemas,
                'encodings': {n: f for n, _, f in topics.values()}, 'counts': counts,
                'messages': messages}
    finally:
        con.close()
