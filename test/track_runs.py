"""Rig runs for the tracker: a twin whose gear pair changes, its encoders and its measured inputs.

The truth is the real-time core following measured inputs as sim_node does (1 kHz speed and
torque, stamped with 20 us of jitter and measured with noise, delivered at their log times,
100 ticks a second), its gear set changed on a schedule (a step, a drift). Its two shaft encoders
read the rotations as a rig's would: :data:`COUNTS` counts a revolution (a 4096-line encoder
with 256-fold interpolation: 2^20), 20 nm rms of noise at the pinion's mean radius, an unknown
zero, 10 kHz, published in batches of :data:`BATCH` (``sensor_msgs/PointCloud2`` of float64
``t``, ``pinion``, ``gear``). Everything goes into a bag written by rosbags' Writer (not the
project's): the measured speed as ``sensor_msgs/JointState``, the torque as
``geometry_msgs/WrenchStamped``, the encoders' batches.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
import pathlib

import numpy as np
from rig_bags import _rosbags, ENCODER_TOPIC, LATENCY_NS, SPEED_TOPIC, TORQUE_TOPIC
import yaml

from gear_dynamics.model.params import PhysicalParams
from gear_dynamics.realtime import RealtimeConfig, VirtualGearPair
from gear_dynamics.realtime.inputs import InputConfig
from gear_dynamics.settings.fit_keys import value_of, with_values

#: Encoder counts a revolution, noise at the pinion's mean radius (m), the zero (rad).
COUNTS, ENCODER_NOISE, ZERO = 2 ** 20, 2e-8, 0.3
#: Encoder rate (Hz) and samples a message.
ENCODER_RATE, BATCH = 10_000.0, 100
#: The rig's clock at the first measurement, ns.
T0_NS = 1_700_000_000 * 10 ** 9
#: The node's tick rate and the inputs' delay (the parameter file's).
TICK_RATE, DELAY = 100.0, 0.005
REMAPS = {'speed_measured': SPEED_TOPIC, 'torque_measured': TORQUE_TOPIC}
SIGNAL = f'encoders:{ENCODER_TOPIC}'


@dataclass
class Profile:
    """The rig's drive: pinion speed (rad/s) and torque (N*m) as functions of time (s)."""

    speed: Callable[[np.ndarray], np.ndarray]
    torque: Callable[[np.ndarray], np.ndarray]


def steady(speed: float = 350.0, torque: float = 96.25) -> Profile:
    """A steady operating point with a slow +-3 % speed wobble (what a rig's drive does)."""
    return Profile(lambda t: speed * (1 + 0.03 * np.sin(2 * np.pi * t / 7.0)),
                   lambda t: np.full_like(t, torque))


def operating_changes(seconds: float) -> Profile:
    """Ten minutes of what a rig does that is not a fault, repeated every 120 s.

    0-30 s steady at 350 rad/s; 30-40 s a ramp to 420; 40-55 s there; 55-60 s a torque
    reversal to the coast flank and back (through the backlash) by 65 s; 65-75 s a ramp to
    3000 rpm (314.16 rad/s); 75-100 s there (the default set's period-6 response at 3000 rpm);
    100-110 s back to 350 with the load halved, 110-120 s the load back.
    """
    def speed(t):
        c = np.mod(t, 120.0)
        return np.interp(c, [0, 30, 40, 55, 65, 75, 100, 110, 120],
                         [350, 350, 420, 420, 420, 314.16, 314.16, 350, 350])

    def torque(t):
        c = np.mod(t, 120.0)
        return np.interp(c, [0, 55, 57, 63, 65, 100, 102, 110, 112, 120],
                         [96.25, 96.25, -96.25, -96.25, 96.25, 96.25, 48.0, 48.0, 96.25,
                          96.25])
    return Profile(speed, torque)


def scaled(phys: PhysicalParams, factors: dict[str, float]) -> PhysicalParams:
    """``phys`` with each key multiplied by its factor."""
    keys = list(factors)
    return with_values(phys, keys, [value_of(phys, k) * f for k, f in factors.items()])


def step_schedule(key: str, at: float, factor: float) -> Callable[[float], dict[str, float]]:
    """``key`` times ``factor`` from ``at`` (s) on."""
    return lambda t: {key: factor if t >= at else 1.0}


def drift_schedule(rates: dict[str, float],
                   start: float = 0.0) -> Callable[[float], dict[str, float]]:
    """Each key drifting by its relative rate per minute from ``start`` (s), linearly."""
    return lambda t: {k: 1.0 + r * max(0.0, t - start) / 60.0 for k, r in rates.items()}


@dataclass
class TrackRun:
    """A simulated rig run: its bag, the parameter file, and the truth over time."""

    bag: str
    params: str
    t: np.ndarray                     # s from the first measurement, at each truth point
    truth: dict[str, np.ndarray]      # key -> SI value at t


def rig_track_run(directory: pathlib.Path, seconds: float, *, seed: int = 0,
                  profile: Profile | None = None,
                  schedule: Callable[[float], dict[str, float]] | None = None,
                  phys: PhysicalParams | None = None, storage: str = 'mcap',
                  encoders: str = 'batch', t0_ns: int = T0_NS) -> TrackRun:
    """Simulate ``seconds`` of a rig run and write its bag (see the module docstring).

    ``encoders``: 'batch' (PointCloud2 of :data:`BATCH` samples) or 'joint_state' (one
    sensor_msgs/JointState a sample, both joints). The first measurement is stamped
    ``t0_ns`` exactly (the twin's sample 0; a live node's first tick, for a node test).
    """
    rng = np.random.default_rng(seed)
    phys = phys or PhysicalParams()
    profile = profile or steady()
    schedule = schedule or (lambda t: {})
    n = int(round(seconds * 1000))
    s = np.arange(n) / 1000.0
    jitter = 20e-6 * rng.standard_normal(n)
    jitter[0] = 0.0
    stamps = t0_ns + np.round((s + jitter) * 1e9).astype(np.int64)
    stamps = np.maximum.accumulate(stamps)
    speed = profile.speed(s) + 0.3 * rng.standard_normal(n)
    torque = profile.torque(s) + 1.0 * rng.standard_normal(n)
    cfg = RealtimeConfig()
    sim = VirtualGearPair(phys, float(profile.speed(np.zeros(1))[0]),
                          torque=float(profile.torque(np.zeros(1))[0]), config=cfg,
                          inputs=InputConfig(delay=DELAY))
    sim.anchor(int(stamps[0]))
    logs = {'speed': stamps + LATENCY_NS['speed'], 'torque': stamps + LATENCY_NS['torque']}
    i = 0
    t_out, te, phase, truth_t, truth = [], [], [], [], {}
    current: dict[str, float] = {}
    k = 1
    end_ns = int(stamps[-1])
    while True:
        now = int(stamps[0]) + int(round(k * 1e9 / TICK_RATE))
        while i < n and logs['speed'][i] <= now:
            sim.measure_speed(int(stamps[i]), float(speed[i]))
            sim.measure_torque(int(stamps[i]), float(torque[i]))
            i += 1
        factors = schedule((now - int(stamps[0])) * 1e-9)
        if factors != current:
            sim.set_physical(scaled(phys, factors))
            current = dict(factors)
        out = sim.advance_to_index(sim.grid.last_at_or_before_ns(now), catch_up=False)
        t_out.append(out.t_ns)
        te.append(out.rotation_te)
        phase.append(out.mesh_phase)
        truth_t.append((now - int(stamps[0])) * 1e-9)
        for key in factors:
            truth.setdefault(key, []).append(value_of(sim.phys, key))
        if now >= end_ns:
            break
        k += 1
    t_ns, te_all, ph = (np.concatenate(x) for x in (t_out, te, phase))
    step = int(round(cfg.sample_rate / ENCODER_RATE))
    t_ns, te_all, ph = t_ns[::step], te_all[::step], ph[::step]
    g = phys.geometry
    theta = np.column_stack([ph / g.z1 + te_all / phys.rm1 + ZERO, ph / g.z2])
    theta[:, 0] += ENCODER_NOISE / phys.rm1 * rng.standard_normal(t_ns.size)
    q = 2 * np.pi / COUNTS
    angles = np.round(np.mod(theta, 2 * np.pi) / q) * q
    bag = str(directory / 'rig')
    write_track_bag(bag, stamps, speed, torque, t_ns, angles, storage=storage,
                    encoders=encoders)
    params = parameter_file(directory / 'rig.yaml', phys, float(profile.speed(np.zeros(1))[0]),
                            float(profile.torque(np.zeros(1))[0]))
    return TrackRun(bag, params, np.array(truth_t),
                    {k: np.array(v) for k, v in truth.items()})


def parameter_file(path: pathlib.Path, phys: PhysicalParams, speed: float = 350.0,
                   torque: float = 96.25, **track) -> str:
    """The node's parameter file: measured speed and torque, the gear set, ``track.*``.

    The operating point is where the rig starts (``speed`` rad/s, ``torque`` N*m): the twin's
    mesh phase is the integral of its speed from there.
    """
    params = {'inputs': {'speed_source': 'joint_state', 'torque_source': 'wrench',
                         'delay': DELAY},
              'operating_point': {'speed': float(speed), 'torque': float(torque)},
              'gear': {'khm1': phys.khm1, 'ch': phys.ch, 'backlash_half': phys.backlash_half,
                       'e_r': list(phys.e_r)},
              'rates': {'publish_rate': TICK_RATE}}
    if track:
        params['track'] = track
    path.write_text(yaml.safe_dump({'/**': {'ros__parameters': params}}))
    return str(path)


def write_track_bag(path: str, stamps, speed, torque, enc_ns, angles, *, storage='mcap',
                    encoders='batch') -> None:
    """The rig bag: speed (JointState), torque (WrenchStamped), encoders (see the module)."""
    Writer, store, T, plugin, _, header = _rosbags(storage)
    v3 = T['geometry_msgs/msg/Vector3']
    messages = []
    for t, w, q in zip(stamps, speed, torque):
        messages.append((int(t) + LATENCY_NS['speed'], 'speed', store.serialize_cdr(
            T['sensor_msgs/msg/JointState'](header=header(t), name=['pinion'],
                                            position=np.zeros(1), velocity=np.array([w]),
                                            effort=np.zeros(1)), 'sensor_msgs/msg/JointState')))
        wrench = T['geometry_msgs/msg/Wrench'](force=v3(x=0.0, y=0.0, z=0.0),
                                               torque=v3(x=float(q), y=0.0, z=0.0))
        messages.append((int(t) + LATENCY_NS['torque'], 'torque', store.serialize_cdr(
            T['geometry_msgs/msg/WrenchStamped'](header=header(t), wrench=wrench),
            'geometry_msgs/msg/WrenchStamped')))
    if encoders == 'batch':
        fields = [T['sensor_msgs/msg/PointField'](name=nm, offset=8 * i, datatype=8, count=1)
                  for i, nm in enumerate(('t', 'pinion', 'gear'))]
        for i in range(0, len(enc_ns), BATCH):
            t = np.asarray(enc_ns[i:i + BATCH])
            points = np.empty((t.size, 3), '<f8')
            points[:, 0] = (t - t[0]) * 1e-9
            points[:, 1:] = angles[i:i + BATCH]
            cloud = T['sensor_msgs/msg/PointCloud2'](
                header=header(t[0]), height=1, width=t.size, fields=fields,
                is_bigendian=False, point_step=24, row_step=24 * t.size,
                data=np.frombuffer(points.tobytes(), np.uint8), is_dense=True)
            messages.append((int(t[-1]) + LATENCY_NS['encoders'], 'encoders',
                             store.serialize_cdr(cloud, 'sensor_msgs/msg/PointCloud2')))
        enc_type = 'sensor_msgs/msg/PointCloud2'
    else:
        for t, a in zip(enc_ns, angles):
            messages.append((int(t) + LATENCY_NS['encoders'], 'encoders', store.serialize_cdr(
                T['sensor_msgs/msg/JointState'](header=header(t), name=['pinion', 'gear'],
                                                position=np.asarray(a, float),
                                                velocity=np.zeros(2), effort=np.zeros(2)),
                'sensor_msgs/msg/JointState')))
        enc_type = 'sensor_msgs/msg/JointState'
    messages.sort(key=lambda m: m[0])
    with Writer(pathlib.Path(path), version=9, storage_plugin=plugin) as w:
        conns = {'speed': w.add_connection(SPEED_TOPIC, 'sensor_msgs/msg/JointState',
                                           typestore=store),
                 'torque': w.add_connection(TORQUE_TOPIC, 'geometry_msgs/msg/WrenchStamped',
                                            typestore=store),
                 'encoders': w.add_connection(ENCODER_TOPIC, enc_type, typestore=store)}
        for log, kind, data in messages:
            w.write(conns[kind], log, data)
