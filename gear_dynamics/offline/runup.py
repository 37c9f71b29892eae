"""The virtual run-up: the real-time core driven through a speed and torque profile, recorded.

A run-up (or coast-down) at a constant rate is a speed command under a speed slew limit: the
core plans the ramp on its sample grid exactly as it does for the node, so a run-up recording
is a node recording made as fast as the core runs (no clock, no ROS). It holds what the node
records (``dte_samples``, ``joint_states``, ``dte``, ``mesh_force``, ``impact_state``, the run's
events and the ``gear_dynamics`` metadata), and every offline command reads it like a rig
recording; ``resimulate`` reproduces it exactly.
"""

from __future__ import annotations

from collections.abc import Callable
import dataclasses
from dataclasses import dataclass
import json
import math
import time

from gear_dynamics.bag import cdr
from gear_dynamics.bag.layout import (
    BEARING_TOPICS,
    run_metadata,
    TOPICS,
)
from gear_dynamics.bag.payloads import per_sample_payloads, TickPayloads
from gear_dynamics.bag.writer import ChannelSpec, McapRecorder, qos_profile
from gear_dynamics.model.params import DEFAULT_TORQUE, PhysicalParams
from gear_dynamics.model.validation import check_real, ParameterError
from gear_dynamics.realtime import Batch, RealtimeConfig, TICK_RATE, VirtualGearPair
from gear_dynamics.sensors import (
    Accelerometer,
    AccelerometerBank,
    DEFAULT_ACCELEROMETERS,
    DEFAULT_TACHOMETER,
    Tachometer,
    TachometerSpec,
)

NODE_NAME = '/runup'


#: Largest pinion speed of a run-up, rad/s, and its largest rate of change, rad/s^2.
SPEED_MAX = 1e5
RATE_MAX = 1e7


@dataclass(frozen=True)
class RunupProfile:
    """A run-up or coast-down: dwell, a linear speed (and torque) ramp, dwell.

    Parameters
    ----------
    speed_start, speed_end : float
        Pinion speed before and after the ramp, rad/s (> 0).
    speed_rate : float
        |d(speed)/dt| during the ramp, rad/s^2 (> 0).
    torque_start : float
        Mean pinion torque at the start, N*m.
    torque_end : float or None
        At the end of the ramp, N*m (None: constant); it ramps linearly with the speed.
    dwell : float
        Seconds at the start speed before the ramp, and at the end speed after it.
    """

    speed_start: float
    speed_end: float
    speed_rate: float
    torque_start: float = DEFAULT_TORQUE
    torque_end: float | None = None
    dwell: float = 0.5

    def __post_init__(self) -> None:
        check_real('speed_start', self.speed_start, lo=0.0, hi=SPEED_MAX, lo_open=True)
        check_real('speed_end', self.speed_end, lo=0.0, hi=SPEED_MAX, lo_open=True)
        check_real('speed_rate', self.speed_rate, lo=0.0, hi=RATE_MAX, lo_open=True)
        check_real('torque_start', self.torque_start, lo=-1e7, hi=1e7)
        if self.torque_end is not None:
            check_real('torque_end', self.torque_end, lo=-1e7, hi=1e7)
        check_real('dwell', self.dwell, lo=0.0, hi=1e4)
        if self.ramp_time > 3600.0:
            raise ParameterError('speed_rate', self.speed_rate,
                                 f'a ramp of at most an hour (this takes {self.ramp_time:g} s)')

    @property
    def ramp_time(self) -> float:
        """Duration of the ramp, s."""
        return abs(self.speed_end - self.speed_start) / self.speed_rate

    @property
    def duration(self) -> float:
        """The whole run, s."""
        return 2 * self.dwell + self.ramp_time

    def config(self, base: RealtimeConfig) -> RealtimeConfig:
        """The real-time settings that make the core ramp as the profile says."""
        torque_end = self.torque_start if self.torque_end is None else self.torque_end
        dtorque = abs(torque_end - self.torque_start)
        torque_slew = dtorque / self.ramp_time if dtorque and self.ramp_time else math.inf
        lo, hi = sorted((self.speed_start, self.speed_end))
        return dataclasses.replace(
            base, speed_slew=self.speed_rate, torque_slew=torque_slew,
            speed_min=min(base.speed_min, lo), speed_max=max(base.speed_max, hi),
            torque_limit=max(base.torque_limit, abs(self.torque_start), abs(torque_end)))


def run_up(phys: PhysicalParams, profile: RunupProfile, directory: str, *,
           config: RealtimeConfig | None = None, prefix: str = 'runup',
           t0: float | None = None, per_sample: bool = False,
           accelerometers: tuple[Accelerometer, ...] = DEFAULT_ACCELEROMETERS,
           accelerometer_seed: int = 0,
           tachometer: TachometerSpec | None = DEFAULT_TACHOMETER,
           progress: Callable[[float], None] | None = None) -> str:
    """Run the profile on the real-time core and record it as a bag directory; returns its path.

    Parameters
    ----------
    phys : PhysicalParams
        The SI gear set.
    profile : RunupProfile
        Speeds, rate, torques, dwell.
    directory : str
        Where the bag directory goes (created if missing).
    config : RealtimeConfig, optional
        Rates and limits (default the node's); the profile sets the slew limits.
    prefix : str
        Bag name prefix.
    t0 : float, optional
        Time of the first sample, s since the epoch (default: now).
    per_sample : bool
        Also write every sample as its own ``dte_full`` message, as the node's
        ``record.per_sample`` does.
    accelerometers : tuple of Accelerometer
        The virtual accelerometer channels recorded (``accel_samples``, ``accel_rms``), the
        node's defaults unless given; ``()`` for none.
    accelerometer_seed : int
        Seed of their sensor noise.
    tachometer : TachometerSpec or None
        The tachometer recorded (``tachometer``; default 10 pulses per pinion revolution).
    progress : callable, optional
        Called with the simulated seconds done since the last call.
    """
    cfg = profile.config(config or RealtimeConfig())
    start = time.time() if t0 is None else t0
    sim = VirtualGearPair(phys, profile.speed_start, torque=profile.torque_start, config=cfg,
                          t0=float(int(start)))
    bank = AccelerometerBank(accelerometers, phys, cfg.sample_rate, accelerometer_seed)
    rec = McapRecorder(directory, run_metadata(NODE_NAME, sim, bank, tachometer), prefix=prefix)
    try:
        _record_run(sim, profile, rec, progress, TwinRecording(rec, per_sample, bank,
                                                               tachometer))
    finally:
        rec.close()
    if rec.error:
        raise OSError(rec.error)
    return rec.bag


class TwinRecording:
    """The node's recording of a twin run offline: its topics, its events, its samples.

    What sim_node records for each tick (the 100 Hz outputs, the sample batch, the events
    with the sample they took effect at, optionally every sample as ``dte_full``), written
    by the core writer without ROS. The run-up and the twin of a rig bag record through it.

    Parameters
    ----------
    rec : McapRecorder
        The open bag.
    per_sample : bool
        Also every sample as its own ``dte_full`` message.
    accelerometers : AccelerometerBank, optional
        The accelerometer channels recorded (``accel_samples``, ``accel_rms``); none without.
    tachometer : TachometerSpec, optional
        The tachometer recorded (``tachometer``); none without. The encoders
        (``encoder_samples``) are recorded always.
    node : str
        The node name the topics are under (``/runup/events``, ``/twin/events``).
    """

    def __init__(self, rec: McapRecorder, per_sample: bool = False,
                 accelerometers: AccelerometerBank | None = None,
                 tachometer: TachometerSpec | None = None, node: str = NODE_NAME) -> None:
        self.rec = rec
        self.node = node
        self.per_sample = per_sample
        self.accelerometers = accelerometers if accelerometers and accelerometers.channels \
            else None
        self._tachometer_spec = tachometer
        self._payloads: TickPayloads | None = None
        keys = ('dte', 'mesh_force', *BEARING_TOPICS, 'impact_state', 'joint_states',
                'dte_samples', 'bearing_samples', 'encoder_samples', 'events')
        keys += ('dte_full',) if per_sample else ()
        keys += ('accel_samples', 'accel_rms') if self.accelerometers else ()
        keys += ('tachometer',) if tachometer else ()
        self.channels = {key: self._channel(key) for key in keys}

    def _channel(self, key: str) -> int:
        topic = TOPICS[key]
        name = topic.name.replace('~', self.node)
        name = name if name.startswith('/') else '/' + name
        return self.rec.channel(ChannelSpec(
            name, topic.type, (qos_profile(topic.reliable, topic.depth),), topic.own_chunks))

    def write(self, sim: VirtualGearPair, batch: Batch) -> None:
        """The core's new events, then a tick's outputs and samples (none for an empty batch)."""
        rec, ch = self.rec, self.channels
        for ev in sim.take_events():
            rec.write(ch['events'], sim.sample_ns(ev.sample_index),
                      cdr.string(json.dumps(ev.to_dict())))
        if not batch.index.size:
            return
        if self._payloads is None:        # the tachometer starts at the run's first batch
            tach = (Tachometer(self._tachometer_spec, sim.phys)
                    if self._tachometer_spec is not None else None)
            self._payloads = TickPayloads(self.channels, self.accelerometers, tach)
        for key, data, log_ns in self._payloads.of(sim, batch):
            rec.write(ch[key], log_ns, data)
        if self.per_sample:
            rec.write_many(ch['dte_full'], batch.t_ns, per_sample_payloads(batch))


def _record_run(sim: VirtualGearPair, profile: RunupProfile, rec: McapRecorder,
                progress: Callable[[float], None] | None, out: TwinRecording) -> None:
    ticks = int(math.ceil(profile.duration * TICK_RATE))
    ramp_tick = int(round(profile.dwell * TICK_RATE))
    t0 = sim.time
    for k in range(1, ticks + 1):
        if k == ramp_tick + 1:
            sim.command_speed(profile.speed_end)
            if profile.torque_end is not None:
                sim.command_torque(profile.torque_end)
        out.write(sim, sim.advance_to_index(sim.sample_index_at(t0 + k / TICK_RATE),
                                            catch_up=False))
        if progress is not None:
            progress(1.0 / TICK_RATE)
