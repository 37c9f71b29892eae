"""Recording format: MCAP files as rosbag2's MCAP storage writes them (no rclpy needed).

* ``ros2`` profile; one schema per message type, encoding ``ros2msg``, whose text is the type's
  ``.msg`` definition followed by every dependency (``MSG: pkg/Type`` blocks), read from the
  installed interface definitions (``<prefix>/share/<pkg>/msg/<Type>.msg``), never hand-copied;
* channels with ``cdr`` message encoding and ``offered_qos_profiles`` metadata;
* zstd / lz4 / uncompressed chunks with CRCs, closed at least once per ``flush_interval`` (1 s),
  so a killed process loses at most about that much;
* a metadata record ``gear_dynamics`` that makes the file explain itself (package version, every
  model parameter in SI and dimensionless form, rates, the time origin);
* a rosbag2 bag directory: ``metadata.yaml`` (version 9) beside ``<bag>_<n>.mcap`` files,
  splitting by size or duration, the metadata record ``rosbag2`` in every file.

Payloads arrive as CDR bytes: the ROS layer serializes with rclpy, and
:func:`gear_dynamics.bag.cdr.vector3_stamped_batch` encodes the per-sample channel for a whole
batch at once with numpy. Write errors (an unwritable
directory, a full disk) never propagate: the recorder stops, keeps the reason in ``error`` and the
owner reports it.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
import datetime
import functools
import json
import os
import re
import sys
import time
from typing import Any

import numpy as np

from gear_dynamics import __version__
from gear_dynamics.bag.layout import BAG_VERSION, METADATA_FILE, METADATA_NAME
from gear_dynamics.bag.mcap_writer import COMPRESSIONS, McapWriter

PRIMITIVES = frozenset('bool byte char float32 float64 int8 uint8 int16 uint16 int32 uint32 '
                       'int64 uint64 string wstring'.split())
_SEPARATOR = '=' * 80 + '\n'


class DefinitionNotFound(LookupError):
    """No installed interface definition for a message type."""


def interface_dirs() -> list[str]:
    """Where installed interface definitions may be: every ament prefix, then this Python's."""
    prefixes = [p for p in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep) if p]
    prefixes.append(sys.prefix)
    return [os.path.join(p, 'share') for p in prefixes]


def _msg_path(pkg: str, name: str) -> str:
    for share in interface_dirs():
        path = os.path.join(share, pkg, 'msg', f'{name}.msg')
        if os.path.isfile(path):
            return path
    raise DefinitionNotFound(f'{pkg}/msg/{name}: no {name}.msg under ' +
                             ', '.join(interface_dirs()))


def _field_types(text: str, pkg: str) -> list[tuple[str, str]]:
    """(package, Type) of every non-primitive field of a .msg text, in order."""
    out = []
    for line in text.splitlines():
        line = line.split('#', 1)[0].strip()
        if not line:
            continue
        typ = line.split()[0]   # constants are primitive: they fall out below
        typ = re.sub(r'\[.*\]$', '', typ)
        typ = re.sub(r'<=\d+$', '', typ)
        if typ in PRIMITIVES:
            continue
        if '/' in typ:
            parts = typ.split('/')
            out.append((parts[0], parts[-1]))
        else:
            out.append((pkg, typ))
    return out


def message_definition(type_name: str) -> str:
    """The full ``ros2msg`` text of a type, dependencies included (as rosbag2 writes it).

    Parameters
    ----------
    type_name : str
        ``pkg/msg/Type`` (or ``pkg/Type``).
    """
    parts = type_name.split('/')
    pkg, name = parts[0], parts[-1]
    with open(_msg_path(pkg, name)) as f:
        main = f.read()
    seen: set[tuple[str, str]] = {(pkg, name)}
    blocks: list[str] = []

    def visit(text: str, owner: str) -> None:
        for dep in _field_types(text, owner):
            if dep in seen:
                continue
            seen.add(dep)
            with open(_msg_path(*dep)) as fh:
                dep_text = fh.read()
            blocks.append(f'{_SEPARATOR}MSG: {dep[0]}/{dep[1]}\n{_ended(dep_text)}')
            visit(dep_text, dep[0])

    visit(main, pkg)
    return _ended(main) + ''.join(blocks)


def _ended(text: str) -> str:
    return text if text.endswith('\n') else text + '\n'


#: rmw's RMW_DURATION_INFINITE as rosbag2 writes it (sec, nsec).
INFINITE = {'sec': 9223372036, 'nsec': 854775807}


def qos_profile(reliable: bool = True, depth: int = 10,
                transient_local: bool = False) -> dict[str, Any]:
    """One offered QoS profile in rosbag2's version-9 form (policy names, not numbers)."""
    return {'history': 'keep_last', 'depth': int(depth),
            'reliability': 'reliable' if reliable else 'best_effort',
            'durability': 'transient_local' if transient_local else 'volatile',
            'deadline': dict(INFINITE), 'lifespan': dict(INFINITE), 'liveliness': 'automatic',
            'liveliness_lease_duration': dict(INFINITE),
            'avoid_ros_namespace_conventions': False}


def qos_yaml(reliable: bool = True, depth: int = 10, transient_local: bool = False) -> str:
    """``offered_qos_profiles`` of a channel: the YAML text rosbag2 (Jazzy) stores in MCAP."""
    return _yaml([qos_profile(reliable, depth, transient_local)])


def _yaml(data: Any) -> str:
    import yaml
    return yaml.safe_dump(data, sort_keys=False, default_flow_style=False)


@functools.cache
def type_hash(type_name: str) -> str:
    """The type description hash (``RIHS01_...``) of ``pkg/msg/Type``, '' if unknown.

    Read from the ``<Type>.json`` that rosidl installs beside the ``.msg``: the hash rclpy
    reports for the type (``TopicEndpointInfo.topic_type_hash``), without rclpy.
    """
    parts = type_name.split('/')
    pkg, name = parts[0], parts[-1]
    for share in interface_dirs():
        path = os.path.join(share, pkg, 'msg', f'{name}.json')
        try:
            with open(path) as f:
                doc = json.load(f)
        except (OSError, ValueError):
            continue
        for entry in doc.get('type_hashes', []):
            if entry.get('type_name') == f'{pkg}/msg/{name}':
                return str(entry.get('hash_string', ''))
    return ''


@dataclass
class RecorderStats:
    """What the recorder has done.

    Attributes
    ----------
    messages : int
        Messages written since start (all files).
    bytes_written : int
        Bytes of closed and open files, as last measured.
    files : list of str
        Files written, in order.
    chunks_flushed : int
        Chunks closed by the flush interval.
    """

    messages: int = 0
    bytes_written: int = 0
    files: list[str] = field(default_factory=list)
    chunks_flushed: int = 0


@dataclass(frozen=True)
class ChannelSpec:
    """A channel to record: topic, ``pkg/msg/Type``, offered QoS profiles (version-9 dicts).

    ``own_chunks``: its messages in chunks of their own (a channel most readers skip, whose
    bytes they then never decompress: :attr:`gear_dynamics.bag.layout.Topic.own_chunks`).
    """

    topic: str
    type_name: str
    qos: tuple[dict[str, Any], ...] = field(default_factory=lambda: (qos_profile(),))
    own_chunks: bool = False


@dataclass
class _FileInfo:
    path: str                     # relative to the bag directory
    start_ns: int | None = None
    end_ns: int | None = None
    messages: int = 0


def write_errors(compression: str) -> tuple[type[BaseException], ...]:
    """The errors writing a chunk with ``compression`` raises for a reason that is not a bug."""
    errors: list[type[BaseException]] = [OSError, ValueError, OverflowError]
    if compression == 'zstd':
        import zstandard
        errors.append(zstandard.ZstdError)
    elif compression == 'lz4':
        errors.append(RuntimeError)
    return tuple(errors)


class McapRecorder:
    """Writes a rosbag2 bag directory of MCAP files, as rosbag2 would, never raising on I/O errors.

    Layout (rosbag2's ``SequentialWriter`` and MCAP storage, Jazzy)::

        <directory>/<prefix>_<UTC start>/
            metadata.yaml                        # version 9; written on every split and close
            <prefix>_<UTC start>_0.mcap          # each with a 'rosbag2' metadata record
            <prefix>_<UTC start>_1.mcap          # ...after a split

    Parameters
    ----------
    directory : str
        Where bags go (created if missing); each recording is a new bag directory in it.
    metadata : dict
        The ``gear_dynamics`` metadata record (values are converted to strings / JSON).
    compression : {'zstd', 'lz4', 'none'}
        Chunk compression (MCAP storage level: the bag's ``compression_format`` stays empty).
    chunk_size : int
        Chunk size before compression, bytes.
    split_size : int
        Start a new file beyond this many bytes (0: never).
    split_duration : float
        Start a new file after this many seconds of log time (0: never).
    flush_interval : float
        Close the open chunk at least this often, s (wall clock).
    prefix : str
        Bag name prefix.
    clock : callable
        Wall clock for the flush interval (seconds).
    """

    def __init__(self, directory: str, metadata: dict[str, Any] | None = None, *,
                 compression: str = 'zstd', chunk_size: int = 1 << 20, split_size: int = 0,
                 split_duration: float = 0.0, flush_interval: float = 1.0,
                 prefix: str = 'gear_dynamics', clock: Callable[[], float] = time.monotonic):
        if compression not in COMPRESSIONS:
            raise ValueError(f'record.compression = {compression!r} is not allowed: one of '
                             + ', '.join(COMPRESSIONS))
        self.directory = directory
        self.metadata = {k: v if isinstance(v, str) else json.dumps(v)
                         for k, v in (metadata or {}).items()}
        self.compression = compression
        # What writing a message can raise without a bug: the file system (OSError), a value
        # the format cannot hold (ValueError, OverflowError), the compressor (zstandard's
        # ZstdError, lz4.frame's RuntimeError). The recording stops with the reason; anything
        # else is a bug and propagates.
        self._errors = write_errors(compression)
        self.chunk_size = int(chunk_size)
        self.split_size = int(split_size)
        self.split_duration = float(split_duration)
        self.flush_interval = float(flush_interval)
        stamp = datetime.datetime.now(datetime.timezone.utc).strftime('%Y%m%d_%H%M%S_%f')
        self.name = f'{prefix}_{stamp}'
        self.bag = os.path.join(directory, self.name)
        self.clock = clock
        self.stats = RecorderStats()
        self.error = ''
        self._writer = None
        self._file = None
        self._specs: list[ChannelSpec] = []
        self._ids: list[int] = []
        self._schemas: dict[str, int] = {}
        self._files: list[_FileInfo] = []
        self._topic_counts: list[int] = []
        self._last_flush = clock()
        self._open()

    @property
    def ok(self) -> bool:
        """True while recording works (no I/O error so far)."""
        return not self.error and self._writer is not None

    @property
    def path(self) -> str:
        """The file being written ('' if none)."""
        return self.stats.files[-1] if self.stats.files else ''

    def _fail(self, what: str, e: BaseException) -> None:
        reason = getattr(e, 'strerror', None) or str(e)
        self.error = f'{what}: {reason} ({getattr(e, "filename", None) or self.path})'
        try:
            if self._file is not None:
                self._file.close()
        except OSError:
            pass
        self._writer = None
        self._file = None

    def _open(self) -> None:
        try:
            os.makedirs(self.bag, exist_ok=True)
            info = _FileInfo(f'{self.name}_{len(self._files)}.mcap')
            path = os.path.join(self.bag, info.path)
            self._file = open(path, 'wb')
            self._writer = McapWriter(self._file, chunk_size=self.chunk_size,
                                      compression=self.compression)
            self._writer.start(profile='ros2', library=f'gear_dynamics {__version__}')
            self._files.append(info)
            self.stats.files.append(path)
            self._schemas = {}
            self._ids = [self._register(spec) for spec in self._specs]
            self._writer.add_metadata(METADATA_NAME, {**self.metadata, 'split_index':
                                                      str(len(self._files) - 1)})
            self._file.flush()
        except (OSError, ValueError, ImportError, DefinitionNotFound) as e:
            self._fail('cannot open a recording', e)

    def _register(self, spec: ChannelSpec) -> int:
        if spec.type_name not in self._schemas:
            text = message_definition(spec.type_name)
            self._schemas[spec.type_name] = self._writer.register_schema(
                name=spec.type_name, encoding='ros2msg', data=text.encode())
        return self._writer.register_channel(
            topic=spec.topic, message_encoding='cdr', schema_id=self._schemas[spec.type_name],
            metadata={'offered_qos_profiles': _yaml(list(spec.qos)),
                      'topic_type_hash': type_hash(spec.type_name)},
            own_chunks=spec.own_chunks)

    def channel(self, spec: ChannelSpec) -> int:
        """Add a channel; returns the handle to write with (stable across split files)."""
        self._specs.append(spec)
        self._topic_counts.append(0)
        if self._writer is not None:
            try:
                self._ids.append(self._register(spec))
            except (OSError, DefinitionNotFound) as e:
                self._fail('cannot register a channel', e)
        return len(self._specs) - 1

    def write(self, handle: int, log_time_ns: int, data: bytes,
              publish_time_ns: int | None = None) -> None:
        """Write one message (log time: when it happened; ns since the epoch)."""
        if self._writer is None:
            return
        t = int(log_time_ns)
        try:
            self._writer.add_message(self._ids[handle], t, data,
                                     t if publish_time_ns is None else int(publish_time_ns))
            self._count(handle, 1, t, t)
        except self._errors as e:
            self._fail('recording stopped', e)

    def _count(self, handle: int, n: int, lo: int, hi: int) -> None:
        """Book n messages on a channel, spanning log times lo..hi, then flush or split."""
        info = self._files[-1]
        info.start_ns = lo if info.start_ns is None else min(info.start_ns, lo)
        info.end_ns = hi if info.end_ns is None else max(info.end_ns, hi)
        info.messages += n
        self._topic_counts[handle] += n
        self.stats.messages += n
        self._maybe_flush_or_split(hi)

    def write_many(self, handle: int, log_times_ns: np.ndarray | Sequence[int],
                   payloads: np.ndarray | Sequence[bytes],
                   publish_time_ns: int | None = None) -> None:
        """Write a batch of messages on one channel.

        Parameters
        ----------
        handle : int
            From :meth:`channel`.
        log_times_ns : array of int
            When each message happened, ns since the epoch.
        payloads : array of uint8, shape (n, size), or sequence of bytes
            CDR payloads; equal-length payloads as one array take the vectorised path.
        publish_time_ns : int, optional
            One publish time for the batch (default: each message's log time).
        """
        if self._writer is None:
            return
        try:
            cid = self._ids[handle]
            times = np.asarray(log_times_ns, np.int64)
            n = times.size
            if not n:
                return
            if isinstance(payloads, np.ndarray):
                pub = None if publish_time_ns is None else np.full(n, publish_time_ns, np.int64)
                self._writer.add_messages(cid, times, payloads, pub)
            else:
                for t, data in zip(times.tolist(), payloads):
                    self._writer.add_message(cid, t, data,
                                             t if publish_time_ns is None else publish_time_ns)
            self._count(handle, n, int(times.min()), int(times.max()))
        except self._errors as e:
            self._fail('recording stopped', e)

    def _maybe_flush_or_split(self, last_ns: int | None) -> None:
        now = self.clock()
        if now - self._last_flush >= self.flush_interval:
            self._writer.flush()   # closes the chunk: readable up to here after a crash
            self._last_flush = now
            self.stats.chunks_flushed += 1
            if not os.path.exists(self.path):
                # Writes into an unlinked file succeed silently: say so instead.
                raise FileNotFoundError(2, 'the recording file was removed', self.path)
        # Bytes on disk (closed chunks) decide a size split; log time a duration split.
        self.stats.bytes_written = self._file.tell()
        start = self._files[-1].start_ns
        if (self.split_size and self.stats.bytes_written >= self.split_size) or (
                self.split_duration and last_ns is not None and start is not None
                and last_ns - start >= self.split_duration * 1e9):
            self._close_file()
            if not self.error:
                self._open()

    def bag_metadata(self) -> dict[str, Any]:
        """The bag's metadata as rosbag2 (Jazzy, version 9) serializes ``BagMetadata``."""
        starts = [f.start_ns for f in self._files if f.start_ns is not None]
        ends = [f.end_ns for f in self._files if f.end_ns is not None]
        start = min(starts) if starts else 0
        end = max(ends) if ends else start
        return {
            'version': BAG_VERSION,
            'storage_identifier': 'mcap',
            'duration': {'nanoseconds': end - start},
            'starting_time': {'nanoseconds_since_epoch': start},
            'message_count': sum(f.messages for f in self._files),
            'topics_with_message_count': [
                {'topic_metadata': {'name': spec.topic, 'type': spec.type_name,
                                    'serialization_format': 'cdr',
                                    'offered_qos_profiles': list(spec.qos),
                                    'type_description_hash': type_hash(spec.type_name)},
                 'message_count': count}
                for spec, count in zip(self._specs, self._topic_counts)],
            'compression_format': '',
            'compression_mode': '',
            'relative_file_paths': [f.path for f in self._files],
            'files': [{'path': f.path,
                       'starting_time': {'nanoseconds_since_epoch': f.start_ns or 0},
                       'duration': {'nanoseconds': (f.end_ns or 0) - (f.start_ns or 0)},
                       'message_count': f.messages} for f in self._files],
            'custom_data': {},
            'ros_distro': os.environ.get('ROS_DISTRO') or 'jazzy',
        }

    def _write_metadata_yaml(self, info: dict[str, Any]) -> None:
        text = _yaml({'rosbag2_bagfile_information': info})
        tmp = os.path.join(self.bag, METADATA_FILE + '.tmp')
        with open(tmp, 'w') as f:
            f.write(text)
        os.replace(tmp, os.path.join(self.bag, METADATA_FILE))   # never half a file

    def _close_file(self) -> None:
        if self._writer is None:
            return
        try:
            # As rosbag2's MCAP storage: the bag metadata inside every file, then metadata.yaml.
            info = self.bag_metadata()
            self._writer.add_metadata('rosbag2', {'serialized_metadata': _yaml(info)})
            self._writer.finish()
            self._file.close()
            self._write_metadata_yaml(info)
        except (OSError, ValueError) as e:
            self._fail('cannot finish the recording', e)
        self._writer = None
        self._file = None

    def close(self) -> None:
        """Finish the file (summary and index) and the bag's metadata.yaml."""
        self._close_file()
