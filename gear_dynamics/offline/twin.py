"""The twin of a recording: its events, and the run re-simulated from them.

The recording's metadata holds the start state (:meth:`Recording.twin`) and its ``events``
channel every command, reset, skip and clock jump with the sample it took effect at, so the
real-time core replays the run sample for sample.
"""

from __future__ import annotations

import bisect
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field
import math
import threading
from types import SimpleNamespace
from typing import Any

import numpy as np

from gear_dynamics.bag.layout import accelerometers_from_metadata, run_metadata
from gear_dynamics.bag.reader import decode_json, gc_paused, Recording, RecordingError
from gear_dynamics.bag.writer import McapRecorder
from gear_dynamics.model.params import PhysicalParams
from gear_dynamics.model.validation import ParameterError
from gear_dynamics.offline.analysis import tracked
from gear_dynamics.offline.measurement import measurement
from gear_dynamics.offline.rig_inputs import rig_inputs
from gear_dynamics.offline.runup import TwinRecording
from gear_dynamics.realtime import (
    Batch,
    RealtimeConfig,
    RunEvent,
    TICK_RATE,
    VirtualGearPair,
)
from gear_dynamics.realtime.events import ReplayScript
from gear_dynamics.realtime.time_grid import grid_after
from gear_dynamics.sensors import AccelerometerBank
from gear_dynamics.settings import params_file


def recorded_events(rec: Recording) -> list[RunEvent]:
    """The run's events from the ``events`` channel, in the order they happened."""
    topic = rec.topic_of('events')
    out = []
    for _, _, msg in rec.messages.get(topic, []) if topic else []:
        try:
            out.append(RunEvent.from_dict(decode_json(msg.data)))
        except (KeyError, TypeError, ValueError, AttributeError):
            raise RecordingError(f'{rec.path}: an event that is not an event: '
                                 f'{msg.data!r}') from None
    return out


def resimulate(rec: Recording) -> dict[str, Any]:
    """Run the model again from the recorded parameters, start state and events.

    The events channel holds every command, reset, skip and clock jump with the sample it took
    effect at, so the replay follows the run whatever happened to it. Returns the largest
    deviation from the recorded full-rate DTE and mesh force (m, N) and the sample count
    compared: with the fixed-step integrator it is exactly 0. And of the recorded
    accelerometer channels (``accel_samples``), each in its unit (m/s^2, or V), noise and
    all (its seed is recorded): ``max_abs_accel_deviation`` per channel, None when none
    was recorded or the sample rate changed during the run.
    """
    out, events, s = _replay(rec)
    pos = _align(out.t_ns, s['t_ns'])
    ok = pos >= 0
    dte_dev = np.abs(out.dte[pos[ok]] - s['dte'][ok])
    force_dev = np.abs(out.mesh_force[pos[ok]] - s['mesh_force'][ok])
    return {
        'max_abs_accel_deviation': _accelerometer_deviation(rec, out, events),
        'samples_compared': int(ok.sum()), 'samples_recorded': int(ok.size),
        'commands_replayed': sum(1 for e in events if e.kind in ('torque', 'speed')),
        'events_replayed': len(events),
        'max_abs_dte_deviation_m': float(dte_dev.max()) if dte_dev.size else math.nan,
        'max_abs_force_deviation_n': float(force_dev.max()) if force_dev.size else math.nan,
    }


def _accelerometer_deviation(rec: Recording, out: Batch,
                             events: list[RunEvent]) -> dict[str, float] | None:
    """Per channel, the largest |replayed - recorded| accelerometer sample (its unit)."""
    if rec.topic_of('accel_samples') is None:
        return None
    try:
        channels, seed = accelerometers_from_metadata(rec.metadata)
    except ValueError as e:
        raise RecordingError(f'{rec.path}: damaged accelerometer channels ({e})') from None
    v = rec.twin()
    rates = {RealtimeConfig.from_dict(e.settings).sample_rate
             for e in events if e.kind == 'config'}
    if not channels or rates - {v.config.sample_rate}:
        return None
    blocks = list(rec.accelerometer_samples())
    if not blocks:
        return None
    recorded = {k: np.concatenate([b[k] for b in blocks]) for k in blocks[0]}
    # The node's bank: its gear set follows the run's changes, and a gap in the samples (a
    # skip) restarts its channels where the live bank's next call did.
    bank = AccelerometerBank(channels, v.phys, v.config.sample_rate, seed)
    cuts = {0, out.index.size}
    cuts.update((np.flatnonzero(np.diff(out.index) != 1) + 1).tolist())
    gear = [e for e in events if e.kind == 'gear']
    cuts.update(int(np.searchsorted(out.index, e.sample_index, side='right')) for e in gear)
    parts, g = [], 0
    for a, b in zip(sorted(cuts), sorted(cuts)[1:]):
        while g < len(gear) and out.index[a] > gear[g].sample_index:
            bank.phys = PhysicalParams.from_dict(gear[g].settings)
            g += 1
        parts.append(bank.respond(SimpleNamespace(
            index=out.index[a:b], state=out.state[a:b], bearing_force=out.bearing_force[a:b],
            mesh_force=out.mesh_force[a:b])))
    replayed = np.concatenate(parts) if parts else np.zeros((0, len(channels)))
    pos = _align(out.t_ns, recorded['t_ns'])
    ok = pos >= 0
    return {c.name: float(np.abs(replayed[pos[ok], i] - recorded[c.name][ok]).max())
            if ok.any() else math.nan for i, c in enumerate(channels)}


def node_run(rec: Recording) -> bool:
    """Whether a recording holds a run of the node's core (sim_node, runup, twin).

    Such a run has its start state, so it can be replayed; a rig's own bag has not.
    """
    return 'snapshot' in rec.metadata


def replayed(rec: Recording) -> Batch:
    """Every sample of a node or twin recording run again from its start and events (SI).

    With what the node does not record per sample: the rotation TE and the mesh phase.
    """
    return _replay(rec)[0]


def _replay(rec: Recording) -> tuple[Batch, list[RunEvent], dict[str, np.ndarray]]:
    """(the replay, the recorded events, the recorded samples)."""
    v = rec.twin()
    if rec.topic_of('events') is None:
        raise RecordingError(f'{rec.path}: no events channel (recorded by an older sim_node)')
    events = recorded_events(rec)
    s = rec.samples()
    if s['dte'].size == 0:
        raise RecordingError(f'{rec.path}: no full-rate samples recorded')
    last = grid_after(events, v.t0_ns, v.config.sample_rate).nearest(int(s['t_ns'][-1]))
    return v.replay(events, last), events, s


def measured_order_cuts(rec: Recording, signal: str,
                        gear: PhysicalParams | None = None) -> dict[str, Any]:
    """Order cuts of what a rig's sensor measures, from a bag with it or a twin's bag.

    ``signal`` is ``encoders:TOPIC[:PINION,GEAR]``. A bag that recorded the topic gives its
    measured rotation TE against its own mesh phase (Z1 times the pinion encoder's angle);
    a twin's bag without it gives the same quantity replayed (:func:`replayed`: the model's
    rotation TE, which is what two encoders on it would read, and its mesh phase). ``gear``:
    the gear set for a bag that has none (default: the bag's). In the form of
    :func:`analysis.order_tracking`, m.
    """
    if not signal.startswith('encoders:'):
        raise RecordingError(f'--signal {signal}: order cuts need the mesh phase with the '
                             'signal: encoders:TOPIC[:PINION,GEAR]')
    topic = signal[len('encoders:'):].partition(':')[0]
    if rec.topic_of(topic) is not None or not node_run(rec):
        meas = measurement(rec, signal, gear)
        t = (meas.t_ns - meas.t_ns[0]) * 1e-9
        z1 = (gear or rec.gear_set()).geometry.z1
        return tracked(t, meas.values - meas.values.mean(), None, meas.phase, z1)
    out = replayed(rec)
    t = (out.t_ns - out.t_ns[0]) * 1e-9
    return tracked(t, out.rotation_te, None, out.mesh_phase, rec.gear_set().geometry.z1)


def _align(replayed_ns: np.ndarray, recorded_ns: np.ndarray) -> np.ndarray:
    """Position in ``replayed_ns`` of each recorded stamp, in order (-1 where none)."""
    starts = np.flatnonzero(replayed_ns == recorded_ns[0])
    if starts.size:
        p0 = int(starts[0])
        seg = replayed_ns[p0:p0 + recorded_ns.size]
        if seg.size == recorded_ns.size and np.array_equal(seg, recorded_ns):
            return np.arange(p0, p0 + recorded_ns.size)      # the usual case: no gap at all
    replayed = replayed_ns.tolist()
    pos = np.full(recorded_ns.size, -1, dtype=np.int64)
    j = 0
    for i, t in enumerate(recorded_ns.tolist()):
        k = j
        while k < len(replayed) and replayed[k] != t:
            k += 1
        if k < len(replayed):
            pos[i] = k
            j = k + 1
    return pos


# ---------------------------------------------------------------- the twin of a rig's bag

#: The node name a twin of a rig bag records under (``/twin/events``).
TWIN_NODE = '/twin'


@dataclass
class RigRun:
    """The inputs of a rig bag's run as the twin takes them: what a candidate gear set replays.

    Attributes
    ----------
    phys : PhysicalParams
        The parameter file's gear set (SI).
    config : RealtimeConfig
        The parameter file's real-time settings.
    snapshot : dict
        The twin's start (:meth:`VirtualGearPair.snapshot`): the first measurement's stamp is
        sample 0, the state the static equilibrium of ``operating_point``.
    events : list of RunEvent
        Every command and speed ramp the measurements made, at the sample it took effect at:
        they depend on the measurements alone, not on the gear set.
    last_index : int
        The last sample the twin ran to.
    """

    phys: PhysicalParams
    config: RealtimeConfig
    snapshot: dict
    events: list[RunEvent] = field(repr=False)
    last_index: int


def _rig_twin(rec: Recording, values: Mapping[str, Any],
              remaps: Mapping[str, str] | None) -> tuple[VirtualGearPair, list]:
    """The twin of a parameter file anchored at a rig bag's first measurement, and them all."""
    measured = rig_inputs(rec, values, remaps or {}).measured
    if not measured:
        raise RecordingError(f'{rec.path}: no measured input to follow (inputs.speed_source / '
                             "inputs.torque_source of the parameter file say 'command')")
    sim = VirtualGearPair(params_file.gear_set(values), params_file.operating_speed(values),
                          torque=params_file.operating_torque(values),
                          config=params_file.realtime_config(values),
                          inputs=params_file.input_config(values))
    sim.anchor(min(m[2] for m in measured))             # sample 0 at the first stamp
    return sim, measured


def _follow(sim: VirtualGearPair, measured: list, rate: float, outputs: bool = True,
            model: bool = True) -> Iterator[Batch | None]:
    """Every tick's samples, the measurements delivered at their log times, as the node does.

    Without ``outputs`` each tick only runs (None for its batch): the same steps and events;
    without ``model`` too, the measurements and commands only
    (:meth:`VirtualGearPair.run_commands_to_index`): the same events, the model not run.
    """
    first, end = sim.t0_ns, max(m[0] for m in measured)
    i, k = 0, 1
    while True:
        now = first + int(round(k * 1e9 / rate))
        while i < len(measured) and measured[i][0] <= now:
            _, kind, stamp, value = measured[i]
            try:
                (sim.measure_speed if kind == 'speed' else sim.measure_torque)(stamp, value)
            except ParameterError:
                pass                                    # the node rejects it, and goes on
            i += 1
        index = sim.grid.last_at_or_before_ns(now)
        if outputs:
            yield sim.advance_to_index(index, catch_up=False)
        else:
            (sim.run_to_index if model else sim.run_commands_to_index)(index)
            yield None
        if now >= end and i >= len(measured):
            return
        k += 1


def _sample_of(event: RunEvent) -> int:
    return event.sample_index


#: Samples of the follower's run a check's replay waits for (0.5 s at 20 kHz): each replay a
#: compiled stretch of a thousand events.
CHECK_SAMPLES = 10_000


def _tick_rate(values: Mapping[str, Any]) -> float:
    return float(values.get('rates.publish_rate', TICK_RATE))


def rig_run(rec: Recording, values: Mapping[str, Any],
            remaps: Mapping[str, str] | None = None) -> RigRun:
    """The twin's inputs from a rig bag, as :func:`follow_rig` takes them, without recording.

    The twin with the parameter file's settings runs the measurements and commands (the model
    not run: :meth:`VirtualGearPair.run_commands_to_index`) and collects the events a model
    run logs; a candidate gear set then replays them (:meth:`VirtualGearPair.replay`) exactly
    as it would have followed the bag. Raises RecordingError as :func:`follow_rig` does.
    """
    follower = RigFollower(rec, values, remaps, thread=False)
    events, last_index = follower.rest()
    return RigRun(follower.phys, follower.config, follower.snapshot, events, last_index)


class RigFollower:
    """:func:`rig_run`'s run in a thread of its own, its events taken while it goes on.

    A tracker over a finished bag needs the events only as far as each encoder block
    reaches; the twin collecting them (Python for each of a rig's 2 000 measurements a
    second) runs meanwhile. The same events in the same order as :func:`rig_run` (events are
    logged at the run's current sample, so once it has passed a sample every event up to it
    is in). ``phys``, ``config`` and ``snapshot`` are :class:`RigRun`'s, known at once;
    ``last_index`` once the run has ended. Use as a context manager: leaving it stops the run
    and raises what the run raised.

    The run is of the measurements and commands only
    (:meth:`VirtualGearPair.run_commands_to_index`): the events of a model run up to its
    first fault, which only a model run finds (a fault drops a speed ramp in progress: the
    events after it differ). With ``model`` (in the thread) the model runs too, and the
    events are a model run's throughout; without, :meth:`faults_after` checks a stretch of
    them on the model (``track``: its tracker's follower runs the model run of the events
    anyway while it keeps the reference set, so the model twice over was a third of the
    command's CPU). ``thread=False`` runs it all at once (what :func:`rig_run` and the tests
    take).
    """

    def __init__(self, rec: Recording, values: Mapping[str, Any],
                 remaps: Mapping[str, str] | None = None, thread: bool = True,
                 model: bool = False) -> None:
        sim, measured = _rig_twin(rec, values, remaps)
        self.phys, self.config, self.snapshot = sim.phys, sim.config, sim.snapshot()
        self.last_index: int | None = None
        self._sim, self._measured, self._rate = sim, measured, _tick_rate(values)
        self._events: list[RunEvent] = []
        self._given = 0
        self._ran = -1                      # every event at a sample before it is in
        self._error: BaseException | None = None
        self._stop = False
        self._cond = threading.Condition()
        self._thread = threading.Thread(target=self._run, name='rig follower', daemon=True)
        self._model = model
        self._checker: tuple[int, threading.Thread] | None = None
        self._check_faulted = False
        self._check_error: BaseException | None = None
        if thread:
            self._thread.start()
        else:
            self._run()

    def _run(self) -> None:
        sim = self._sim
        try:
            # The collector paused: its passes over the bag's decoded messages cost a third
            # of the run (60 s at 1 kHz: 3.0 s against 2.0 s); the few cycles made are
            # collected after.
            with gc_paused():
                for _ in _follow(sim, self._measured, self._rate, outputs=False,
                                 model=self._model):
                    new = [e for e in sim.take_events() if e.kind != 'fault']
                    with self._cond:
                        self._events += new
                        self._ran = sim.sample_index
                        self._cond.notify_all()
                    if self._stop:
                        return
        except BaseException as e:  # noqa: BLE001 - raised again in the caller's thread
            self._error = e
        finally:
            with self._cond:
                self.last_index = sim.sample_index
                self._cond.notify_all()

    def check_from(self, index: int, snap: dict) -> None:
        """Start checking the model run of the events after sample ``index`` (a thread).

        ``snap``: the model run's state at ``index`` on the follower's gear set (a tracker's
        follower where it left that run). The check replays the events as they come, a
        compiled stretch at a time, beside the tracker; :meth:`faults_after` its answer.
        """
        if self._checker is None:           # once: from where the follower left the run
            self._checker = (index, threading.Thread(target=self._check, args=(index, snap),
                                                     name='rig check', daemon=True))
            self._checker[1].start()

    def _check(self, index: int, snap: dict) -> None:
        check = VirtualGearPair.from_snapshot(self.phys, snap, self.config)
        with self._cond:
            pos = bisect.bisect_right(self._events, index, key=_sample_of)
        try:
            while not self._stop:
                with self._cond:
                    self._cond.wait_for(lambda: self._ran > check.sample_index + CHECK_SAMPLES
                                        or self.last_index is not None or self._stop)
                    # Every event at a sample before the run's is in.
                    upto = self.last_index if self.last_index is not None else self._ran - 1
                    end = bisect.bisect_right(self._events, upto, lo=pos, key=_sample_of)
                    events, pos = self._events[pos:end], end
                if upto > check.sample_index:
                    check.replay_to(ReplayScript.of(events), upto)
                if check.health.resets or upto == self.last_index:
                    break
        except BaseException as e:  # noqa: BLE001 - raised again by faults_after
            self._check_error = e
        self._check_faulted = check.health.resets > 0

    def faults_after(self, index: int, snap: dict) -> bool:
        """Whether the model run of the events after sample ``index`` faults, from ``snap``.

        ``snap`` as :meth:`check_from` takes it: the check started there, or started now
        and waited for. Once the run has ended; the events are the commands' (a model run's
        up to its first fault: so the same first fault).
        """
        self.rest()
        self.check_from(index, snap)            # (started already where the tracker left)
        self._checker[1].join()
        if self._check_error is not None:
            raise self._check_error
        return self._check_faulted

    def events_upto(self, index: int) -> tuple[list[RunEvent], int]:
        """The events not yet taken at samples up to ``index``, and that sample.

        Waits until the run has passed ``index`` or ended; the sample returned is ``index``,
        or the run's last where it ended before. Raises what the run raised.
        """
        with self._cond:
            self._cond.wait_for(lambda: self._ran > index or self.last_index is not None)
            if self._error is not None:
                raise self._error
            known = index if self._ran > index else min(index, self.last_index)
            events, start = self._events, self._given
            end = start
            while end < len(events) and events[end].sample_index <= known:
                end += 1
            self._given = end
            return events[start:end], known

    def rest(self) -> tuple[list[RunEvent], int]:
        """Every event not yet taken, and the last sample, once the run has ended."""
        if self._thread.is_alive():
            self._thread.join()
        if self._error is not None:
            raise self._error
        with self._cond:
            out, self._given = self._events[self._given:], len(self._events)
        return out, self.last_index

    def __enter__(self) -> RigFollower:
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop = True
        with self._cond:
            self._cond.notify_all()
        for t in (self._thread, self._checker[1] if self._checker else None):
            if t is not None and t.is_alive():
                t.join()


def follow_rig(rec: Recording, values: Mapping[str, Any], directory: str, *,
               remaps: Mapping[str, str] | None = None, per_sample: bool = False,
               progress: Callable[[float], None] | None = None) -> str:
    """The twin driven by a rig bag's measured inputs, as sim_node would be; its bag directory.

    Recorded as the node records (:class:`TwinRecording`).

    ``values`` are the node's parameters (a parameter file, :func:`params_file.load`): the gear
    set, the real-time settings, the inputs (sources, joint, delay, filter). The twin starts
    at the first measurement, at the static equilibrium of ``operating_point``; every
    measurement acts at its stamp + ``inputs.delay``, delivered at its log time (when the node
    would have received it), tick by tick at the node's publish rate. The recording
    resimulates exactly. Raises RecordingError for a bag without the mapped topics or without
    any measurement.
    """
    sim, measured = _rig_twin(rec, values, remaps)
    rate = _tick_rate(values)
    channels, seed = params_file.accelerometer_channels(values)
    bank = AccelerometerBank(channels, sim.phys, sim.config.sample_rate, seed)
    tach = params_file.tachometer_spec(values)
    rec_out = McapRecorder(directory, run_metadata(TWIN_NODE, sim, bank, tach), prefix='twin')
    try:
        out = TwinRecording(rec_out, per_sample, bank, tach, TWIN_NODE)
        for batch in _follow(sim, measured, rate):
            out.write(sim, batch)
            if progress is not None:
                progress(1.0 / rate)
    finally:
        rec_out.close()
    if rec_out.error:
        raise OSError(rec_out.error)
    return rec_out.bag
