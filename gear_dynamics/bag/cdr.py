"""CDR (XCDR1, little endian) encoding of the few standard messages a recording holds, no rclpy.

What rclpy's ``serialize_message`` writes for these types: the 4-byte encapsulation header
``00 01 00 00``, then the fields in order, each primitive aligned to its size relative to the
end of the header, strings as a uint32 length (with the NUL) and the bytes, sequences as a
uint32 count and the elements. The offline run-up (:mod:`gear_dynamics.offline.runup`) writes its
recordings with it; the tests decode them with rclpy, ``mcap-ros2-support`` and ``rosbags``.
"""

from __future__ import annotations

from collections.abc import Sequence
import struct
from typing import Any

import numpy as np

from gear_dynamics.bag.fields import stamp_ns
from gear_dynamics.bag.layout import FLOAT64, PointLayout, SAMPLES


class CdrWriter:
    """Appends CDR fields with their alignment; :meth:`bytes` gives the payload."""

    def __init__(self) -> None:
        self._buf = bytearray(b'\x00\x01\x00\x00')

    def _align(self, n: int) -> None:
        pad = (-(len(self._buf) - 4)) % n
        self._buf += b'\x00' * pad

    def u8(self, v: int) -> CdrWriter:
        """A uint8 / bool / byte."""
        self._buf += struct.pack('<B', v)
        return self

    def u32(self, v: int) -> CdrWriter:
        """A uint32."""
        self._align(4)
        self._buf += struct.pack('<I', v)
        return self

    def i32(self, v: int) -> CdrWriter:
        """An int32."""
        self._align(4)
        self._buf += struct.pack('<i', v)
        return self

    def f64(self, v: float) -> CdrWriter:
        """A float64."""
        self._align(8)
        self._buf += struct.pack('<d', v)
        return self

    def string(self, s: str) -> CdrWriter:
        """A string (length with the terminating NUL)."""
        b = s.encode() + b'\x00'
        self.u32(len(b))
        self._buf += b
        return self

    def f64_seq(self, values: Sequence[float]) -> CdrWriter:
        """A sequence<float64>."""
        self.u32(len(values))
        if len(values):
            self._align(8)
            self._buf += np.asarray(values, '<f8').tobytes()
        return self

    def u8_seq(self, data: bytes) -> CdrWriter:
        """A sequence<uint8>."""
        self.u32(len(data))
        self._buf += data
        return self

    def header(self, stamp_ns: int, frame_id: str) -> CdrWriter:
        """std_msgs/Header."""
        return self.i32(stamp_ns // 1_000_000_000).u32(stamp_ns % 1_000_000_000).string(frame_id)

    def bytes(self) -> bytes:
        """The payload."""
        return bytes(self._buf)


def _message_type(name: str, fields: tuple[str, ...]) -> type:
    """A plain message class named as the ROS type, with ``fields`` as slots (in order).

    Its ``__init__`` assigns each field by name (generated once, as dataclasses do): the
    decoders build hundreds of thousands of these per hour of recording.
    """
    args = ', '.join(fields)
    body = '\n'.join(f'    self.{f} = {f}' for f in fields)
    namespace: dict[str, Any] = {}
    exec(f'def __init__(self, {args}):\n{body}\n', namespace)  # noqa: S102 - fixed names

    def __repr__(self: Any) -> str:
        return f"{name}({', '.join(f'{f}={getattr(self, f)!r}' for f in fields)})"
    return type(name, (), {'__slots__': fields, '__init__': namespace['__init__'],
                           '__repr__': __repr__})


# What the fast decoders give: the generic decoder's classes have these names and fields.
Time = _message_type('Time', ('sec', 'nanosec'))
Header = _message_type('Header', ('stamp', 'frame_id'))
PointField = _message_type('PointField', ('name', 'offset', 'datatype', 'count'))
PointCloud2 = _message_type('PointCloud2', ('header', 'height', 'width', 'fields',
                                            'is_bigendian', 'point_step', 'row_step', 'data',
                                            'is_dense'))
JointState = _message_type('JointState', ('header', 'name', 'position', 'velocity', 'effort'))
TimeReference = _message_type('TimeReference', ('header', 'time_ref', 'source'))
Vector3 = _message_type('Vector3', ('x', 'y', 'z'))
Quaternion = _message_type('Quaternion', ('x', 'y', 'z', 'w'))
Wrench = _message_type('Wrench', ('force', 'torque'))
WrenchStamped = _message_type('WrenchStamped', ('header', 'wrench'))
Imu = _message_type('Imu', ('header', 'orientation', 'orientation_covariance',
                            'angular_velocity', 'angular_velocity_covariance',
                            'linear_acceleration', 'linear_acceleration_covariance'))

_U32 = struct.Struct('<I')
_HEAD = struct.Struct('<iII')          # stamp sec, nanosec, the frame_id's length
_FIELD_TAIL = struct.Struct('<IBxxxI')  # PointField offset, datatype, (pad), count


def _string_at(data: bytes, pos: int) -> tuple[str, int]:
    """The CDR string at ``pos`` (aligned) and the position after it."""
    pos += (-(pos - 4)) % 4
    (n,) = _U32.unpack_from(data, pos)
    end = pos + 4 + n
    if n < 1 or end > len(data):
        raise struct.error('a string past the end of the payload')
    return data[pos + 4:end - 1].decode('utf-8'), end


def _header_at(data: bytes) -> tuple[Any, int]:
    """The std_msgs/Header at the start of a payload and the position after it."""
    if data[:2] != b'\x00\x01':
        raise struct.error('not little-endian CDR')
    sec, nsec, n = _HEAD.unpack_from(data, 4)
    end = 16 + n
    if n < 1 or end > len(data):
        raise struct.error('a string past the end of the payload')
    return Header(Time(sec, nsec), data[16:end - 1].decode('utf-8')), end


#: Batch layouts decoded, by their first bytes after the stamp: each one's bytes from the
#: frame_id's length to the end of the fields, then frame_id, height, width, fields and the
#: position after them. A topic's batches repeat their layout, so the next one's is compared
#: as bytes rather than parsed field by field (streamed topics interleave: one per layout).
_clouds: dict[bytes, tuple[bytes, str, int, int, list, int]] = {}
_CLOUD_KEY = 48          # bytes of the key: past the frame_id into the field names
_CLOUDS_HELD = 64        # layouts remembered at most (a topic's last batch is narrower)


def decode_point_cloud(data: bytes) -> Any:
    """A sensor_msgs/PointCloud2 payload decoded without the generic decoder (its fields).

    The ``dte_samples`` batches: a hundred a second of every node recording, each a couple of
    hundred points, read here at struct speed rather than field by field in Python.
    """
    if data[:2] != b'\x00\x01':
        raise struct.error('not little-endian CDR')
    key = data[12:12 + _CLOUD_KEY]
    known = _clouds.get(key)
    if known is not None and data.startswith(known[0], 12):
        _, frame_id, height, width, fields, pos = known
        sec, nsec = struct.unpack_from('<iI', data, 4)
        header = Header(Time(sec, nsec), frame_id)
    else:
        header, pos = _header_at(data)
        pos += (-(pos - 4)) % 4
        height, width, n_fields = struct.unpack_from('<III', data, pos)
        pos += 12
        fields = []
        for _ in range(n_fields):
            name, pos = _string_at(data, pos)
            pos += (-(pos - 4)) % 4
            offset, datatype, count = _FIELD_TAIL.unpack_from(data, pos)
            fields.append(PointField(name, offset, datatype, count))
            pos += 12
        if len(_clouds) >= _CLOUDS_HELD:
            _clouds.clear()
        _clouds[key] = (data[12:pos], header.frame_id, height, width, fields, pos)
    (big,) = struct.unpack_from('<B', data, pos)
    pos += 1 + (-(pos + 1 - 4)) % 4
    point_step, row_step, n = struct.unpack_from('<III', data, pos)
    pos += 12
    if pos + n + 1 > len(data):
        raise struct.error('a sequence past the end of the payload')
    return PointCloud2(header, height, width, list(fields), bool(big), point_step, row_step,
                       data[pos:pos + n], bool(data[pos + n]))


#: Compiled formats of sequence<float64> by length (a topic repeats its lengths).
_F64_SEQ: dict[int, struct.Struct] = {}


def _f64_seq_span(data: bytes, pos: int) -> tuple[int, int, int]:
    """A sequence<float64> at ``pos``: where its values start, their count, the end."""
    pos += (-(pos - 4)) % 4
    (n,) = _U32.unpack_from(data, pos)
    pos += 4
    if n:
        pos += (-(pos - 4)) % 8
    end = pos + 8 * n
    if end > len(data):
        raise struct.error('a sequence past the end of the payload')
    return pos, n, end


def _f64_seq_at(data: bytes, pos: int) -> tuple[list[float], int]:
    """A sequence<float64> at ``pos``: its values and the position after it."""
    pos, n, end = _f64_seq_span(data, pos)
    fmt = _F64_SEQ.get(n)
    if fmt is None:
        fmt = struct.Struct(f'<{n}d')
        if len(_F64_SEQ) < 64:
            _F64_SEQ[n] = fmt
    return list(fmt.unpack_from(data, pos)), end


#: JointState layouts seen, by payload length: a rig's DAQ bridge sends the same frame_id,
#: joints and sequence lengths message after message, so a payload of a known length whose
#: bytes outside the stamp and the values equal the layout's (three spans compared) has its
#: values at the layout's offsets: one struct unpacks the stamp and all of them. Each entry:
#: the three spans (offset, bytes), the frame_id, the joints, the struct, the three counts.
_joint_layouts: dict[int, tuple] = {}
_LAYOUTS_HELD = 64       # layouts remembered at most (a topic's joints may change)


def _joint_layout(data: bytes) -> tuple:
    """A JointState payload parsed field by field: its layout (:data:`_joint_layouts`)."""
    header, pos = _header_at(data)
    pos += (-(pos - 4)) % 4
    (n,) = _U32.unpack_from(data, pos)
    pos += 4
    if n > len(data):
        raise struct.error('a sequence past the end of the payload')
    names = []
    for _ in range(n):
        name, pos = _string_at(data, pos)
        names.append(name)
    fmt, spans, counts, at = '<4xiI', [], [], 12
    for _ in range(3):
        start, count, end = _f64_seq_span(data, pos)
        spans += [at, data[at:start]]
        fmt += f'{start - at}x{count}d'
        counts.append(count)
        at = pos = end
    return (*spans, header.frame_id, names, struct.Struct(fmt), *counts)


def decode_joint_state(data: bytes) -> Any:
    """A sensor_msgs/JointState payload at struct speed (the node's 100 a second, a rig's 1 kHz).

    The same fields as the generic decoder gives (lists of str and float); a payload of a
    layout seen before (:data:`_joint_layouts`) in one unpack.
    """
    known = _joint_layouts.get(len(data))
    if known is None or not (data.startswith(b'\x00\x01') and data.startswith(known[1], 12)
                             and data.startswith(known[3], known[2])
                             and data.startswith(known[5], known[4])):
        known = _joint_layout(data)
        if len(_joint_layouts) >= _LAYOUTS_HELD:
            _joint_layouts.clear()
        _joint_layouts[len(data)] = known
    v = known[8].unpack_from(data)
    p = 2 + known[9]
    q = p + known[10]
    return JointState(Header(Time(v[0], v[1]), known[6]), list(known[7]), list(v[2:p]),
                      list(v[p:q]), list(v[q:]))


_TIME = struct.Struct('<iI')
#: An Imu after its header (8-aligned): orientation x y z w, its covariance (9), angular
#: velocity x y z, its covariance, linear acceleration x y z, its covariance.
_IMU_BODY = struct.Struct('<37d')


def header_stamp_ns(data: bytes) -> int:
    """The ``header.stamp`` (ns) of a payload whose message starts with a std_msgs/Header.

    Straight from the bytes, no message built: a tachometer's pulse times, by the thousand.
    """
    if data[:2] != b'\x00\x01' or len(data) < 12:
        raise struct.error('not a little-endian CDR header')
    sec, nsec = _TIME.unpack_from(data, 4)
    return sec * 1_000_000_000 + nsec


def decode_time_reference(data: bytes) -> Any:
    """A sensor_msgs/TimeReference payload at struct speed (a rig's tachometer: one a pulse)."""
    header, pos = _header_at(data)
    pos += (-(pos - 4)) % 4
    if pos + 8 > len(data):
        raise struct.error('a time past the end of the payload')
    time_ref = Time(*_TIME.unpack_from(data, pos))
    source, _ = _string_at(data, pos + 8)
    return TimeReference(header, time_ref, source)


def decode_imu(data: bytes) -> Any:
    """A sensor_msgs/Imu payload at struct speed.

    An accelerometer a rig publishes a sample at a time: tens of thousands a second.
    """
    header, pos = _header_at(data)
    pos += (-(pos - 4)) % 8
    v = _IMU_BODY.unpack_from(data, pos)
    return Imu(header, Quaternion(*v[0:4]), list(v[4:13]), Vector3(*v[13:16]),
               list(v[16:25]), Vector3(*v[25:28]), list(v[28:37]))


#: WrenchStamped layouts seen, by payload length: the frame_id's bytes (from its length to the
#: values), the frame_id, one struct for the stamp and the six values (as :data:`_joint_layouts`).
_wrench_layouts: dict[int, tuple[bytes, str, struct.Struct]] = {}


def _wrench_at(data: bytes) -> tuple[Any, tuple[float, ...]]:
    """A WrenchStamped payload's header and its force x, y, z and torque x, y, z."""
    known = _wrench_layouts.get(len(data))
    if known is None or not (data.startswith(b'\x00\x01') and data.startswith(known[0], 12)):
        header, pos = _header_at(data)
        pos += (-(pos - 4)) % 8
        if pos + 48 > len(data):
            raise struct.error('a wrench past the end of the payload')
        if len(_wrench_layouts) >= _LAYOUTS_HELD:
            _wrench_layouts.clear()
        known = _wrench_layouts[len(data)] = (data[12:pos], header.frame_id,
                                              struct.Struct(f'<4xiI{pos - 12}x6d'))
    v = known[2].unpack_from(data)
    return Header(Time(v[0], v[1]), known[1]), v[2:]


def decode_wrench_stamped(data: bytes) -> Any:
    """A geometry_msgs/WrenchStamped payload at struct speed (a rig's measured torque, 1 kHz).

    The same fields as the generic decoder gives (force and torque, N and N*m).
    """
    header, v = _wrench_at(data)
    return WrenchStamped(header, Wrench(Vector3(*v[:3]), Vector3(*v[3:])))


def wrench_torque_x(data: bytes) -> tuple[int, float]:
    """(header stamp ns, ``wrench.torque.x``) of a geometry_msgs/WrenchStamped payload.

    A measured torque (N*m) taken straight from the bytes: no message object is built.
    """
    header, v = _wrench_at(data)
    return stamp_ns(header.stamp), v[3]


def float64(value: float) -> bytes:
    """std_msgs/Float64."""
    return CdrWriter().f64(value).bytes()


def uint8(value: int) -> bytes:
    """std_msgs/UInt8."""
    return CdrWriter().u8(value).bytes()


def string(text: str) -> bytes:
    """std_msgs/String."""
    return CdrWriter().string(text).bytes()


def joint_state(stamp_ns: int, names: Sequence[str], position: Sequence[float],
                velocity: Sequence[float], effort: Sequence[float]) -> bytes:
    """sensor_msgs/JointState."""
    w = CdrWriter().header(stamp_ns, '')
    w.u32(len(names))
    for n in names:
        w.string(n)
    return w.f64_seq(position).f64_seq(velocity).f64_seq(effort).bytes()


def wrench_stamped(stamp_ns: int, frame_id: str, force: Sequence[float],
                   torque: Sequence[float]) -> bytes:
    """geometry_msgs/WrenchStamped."""
    w = CdrWriter().header(stamp_ns, frame_id)
    for v in (*force, *torque):
        w.f64(float(v))
    return w.bytes()


def point_cloud(stamp_ns: int, frame_id: str, width: int, data: bytes,
                layout: PointLayout = SAMPLES) -> bytes:
    """sensor_msgs/PointCloud2 of a batch layout (height 1, float64 fields; ``dte_samples``)."""
    w = CdrWriter().header(stamp_ns, frame_id).u32(1).u32(width)
    w.u32(len(layout.fields))
    for i, name in enumerate(layout.fields):
        w.string(name).u32(8 * i).u8(FLOAT64).u32(1)
    step = layout.point_step
    w.u8(0).u32(step).u32(step * width).u8_seq(data).u8(1)
    return w.bytes()


def vector3_stamped_batch(stamp_ns: np.ndarray, x: np.ndarray, y: np.ndarray, z: np.ndarray,
                        frame_id: str) -> np.ndarray:
    """CDR payloads of geometry_msgs/Vector3Stamped for a batch, built with numpy.

    Returns an array of uint8, shape (n, size): row i is message i's CDR bytes, the form
    :meth:`gear_dynamics.bag.writer.McapRecorder.write_many` writes without a Python loop per
    message.

    Layout (little endian, offsets after the 4-byte encapsulation header): int32 sec, uint32
    nanosec, uint32 string length (with the NUL), the string, padding to 8, three float64.
    """
    frame = frame_id.encode() + b'\0'
    head = 12 + len(frame)
    pad = (-head) % 8
    size = 4 + head + pad + 24
    n = stamp_ns.size
    buf = np.zeros((n, size), dtype=np.uint8)
    buf[:, 1] = 1                                  # CDR_LE encapsulation
    sec = (stamp_ns // 1_000_000_000).astype('<i4')
    nsec = (stamp_ns % 1_000_000_000).astype('<u4')
    buf[:, 4:8] = sec.view(np.uint8).reshape(n, 4)
    buf[:, 8:12] = nsec.view(np.uint8).reshape(n, 4)
    buf[:, 12:16] = np.frombuffer(np.array([len(frame)], '<u4').tobytes(), np.uint8)
    buf[:, 16:16 + len(frame)] = np.frombuffer(frame, np.uint8)
    vec = np.column_stack([x, y, z]).astype('<f8')
    buf[:, 4 + head + pad:] = vec.view(np.uint8).reshape(n, 24)
    return buf
