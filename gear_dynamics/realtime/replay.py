"""Replaying a run: a recorded history through the stepper again, sample for sample.

The replay family of :class:`gear_dynamics.realtime.VirtualGearPair` (mixed into it): a run's
events applied at their samples (:meth:`ReplayMixin.replay`), one output of it with the stamps
and the mesh phase for a fit (:meth:`ReplayMixin.replay_series`), the same with the forward
sensitivities (:meth:`ReplayMixin.replay_sensitivity`), a rig's measured inputs in one compiled
call. The stepper itself (``_advance_rows``, the commands, the time grid) is the gear pair's.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable

import numpy as np

from gear_dynamics.model import kernels as K
from gear_dynamics.model.gear_pair import rotation_te_tangent
from gear_dynamics.model.params import PhysicalParams
from gear_dynamics.model.sensitivity import static_te_tangent
from gear_dynamics.realtime import kernels as RK
from gear_dynamics.realtime.config import RealtimeConfig
from gear_dynamics.realtime.events import Batch, FollowedEvents, Mark, ReplayScript, RunEvent
from gear_dynamics.realtime.samples import SERIES as SAMPLE_SERIES
from gear_dynamics.realtime.samples import series_of

#: One stretch of trace rows: (rows, sample indices, integrator steps, reset in it).
Rows = tuple[np.ndarray, np.ndarray, int, bool]


class SensitivityError(ValueError):
    """A run whose sensitivities cannot be carried (a fault's restart, another gear set)."""


class ReplayMixin:
    """The replay family of :class:`VirtualGearPair` (SI outputs, integer-ns stamps)."""

    #: Where the last replay passed a :class:`Mark` of its script (:meth:`ReplayScript.marked`):
    #: sample index -> (the run's :meth:`snapshot` there, the carried sensitivities there or
    #: None where the replay carried none).
    marks: dict[int, tuple[dict, np.ndarray | None]] = {}

    def _follow_events(self, run: FollowedEvents) -> Rows:
        """Advance to each event's sample and apply it (torque, speed, ramp), compiled.

        What applying them one by one does (:meth:`replay`), without Python between them: a
        rig's 1 kHz inputs are an event every 10 samples. Returns what :meth:`_advance_rows`
        does; the window is not fed.
        """
        self._check_model_run()
        cfg = self.config
        kinds, index, ends = run.kinds, run.index, run.ends
        values = run.values.copy()
        speeds = kinds == RK.EV_SPEED
        values[speeds] = cfg.check_speeds(values[speeds])
        cfg.check_torques(values[kinds == RK.EV_TORQUE])
        rows = max(0, int(index[-1]) - self.sample_index)
        out = np.empty((rows, self._trace_cols))
        idx = np.empty(rows, dtype=np.int64)
        at = self._start_at()
        was_reset = False
        while True:
            bad = RK.follow_events(self.state.y, self.state.clock, self.engine.model.arrays,
                                   self.commands.state, self._segment_constants(), at, index,
                                   kinds, values, ends, out, idx, self._w, self._tangents,
                                   self._stats, self._seg)
            self._n = int(at[RK.AT_N])
            if bad < 0:
                break
            self._fault_at(out[bad])
            was_reset = True
        self._apply_torque(self.commands.torque)
        k = int(at[RK.AT_ROWS])
        return out[:k], idx[:k], k * self.config.substeps, was_reset

    def replay(self, events: Iterable[RunEvent] | ReplayScript, to_index: int) -> Batch:
        """Run a recorded history again: every sample up to ``to_index``, exactly.

        Parameters
        ----------
        events : iterable of RunEvent, or ReplayScript
            What the original run received or did, in the order it happened (or its
            :class:`ReplayScript`, prepared once for many replays): commands and
            resets are applied at their sample; skips and clock jumps move the time grid to
            their origin, so the samples come back with their recorded stamps; a fault needs
            nothing (the model faults again at the same sample by itself).
        to_index : int
            The last sample to produce.

        Returns
        -------
        Batch
            Every sample produced, as one batch.
        """
        parts: list[Batch] = []

        def emit(group: list[Rows]) -> None:
            rows, idx, steps, reset = zip(*group)
            rows, idx = np.concatenate(rows), np.concatenate(idx)
            self._push_window(rows, idx)    # once per group: the same window content
            parts.append(self._batch(rows, idx, self.time, n_steps=sum(steps),
                                     reset=any(reset)))

        self._replay(events, to_index, emit)
        return Batch.concat(parts)

    def replay_to(self, events: Iterable[RunEvent] | ReplayScript, to_index: int) -> None:
        """:meth:`replay` without its outputs: the run moved on to ``to_index``, nothing kept.

        For a follower that needs the state and commands at a later sample (the tracker's
        windows start where the run is), at the cost of the steps alone.
        """
        self._replay(events, to_index, lambda group: None)

    #: Per-sample outputs :meth:`replay_series` gives, from a trace's rows.
    SERIES = SAMPLE_SERIES

    def replay_series(self, events: Iterable[RunEvent] | ReplayScript, to_index: int,
                      quantity: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """One output of :meth:`replay`, with the stamps and the mesh phase: what a fit runs.

        The same samples, bit for bit, without the rest of the batch (bearing forces, states)
        and without feeding the regime window. ``quantity``: one of :data:`SERIES`. Returns
        (t_ns int64 ns, the quantity in its :class:`Batch` unit, mesh phase rad).
        """
        if quantity not in self.SERIES:
            raise ValueError(f'quantity {quantity!r}: one of {", ".join(self.SERIES)}')
        parts: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []

        def emit(group: list[Rows]) -> None:
            for rows, idx, _, _ in group:
                parts.append((self.sample_ns(idx) if idx.size else np.empty(0, np.int64),
                              self._series(rows, quantity), rows[:, K.T_PHASE].copy()))

        self._replay(events, to_index, emit)
        t_ns, series, phase = (np.concatenate(p) for p in zip(*parts))
        return t_ns, series, phase

    #: The outputs :meth:`replay_sensitivity` differentiates (linear in the state).
    SENSITIVE_SERIES = ('dte', 'dte_rate', 'rotation_te')

    def replay_sensitivity(self, events: Iterable[RunEvent] | ReplayScript, to_index: int,
                           quantity: str, directions: np.ndarray,
                           restarts: Iterable[int] = (), *, from_state: bool = False,
                           tangents: np.ndarray | None = None
                           ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`replay_series` from the static equilibrium, with the output's sensitivities.

        Parameters
        ----------
        events, to_index
            As :meth:`replay_series`.
        quantity : str
            One of :data:`SENSITIVE_SERIES`.
        directions : numpy.ndarray
            (n, L) parameter directions of this gear set
            (:func:`gear_dynamics.model.sensitivity.parameter_direction`).
        restarts : iterable of int
            Samples where the sensitivities start again from the static equilibrium's under
            the load there: from there on they are those of the run given its dynamic state
            there (a fit's stretch after one it leaves out, whose outcome a linearisation
            cannot follow: a rattle), the static deflection and the backlash offset moving
            with the parameters as they do.
        from_state : bool
            Start from the state the run is in (a follower's, on the orbit the run's history
            chose) instead of the static equilibrium, with the sensitivities the equilibrium's
            under the load there: they are then those of the run given its state at the start
            once that start's transient has died out (a tracker's window, whose first ``skip``
            seconds it does not compare). A speed ramp in progress goes on.
        tangents : numpy.ndarray, optional
            With ``from_state``: the sensitivities of the state to start with, (n, 14) in the
            core's scaled units, as a :class:`Mark` of an earlier replay along the same
            ``directions`` kept them (:attr:`marks`): the run then goes on as that replay
            went on, its sensitivities those of the whole run from that replay's start.

        Returns
        -------
        t_ns, series, phase : numpy.ndarray
            What :meth:`replay_series` returns after :meth:`reset`, the same bits.
        slopes : numpy.ndarray
            (n, samples): d(quantity)/d(log theta_j), in the quantity's unit, from the forward
            sensitivity equation carried through the same steps (the gear set's scales held).

        Raises SensitivityError where a sample faults (no sensitivity through a restart) or
        the gear set changes, ValueError for an unsupported quantity or a scheme other than
        RK4.
        """
        if quantity not in self.SENSITIVE_SERIES:
            raise ValueError(f'quantity {quantity!r}: sensitivities of '
                             + ', '.join(self.SENSITIVE_SERIES))
        if self.engine.order != 4:
            raise ValueError('sensitivities are carried by the RK4 scheme only')
        dm = np.ascontiguousarray(directions, dtype=float)
        n = dm.shape[0]
        model = self.engine.model
        width = K.N_PARAMS + sum(a.size for a in model.arrays[1:5])
        if dm.ndim != 2 or dm.shape[1] != width:
            raise ValueError(f'directions: shape {dm.shape}, (n, {width}) for this gear set')
        if tangents is not None:
            tangents = np.asarray(tangents, dtype=float)
            if not from_state or tangents.shape != (n, K.N_STATE):
                raise ValueError(f'tangents: shape {tangents.shape} from a state, (n, '
                                 f'{K.N_STATE}) of the directions')
        self._tangents = (np.zeros((n, K.N_STATE)), dm, K.tangent_work(dm, model.arrays))
        parts: list[tuple[np.ndarray, ...]] = []

        def emit(group: list[Rows]) -> None:
            if self.engine.model is not model:
                raise SensitivityError('the gear set changed: its directions no longer apply')
            for rows, idx, _, _ in group:
                parts.append((self.sample_ns(idx) if idx.size else np.empty(0, np.int64),
                              self._series(rows, quantity), rows[:, K.T_PHASE].copy(),
                              self._series_slopes(rows, quantity)))

        script = events if isinstance(events, ReplayScript) else ReplayScript.of(events)
        restarts = list(restarts)
        try:
            if tangents is not None:
                self._tangents[0][:] = tangents
            elif from_state:
                self._tangents_at_rest(self.scaling.f_1m(self.commands.torque))
            else:
                self._to_equilibrium()
            self._replay(script.cut(restarts) if restarts else script, to_index, emit)
        finally:
            self._tangents = K.no_tangents()
        t_ns, series, phase, slopes = (np.concatenate(p, axis=-1) for p in zip(*parts))
        return t_ns, series, phase, slopes

    def _series_slopes(self, rows: np.ndarray, quantity: str) -> np.ndarray:
        """(n, rows): the carried tangents' derivative of a :data:`SENSITIVE_SERIES` output."""
        s = self.scaling
        b = s.length
        tan, dm, _ = self._tangents
        out = np.empty((tan.shape[0], rows.shape[0]))
        for d in range(tan.shape[0]):
            t = rows[:, K.TRACE_COLS + K.N_STATE * d:K.TRACE_COLS + K.N_STATE * (d + 1)]
            if quantity == 'dte':
                out[d] = t[:, K.Y_LAMBDA] * b
            elif quantity == 'dte_rate':
                out[d] = t[:, K.Y_LAMBDA_DOT] * b * s.omega_n
            else:   # rotation_te is linear in the state, plus the static TE's own change
                out[d] = (rotation_te_tangent(t, self.params)
                          + static_te_tangent(rows[:, K.T_PHASE], dm[d], self.engine.model)
                          / self.directions[2]) * b
        return out

    def _series(self, rows: np.ndarray, quantity: str) -> np.ndarray:
        """A :class:`Batch` output from trace rows, in the gear set's units now."""
        return series_of(rows, quantity, self.scaling, self.params)

    def _replay(self, events: Iterable[RunEvent] | ReplayScript, to_index: int,
                emit: Callable[[list[Rows]], None]) -> None:
        """:meth:`replay`'s loop: ``emit`` takes the rows of each stretch of one time grid.

        The samples between events are handed on only where the time grid or the gear set
        changes (their stamps and SI values depend on them): a rig's 1 kHz measurements are
        an event every 10 samples, and a batch each cost 4x the samples.
        """
        group: list[Rows] = []

        def flush() -> None:
            if group:
                emit(group)
                group.clear()

        script = events if isinstance(events, ReplayScript) else ReplayScript.of(events)
        items = list(script.items)
        self.marks = {}
        pos = 0
        while pos < len(items):
            item = items[pos]
            if isinstance(item, Mark):        # a mark: the run's snapshot kept here
                pos += 1
                if item.index <= to_index:
                    group.append(self._advance_rows(item.index, catch_up=False, window=False))
                    tan = self._tangents[0]
                    self.marks[item.index] = (self.snapshot(),
                                              tan.copy() if tan.shape[0] else None)
                continue
            if isinstance(item, int):         # a stop: the tangents restart from here
                pos += 1
                if item < to_index:
                    group.append(self._advance_rows(item, catch_up=False, window=False))
                    self._tangents_at_rest(self.scaling.f_1m(self.commands.torque))
                continue
            if isinstance(item, FollowedEvents):
                if not (self._speed_points or self._torque_points):
                    group.append(self._follow_events(item))
                    pos += 1
                    continue
                # Measurements pending: one event by Python, then the rest compiled again.
                ev, rest = item.events[0], item.rest()
                if rest is None:
                    pos += 1
                else:
                    items[pos] = rest
            else:
                ev = item
                pos += 1
            group.append(self._advance_rows(ev.sample_index, catch_up=False, window=False))
            if ev.kind in ('skip', 'origin', 'gear', 'config'):
                flush()
            if ev.kind == 'torque':
                self.command_torque(ev.value)
            elif ev.kind == 'speed':
                self.command_speed(ev.value)
            elif ev.kind == 'speed_ramp':
                self._begin_ramp(ev.value, ev.sample_index + ev.samples)
            elif ev.kind == 'reset':
                self.reset()
            elif ev.kind in ('skip', 'origin'):
                self._t0_ns = ev.t0_ns
            elif ev.kind == 'gear':
                self.set_physical(PhysicalParams.from_dict(ev.settings))
            elif ev.kind == 'config':
                self.set_config(RealtimeConfig.from_dict(ev.settings))
            elif ev.kind != 'fault':
                raise ValueError(f'unknown event kind {ev.kind!r}')
        group.append(self._advance_rows(to_index, catch_up=False, window=False))
        flush()
        self.take_events()                        # replayed, not new
