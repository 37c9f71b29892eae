"""The recording layout, in one place: topic names, the sample field layout, the metadata schema.

The node (``ros/``) writes recordings with these definitions and the offline tools (``bag/``)
read them back with the same ones, so a change here changes both.

Full-rate samples (``dte_samples``)
-----------------------------------
A ``sensor_msgs/PointCloud2`` of height 1, one point per sample, little-endian float64 fields:

=============  =====================================================================
field          meaning
=============  =====================================================================
``t``          sample time minus ``header.stamp``, s (k / sample_rate, k = 0, 1, ...)
``dte``        dynamic transmission error lambda_n, m
``dte_rate``   d(lambda_n)/dt, m/s
``mesh_force`` normal mesh force F_n, N
=============  =====================================================================

``header.stamp`` is the exact time of the first sample (integer ns). Per-sample messages
(``dte_full``, ``geometry_msgs/Vector3Stamped``: x = DTE m, y = its rate m/s, z = force N) carry
each sample with its own stamp, in MCAP chunks of their own (``Topic.own_chunks``), which
overlap the others' chunks in time: a reader in log-time order merges them.

Metadata record ``gear_dynamics``
---------------------------------
Written at the start of every file of a bag (:func:`run_metadata`), JSON values: the gear set in
SI (``PhysicalParams.as_dict``) and dimensionless form, the real-time settings
(``RealtimeConfig.to_dict``: "no limit" is ``null``), the time origin ``t0_ns``, the start state
(``snapshot``) and the operating point. What changed later is on the ``events`` topic
(``RunEvent.to_dict`` as JSON in a ``std_msgs/String``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from gear_dynamics import __version__
from gear_dynamics.model.params import PhysicalParams
from gear_dynamics.realtime import RealtimeConfig, VirtualGearPair
from gear_dynamics.sensors import (
    Accelerometer,
    AccelerometerBank,
    accelerometers_from,
    TachometerSpec,
)

#: Name of the metadata record that makes a recording explain itself.
METADATA_NAME = 'gear_dynamics'
#: rosbag2's bag metadata file and its version (Jazzy).
METADATA_FILE = 'metadata.yaml'
BAG_VERSION = 9
#: How rosbag2's reindexer recognises the files of a bag: ``<anything>_<n>.<extension>``.
BAG_FILE_PATTERN = r'.+_(\d+)\.([a-zA-Z0-9])+'

#: Frame of every stamped output.
FRAME_ID = 'gear_mesh'
#: Joint names of ``joint_states`` (and the default encoder joints of ``calibrate``); also the
#: frames of the bearing forces (``pinion_bearing``, ``gear_bearing``: the force each body's
#: bearings transmit to the housing, N, in the paper's axes).
JOINT_NAMES = ('pinion', 'gear')
#: The per-tick bearing-force topics, in the order of ``TickOutputs.bearings``.
BEARING_TOPICS = ('pinion_bearing', 'gear_bearing')

@dataclass(frozen=True)
class Topic:
    """One topic of the node: what the node creates, a recorder stores and a reader expects.

    Attributes
    ----------
    name : str
        As the node creates it: relative, private (``~/``) or absolute.
    type : str
        ``pkg/msg/Type``.
    depth : int
        Keep-last history depth of its QoS.
    reliable : bool
        Reliable (every output and command) or best effort (the sensor-data profile of the
        measured inputs, which matches a rig's publishers either way).
    own_chunks : bool
        Recorded in MCAP chunks of its own: the per-sample messages, 20 000 a second that
        the offline tools do not read (the batches hold the same samples), whose bytes they
        then never decompress.
    """

    name: str
    type: str
    depth: int = 10
    reliable: bool = True
    own_chunks: bool = False


#: History of a measured input's subscription: 0.2 s of a rig's 1 kHz stream, what arrives
#: while a tick integrates and publishes (a few ms) waits there instead of being dropped.
MEASURED_DEPTH = 200

#: The node's topics, key -> :class:`Topic`: the one table of names, types and QoS depths.
#: Outputs keep the last 10 (what ``ros2 topic echo`` and rosbag2 expect by default); sample
#: batches 100, so a slow subscriber does not lose samples to a short burst; events (inputs,
#: skips, clock jumps, resets) 1000, none may be lost; measured inputs: best effort, 200.
TOPICS = {
    'dte': Topic('dte', 'std_msgs/msg/Float64'),
    'dte_peak_to_peak': Topic('dte_peak_to_peak', 'std_msgs/msg/Float64'),
    'mesh_force': Topic('mesh_force', 'geometry_msgs/msg/WrenchStamped'),
    'pinion_bearing': Topic('pinion_bearing', 'geometry_msgs/msg/WrenchStamped'),
    'gear_bearing': Topic('gear_bearing', 'geometry_msgs/msg/WrenchStamped'),
    'impact_state': Topic('impact_state', 'std_msgs/msg/UInt8'),
    'joint_states': Topic('joint_states', 'sensor_msgs/msg/JointState'),
    'dte_samples': Topic('dte_samples', 'sensor_msgs/msg/PointCloud2', 100),
    'bearing_samples': Topic('bearing_samples', 'sensor_msgs/msg/PointCloud2', 100),
    'accel_samples': Topic('accel_samples', 'sensor_msgs/msg/PointCloud2', 100),
    'accel_rms': Topic('accel_rms', 'sensor_msgs/msg/JointState'),
    'tachometer': Topic('tachometer', 'sensor_msgs/msg/PointCloud2', 100),
    'encoder_samples': Topic('encoder_samples', 'sensor_msgs/msg/PointCloud2', 100),
    'dte_full': Topic('dte_full', 'geometry_msgs/msg/Vector3Stamped', 100, own_chunks=True),
    'events': Topic('~/events', 'std_msgs/msg/String', 1000),
    'diagnostics': Topic('/diagnostics', 'diagnostic_msgs/msg/DiagnosticArray'),
    'order_amplitudes': Topic('order_amplitudes', 'sensor_msgs/msg/JointState'),
    'track': Topic('track', 'sensor_msgs/msg/JointState'),
    'torque_command': Topic('torque_command', 'std_msgs/msg/Float64'),
    'speed_command': Topic('speed_command', 'std_msgs/msg/Float64'),
    'speed_measured': Topic('speed_measured', 'sensor_msgs/msg/JointState', MEASURED_DEPTH,
                            False),
    'torque_measured': Topic('torque_measured', 'geometry_msgs/msg/WrenchStamped', MEASURED_DEPTH,
                             False),
}
#: key -> topic name as the node creates it.
TOPIC_NAMES = {key: t.name for key, t in TOPICS.items()}
#: ``sensor_msgs/PointField.FLOAT64``: the datatype of every field of a batch.
FLOAT64 = 8


@dataclass(frozen=True)
class PointLayout:
    """A full-rate batch topic: a PointCloud2 of height 1, one point per sample.

    Little-endian float64 fields, the first ``t`` (the sample's time minus ``header.stamp``,
    s); ``header.stamp`` is the exact time of the first sample (integer ns).
    """

    fields: tuple[str, ...]

    @classmethod
    def of_message(cls, msg: Any) -> PointLayout | None:
        """The layout of a ``PointCloud2`` message if it is a batch in this layout, else None.

        A batch: height 1, every field one float64 packed in order, the first ``t``; anything
        else (a point cloud of a scene, float32 fields) is not one.
        """
        names = tuple(f.name for f in msg.fields)
        if not names or names[0] != 't' or msg.height != 1:
            return None
        if not all(f.datatype == FLOAT64 and f.count == 1 and f.offset == 8 * i
                   for i, f in enumerate(msg.fields)):
            return None
        return cls(names)

    @property
    def point_step(self) -> int:
        """Bytes per point."""
        return 8 * len(self.fields)

    def pack(self, t_ns: np.ndarray, *columns: np.ndarray) -> tuple[int, bytes]:
        """A batch's payload: (header stamp, ns; point data bytes) of the columns after ``t``."""
        data = np.empty((t_ns.size, len(self.fields)), '<f8')
        data[:, 0] = (t_ns - t_ns[0]) * 1e-9
        for i, column in enumerate(columns, 1):
            data[:, i] = column
        return int(t_ns[0]), data.tobytes()

    def unpack(self, stamps_ns: list[int], widths: list[int],
               data: list[bytes]) -> dict[str, np.ndarray]:
        """Consecutive batches as one array per field: ``t_ns`` (ns) and the others.

        ``stamps_ns`` (ns), ``widths`` and ``data`` per batch, as the messages hold them; a
        batch whose data does not hold ``width`` points is damaged and raises ValueError.
        """
        if any(len(d) != w * self.point_step for d, w in zip(data, widths)):
            raise ValueError('a batch whose data does not hold its width')
        arr = np.frombuffer(b''.join(data), dtype='<f8').reshape(-1, len(self.fields))
        base = np.repeat(np.asarray(stamps_ns, np.int64), widths)
        with np.errstate(invalid='ignore', over='ignore'):   # a damaged file: garbage
            t_ns = base + np.round(arr[:, 0] * 1e9).astype(np.int64)
        return {'t_ns': t_ns, **{name: arr[:, i].copy() for i, name in enumerate(self.fields)
                                  if name != 't'}}


#: ``dte_samples``: lambda_n (m), its rate (m/s), the normal mesh force F_n (N).
SAMPLES = PointLayout(('t', 'dte', 'dte_rate', 'mesh_force'))
#: ``bearing_samples``: the force each bearing transmits to the housing, N, per axis of the
#: paper's frame (``PhysicalParams.bearing_forces``).
BEARINGS = PointLayout(('t', 'pinion_x', 'pinion_y', 'pinion_z', 'gear_x', 'gear_y', 'gear_z'))
#: ``encoder_samples``: both shafts' angles with their vibratory rotation, rad, each increasing
#: in its own direction of rotation (:func:`gear_dynamics.sensors.shaft_angles`).
ENCODERS = PointLayout(('t', 'pinion', 'gear'))
#: ``tachometer``: a tick's pulses, ``t`` each pulse's exact time minus ``header.stamp`` (the
#: first pulse's, ns), ``pulse`` its number k (the shaft angle passed 2 pi k / N); a tick
#: without a pulse publishes none.
TACHOMETER = PointLayout(('t', 'pulse'))
#: topic key -> the layout of its points (``accel_samples``: :func:`accel_layout`).
POINT_LAYOUTS = {'dte_samples': SAMPLES, 'bearing_samples': BEARINGS,
                 'encoder_samples': ENCODERS, 'tachometer': TACHOMETER}


def accel_layout(names: tuple[str, ...] | list[str]) -> PointLayout:
    """The points of ``accel_samples``: one field per accelerometer channel, named after it.

    In m/s^2, or V for a channel with a sensitivity (the metadata's ``accelerometers`` say
    which).

    ``accel_rms`` (``sensor_msgs/JointState``, per tick) names the same channels: ``position``
    the tick's RMS, ``velocity`` its largest absolute value, ``effort`` its mean, in the
    channel's unit.
    """
    return PointLayout(('t', *names))
#: Fields of a ``dte_samples`` point, in order, each float64.
SAMPLE_FIELDS = SAMPLES.fields
POINT_STEP = SAMPLES.point_step


def pack_samples(t_ns: np.ndarray, dte: np.ndarray, dte_rate: np.ndarray,
                 mesh_force: np.ndarray) -> tuple[int, bytes]:
    """The ``dte_samples`` payload of a batch: (header stamp in ns, point data bytes).

    Parameters
    ----------
    t_ns : array of int
        Sample times, ns.
    dte, dte_rate, mesh_force : array of float
        lambda_n in m, its rate in m/s, F_n in N.
    """
    return SAMPLES.pack(t_ns, dte, dte_rate, mesh_force)


def unpack_samples(stamp_ns: int, data: bytes, width: int) -> dict[str, np.ndarray]:
    """Inverse of :func:`pack_samples`: ``t_ns`` (ns) and the SI sample fields."""
    return SAMPLES.unpack([stamp_ns], [width], [bytes(data)])


def unpack_batches(stamps_ns: list[int], widths: list[int],
                   data: list[bytes]) -> dict[str, np.ndarray]:
    """:func:`unpack_samples` of consecutive ``dte_samples`` batches at once.

    See :meth:`PointLayout.unpack`.
    """
    return SAMPLES.unpack(stamps_ns, widths, data)


def run_metadata(node_name: str, sim: VirtualGearPair,
                 accelerometers: AccelerometerBank | None = None,
                 tachometer: TachometerSpec | None = None) -> dict[str, Any]:
    """The ``gear_dynamics`` metadata record of a recording that starts now.

    With the run's accelerometer channels (``accelerometers``: their definitions and the seed
    of their noise, what :func:`accelerometers_from_metadata` reads back) and its tachometer.
    """
    cfg = sim.config
    sensors: dict[str, Any] = {} if accelerometers is None else {
        'accelerometers': [c.to_dict() for c in accelerometers.channels],
        'accelerometer_seed': accelerometers.seed}
    if tachometer is not None:
        sensors['tachometer'] = tachometer.to_dict()
    return {
        'package': 'gear_dynamics', 'version': __version__, 'node': node_name,
        'params_si': sim.phys.as_dict(),
        'params_dimensionless': sim.phys.to_dimensionless(sim.torque).as_dict(),
        'realtime': cfg.to_dict(),
        't0_ns': sim.t0_ns, 'sample_rate': cfg.sample_rate, 'substeps': cfg.substeps,
        'initial_torque': sim.torque_target, 'initial_speed': sim.speed_target,
        'initial_sample_index': sim.sample_index,
        'snapshot': sim.snapshot(),
        'units': 'SI: m, N, N*m, rad/s, s; times in ns since the epoch of the node clock',
        **sensors,
    }


#: The JSON type each value of :func:`run_metadata` decodes to (``split_index`` is added per
#: file by the recorder). A reader leaves out a value of another type: it is damaged.
METADATA_TYPES: dict[str, tuple[type, ...]] = {
    'package': (str,), 'version': (str,), 'node': (str,), 'params_si': (dict,),
    'params_dimensionless': (dict,), 'realtime': (dict,), 't0_ns': (int,),
    'sample_rate': (int, float), 'substeps': (int,), 'initial_torque': (int, float),
    'initial_speed': (int, float), 'initial_sample_index': (int,), 'snapshot': (dict,),
    'units': (str,), 'split_index': (int,), 'accelerometers': (list,),
    'accelerometer_seed': (int,), 'tachometer': (dict,)}


def checked_metadata(meta: dict[str, Any]) -> tuple[dict[str, Any], str]:
    """The metadata without its values of the wrong type, and which keys were left out ('')."""
    bad = [k for k, v in meta.items() if k in METADATA_TYPES
           and not isinstance(v, METADATA_TYPES[k])]
    return ({k: v for k, v in meta.items() if k not in bad},
            f'damaged metadata: {", ".join(bad)} left out' if bad else '')


def physical_from_metadata(meta: dict[str, Any]) -> PhysicalParams:
    """The SI gear set recorded by :func:`run_metadata`.

    Raises ValueError (a :class:`ParameterError` naming the key) if it is missing or damaged.
    """
    si = meta.get('params_si')
    if not isinstance(si, dict):
        raise ValueError('params_si missing or not an object')
    try:
        return PhysicalParams.from_dict(si)
    except TypeError as e:      # a value of another JSON type than the parameter's
        raise ValueError(f'params_si: {e}') from None


def accelerometers_from_metadata(meta: dict[str, Any]) -> tuple[tuple[Accelerometer, ...], int]:
    """The recorded accelerometer channels and their noise seed (none: ``((), 0)``).

    Raises ValueError (a :class:`ParameterError` naming the key) if they are damaged.
    """
    try:
        return (accelerometers_from(meta.get('accelerometers')),
                int(meta.get('accelerometer_seed', 0)))
    except TypeError as e:
        raise ValueError(f'accelerometers: {e}') from None


def twin_from_metadata(meta: dict[str, Any]) -> VirtualGearPair:
    """The real-time core as the recording started: its gear set, settings and start state.

    Raises ValueError saying what is missing or damaged (the metadata comes from a file).
    """
    phys = physical_from_metadata(meta)
    try:
        cfg = RealtimeConfig.from_dict(meta['realtime'])
        v = VirtualGearPair.from_snapshot(phys, meta['snapshot'], cfg)
    except KeyError as e:
        raise ValueError(f'no {e.args[0]!r} recorded') from None
    except (TypeError, AttributeError) as e:   # a value or entry of another JSON type
        raise ValueError(f'{type(e).__name__}: {e}') from None
    return v
