"""Measured inputs: a rig's stamped speed and torque, scheduled onto the twin's samples.

The measured-input family of :class:`gear_dynamics.realtime.VirtualGearPair` (mixed into it):
the one owner of when a measurement acts (its stamp plus the delay, on the grid as it is then),
of the speed filter's ramps chaining, of what is counted (out of order, late, missing, stale)
and of the events a measurement logs (``torque``, ``speed``, ``speed_ramp``). The filter and the
counters themselves are :mod:`gear_dynamics.realtime.inputs`; the stepping (``_advance_rows``),
the commands and the time grid are the gear pair's.

A run's events from measured inputs depend on the measurements, the tick schedule and the
commands alone, not on the gear set's state: :meth:`MeasuredInputsMixin.run_commands_to_index`
runs this schedule with the commands and the mesh clock only, and logs the same events as a
model run (up to a fault, which only a model run finds) at a fraction of its cost.
"""

from __future__ import annotations

from collections import deque

from gear_dynamics.model import kernels as K
from gear_dynamics.model.validation import ParameterError
from gear_dynamics.realtime import kernels as RK
from gear_dynamics.realtime.inputs import InputConfig, MeasuredInput, SpeedFilter

#: Most measurements of one input waiting for their sample (100 s of a 1 kHz stream): beyond
#: it a measurement is refused, so a stopped clock cannot make the queue grow without bound.
PENDING_MAX = 100_000


class ScheduleOnlyError(RuntimeError):
    """A model run asked of a twin that has run its commands only (its state is not the run's)."""


class MeasuredInputsMixin:
    """The measured-input family of :class:`VirtualGearPair` (rad/s, N*m, integer-ns stamps)."""

    #: Whether the twin has run its commands only (:meth:`run_commands_to_index`): its model
    #: state was left behind, and a model run would go on from a state of another time.
    schedule_only = False

    def _init_measured(self, inputs: InputConfig) -> None:
        self.inputs = inputs
        self.speed_input = MeasuredInput()
        self.torque_input = MeasuredInput()
        self._speed_filter = SpeedFilter(inputs.speed_time_constant)
        # Measurements waiting to act: (stamp + delay in ns on the caller's clock, value). Kept
        # in time, not in samples: the grid may be anchored, skip or jump before they act.
        self._speed_points: deque[tuple[int, float]] = deque()    # (ns, rad/s)
        self._torque_points: deque[tuple[int, float]] = deque()   # (ns, N*m)
        self._following_speed = False     # a measured speed has been applied

    def set_inputs(self, inputs: InputConfig) -> None:
        """Change how measured inputs are applied (delay, staleness, filter) on the fly."""
        if inputs.speed_time_constant != self.inputs.speed_time_constant:
            self._speed_filter.time_constant = inputs.speed_time_constant
        self.inputs = inputs

    def measure_speed(self, stamp_ns: int, speed: float) -> None:
        """Follow a measured pinion speed (rad/s) taken at ``stamp_ns`` (caller's clock).

        The speed goes through the filter of :mod:`gear_dynamics.realtime.inputs` and is
        reached by a linear ramp at the sample of ``stamp_ns + delay``; each ramp is logged as
        a ``speed_ramp`` :class:`RunEvent` when it starts. Raises ParameterError for a reverse
        speed or one beyond ``speed_max`` (nothing changes); an out-of-order stamp is dropped
        and counted.
        """
        speed = self.config.check_speed(speed, 'speed_measured', measured=True)
        self._check_pending('speed_measured', self._speed_points, stamp_ns)
        if not self.speed_input.accept(stamp_ns):
            return
        goal = self._speed_filter.update(int(stamp_ns), speed)
        goal = 0.0 if goal < self.config.standstill_speed else goal
        self._speed_points.append((self._acts_at_ns(stamp_ns), goal))

    def measure_torque(self, stamp_ns: int, torque: float) -> None:
        """Apply a measured pinion torque (N*m) taken at ``stamp_ns`` at its sample + delay.

        Applied as a torque command at that sample (through the slew limit; a ``torque``
        :class:`RunEvent`). Raises ParameterError beyond the torque limit; an out-of-order
        stamp is dropped and counted.
        """
        torque = self.config.check_torque(torque, 'torque_measured')
        self._check_pending('torque_measured', self._torque_points, stamp_ns)
        if self.torque_input.accept(stamp_ns):
            self._torque_points.append((self._acts_at_ns(stamp_ns), torque))

    @property
    def pending_measurements(self) -> tuple[int, int]:
        """Measured (speeds, torques) received and waiting for their samples."""
        return len(self._speed_points), len(self._torque_points)

    def _check_pending(self, key: str, points: deque, stamp_ns: int) -> None:
        """Refuse a measurement when :data:`PENDING_MAX` wait for their samples already.

        Measurements stamped ahead of the model (a clock that stopped, a wrong stamp source)
        would otherwise queue without bound.
        """
        if len(points) >= PENDING_MAX:
            ahead = (int(stamp_ns) - self.sample_ns(self.sample_index)) * 1e-9
            raise ParameterError(key, stamp_ns, f'at most {PENDING_MAX} measurements waiting for '
                                 f'their sample (this one acts {ahead:.3g} s ahead of the model)')

    def check_inputs(self, now_ns: int) -> list[str]:
        """The measured inputs that have just gone stale at ``now_ns`` ('speed', 'torque')."""
        return [name for name, m in (('speed', self.speed_input), ('torque', self.torque_input))
                if m.check_stale(now_ns, self.inputs)]

    def _acts_at_ns(self, stamp_ns: int) -> int:
        """When a measurement stamped ``stamp_ns`` acts: stamp plus the delay, ns."""
        return int(stamp_ns) + int(round(self.inputs.delay * 1e9))

    def _due_measurements(self) -> int:
        """Apply the measurements due at this sample; returns the next one's sample (or -1).

        A measurement acts at the first sample at or after its stamp plus the delay, on the
        grid as it is when it comes due (one that arrived before the grid was anchored, or
        before a skip, is placed on the grid it acts on).
        """
        cur = self.sample_index
        at = self.grid.first_at_or_after
        # Each head's sample is found once (a rig's 1 kHz inputs come through here twice a
        # millisecond): the torque's, then the speed's, reused for the next one due.
        torques, speeds = self._torque_points, self._speed_points
        next_torque = -1
        while torques:
            k = at(torques[0][0])
            if k > cur:
                next_torque = k
                break
            _, torque = torques.popleft()
            self.torque_input.late += k < cur
            # Checked when it was measured (measure_torque): applied as command_torque does.
            self.commands.torque_target = torque
            self._log('torque', value=torque)
        next_speed = -1
        while speeds:
            t_ns, goal = speeds[0]
            end = at(t_ns)
            if self.commands.ramp is not None:
                next_speed = end
                break
            if self._following_speed and end > cur:
                # Ramps chain: each starts where the last landed, if it arrived by then.
                self._log('speed_ramp', value=goal, samples=end - cur)
                self._begin_ramp(goal, end)
            elif end > cur:
                next_speed = end
                break                     # the first measurement: a step at its own sample
            else:
                self.speed_input.late += end < cur
                self.commands.speed_target = goal
                self._log('speed', value=goal)
            speeds.popleft()
            self._following_speed = True
        if next_torque < 0 or 0 <= next_speed < next_torque:
            return next_speed
        return next_torque

    def _begin_ramp(self, speed: float, end: int) -> None:
        """Ramp omega_h linearly from now to ``speed`` (rad/s), landing on sample ``end``."""
        goal = self.scaling.omega_h(speed)
        n_end = end * self.config.substeps
        alpha = (goal - float(self.state.clock[K.C_OMEGA])) / ((n_end - self._n) * self._h)
        self.commands.speed_target = speed
        self.commands.ramp = (alpha, n_end, goal)


    def run_commands_to_index(self, index: int) -> None:
        """The measurements and commands up to sample ``index`` without the model.

        The schedule of :meth:`run_to_index`: the same measurements come due at the same
        samples, the same ramps are planned and the same events logged (a rig bag's 60 s of 1
        kHz inputs: every one of its 119 991 events equal), with the commands and the mesh
        clock moved on by the compiled planner (:func:`gear_dynamics.realtime.kernels.
        run_commands`) and nothing integrated. For a follower whose events alone are needed
        (the twin of a rig bag whose events a tracker's or a fit's runs replay). The model's
        state is left where it was: the twin is then :attr:`schedule_only`, and a model run
        from it raises ScheduleOnlyError. A fault (which drops a ramp in progress) is found by
        a model run only: a model run that faults logs different events after it.
        """
        self.schedule_only = True
        sub = self.config.substeps
        end = index * sub
        clock, cmd, seg = self.state.clock, self.commands.state, self._seg
        q = self._segment_constants()
        at = self._start_at()
        while self._n < end:
            due = self._due_measurements()
            cap = end - self._n if due < 0 else min(end - self._n, due * sub - self._n)
            RK.run_commands(clock, cmd, q, at, cap, seg)
            self._n = int(at[RK.AT_N])
        self._apply_torque(self.commands.torque)

    def _check_model_run(self) -> None:
        """Raise ScheduleOnlyError if the model state is not the run's (see above)."""
        if self.schedule_only:
            raise ScheduleOnlyError('this twin ran its commands only (run_commands_to_index):'
                                    ' its model state is not the one of its time; restore a '
                                    'snapshot or reset it first')
