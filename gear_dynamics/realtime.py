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

from collections.abc import Iterable, Mapping, Sequence
import dataclasses
from dataclasses import dataclass, field
import math
from typing import Any

import numpy as np

from gear_dynamics import _kernels as K
from gear_dynamics.analysis import classify_regime, Regime
from gear_dynamics.engine import Engine, EngineState
from gear_dynamics.model import LAMBDA, LAMBDA_DOT, PackedModel
from gear_dynamics.params import (
    _check_real,
    DEFAULT_TORQUE,
    DimensionlessParams,
    ParameterError,
    PhysicalParams,
)

# RK4's stability region reaches |h lambda| = 2.785 on the real axis and 2.83 on the imaginary
# one; keep a margin.
STABILITY_LIMIT = 2.0
#: ParameterError key of a gear set / rate combination whose fixed step would be unstable: no
#: single parameter owns it, the caller names what it changed.
STEP_KEY = 'step'


@dataclass(frozen=True)
class RealtimeConfig:
    """Settings of the real-time stepping.

    Parameters
    ----------
    sample_rate : float
        Full-rate output samples per second, Hz (default 20 kHz).
    substeps : int
        Integrator steps per output sample.
    window_periods : float
        Mesh periods in the sliding window of the impact state and A.
    max_catch_up : float
        Most simulated time integrated in one call, s; a caller that fell further behind is
        told so (``Batch.lag``) rather than blocked.
    torque_limit : float
        Largest accepted |torque command|, N*m.
    speed_min, speed_max : float
        Accepted pinion speed commands, rad/s.
    torque_slew : float
        Largest torque change rate, N*m/s (inf: a step).
    speed_slew : float
        Largest pinion speed change rate, rad/s^2 (inf: a step).
    runaway_limit : float
        |lambda| / (b + static deflection under the load) beyond which the state counts as
        runaway and is reset.
    """

    sample_rate: float = 20000.0
    substeps: int = 4
    window_periods: float = 20.0
    max_catch_up: float = 0.1
    torque_limit: float = 2000.0
    speed_min: float = 1.0
    speed_max: float = 2000.0
    torque_slew: float = math.inf
    speed_slew: float = math.inf
    runaway_limit: float = 1e3

    def __post_init__(self) -> None:
        _check_real('sample_rate', self.sample_rate, lo=10.0, hi=1e7)
        if isinstance(self.substeps, bool) or int(self.substeps) != self.substeps \
                or not 1 <= self.substeps <= 1000:
            raise ParameterError('substeps', self.substeps, 'an integer from 1 to 1000')
        object.__setattr__(self, 'substeps', int(self.substeps))
        _check_real('window_periods', self.window_periods, lo=1.0, hi=1e5)
        _check_real('max_catch_up', self.max_catch_up, lo=1e-4, hi=10.0)
        _check_real('torque_limit', self.torque_limit, lo=0.0, hi=1e7, lo_open=True)
        _check_real('speed_min', self.speed_min, lo=0.0, hi=1e5, lo_open=True)
        _check_real('speed_max', self.speed_max, lo=self.speed_min, hi=1e5)
        for key in ('torque_slew', 'speed_slew'):
            v = getattr(self, key)
            if not (isinstance(v, (int, float)) and v > 0 and not math.isnan(v)):
                raise ParameterError(key, v, 'a number > 0 (inf for no limit)')
        _check_real('runaway_limit', self.runaway_limit, lo=10.0, hi=1e9)

    @property
    def dt(self) -> float:
        """Integrator step, s."""
        return 1.0 / (self.sample_rate * self.substeps)

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly: "no limit" (inf) is written None, the one spelling JSON has."""
        return {f.name: (None if getattr(self, f.name) == math.inf else getattr(self, f.name))
                for f in dataclasses.fields(self)}

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> RealtimeConfig:
        """The inverse of :meth:`to_dict`: ``from_dict(c.to_dict()) == c`` exactly."""
        known = {f.name for f in dataclasses.fields(cls)}
        for key, value in d.items():
            if key not in known:
                raise ParameterError(key, value, 'a key of RealtimeConfig')
        return cls(**{k: (math.inf if v is None else v) for k, v in d.items()})


@dataclass
class Batch:
    """The full-rate samples of one :meth:`VirtualGearPair.advance_to` call, in SI units.

    Attributes
    ----------
    index : numpy.ndarray
        Sample indices since the start (int64); sample k is at ``t0 + k / sample_rate``.
    t_ns : numpy.ndarray
        Exact sample times, integer ns on the caller's clock (int64); ``t`` gives them in s.
    dte : numpy.ndarray
        Dynamic transmission error lambda_n, m.
    dte_rate : numpy.ndarray
        Its time derivative, m/s.
    mesh_force : numpy.ndarray
        Normal mesh force F_n = k_h f(lambda_n) + c_h d(lambda_n)/dt, N (positive: drive flank).
    mesh_phase : numpy.ndarray
        Mesh phase phi, rad (pinion rotation angle times Z1).
    pinion_speed : float
        Pinion speed at the end, rad/s.
    torque : float
        Pinion torque applied at the end, N*m.
    lag : float
        How far the end of the batch is behind the requested time, s.
    steps : int
        Integrator steps taken.
    reset : bool
        The state was non-finite or runaway and was reset to equilibrium.
    """

    index: np.ndarray
    t_ns: np.ndarray
    dte: np.ndarray
    dte_rate: np.ndarray
    mesh_force: np.ndarray
    mesh_phase: np.ndarray
    pinion_speed: float
    torque: float
    lag: float
    steps: int
    reset: bool = False

    @property
    def t(self) -> np.ndarray:
        """Sample times, s (float; derived from the exact ``t_ns``)."""
        return self.t_ns * 1e-9

    @classmethod
    def concat(cls, batches: Sequence[Batch]) -> Batch:
        """One batch of several consecutive ones (end values from the last)."""
        if len(batches) == 1:
            return batches[0]
        arrays = {f: np.concatenate([getattr(b, f) for b in batches]) for f in _BATCH_ARRAYS}
        last = batches[-1]
        return cls(**arrays, pinion_speed=last.pinion_speed, torque=last.torque, lag=last.lag,
                   steps=sum(b.steps for b in batches), reset=any(b.reset for b in batches))


_BATCH_ARRAYS = ('index', 't_ns', 'dte', 'dte_rate', 'mesh_force', 'mesh_phase')


@dataclass(frozen=True)
class RunEvent:
    """Something a run received or did between two samples: what :meth:`replay` needs.

    Attributes
    ----------
    sample_index : int
        The sample after which it took effect (for a skip: the last sample before the gap).
    kind : {'torque', 'speed', 'reset', 'skip', 'origin', 'fault', 'gear', 'config'}
        ``torque`` / ``speed``: an accepted command (``value`` in N*m or rad/s); ``reset``: back
        to equilibrium on request; ``skip``: the grid jumped ``samples`` ahead without
        integrating (the caller lagged); ``origin``: the clock jumped, the grid was re-anchored;
        ``fault``: back to equilibrium after a non-finite or runaway state (``reason``);
        ``gear`` / ``config``: the gear set or the real-time settings changed on the fly
        (``settings``: ``PhysicalParams.as_dict()`` or ``RealtimeConfig.to_dict()``, SI).
    t0_ns : int
        The grid origin (time of sample 0, integer ns) from then on.
    value : float
        The command's value (``torque`` and ``speed`` only).
    samples : int
        Samples skipped (``skip`` only).
    reason : str
        Why (``fault`` only).
    settings : dict
        The new gear set or settings (``gear`` and ``config`` only).
    """

    sample_index: int
    kind: str
    t0_ns: int
    value: float = 0.0
    samples: int = 0
    reason: str = ''
    settings: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict:
        """A JSON-friendly dict (the ``events`` channel of a recording)."""
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> RunEvent:
        """Inverse of :meth:`to_dict` (raises KeyError, TypeError or ValueError if it is not)."""
        return cls(int(d['sample_index']), str(d['kind']), int(d['t0_ns']),
                   float(d.get('value', 0.0)), int(d.get('samples', 0)), str(d.get('reason', '')),
                   dict(d.get('settings') or {}))


@dataclass
class Health:
    """Counters of the integrator's health.

    Attributes
    ----------
    resets : int
        Resets after a non-finite or runaway state.
    last_reset_reason : str
        Why the last reset happened ('' if none).
    """

    resets: int = 0
    last_reset_reason: str = ''


@dataclass
class _Window:
    """Sliding extremes of lambda: ring buffers of per-sample minima and maxima.

    The per-sample extremes come refined between grid points from the kernel.
    """

    size: int
    lo: np.ndarray = field(init=False)
    hi: np.ndarray = field(init=False)
    count: int = 0
    pos: int = 0

    def __post_init__(self) -> None:
        self.lo = np.full(self.size, np.inf)
        self.hi = np.full(self.size, -np.inf)

    def push(self, lo: np.ndarray, hi: np.ndarray) -> None:
        n = lo.size
        if n >= self.size:
            self.lo[:] = lo[-self.size:]
            self.hi[:] = hi[-self.size:]
            self.pos = 0
        else:
            idx = (self.pos + np.arange(n)) % self.size
            self.lo[idx] = lo
            self.hi[idx] = hi
            self.pos = (self.pos + n) % self.size
        self.count = min(self.size, self.count + n)

    def clear(self) -> None:
        self.lo.fill(np.inf)
        self.hi.fill(-np.inf)
        self.count = 0
        self.pos = 0


def spectral_radius(params: DimensionlessParams) -> float:
    """Largest |eigenvalue| of the first-order system (2.9) in contact, per unit tau.

    Stiffness and damping both count (a heavily damped mode is as fatal to an explicit step as a
    stiff one); the flank stiffness is taken at its peak (mean + sum of |harmonics|) on the
    stiffer flank. RK4 is stable for h * rho up to about 2.8 on both axes.
    """
    a1, a2, a3 = params.directions
    c = np.array([a1, -a2, -a3, -a1, a2, a3])
    kb = np.array([params.k_1x, params.k_1y, params.k_1z, params.k_2x, params.k_2y, params.k_2z])
    zb = np.array([params.zeta_1x, params.zeta_1y, params.zeta_1z, params.zeta_2x,
                   params.zeta_2y, params.zeta_2z])
    kh = np.array([params.k_1h] * 3 + [params.k_2h] * 3)
    zh = np.array([params.zeta_1h] * 3 + [params.zeta_2h] * 3)
    g = max(params.k_hm1 + sum(map(abs, params.k_hr1)), params.k_hm2 + sum(map(abs, params.k_hr2)))
    S = np.zeros((7, 7))
    D = np.zeros((7, 7))
    S[np.arange(6), np.arange(6)] = kb
    D[np.arange(6), np.arange(6)] = 2 * zb
    S[:6, 6] = -c * kh * g
    D[:6, 6] = -c * 2 * zh
    S[6, 6] = a3**2 * g
    D[6, 6] = 2 * a3**2 * params.zeta_h
    S[6, :] -= c @ S[:6, :]
    D[6, :] -= c @ D[:6, :]
    A = np.block([[np.zeros((7, 7)), np.eye(7)], [-S, -D]])
    return float(np.abs(np.linalg.eigvals(A)).max())


def check_step(phys: PhysicalParams, config: RealtimeConfig) -> float:
    """Return h * w_max of the real-time step; raise ParameterError if RK4 would be unstable.

    The error's key is :data:`STEP_KEY` and its value h * w_max (dimensionless).
    """
    d = phys.to_dimensionless()
    hw = config.dt * phys.scaling.omega_n * spectral_radius(d)
    if hw > STABILITY_LIMIT:
        need = config.sample_rate * config.substeps * hw / STABILITY_LIMIT
        raise ParameterError(STEP_KEY, hw,
                             f'a step small enough for the fastest mode (h*w_max = {hw:.2f} > '
                             f'{STABILITY_LIMIT}: needs sample_rate*substeps >= {need:.0f}/s)')
    return hw


class VirtualGearPair:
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
    """

    def __init__(self, phys: PhysicalParams, pinion_speed: float, *,
                 torque: float = DEFAULT_TORQUE, config: RealtimeConfig = RealtimeConfig(),
                 t0: float = 0.0) -> None:
        self.config = config
        self.health = Health()
        self._t0_ns = int(round(t0 * 1e9))   # time of sample 0, integer ns on the caller's clock
        self._n = 0                       # integrator steps since sample 0 (never reset)
        self.events: list[RunEvent] = []
        self._ramp: tuple[float, int, float] | None = None   # speed ramp: alpha, end step, goal
        self._set_physical(phys)
        self._torque = self._torque_target = self._check_torque(torque)
        self._speed_target = self._check_speed(pinion_speed)
        self._to_equilibrium()

    # ---------------------------------------------------------------- parameters and commands

    def _set_physical(self, phys: PhysicalParams) -> None:
        check_step(phys, self.config)
        self.phys = phys
        self.scaling = phys.scaling
        self.params = phys.to_dimensionless()
        self.engine = Engine(PackedModel.from_params(self.params))
        self._h = self.config.dt * self.scaling.omega_n
        a1, a2, a3 = self.params.directions
        self.directions = (a1, a2, a3)
        # The ring holds the window at the slowest allowed speed (at most 10 s of samples).
        self._window = _Window(self._window_samples(self.config.speed_min))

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
            self._window = _Window(self._window_samples(config.speed_min))
        self._h = config.dt * self.scaling.omega_n

    @property
    def steps_per_mesh_period(self) -> float:
        """Integrator steps per mesh period at the current speed."""
        cfg = self.config
        return cfg.sample_rate * cfg.substeps / max(self.scaling.mesh_hz(self.pinion_speed), 1e-9)

    def set_physical(self, phys: PhysicalParams) -> None:
        """Change the gear set on the fly (stiffness, damping, backlash, ...); state is kept.

        Raises ParameterError if the real-time step would be unstable for it.
        """
        torque = self._torque
        changed = phys != self.phys
        self._set_physical(phys)
        if changed:
            self._log('gear', settings=phys.as_dict())
        self._torque = torque
        self._apply_torque(torque)

    def _check_torque(self, torque: float) -> float:
        return _check_real('torque_command', torque, lo=-self.config.torque_limit,
                           hi=self.config.torque_limit)

    def _check_speed(self, speed: float) -> float:
        return _check_real('speed_command', speed, lo=self.config.speed_min,
                           hi=self.config.speed_max)

    def command_torque(self, torque: float) -> None:
        """Set the mean pinion torque, N*m (negative loads the coast flank).

        Applied at the next sample boundary, through the slew limit; logged as a
        :class:`RunEvent`. Raises ParameterError outside the limits (the previous command
        stays).
        """
        self._torque_target = self._check_torque(torque)
        self._log('torque', value=self._torque_target)

    def command_speed(self, speed: float) -> None:
        """Set the pinion speed, rad/s.

        Applied at the next sample boundary, through the slew limit, with the mesh phase
        continuous; logged as a :class:`RunEvent`. Raises ParameterError outside the limits
        (the previous command stays).
        """
        self._speed_target = self._check_speed(speed)
        self._log('speed', value=self._speed_target)

    def _apply_torque(self, torque: float) -> None:
        self._torque = torque
        self.engine.model.p[K.P_F_1M] = self.scaling.f_1m(torque)

    # ---------------------------------------------------------------- state

    @property
    def t0_ns(self) -> int:
        """Time of sample 0 on the caller's clock, integer ns (moves on skips and clock jumps)."""
        return self._t0_ns

    def sample_ns(self, index: int | np.ndarray) -> int | np.ndarray:
        """Exact time of sample ``index`` on the caller's clock, integer ns."""
        ns = np.round(np.asarray(index, dtype=np.int64) * (1e9 / self.config.sample_rate))
        out = self._t0_ns + ns.astype(np.int64)
        return int(out) if np.ndim(out) == 0 else out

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
        return self._torque

    @property
    def torque_target(self) -> float:
        """Commanded pinion torque, N*m."""
        return self._torque_target

    @property
    def speed_target(self) -> float:
        """Commanded pinion speed, rad/s."""
        return self._speed_target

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
        self.health.resets += 1
        self.health.last_reset_reason = reason
        self._log('fault', reason=reason)
        self._to_equilibrium()

    def _to_equilibrium(self) -> None:
        self._ramp = None
        old = getattr(self, 'state', None)
        phase = old.phase if old is not None and math.isfinite(old.phase) else 0.0
        self._apply_torque(self._torque_target)
        speed = self._speed_target
        self.state = EngineState.at_rest(self.params, self.scaling.omega_h(speed),
                                         tau=self._n * self._h, phase=phase,
                                         f_1m=self.scaling.f_1m(self._torque))
        self._window.clear()

    def snapshot(self) -> dict:
        """Everything needed to continue this run exactly elsewhere (JSON-friendly floats)."""
        return {'y': self.state.y.tolist(), 'clock': self.state.clock.tolist(), 'n': self._n,
                't0_ns': self._t0_ns, 'torque': self._torque, 'torque_target': self._torque_target,
                'speed_target': self._speed_target, 'ramp': self._ramp}

    def restore(self, snap: dict) -> None:
        """Continue from a :meth:`snapshot` (same gear set and config)."""
        self.state = EngineState(np.array(snap['y'], dtype=float),
                                 np.array(snap['clock'], dtype=float))
        self._n = int(snap['n'])
        self._t0_ns = int(snap['t0_ns'])
        self._apply_torque(float(snap['torque']))
        self._torque_target = float(snap['torque_target'])
        self._speed_target = float(snap['speed_target'])
        self._ramp = tuple(snap['ramp']) if snap.get('ramp') else None
        self._window.clear()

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
        self._t0_ns = int(now_ns) - int(round(self.sample_index * 1e9 / self.config.sample_rate))

    def skip_to(self, t: float) -> int:
        """Move the time grid forward to t (s) without integrating; returns samples skipped.

        For a caller that fell too far behind its clock: the model state and the sample index
        are kept, the gap is simply not simulated (a :class:`RunEvent` of kind ``'skip'``).
        """
        gap = self.sample_index_at(t) - self.sample_index
        if gap <= 0:
            return 0
        self._t0_ns += int(round(gap * 1e9 / self.config.sample_rate))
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
        return int(math.floor((t - self._t0) * self.config.sample_rate + 1e-6))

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
        cfg = self.config
        sub = cfg.substeps
        t = self._t0 + index / cfg.sample_rate if t_request is None else t_request
        n_todo = max(0, index * sub - self._n)
        if catch_up:
            n_todo = min(n_todo, int(cfg.max_catch_up * cfg.sample_rate) * sub)
        out = np.empty((n_todo // sub, K.TRACE_COLS))
        idx = np.empty(n_todo // sub, dtype=np.int64)
        k = 0
        was_reset = False
        while n_todo > 0:
            seg, alpha, landing = self._next_segment(n_todo)
            first = self._n // sub + 1
            rows = self.engine.advance(self.state, self._h, seg, stride=sub, alpha=alpha,
                                       out=out[k:k + seg // sub])
            bad, reason = self._first_unhealthy(rows)
            if bad < 0:
                idx[k:k + rows.shape[0]] = first + np.arange(rows.shape[0])
                k += rows.shape[0]
                self._n += seg
                n_todo -= seg
                if landing is not None:
                    self.state.clock[K.C_OMEGA] = landing     # the ramp ends exactly on its goal
                continue
            # Keep the samples before the fault, restart from equilibrium at the faulty one.
            idx[k:k + bad] = first + np.arange(bad)
            k += bad
            done = (bad + 1) * sub
            self._n += done
            n_todo -= done
            self.state.clock[K.C_PHASE] = rows[bad, 1]
            was_reset = True
            self._fault(reason)
        out = out[:k]
        self._window.push(out[:, K.T_MIN], out[:, K.T_MAX])
        return self._batch(out, idx[:k], t, n_steps=k * sub, reset=was_reset)

    def replay(self, events: Iterable[RunEvent], to_index: int) -> Batch:
        """Run a recorded history again: every sample up to ``to_index``, exactly.

        Parameters
        ----------
        events : iterable of RunEvent
            What the original run received or did, in the order it happened: commands and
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
        parts = []
        for ev in sorted(events, key=lambda e: e.sample_index):   # stable: keeps their order
            parts.append(self.advance_to_index(ev.sample_index, catch_up=False))
            if ev.kind == 'torque':
                self.command_torque(ev.value)
            elif ev.kind == 'speed':
                self.command_speed(ev.value)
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
        parts.append(self.advance_to_index(to_index, catch_up=False))
        self.take_events()                        # replayed, not new
        return Batch.concat(parts)

    def _first_unhealthy(self, rows: np.ndarray) -> tuple[int, str]:
        """Row of the first non-finite or runaway sample (-1 if none) and why."""
        lam = rows[:, 2 + LAMBDA]
        # Runaway is measured against the larger of b and the static deflection under the load:
        # a heavy load on a soft flank deflects far beyond b without anything running away.
        p = self.params
        static = abs(self.scaling.f_1m(self._torque)) / (self.directions[2]
                                                         * min(p.k_hm1, p.k_hm2))
        limit = self.config.runaway_limit * (p.b + static)
        # One reduction on the hot path: NaN propagates through max, and a non-finite state
        # reaches lambda within a step, so a healthy segment costs no more than this.
        peak = float(np.max(np.abs(lam))) if lam.size else 0.0
        if peak <= limit:
            if self.state.is_finite():
                return -1, ''
            return rows.shape[0] - 1, 'non-finite state'
        bad = ~np.isfinite(lam) | (np.abs(lam) > limit)
        i = int(np.argmax(bad))
        if not np.isfinite(rows[i]).all():
            return i, 'non-finite state'
        return i, f'runaway: |lambda| = {abs(lam[i]):.3g} b'

    def _next_segment(self, n_todo: int) -> tuple[int, float, float | None]:
        """The next constant-input segment: steps (whole samples), speed ramp, ramp goal.

        Applies the torque step or slew increment due at its start; the goal (omega_h) is set
        when the segment ends a speed ramp.
        """
        cfg = self.config
        sub = cfg.substeps
        seg = n_todo
        # Torque: a step, or a ramp of per-sample increments.
        if self._torque != self._torque_target:
            max_step = cfg.torque_slew / cfg.sample_rate
            delta = self._torque_target - self._torque
            if abs(delta) <= max_step:
                self._apply_torque(self._torque_target)
            else:
                self._apply_torque(self._torque + math.copysign(max_step, delta))
                seg = min(seg, sub)
        # Speed: a step, or an exact linear ramp of omega_h that lands on a sample boundary. The
        # ramp is planned once (alpha, end step, goal) and continued across calls, so how a run
        # is cut into calls cannot change a bit of it.
        w_now = self.state.clock[K.C_OMEGA]
        w_goal = self.scaling.omega_h(self._speed_target)
        if self._ramp is not None and self._ramp[2] != w_goal:
            self._ramp = None                         # a new target: plan again from here
        if self._ramp is None and w_now != w_goal:
            rate = cfg.speed_slew * self.scaling.z1 / self.scaling.omega_n**2   # d(omega_h)/dtau
            samples = int(math.ceil(abs(w_goal - w_now) / (rate * self._h * sub) - 1e-12))
            if samples <= 0:
                self.state.clock[K.C_OMEGA] = w_goal
            else:
                alpha = (w_goal - w_now) / (samples * sub * self._h)
                self._ramp = (alpha, self._n + samples * sub, w_goal)
        if self._ramp is None:
            return seg, 0.0, None
        alpha, n_end, _ = self._ramp
        seg = min(seg, n_end - self._n)
        landing = None
        if self._n + seg == n_end:
            landing = w_goal                          # lands exactly on the goal afterwards
            self._ramp = None
        return seg, alpha, landing

    def _batch(self, rows: np.ndarray, index: np.ndarray, t_req: float, n_steps: int,
               reset: bool) -> Batch:
        s = self.scaling
        b = s.length
        t_ns = self.sample_ns(index) if index.size else np.empty(0, dtype=np.int64)
        lam = rows[:, 2 + LAMBDA]
        lamd = rows[:, 2 + LAMBDA_DOT]
        force = s.k_hm * b * (rows[:, K.T_LOAD] + 2.0 * self.params.zeta_h * lamd)
        return Batch(
            index=index, t_ns=t_ns,
            dte=lam * b, dte_rate=lamd * b * s.omega_n, mesh_force=force,
            mesh_phase=rows[:, 1].copy(), pinion_speed=self.pinion_speed, torque=self._torque,
            lag=max(0.0, t_req - self.time), steps=n_steps, reset=reset)

    # ---------------------------------------------------------------- derived outputs

    def force_components(self, mesh_force: float | np.ndarray):
        """Mesh force on the pinion in the paper's frame, N: (a1 F, -a2 F, -a3 F)."""
        a1, a2, a3 = self.directions
        return a1 * mesh_force, -a2 * mesh_force, -a3 * mesh_force

    def mesh_moment(self, mesh_force: float | np.ndarray):
        """Moment of the mesh force about the pinion axis, F_z rm1, N*m (balances the torque)."""
        return -self.directions[2] * mesh_force * self.scaling.rm1

    def window_summary(self) -> tuple[Regime, float]:
        """Impact regime and A (peak-to-peak DTE, m) over the last ``window_periods`` periods."""
        w = self._window
        n = min(w.count, self._window_samples(self.pinion_speed))
        if n == 0:
            return Regime.NONE, 0.0
        idx = (w.pos - 1 - np.arange(n)) % w.size
        lo, hi = float(w.lo[idx].min()), float(w.hi[idx].max())
        regime = classify_regime(lo, hi, self.params.b, self._torque)
        return regime, (hi - lo) * self.scaling.length
