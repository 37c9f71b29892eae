"""Decoding a recording's messages: schema text to decoders, and what damage raises.

The schemas a file carries (or the installed definitions, normalised as rosbag2 writes them),
mcap-ros2's decoders of them, and the errors a damaged file or payload raises.
"""

from __future__ import annotations

from collections.abc import Callable
import functools
import json
import re
from typing import Any, Protocol

from gear_dynamics.bag import cdr
from gear_dynamics.bag.writer import DefinitionNotFound, message_definition, PRIMITIVES


class Damaged(Protocol):
    """What the damage of a decoding is said on: the recording being read (its ``damage``)."""

    damage: str


def _normalized(line: str, package: str) -> str:
    """One field or constant line in one spelling, whichever writer spelled it.

    ``Vector3 force`` in geometry_msgs is ``geometry_msgs/Vector3 force``; ``uint8 INT8 = 1``
    is ``uint8 INT8=1``; ``float64 w 1`` (a default, which is not on the wire) is
    ``float64 w``.
    """
    line = re.sub(r'\s*=\s*', '=', line)
    if '=' not in line:                   # a field: its default value is not on the wire
        line = ' '.join(line.split()[:2])
    kind, _, rest = line.partition(' ')
    base = re.split(r'[\[<]', kind, maxsplit=1)[0]
    suffix = kind[len(base):]
    if '/' in base:
        base = base.replace('/msg/', '/')
    elif base not in PRIMITIVES and package:
        base = f'{package}/{base}'
    return f'{base}{suffix} {rest}' if rest else base + suffix


def _definition(text: str, type_name: str = '') -> dict[str, tuple[str, ...]]:
    """A ``ros2msg`` text as {type: its field and constant lines}, in one spelling.

    Comments and spacing go, relative type names are qualified with their section's package,
    ``=`` of a constant loses its spaces: the installed ``.msg`` files and another writer's text
    (rosbags') give the same. The main type is ``''``; dependencies are named ``pkg/Type``
    however the writer spelled them (``pkg/msg/Type``).
    """
    sections: dict[str, tuple[str, ...]] = {}
    name: str | None = ''
    package = type_name.split('/', 1)[0] if '/' in type_name else ''
    lines: list[str] = []
    for raw in text.splitlines():
        if raw.startswith('===='):
            if name is not None:
                sections[name] = tuple(lines)
            name, lines = None, []
        elif name is None and raw.startswith('MSG:'):
            name = raw[4:].strip().replace('/msg/', '/')
            package = name.split('/', 1)[0]
        elif line := ' '.join(raw.split('#', 1)[0].split()):
            lines.append(_normalized(line, package))
    if name is not None:
        sections[name] = tuple(lines)
    return sections


@functools.cache
def _installed_definition(type_name: str) -> dict[str, tuple[str, ...]] | None:
    try:
        return _definition(message_definition(type_name), type_name)
    except (DefinitionNotFound, OSError):
        return None


def stamped_as_installed(schema: Any) -> bool:
    """Whether a ``ros2msg`` schema is its installed definition and starts with a Header.

    Then every payload's first bytes after the CDR header are ``header.stamp``
    (:func:`gear_dynamics.bag.cdr.header_stamp_ns`).
    """
    if schema is None or schema.encoding != 'ros2msg':
        return False
    installed = _installed_definition(schema.name)
    if installed is None or not installed.get('', ())[:1] == ('std_msgs/Header header',):
        return False
    return _definition(schema.data.decode('utf-8', 'replace'), schema.name) == installed


#: Types decoded at struct speed (:mod:`gear_dynamics.bag.cdr`) when the file's schema is the
#: installed definition: the ones a node recording holds by the hundred a second, and the ones
#: a rig publishes by the thousand: a tachometer's pulses, an accelerometer's
#: samples one a message, a measured torque.
FAST_DECODERS: dict[str, Callable[[bytes], Any]] = {
    'sensor_msgs/msg/PointCloud2': cdr.decode_point_cloud,
    'sensor_msgs/msg/JointState': cdr.decode_joint_state,
    'sensor_msgs/msg/TimeReference': cdr.decode_time_reference,
    'sensor_msgs/msg/Imu': cdr.decode_imu,
    'geometry_msgs/msg/WrenchStamped': cdr.decode_wrench_stamped}


def schema_decoder(factory: Any, channel: Any, schema: Any) -> Any:
    """The channel's message decoder (None if there is none), built from its schema text.

    The schema text comes from the file: a damaged one makes the message-definition parser
    raise whatever its checks raise (TypeError, NameError, ...), or parse into messages without
    the fields the type has; for a type installed here, its fields must be the installed ones.
    Either is damaged input, reported as ValueError; the channel then gives no messages.
    """
    import contextlib
    import io
    name = getattr(schema, 'name', '?')
    if schema is not None and schema.encoding == 'ros2msg':
        installed = _installed_definition(schema.name)
        text = schema.data.decode('utf-8', 'replace')
        if installed is not None and _definition(text, schema.name) != installed:
            raise ValueError(f'damaged schema {name!r} (its fields differ from the installed '
                             'definition)')
        if installed is not None and channel.message_encoding == 'cdr' and \
                schema.name in FAST_DECODERS:
            return FAST_DECODERS[schema.name]
    try:
        # The parser prints what it could not parse before raising: the caller reports it.
        with contextlib.redirect_stderr(io.StringIO()):
            return factory.decoder_for(channel.message_encoding, schema)
    except Exception as e:  # noqa: BLE001 - any parse failure of untrusted schema text
        raise ValueError(f'damaged schema {name!r} ({type(e).__name__}: '
                         f'{str(e).splitlines()[0] if str(e) else ""})') from None


def installed_text(type_name: str) -> str | None:
    """The installed ``.msg`` text of ``pkg/msg/Type`` with its dependencies, or None."""
    try:
        return message_definition(type_name)
    except (DefinitionNotFound, OSError):
        return None


def bad_input_errors() -> tuple[type[BaseException], ...]:
    """The errors the MCAP and compression layers raise for damaged bytes in a file.

    mcap's readers: McapError (bad magic, opcodes, CRCs, lengths), struct.error and EOFError
    (truncation); a corrupt length: ValueError, OverflowError; a corrupt chunk: zstandard's
    ZstdError, and lz4.frame's plain RuntimeError (only that exact type counts:
    :func:`is_bad_input`). Anything else (an AttributeError, a TypeError) is a bug and
    propagates.
    """
    import struct

    from mcap.exceptions import McapError
    errors: list[type[BaseException]] = [McapError, struct.error, EOFError, ValueError,
                                         OverflowError, RuntimeError]
    try:
        import zstandard
        errors.append(zstandard.ZstdError)
    except ImportError:  # pragma: no cover - mcap requires it
        pass
    return tuple(errors)


def payload_errors() -> tuple[type[BaseException], ...]:
    """The errors mcap-ros2's CDR decoder raises for a damaged message payload.

    struct.error and EOFError (read past the end), ValueError (UnicodeDecodeError of a string),
    IndexError (a sequence length past the buffer), OverflowError (an absurd length).
    """
    import struct
    return (struct.error, EOFError, ValueError, IndexError, OverflowError)


def is_bad_input(e: BaseException) -> bool:
    """Whether an error caught as :func:`bad_input_errors` is damage (not a bug).

    A RuntimeError is damage only as lz4.frame raises it (the plain type); its subclasses
    (NotImplementedError, RecursionError) are not.
    """
    return not isinstance(e, RuntimeError) or type(e) is RuntimeError


def decoder_or_none(rec: Damaged, factory: Any, channel: Any, schema: Any) -> Any:
    """The channel's decoder, or None with the reason noted as damage."""
    try:
        dec = schema_decoder(factory, channel, schema)
        if dec is None:
            raise ValueError(f'no decoder for {channel.message_encoding!r}')
        return dec
    except payload_errors() as e:
        rec.damage = rec.damage or f'undecodable message on {channel.topic}: {e}'
        return None


def decode_payload(rec: Damaged, topic: str, dec: Any, data: bytes) -> Any:
    """One payload decoded, or None with the reason noted as the recording's damage."""
    try:
        return dec(data)
    except payload_errors() as e:
        rec.damage = rec.damage or f'undecodable message on {topic}: {e}'
        return None


def decode_json(text: str) -> Any:
    """A JSON value, or the text itself if it is not JSON (metadata values, event payloads)."""
    try:
        return json.loads(text)
    except (TypeError, ValueError):
        return text
