"""The tracker over a finished rig bag: what sim_node's ``track.*`` would have said, faster.

The twin follows the bag's measured speed and torque as sim_node with the parameter file would
(:class:`gear_dynamics.offline.twin.RigFollower`: the same events, sample for sample, in a
thread of its own; its measurements and commands, which are a model run's up to a fault of
the model, and where the model faults the bag again with the model following), the rig's
encoders become their TE block by block (:class:`~gear_dynamics.tracking.EncoderTE`), and
the same :class:`~gear_dynamics.tracking.Tracker` computes the same windows (the next
window's first run made on the other core while this one is fitted,
:class:`~gear_dynamics.tracking.ahead.WindowsAhead`): the live node fed the same bag
publishes the same records.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from gear_dynamics.bag.reader import gc_paused
from gear_dynamics.bag.recording import Recording, RecordingError
from gear_dynamics.bag.rig_messages import joint_angles, POINT_CLOUD
from gear_dynamics.offline.twin import RigFollower
from gear_dynamics.tracking import EncoderTE, Tracker, TrackRecord, TrackSettings
from gear_dynamics.tracking.ahead import WindowsAhead
from gear_dynamics.tracking.settings import EncoderSpec


@dataclass
class TrackResult:
    """A bag's tracking: every window's record, the run's start, what was noticed on the way.

    Attributes
    ----------
    records : list of TrackRecord
        One a window, in order.
    t0_ns : int
        The twin's sample 0 (the bag's first measurement), ns: what times are counted from.
    settings : TrackSettings
        What was tracked.
    notes : list of str
        Measurements refused, encoder messages left out.
    seconds : float
        The bag's run, s.
    """

    records: list[TrackRecord]
    t0_ns: int
    settings: TrackSettings
    notes: list[str] = field(default_factory=list)
    seconds: float = 0.0

    def alarm_changes(self) -> list[tuple[float, str]]:
        """(s, line) each time a parameter's alarm level changes (raised, escalated, cleared)."""
        from gear_dynamics.realtime.rig_condition import ALARM_LEVELS as LEVELS
        out, before = [], {}
        for r in self.records:
            now = {a.name: a for a in r.alarms}
            for name in r.names:
                a, was = now.get(name), before.get(name, 0)
                level = a.level if a else 0
                if level != was:
                    t = (r.end_ns - self.t0_ns) * 1e-9
                    out.append((t, f'{LEVELS[level]} {a.text(self.t0_ns)}' if a else
                                f'OK {name} back within its levels'))
                before[name] = level
        return out


#: Samples of a rig's encoder batches gathered into one block (0.1 s at 10 kHz): a window
#: is the same computation whatever the pieces its signal comes in (:class:`Tracker`), and
#: a block a batch (10 ms) cost a tracker's step, a follower's wait and a conversion each
#: (0.3 s of a 60 s bag's 3.3 s).
ENCODER_BLOCK = 1000


def encoder_blocks(rec: Recording, spec: EncoderSpec):  # noqa: ANN201 - an iterator
    """(stamps ns, (n, 2) angles rad) of the spec's encoder topic.

    Batches (PointCloud2) in blocks of :data:`ENCODER_BLOCK` samples or more; JointStates
    message by message.
    """
    topic = rec.topic_of(spec.topic)
    if topic is None:
        raise RecordingError(f'{rec.path}: no topic {spec.topic!r} for the encoders (recorded: '
                             + ', '.join(sorted(rec.topics)) + ')')
    type_name = rec.topics[topic]
    if type_name == POINT_CLOUD:
        for block in rec.point_samples(topic, ENCODER_BLOCK):
            missing = [j for j in spec.joints if j not in block]
            if missing:
                raise RecordingError(f'{rec.path}: {topic} has no field {missing[0]!r} (fields: '
                                     + ', '.join(k for k in block if k != 't_ns') + ')')
            yield block['t_ns'], np.column_stack([block[j] for j in spec.joints])
        return
    if type_name != 'sensor_msgs/msg/JointState':
        raise RecordingError(f'{rec.path}: {topic} is a {type_name}; the encoders are a '
                             'sensor_msgs/JointState naming both joints or PointCloud2 batches')
    for i, (_, _, msg) in enumerate(rec.stream(topic)):
        try:
            yield joint_angles(msg, spec.joints)
        except KeyError as e:
            raise RecordingError(f'{rec.path}: {topic} message {i}: {e.args[0]}') from None


def track_bag(rec: Recording, values: Mapping[str, Any], settings: TrackSettings,
              signal: str, remaps: Mapping[str, str] | None = None,
              progress: Callable[[float], None] | None = None,
              follower_thread: bool = True) -> TrackResult:
    """Track ``settings.keys`` over a rig bag (see the module docstring).

    Parameters
    ----------
    rec : Recording
        The rig's bag: its measured speed and torque, its encoders.
    values : mapping
        The node's parameters (a parameter file): the gear set (the reference), the inputs.
    settings : TrackSettings
        What is tracked and how.
    signal : str
        ``encoders:TOPIC[:PINION,GEAR]``.
    remaps : mapping, optional
        The node's ``speed_measured`` / ``torque_measured`` mapped to the bag's topics.
    progress : callable, optional
        Called with the seconds of the run each encoder block covered.
    follower_thread : bool, optional
        The twin following the inputs in a thread of its own (default), or run to its end
        first (its measurements and commands only, unchecked): the same records where the
        twin's model does not fault.

    Raises RecordingError (one line) for a bag without the topics, ParameterError for a
    setting the tracker refuses.
    """
    with gc_paused():       # (see RigFollower)
        result = _track_bag(rec, values, settings, signal, remaps, progress,
                            follower_thread)
        if result is None:
            # The twin's model faults on the bag's inputs (the tracker's follower or the check
            # found it):
            # the events after the fault are a model run's, so the bag again with the model
            # following (the events the live node's twin logs).
            result = _track_bag(rec, values, settings, signal, remaps, progress,
                                follower_thread, model=True)
        return result


def _track_bag(rec: Recording, values: Mapping[str, Any], settings: TrackSettings,
               signal: str, remaps: Mapping[str, str] | None,
               progress: Callable[[float], None] | None,
               follower_thread: bool, model: bool = False) -> TrackResult | None:
    """:func:`track_bag`'s pass, the follower's model running or not.

    None where the model faults on the inputs (the tracker's follower or the check after
    it found it): the follower's events are not the model's after the fault.
    """
    spec = EncoderSpec.parse(signal)
    # The twin following the rig's inputs runs ahead (its events, as far as each encoder
    # block reaches and a window further, are what the windows replay); the windows' first
    # runs go on on the other core while the last one is fitted.
    with RigFollower(rec, values, remaps, thread=follower_thread, model=model) as run, \
            WindowsAhead() as ahead:
        tracker = Tracker(settings, run.phys, run.config, run.snapshot)
        tracker.max_backlog = None
        tracker.ahead = ahead
        if not model:
            # The tracker's follower runs the events' model run while it keeps the
            # reference set; from where it leaves it, a check does (a fault: again).
            tracker.on_leave = run.check_from
        # The next window's events too: its first run goes on while this one is fitted.
        lookahead = int(round(settings.every * run.config.sample_rate))
        convert = EncoderTE(run.phys)
        records: list[TrackRecord] = []
        grid = tracker.grid
        last = None
        for t_ns, angles in encoder_blocks(rec, spec):
            tracker.add_signal(t_ns, convert.convert(angles))
            if t_ns.size:
                # The twin as far as the signal (as live, where both come together): a
                # window waits for its signal, not for its timeout.
                index = grid.last_at_or_before_ns(int(t_ns[-1]))
                events, complete = run.events_upto(index + lookahead)
                tracker.add_events(events, min(index, complete), complete)
            records += tracker.step()
            if tracker.reference_faulted and not model:
                return None
            if progress is not None and t_ns.size:
                if last is not None:
                    progress((int(t_ns[-1]) - last) * 1e-9)
                last = int(t_ns[-1])
        events, last_index = run.rest()
        tracker.add_events(events, last_index)
        records += tracker.step()
        # The follower's events are a model run's up to its first fault: the tracker's
        # follower ran that model run as far as it kept the reference set; the rest checked.
        if not model and (tracker.reference_faulted or
                          run.faults_after(*tracker.reference_run)):
            return None
    t0 = int(run.snapshot['t0_ns'])
    seconds = last_index / run.config.sample_rate
    notes = [] if records else [f'no window: the run is {seconds:.2f} s, a window needs '
                                f'{settings.window + settings.skip:g} s']
    return TrackResult(records, t0, settings, notes, seconds)
