"""The virtual gear pair: the engine on a fixed grid in physical time, with SI inputs and outputs.

This is the core of the ROS node, and knows nothing of ROS: :class:`VirtualGearPair` advances the
model to a requested time (in seconds, from any clock), applies torque and speed commands at the
next sample boundary (optionally slew-limited), and returns every full-rate sample in SI units.

Time grid: the integrator step is ``dt = 1 / (sample_rate * substeps)`` seconds; the n-th step ends
at ``t0 + n dt`` exactly (an integer counter, no accumulated rounding). Samples are taken every
``substeps`` steps. Command changes, speed ramps and torque ramps all start and end on sample
boundaries, so a run is a pure function of its parameters and of the sample indices at which
commands were applied: replaying the same history reproduces every output bit for bit.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from gear_dynamics.dsp import kernels as dsp_kernels
from gear_dynamics.model import kernels as K
from gear_dynamics.model.engine import compile_kernels as compile_engine
from gear_dynamics.model.engine import Engine, EngineState, KernelLoad, new_stats
from gear_dynamics.model.gear_pair import PackedModel, static_deflection
from gear_dynamics.model.params import DEFAULT_TORQUE, DimensionlessParams, PhysicalParams
from gear_dynamics.model.sensitivity import equilibrium_tangent
from gear_dynamics.realtime import kernels as RK
from gear_dynamics.realtime.commands import CommandShaper
from gear_dynamics.realtime.config import check_step, RealtimeConfig
from gear_dynamics.realtime.events import Batch, Health, RunEvent
from gear_dynamics.realtime.inputs import InputConfig
from gear_dynamics.realtime.measured import MeasuredInputsMixin
from gear_dynamics.realtime.outputs import OutputsMixin
from gear_dynamics.realtime.replay import ReplayMixin, SensitivityError
from gear_dynamics.realtime.samples import Samples
from gear_dynamics.realtime.time_grid import TimeGrid
from gear_dynamics.realtime.window import ImpactWindow, ring_extremes, ring_push
from gear_dynamics.sensors.kernels import compile_kernels as compile_sensors

DEFAULT_CONFIG = RealtimeConfig()
DEFAULT_INPUTS = InputConfig()


#: The largest runaway limit, |lambda| in units of b, whatever the load: a vanishing mesh
#: stiffness makes the static deflection under a load (and the limit it sets) infinite, and
#: a state then runs away finite and unchecked (a shaft angle of 1e110 rad reached the
#: tachometer in the node's input storm).
RUNAWAY_MAX = 1e12

#: The sample indices of :meth:`VirtualGearPair._advance_rows` when no sample is due.
_NO_INDEX = np.empty(0, dtype=np.int64)


def compile_kernels() -> KernelLoad:
    """Every compiled kernel the twin's timer calls: engine, order tracking, accelerometers.

    Compiled, or loaded from numba's disk cache (what ``colcon build`` and ``make venv`` leave
    warm); ``from_cache`` only if all of them came from it. The account of the engine's first
    load (:func:`gear_dynamics.model.engine.compile_kernels`) with the order kernels' time added.
    """
    import time
    engine = compile_engine()
    start = time.perf_counter()
    cached = dsp_kernels.compile_kernels()
    cached = compile_sensors() and cached
    # The segment loop's kernels, on both of its paths: a tick and a replay.
    v = VirtualGearPair(PhysicalParams(), 100.0)
    v.replay([RunEvent(1, 'torque', 0, value=1.0)], 2)
    v.advance_to_index(3)
    v.window_summary()
    VirtualGearPair(PhysicalParams(), 100.0).run_commands_to_index(2)    # a rig's follower
    stats = [getattr(f, 'stats', None) for f in (RK.run_segment, RK.follow_events,
                                                  RK.run_commands, ring_push, ring_extremes)]
    cached = cached and all(s is not None and bool(s.cache_hits) and not s.cache_misses
                            for s in stats)
    return KernelLoad(engine.seconds + time.perf_counter() - start,
                      engine.from_cache and (cached or not engine.jit), engine.jit)

class VirtualGearPair(MeasuredInputsMixin, ReplayMixin, OutputsMixin):
    """The gear pair stepped in physical time, with torque and speed commands.

    Parameters
    ----------
    phys : PhysicalParams
        The SI gear set.
    pinion_speed : float
        Initial pinion speed, rad/s.
    torque : float
        Initial mean pinion torque, N*m (negative loads the coast flank).
    config : RealtimeConfig
        Rates, limits and slew limits.
    t0 : float
        Time of step 0, s (on the caller's clock).
    inputs : InputConfig
        How measured speeds and torques are applied (:meth:`measure_speed`,
        :meth:`measure_torque`).
    """

    def __init__(self, phys: PhysicalParams, pinion_speed: float, *,
                 torque: float = DEFAULT_TORQUE, config: RealtimeConfig = DEFAULT_CONFIG,
                 t0: float = 0.0, inputs: InputConfig = DEFAULT_INPUTS) -> None:
        self.config = config
        self.health = Health()
        self._init_measured(inputs)
        self._t0_ns = int(round(t0 * 1e9))   # time of sample 0, integer ns on the caller's clock
        self._n = 0                       # integrator steps since sample 0 (never reset)
        self._constants: tuple[Any, Any, np.ndarray] | None = None    # _segment_constants
        self._grid: TimeGrid | None = None                             # grid, while it holds
        # The compiled segment loop's work arrays (it allocates nothing).
        self._at = np.zeros(RK.N_AT, dtype=np.int64)
        self._seg = np.zeros(RK.N_SEG)
        self._stats = new_stats()
        self._w = np.empty((K.W_ROWS, K.N_STATE))
        # The tangents carried through the steps (none but in replay_sensitivity).
        self._tangents = K.no_tangents()
        self.events: list[RunEvent] = []
        torque = self.config.check_torque(torque)
        self.commands = CommandShaper(torque, torque, self.config.check_speed(pinion_speed))
        self._set_physical(phys)
        self._to_equilibrium()

    # ---------------------------------------------------------------- parameters and commands

    def _set_physical(self, phys: PhysicalParams) -> None:
        check_step(phys, self.config)
        self.phys = phys
        self.scaling = phys.scaling
        self.engine = Engine(PackedModel.from_params(phys.to_dimensionless()))
        self._h = self.config.dt * self.scaling.omega_n
        a1, a2, a3 = self.params.directions
        self.directions = (a1, a2, a3)
        # The ring holds the window at the slowest allowed speed (at most 10 s of samples).
        self._window = ImpactWindow(self._window_samples(self.config.speed_min))

    @property
    def params(self) -> DimensionlessParams:
        """The dimensionless parameter set being integrated, with the load applied now."""
        return self.engine.params

    def _window_samples(self, speed: float) -> int:
        """Samples in ``window_periods`` mesh periods at a pinion speed (rad/s)."""
        cap = 10 * self.config.sample_rate
        hz = self.scaling.mesh_hz(speed)
        n = self.config.window_periods * self.config.sample_rate / hz if hz > 0 else cap
        return max(1, int(math.ceil(min(n, cap))))

    def set_config(self, config: RealtimeConfig) -> None:
        """Change rates, limits and slew limits on the fly; state and time grid are kept.

        The impact window is sized again when its size depends on a changed setting. Raises
        ParameterError if the real-time step would be unstable with it.
        """
        check_step(self.phys, config)
        old, self.config = self.config, config
        if config != old:
            self._log('config', settings=config.to_dict())
        if (old.window_periods, old.speed_min, old.sample_rate) != (
                config.window_periods, config.speed_min, config.sample_rate):
            self._window = ImpactWindow(self._window_samples(config.speed_min))
        self._h = config.dt * self.scaling.omega_n

    @property
    def steps_per_mesh_period(self) -> float:
        """Integrator steps per mesh period at the current speed."""
        cfg = self.config
        return cfg.sample_rate * cfg.substeps / max(self.scaling.mesh_hz(self.pinion_speed), 1e-9)

    def set_physical(self, phys: PhysicalParams) -> None:
        """Change the gear set on the fly (stiffness, damping, backlash, ...); state is kept.

        The physical state is kept: displacements (m), velocities (m/s), the mesh speed
        (rad/s) and a speed ramp in progress, carried into the new set's scales (a stiffness
        moves omega_n, the backlash the length scale). Raises ParameterError if the real-time
        step would be unstable for it.
        """
        changed = phys != self.phys
        old = self.scaling
        self._set_physical(phys)
        if changed:
            self._keep_physical_state(old)
            self._log('gear', settings=phys.as_dict())
        self._apply_torque(self.commands.torque)

    def _keep_physical_state(self, old: Any) -> None:
        """The state and the speed ramp, dimensionless in ``old``'s scales, in the new ones.

        Without it a new omega_n would change the mesh speed omega_h omega_n at once (by 5 %
        for a stiffness 10 % down) until the next speed command, and the mesh phase would
        keep the offset for good.
        """
        new = self.scaling
        rate = old.omega_n / new.omega_n            # a dimensionless rate times this: the same
        length = old.length / new.length
        n = K.N_STATE // 2
        self.state.y[:n] *= length
        self.state.y[n:] *= length * rate
        clock = self.state.clock
        clock[K.C_OMEGA] *= rate
        clock[K.C_TAU] /= rate
        ramp = self.commands.ramp
        if ramp is not None:
            # The goal as the segment planner computes it from the commanded speed in the new
            # scales, not goal * rate: a goal one rounding apart is a new target to it, and it
            # would plan the ramp again at its slew rate (the mesh phase then drifts by ~1e-5
            # rad a change, for good: a tracker's follower's windows then lean to it).
            alpha, n_end, _ = ramp
            self.commands.ramp = (alpha * rate * rate, n_end,
                                  new.omega_h(self.commands.speed_target))

    def command_torque(self, torque: float) -> None:
        """Set the mean pinion torque, N*m (negative loads the coast flank).

        Applied at the next sample boundary, through the slew limit; logged as a
        :class:`RunEvent`. Raises ParameterError outside the limits (the previous command
        stays).
        """
        self.commands.torque_target = self.config.check_torque(torque)
        self._log('torque', value=self.commands.torque_target)

    def command_speed(self, speed: float) -> None:
        """Set the pinion speed, rad/s.

        Applied at the next sample boundary, through the slew limit, with the mesh phase
        continuous; logged as a :class:`RunEvent`. Raises ParameterError outside the limits
        (the previous command stays).
        """
        self.commands.speed_target = self.config.check_speed(speed)
        self._log('speed', value=self.commands.speed_target)

    @property
    def grid(self) -> TimeGrid:
        """The sample grid now (its origin moves on skips and clock jumps)."""
        grid, rate = self._grid, self.config.sample_rate    # kept while it holds
        if grid is None or grid.t0_ns != self._t0_ns or grid.sample_rate != rate:
            grid = self._grid = TimeGrid(self._t0_ns, rate)
        return grid

    def _apply_torque(self, torque: float) -> None:
        self.commands.torque = torque
        self.engine.model.set_load(self.scaling.f_1m(torque))

    # ---------------------------------------------------------------- state

    @property
    def t0_ns(self) -> int:
        """Time of sample 0 on the caller's clock, integer ns (moves on skips and clock jumps)."""
        return self._t0_ns

    def sample_ns(self, index: int | np.ndarray) -> int | np.ndarray:
        """Exact time of sample ``index`` on the caller's clock, integer ns."""
        return self.grid.sample_ns(index)

    @property
    def _t0(self) -> float:
        return self._t0_ns * 1e-9

    @property
    def time(self) -> float:
        """Time of the last integrated step, s."""
        return self._t0 + self._n * self.config.dt

    @property
    def sample_index(self) -> int:
        """Samples produced since t0."""
        return self._n // self.config.substeps

    @property
    def pinion_speed(self) -> float:
        """Current pinion speed, rad/s."""
        return self.scaling.pinion_speed(self.state.omega_h)

    @property
    def torque(self) -> float:
        """Current applied pinion torque, N*m."""
        return self.commands.torque

    @property
    def torque_target(self) -> float:
        """Commanded pinion torque, N*m."""
        return self.commands.torque_target

    @property
    def speed_target(self) -> float:
        """Commanded pinion speed, rad/s."""
        return self.commands.speed_target

    def reset(self) -> None:
        """Go back to the static equilibrium of the commanded operating point.

        The mesh phase and the time grid go on; the impact window starts afresh; a speed ramp
        in progress is dropped (the commanded speed holds at once). Logged as a
        :class:`RunEvent` of kind ``'reset'``.
        """
        self._log('reset')
        self._to_equilibrium()

    def _fault(self, reason: str) -> None:
        """Reset after a non-finite or runaway state: counted, logged as ``'fault'``."""
        if self._tangents[0].shape[0]:
            raise SensitivityError(f'the run faulted ({reason}) at sample '
                                   f'{self.sample_index}: no sensitivity through a restart')
        self.health.resets += 1
        self.health.last_reset_reason = reason
        self._log('fault', reason=reason)
        self._to_equilibrium()

    def _to_equilibrium(self) -> None:
        self.schedule_only = False
        self.commands.ramp = None
        old = getattr(self, 'state', None)
        phase = old.phase if old is not None and math.isfinite(old.phase) else 0.0
        self._apply_torque(self.commands.torque_target)
        speed = self.commands.speed_target
        f_1m = self.scaling.f_1m(self.commands.torque)
        self.state = EngineState.at_rest(self.params, self.scaling.omega_h(speed),
                                         tau=self._n * self._h, phase=phase, f_1m=f_1m)
        self._tangents_at_rest(f_1m)
        self._window.clear()

    def _tangents_at_rest(self, f_1m: float) -> None:
        """Set the carried sensitivities to the static equilibrium's under the load f_1m."""
        tan, dm, _ = self._tangents
        for d in range(tan.shape[0]):
            tan[d] = equilibrium_tangent(self.params, dm[d], f_1m)

    def snapshot(self) -> dict:
        """Everything needed to continue this run exactly elsewhere (JSON-friendly floats)."""
        return {'y': self.state.y.tolist(), 'clock': self.state.clock.tolist(), 'n': self._n,
                't0_ns': self._t0_ns, 'torque': self.commands.torque,
                'torque_target': self.commands.torque_target,
                'speed_target': self.commands.speed_target, 'ramp': self.commands.ramp}

    def restore(self, snap: dict) -> None:
        """Continue from a :meth:`snapshot` (same gear set and config)."""
        self.state = EngineState(np.array(snap['y'], dtype=float),
                                 np.array(snap['clock'], dtype=float))
        self._n = int(snap['n'])
        self._t0_ns = int(snap['t0_ns'])
        self._apply_torque(float(snap['torque']))
        self.commands.torque_target = float(snap['torque_target'])
        self.commands.speed_target = float(snap['speed_target'])
        self.commands.ramp = tuple(snap['ramp']) if snap.get('ramp') else None
        self._window.clear()
        self.schedule_only = False

    @classmethod
    def from_snapshot(cls, phys: PhysicalParams, snap: dict,
                      config: RealtimeConfig | None = None,
                      reuse: VirtualGearPair | None = None) -> VirtualGearPair:
        """A twin of the run a :meth:`snapshot` was taken of: gear set ``phys``, its settings.

        The one way a recording's start state becomes a running core (``resimulate``,
        ``calibrate``). ``reuse``: a twin made so on this very gear set and config object,
        continued instead of a new one (a tracker's windows; its counters are not reset).
        Raises KeyError for a snapshot without an entry, TypeError for a value of another type.
        """
        if reuse is not None and reuse.phys is phys and reuse.config is config:
            reuse.restore(snap)
            return reuse
        v = cls(phys, float(snap['speed_target']), torque=float(snap['torque_target']),
                config=config)
        v.restore(snap)
        return v

    def restart_clock(self, now_ns: int) -> None:
        """Re-anchor the time grid so that the current sample is at ``now_ns`` (integer ns).

        For a clock that jumped (a bag loop, a restarted simulator). The sample index and the
        model state go on: only the mapping from sample index to time changes (a
        :class:`RunEvent` of kind ``'origin'``).
        """
        self.anchor(now_ns)
        self._log('origin')

    def anchor(self, now_ns: int) -> None:
        """Place the current sample at ``now_ns`` (integer ns), logging no jump: the start."""
        self._t0_ns = int(now_ns) - self.grid.span_ns(self.sample_index)

    def skip_to(self, t: float) -> int:
        """Move the time grid forward to t (s) without integrating; returns samples skipped.

        For a caller that fell too far behind its clock: the model state and the sample index
        are kept, the gap is simply not simulated (a :class:`RunEvent` of kind ``'skip'``).
        """
        gap = self.sample_index_at(t) - self.sample_index
        if gap <= 0:
            return 0
        self._t0_ns += self.grid.span_ns(gap)
        self._log('skip', samples=gap)
        return gap

    def _log(self, kind: str, **details: Any) -> None:
        self.events.append(RunEvent(self.sample_index, kind, self._t0_ns, **details))

    def take_events(self) -> list[RunEvent]:
        """The events since the last call (commands, resets, skips, clock jumps), oldest first."""
        out, self.events = self.events, []
        return out

    # ---------------------------------------------------------------- stepping

    def sample_index_at(self, t: float) -> int:
        """The last whole sample at or before time t (s)."""
        return self.grid.last_at_or_before(t)

    def advance_to(self, t: float) -> Batch:
        """Integrate whole samples up to time t (s), at most ``max_catch_up`` of them at once.

        Returns every sample produced, in SI units. Commands given before the call take effect
        at its first sample boundary.
        """
        return self.advance_to_index(self.sample_index_at(t), t)

    def advance_to_index(self, index: int, t_request: float | None = None, *,
                         catch_up: bool = True) -> Batch:
        """Integrate up to sample ``index`` (at most ``max_catch_up`` seconds of samples).

        The exact, clock-free form of :meth:`advance_to`, for replaying a recorded history.
        ``catch_up=False`` lifts the per-call cap (offline: no deadline).

        A sample whose state is non-finite or runaway (|lambda| > ``runaway_limit`` b) is
        dropped and the model restarts from equilibrium at that sample: where that happens
        depends on the trajectory alone, never on how a run is cut into calls.
        """
        t = self._t0 + index / self.config.sample_rate if t_request is None else t_request
        rows, idx, steps, was_reset = self._advance_rows(index, catch_up)
        return self._batch(rows, idx, t, n_steps=steps, reset=was_reset)

    def advance_samples(self, index: int) -> Samples:
        """:meth:`advance_to_index` (``catch_up=False``) with its outputs computed on demand.

        The same steps, events, window and samples; the :class:`Samples` give any output of
        any sample (:meth:`Samples.last`, :meth:`Samples.batch`) as the batch holds it, bit
        for bit, computed when asked (the FMU's 1 ms steps read a few outputs of the last
        sample).
        """
        rows, idx, steps, was_reset = self._advance_rows(index, catch_up=False)
        return self._samples(rows, idx, steps, was_reset)

    def run_to_index(self, index: int) -> None:
        """:meth:`advance_to_index` (``catch_up=False``) without its batch: the run moves on.

        For a follower that needs the run's events and state, not its outputs (the twin of a
        rig bag collecting the events a candidate gear set replays): the same steps, the same
        events, without a batch's outputs each call. The impact window is not fed.
        """
        self._advance_rows(index, catch_up=False, window=False)

    def _advance_rows(self, index: int, catch_up: bool,
                      window: bool = True) -> tuple[np.ndarray, np.ndarray, int, bool]:
        """:meth:`advance_to_index` without its batch.

        Returns (trace rows, sample indices, steps, whether it reset); the impact window is fed
        unless ``window`` is False (the caller feeds it, :meth:`replay`). Each segment ends
        where a measurement comes due; the segments themselves are compiled
        (:func:`gear_dynamics.realtime.kernels.run_segment`).
        """
        self._check_model_run()
        cfg = self.config
        sub = cfg.substeps
        n_todo = max(0, index * sub - self._n)
        if catch_up:
            n_todo = min(n_todo, int(cfg.max_catch_up * cfg.sample_rate) * sub)
        if n_todo == 0:               # nothing due (a second input at the same sample)
            return np.empty((0, self._trace_cols)), _NO_INDEX, 0, False
        out = np.empty((n_todo // sub, self._trace_cols))
        idx = np.empty(n_todo // sub, dtype=np.int64)
        end = self._n + n_todo
        at = self._start_at()
        was_reset = False
        # A segment's arrays looked up once (a fault's restart makes a new state).
        y, clock, model = self.state.y, self.state.clock, self.engine.model.arrays
        cmd, w, tangents, stats, seg = (self.commands.state, self._w, self._tangents,
                                        self._stats, self._seg)
        while self._n < end:
            due = self._due_measurements()
            cap = end - self._n if due < 0 else min(end - self._n, due * sub - self._n)
            bad = RK.run_segment(y, clock, model, cmd, self._segment_constants(), at, cap, out,
                                 idx, w, tangents, stats, seg)
            self._n = int(at[RK.AT_N])
            if bad >= 0:
                self._fault_at(out[bad])
                was_reset = True
                y, clock = self.state.y, self.state.clock
        self._apply_torque(self.commands.torque)          # the packed load, to params.f_1m
        k = int(at[RK.AT_ROWS])
        out, idx = out[:k], idx[:k]
        if window:
            self._push_window(out, idx)
        return out, idx, k * sub, was_reset

    def _start_at(self) -> np.ndarray:
        """The compiled loop's position, at this step with no rows written."""
        at = self._at
        at[:] = 0
        at[RK.AT_N] = self._n
        return at

    def _fault_at(self, row: np.ndarray) -> None:
        """Restart from equilibrium at a sample the segment loop found unhealthy (its row).

        Non-finite, or runaway: |lambda| beyond the limit of the torque it was integrated with
        (the loop also stops where lambda is within it but another state is not finite).
        """
        self._apply_torque(self.commands.torque)
        limit = self._runaway_limit()
        lam = row[K.T_LAMBDA]
        if not np.isfinite(row).all() or -limit <= lam <= limit:
            self._fault('non-finite state')
        else:
            self._fault(f'runaway: |lambda| = {abs(lam):.3g} b')

    @property
    def _trace_cols(self) -> int:
        """Columns of a trace: TRACE_COLS, then 14 per carried tangent."""
        return K.TRACE_COLS + K.N_STATE * self._tangents[0].shape[0]

    def _segment_constants(self) -> np.ndarray:
        """The compiled segment loop's constants (``Q_*``) for the gear set and settings now.

        The runaway limit is linear in |torque|, LIM0 + LIM1 |torque|: runaway (b + sum |F_e|)
        and runaway times the softer flank's static deflection per unit load (a rig's measured
        torque changes at every measurement; the set's coefficients do not). Runaway is
        measured against b, the static deflection under the load and the static TE together:
        a heavy load on a soft flank deflects far beyond b, and a TE large against b drives
        lambda as far, without anything running away.
        """
        model, cfg = self.engine.model, self.config
        cached = self._constants
        if cached is not None and cached[0] is model and cached[1] is cfg:
            return cached[2]
        p, sc = model.params, self.scaling
        per_load = max(static_deflection(p, 1.0), -static_deflection(p, -1.0))
        q = np.zeros(RK.N_Q)
        q[RK.Q_SUB] = cfg.substeps
        q[RK.Q_TORQUE_RATE] = cfg.torque_slew / cfg.sample_rate
        q[RK.Q_OMEGA_RATE] = cfg.speed_slew * sc.z1 / sc.omega_n**2     # d(omega_h)/dtau
        q[RK.Q_H] = self._h
        q[RK.Q_Z1] = sc.z1
        q[RK.Q_OMEGA_N] = sc.omega_n
        q[RK.Q_RM1] = sc.rm1
        q[RK.Q_FORCE] = sc.force
        q[RK.Q_LIM0] = cfg.runaway_limit * (p.b + sum(abs(e) for e in p.F_e))
        q[RK.Q_LIM1] = cfg.runaway_limit * per_load * abs(sc.f_1m(1.0))
        q[RK.Q_ORDER] = self.engine.order
        q[RK.Q_LIM_MAX] = RUNAWAY_MAX
        self._constants = (model, cfg, q)
        return q

    def _runaway_limit(self) -> float:
        """|lambda| beyond which a sample is runaway, for the set and torque now.

        See :meth:`_segment_constants`. No load adds nothing, even where a vanishing stiffness
        makes the deflection per unit load infinite (inf * 0 would be NaN: every sample a
        runaway); and a load on it reaches at most :data:`RUNAWAY_MAX`.
        """
        q = self._segment_constants()
        torque = abs(self.commands.torque)
        return float(min(q[RK.Q_LIM0] + q[RK.Q_LIM1] * torque if torque else q[RK.Q_LIM0],
                         q[RK.Q_LIM_MAX]))

    def _batch(self, rows: np.ndarray, index: np.ndarray, t_req: float, n_steps: int,
               reset: bool) -> Batch:
        return self._samples(rows, index, n_steps, reset).batch(
            self.pinion_speed, self.commands.torque, max(0.0, t_req - self.time))

    def _samples(self, rows: np.ndarray, index: np.ndarray, n_steps: int,
                 reset: bool) -> Samples:
        return Samples(rows, index, self.scaling, self.params, self.phys, self.grid, n_steps,
                       reset)
