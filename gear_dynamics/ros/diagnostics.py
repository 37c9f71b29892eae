"""sim_node's status on ``/diagnostics``: the tick counters and the level, message and values.

No rclpy and no message types: :func:`gear_status` turns the run's counters into the
(level, message, key values) that the node puts into a ``diagnostic_msgs/DiagnosticStatus``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from gear_dynamics.realtime import VirtualGearPair
from gear_dynamics.realtime.inputs import MeasuredInput

#: The statuses a sim_node publishes on /diagnostics, named ``<node>: <name>``: its own (first
#: in every array) and the last condition record's.
NODE_STATUS = 'gear model'
CONDITION_STATUS = 'condition'
#: The statuses of the rig's own condition and of the tracking, after the node's name.
RIG_CONDITION_STATUS = 'rig condition'
TRACKING_STATUS = 'tracking'


@dataclass
class TickStats:
    """Timing counters of the timer callback: since start, and since the last diagnostics.

    Times in s; ``interval_*`` values cover the current diagnostics interval.
    """

    ticks: int = 0
    missed_deadlines: int = 0
    skips: int = 0
    clock_jumps: int = 0
    compute_sum: float = 0.0
    lag: float = 0.0
    interval_ticks: int = 0
    interval_sim: float = 0.0
    interval_wall_start: float = 0.0
    interval_compute_max: float = 0.0
    interval_lag_max: float = 0.0
    interval_resets: int = 0
    interval_missed: int = 0
    interval_rejected: int = 0

    def new_interval(self, wall: float) -> None:
        """Start a diagnostics interval at monotonic time ``wall``, s: maxima and counts anew."""
        self.interval_wall_start = wall
        self.interval_sim = self.interval_compute_max = self.interval_lag_max = 0.0
        self.interval_ticks = self.interval_resets = self.interval_missed = 0
        self.interval_rejected = 0

    def count_tick(self, advanced: float, lag: float, compute: float, period: float,
                   reset: bool) -> None:
        """One tick: ``advanced`` s of model time, ending ``lag`` s behind, in ``compute`` s.

        A deadline is missed when the model ends a tick more than one timer ``period`` (s)
        behind the clock; the wall-clock compute time is reported apart (under use_sim_time it
        is no measure of the deadline).
        """
        self.ticks += 1
        self.interval_ticks += 1
        self.interval_sim += advanced
        self.lag = lag
        self.interval_lag_max = max(self.interval_lag_max, lag)
        self.interval_resets += int(reset)
        self.compute_sum += compute
        self.interval_compute_max = max(self.interval_compute_max, compute)
        if lag > period:
            self.missed_deadlines += 1
            self.interval_missed += 1


@dataclass(frozen=True)
class InputState:
    """One measured input as the status reports it.

    Attributes
    ----------
    kind : str
        'speed' or 'torque'.
    topic : str
        The topic its value comes from (the command topic when ``measured`` is False).
    measured : bool
        Whether a measurement (not a command) drives it.
    stale : bool
        No measurement for longer than ``inputs.stale_after`` (or none yet after that long).
    counters : MeasuredInput
        Its received / late / out-of-order / stale-episode counts.
    pending : int
        Measurements waiting for their sample.
    missing_now : int
        Measurements missing from the stream in this diagnostics interval
        (:attr:`MeasuredInput.missing` since the interval began).
    """

    kind: str
    topic: str
    measured: bool
    stale: bool
    counters: MeasuredInput
    pending: int
    missing_now: int = 0


def gear_status(sim: VirtualGearPair, stats: TickStats, span: float, rejected: dict[str, int],
                inputs: list[InputState], recording: dict[str, Any],
                record_error: str) -> tuple[str, str, dict[str, Any]]:
    """The node's (level, message, values) over a diagnostics interval of ``span`` s.

    ``level`` is OK, WARN or ERROR: a recording error or an integrator reset is an ERROR;
    missed deadlines, rejected inputs and a stale input a WARN. ``recording`` is the
    recorder's key values ({} when not recording), ``record_error`` why it stopped ('' if not).
    """
    regime, amplitude = sim.window_summary()
    level, msg = 'OK', 'running'
    if record_error:
        level, msg = 'ERROR', f'recording: {record_error}'
    elif stats.interval_resets:
        level, msg = 'ERROR', f'integrator reset: {sim.health.last_reset_reason}'
    elif stats.interval_missed:
        level, msg = 'WARN', f'{stats.interval_missed} missed deadlines'
    elif stats.interval_rejected:
        level, msg = 'WARN', f'{stats.interval_rejected} rejected inputs'
    stale = [i for i in inputs if i.measured and i.stale]
    waiting = [i for i in stale if i.counters.last_stamp_ns is None]
    stale = [i for i in stale if i not in waiting]
    if (stale or waiting) and level == 'OK':
        level, msg = 'WARN', '; '.join(
            ([' and '.join(i.kind for i in stale) + ' input stale: holding the last value']
             if stale else [])
            + [f'no measurement yet on {i.topic}' for i in waiting])
    lossy = [i for i in inputs if i.measured and i.missing_now]
    if lossy and level == 'OK':
        level, msg = 'WARN', '; '.join(
            f'{i.kind} input: {i.missing_now} measurements missing from {i.topic} (gaps in '
            'its stamps)' for i in lossy)
    elif level == 'OK' and sim.pinion_speed == 0.0:
        msg = 'standstill: mesh phase held, static equilibrium'
    values: dict[str, Any] = {
        'real_time_factor': stats.interval_sim / max(span, 1e-9),
        'tick_compute_mean_ms': 1e3 * stats.compute_sum / max(stats.ticks, 1),
        'tick_compute_max_ms': 1e3 * stats.interval_compute_max,
        'lag_ms': 1e3 * stats.lag,
        'lag_max_ms': 1e3 * stats.interval_lag_max,
        'ticks': stats.ticks,
        'missed_deadlines': stats.missed_deadlines,
        'skips': stats.skips,
        'clock_jumps': stats.clock_jumps,
        'rejected_torque_commands': rejected['torque_command'],
        'rejected_speed_commands': rejected['speed_command'],
        'rejected_parameters': rejected['parameters'],
        'rejected_inputs': sum(rejected.values()),
        'regime': regime.label,
        'A_m': amplitude,
        'integrator_resets': sim.health.resets,
        'last_reset_reason': sim.health.last_reset_reason or 'none',
        'steps_per_mesh_period': sim.steps_per_mesh_period,
        'pinion_speed_rad_s': sim.pinion_speed,
        'torque_nm': sim.torque,
        'sample_index': sim.sample_index,
        # The time of sample 0 (ns, the node's clock): where the twin's grid, and a tracker's
        # windows, are counted from.
        't0_ns': sim.t0_ns,
        'standstill': sim.pinion_speed == 0.0,
    }
    for i in inputs:
        values[f'{i.kind}_source'] = i.topic
        if i.measured:
            m = i.counters
            values.update({f'{i.kind}_input_received': m.received,
                           f'{i.kind}_input_missing': m.missing,
                           f'{i.kind}_input_period_ms': (m.period_ns * 1e-6 if m.period_ns
                                                         else 'irregular'),
                           f'{i.kind}_input_late': m.late,
                           f'{i.kind}_input_out_of_order': m.out_of_order,
                           f'{i.kind}_input_stale': i.stale,
                           f'{i.kind}_input_pending': i.pending,
                           f'{i.kind}_input_stale_episodes': m.stale_episodes})
    values['rejected_measured_inputs'] = (rejected['speed_measured']
                                          + rejected['torque_measured'])
    if recording:
        values.update(recording)
    else:
        values['recording'] = 'off'
        values['recording_error'] = record_error or 'none'
    return level, msg, values


def condition_summary(record: Any) -> tuple[str, str, dict[str, Any]]:
    """(level, message, values) of the twin's ``condition`` status from its latest record.

    The message: each shaft's SER with the tooth of its TSA peak, and FM4; the values: every
    indicator (:meth:`ConditionRecord.key_values`) and the record's stamp.
    """
    p, g = record.shafts['pinion'], record.shafts['gear']
    msg = (f'SER pinion {p.ser:.3g} (tooth {p.tsa_peak_tooth}), gear {g.ser:.3g} '
           f'(tooth {g.tsa_peak_tooth}); FM4 {p.fm4:.3g} / {g.fm4:.3g}')
    return 'OK', msg, {**record.key_values(), 't_ns': record.t_ns}

