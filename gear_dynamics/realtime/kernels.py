"""Compiled constant-input segments: plan, integrate and check them without Python in between.

A run of the twin is a chain of constant-input segments (:mod:`gear_dynamics.realtime.commands`):
a rig's 1 kHz measured speed and torque make one every 10 samples, and each cost about 35 us of
Python (planning, the load, the health check, the bookkeeping) against 19 us of integration.
These kernels do that work compiled:

* :func:`plan_segment`: the command shaper's next segment (torque slew, speed step or ramp);
* :func:`run_segment`: plan one segment, apply its load, integrate it, check its samples;
* :func:`run_commands`: plan one segment and move the mesh clock by it, nothing integrated (a
  follower that needs a run's events, not its state);
* :func:`follow_events`: a recorded chain of torque, speed and speed-ramp commands, each applied
  at its sample, as :meth:`VirtualGearPair.replay` applies them one by one.

The orchestration (measurements, faults, events that change the time grid or the gear set)
stays in :class:`gear_dynamics.realtime.gear_pair.VirtualGearPair`; a fault returns to it at the
faulty sample. Every value is computed by the same floating-point operations in the same order
as before they were compiled, so a run's bits do not depend on which path stepped it
(``GEAR_DYNAMICS_NO_JIT=1`` runs them as Python).
"""

from __future__ import annotations

import math

import numpy as np

from gear_dynamics.model import kernels as K
from gear_dynamics.model.jit import kernel

# The command state (CommandShaper.state): torque applied now and commanded (N*m), the
# commanded pinion speed (rad/s), and the speed ramp in progress (flag, d(omega_h)/dtau, the
# integrator step it ends at, its goal omega_h).
CMD_TORQUE = 0
CMD_TARGET = 1
CMD_SPEED = 2
CMD_RAMP = 3
CMD_ALPHA = 4
CMD_END = 5
CMD_GOAL = 6
N_CMD = 7

# A planned segment: steps, d(omega_h)/dtau, omega_h set before it and reached after it (NaN:
# none).
SEG_STEPS = 0
SEG_ALPHA = 1
SEG_START = 2
SEG_END = 3
N_SEG = 4

# The run's constants: substeps, largest torque change per sample (N*m), largest d(omega_h)/dtau,
# the step h (tau), the scaling (Z1, omega_n in rad/s, rm1 in m, the force unit in N), the
# runaway limit's coefficients (|lambda| <= min(LIM0 + LIM1 |torque|, LIM_MAX)) and the
# scheme's order.
Q_SUB = 0
Q_TORQUE_RATE = 1
Q_OMEGA_RATE = 2
Q_H = 3
Q_Z1 = 4
Q_OMEGA_N = 5
Q_RM1 = 6
Q_FORCE = 7
Q_LIM0 = 8
Q_LIM1 = 9
Q_ORDER = 10
Q_LIM_MAX = 11
N_Q = 12

# Where a run is (an int64 array): integrator steps since sample 0, trace rows written, the next
# event to apply (its advance may be under way), the trace row of an unhealthy sample.
AT_N = 0
AT_ROWS = 1
AT_EVENT = 2
AT_BAD = 3
N_AT = 4

# Event kinds of follow_events.
EV_NONE = 0        # nothing to apply (a recorded fault: the model faults again by itself)
EV_TORQUE = 1      # the torque target, N*m
EV_SPEED = 2       # the speed target, rad/s
EV_RAMP = 3        # a speed ramp to the value, rad/s, landing on the event's end sample


@kernel
def plan_segment(cmd: np.ndarray, n_todo: int, n: int, sub: int, torque_rate: float,
                 omega_now: float, omega_goal: float, omega_rate: float, h: float,
                 seg: np.ndarray) -> None:  # pragma: no cover - compiled
    """The next segment from step ``n``, at most ``n_todo`` steps, into ``seg``; moves ``cmd``.

    A torque step, or one slew increment per sample; a speed step, or a linear ramp of omega_h
    planned once and kept until it lands on its goal on a sample boundary (see
    :meth:`CommandShaper.next_segment`, which documents the arguments).
    """
    steps = n_todo
    seg[SEG_ALPHA] = 0.0
    seg[SEG_START] = np.nan
    seg[SEG_END] = np.nan
    delta = cmd[CMD_TARGET] - cmd[CMD_TORQUE]
    if delta != 0.0:
        if abs(delta) <= torque_rate:
            cmd[CMD_TORQUE] = cmd[CMD_TARGET]
        else:
            cmd[CMD_TORQUE] += math.copysign(torque_rate, delta)
            steps = min(steps, sub)                      # one sample per increment
    if cmd[CMD_RAMP] != 0.0 and cmd[CMD_GOAL] != omega_goal:
        cmd[CMD_RAMP] = 0.0                              # a new target: plan again from here
    if cmd[CMD_RAMP] == 0.0 and omega_now != omega_goal:
        # A relative tolerance: the quotient of a round ramp is an integer up to the rounding
        # of the scaling, and the ramp length must not depend on the gear set.
        q = abs(omega_goal - omega_now) / (omega_rate * h * sub)
        samples = int(math.ceil(q - 1e-9 * max(1.0, q)))
        if samples <= 0:
            seg[SEG_STEPS] = steps
            seg[SEG_START] = omega_goal
            return
        cmd[CMD_ALPHA] = (omega_goal - omega_now) / (samples * sub * h)
        cmd[CMD_END] = n + samples * sub
        cmd[CMD_GOAL] = omega_goal
        cmd[CMD_RAMP] = 1.0
    if cmd[CMD_RAMP] == 0.0:
        seg[SEG_STEPS] = steps
        return
    n_end = int(cmd[CMD_END])
    steps = min(steps, n_end - n)
    seg[SEG_STEPS] = steps
    seg[SEG_ALPHA] = cmd[CMD_ALPHA]
    if n + steps == n_end:
        cmd[CMD_RAMP] = 0.0
        seg[SEG_END] = cmd[CMD_GOAL]


@kernel
def run_segment(y: np.ndarray, clock: np.ndarray, m: tuple, cmd: np.ndarray, q: np.ndarray,
                at: np.ndarray, n_todo: int, out: np.ndarray, idx: np.ndarray, w: np.ndarray,
                tangents: tuple, stats: np.ndarray,
                seg: np.ndarray) -> int:  # pragma: no cover - compiled
    """One constant-input segment of at most ``n_todo`` steps; its samples go to ``out``/``idx``.

    Plans it (:func:`plan_segment`), applies its load f_1m = torque / rm1 / F to the packed
    model and its speed step, integrates it and checks every sample: |lambda| beyond the runaway
    limit, or a non-finite state. Returns -1 and moves ``at`` on past the segment when it is
    healthy; else the trace row of the first unhealthy sample (``at[AT_BAD]``, not counted in
    ``at[AT_ROWS]``), with the steps up to it done and the clock's phase at it: the caller
    restarts the model there. ``tangents``: carried through the steps and recorded with the
    rows (:func:`gear_dynamics.model.kernels.advance_steps`).
    """
    sub = int(q[Q_SUB])
    n = at[AT_N]
    k = at[AT_ROWS]
    plan_segment(cmd, n_todo, n, sub, q[Q_TORQUE_RATE], clock[K.C_OMEGA],
                 q[Q_Z1] * cmd[CMD_SPEED] / q[Q_OMEGA_N], q[Q_OMEGA_RATE], q[Q_H], seg)
    torque = cmd[CMD_TORQUE]
    m[0][K.P_F_1M] = torque / q[Q_RM1] / q[Q_FORCE]
    if not np.isnan(seg[SEG_START]):
        clock[K.C_OMEGA] = seg[SEG_START]                # a speed step
    steps = int(seg[SEG_STEPS])
    rows = steps // sub
    trace = out[k:k + rows]
    K.advance_steps(y, clock, seg[SEG_ALPHA], q[Q_H], steps, sub, m, trace, stats,
                    int(q[Q_ORDER]), w, tangents)
    limit = min(q[Q_LIM0] + q[Q_LIM1] * abs(torque) if torque != 0.0 else q[Q_LIM0],
                q[Q_LIM_MAX])
    bad = K.first_beyond(trace, K.T_LAMBDA, limit)
    if bad < 0 and not K.all_finite(y, clock):
        bad = rows - 1                                   # lambda finite, the state not
    first = n // sub + 1
    if bad < 0:
        for r in range(rows):
            idx[k + r] = first + r
        at[AT_ROWS] = k + rows
        at[AT_N] = n + steps
        if not np.isnan(seg[SEG_END]):
            clock[K.C_OMEGA] = seg[SEG_END]              # the ramp ends exactly on its goal
        return -1
    for r in range(bad):
        idx[k + r] = first + r
    at[AT_ROWS] = k + bad
    at[AT_N] = n + (bad + 1) * sub
    at[AT_BAD] = k + bad
    clock[K.C_PHASE] = out[k + bad, K.T_PHASE]
    return k + bad


@kernel
def run_commands(clock: np.ndarray, cmd: np.ndarray, q: np.ndarray, at: np.ndarray,
                 n_todo: int, seg: np.ndarray) -> None:  # pragma: no cover - compiled
    """:func:`run_segment` without the model: the commands and the clock, ``n_todo`` steps.

    Plans the segment and moves the mesh clock (tau, phase, omega_h) by the same operations in
    the same order as :func:`gear_dynamics.model.kernels.advance_steps`, so the commands and
    the ramps a run plans (and the events they make) are the model run's; the state, the
    load and the trace are left alone (nothing is checked: only a model run can fault).
    """
    sub = int(q[Q_SUB])
    n = at[AT_N]
    plan_segment(cmd, n_todo, n, sub, q[Q_TORQUE_RATE], clock[K.C_OMEGA],
                 q[Q_Z1] * cmd[CMD_SPEED] / q[Q_OMEGA_N], q[Q_OMEGA_RATE], q[Q_H], seg)
    if not np.isnan(seg[SEG_START]):
        clock[K.C_OMEGA] = seg[SEG_START]
    steps = int(seg[SEG_STEPS])
    alpha = seg[SEG_ALPHA]
    h = q[Q_H]
    tau = clock[K.C_TAU]
    phase = clock[K.C_PHASE]
    omega = clock[K.C_OMEGA]
    for _ in range(steps):
        tau += h
        phase += omega * h + 0.5 * alpha * h * h
        omega += alpha * h
    clock[K.C_TAU] = tau
    clock[K.C_PHASE] = phase
    clock[K.C_OMEGA] = omega
    at[AT_N] = n + steps
    if not np.isnan(seg[SEG_END]):
        clock[K.C_OMEGA] = seg[SEG_END]


@kernel
def follow_events(y: np.ndarray, clock: np.ndarray, m: tuple, cmd: np.ndarray, q: np.ndarray,
                  at: np.ndarray, ev_index: np.ndarray, ev_kind: np.ndarray,
                  ev_value: np.ndarray, ev_end: np.ndarray, out: np.ndarray, idx: np.ndarray,
                  w: np.ndarray, tangents: tuple, stats: np.ndarray,
                  seg: np.ndarray) -> int:  # pragma: no cover - compiled
    """Advance to each event's sample and apply it, from event ``at[AT_EVENT]`` to the last.

    Events (sorted by sample): kind ``EV_*``, value, and for a ramp its end sample. A ramp's
    slope takes it from omega_h now to omega_h(value) at its end step exactly. Returns -1 when
    every event is applied, else the trace row of an unhealthy sample (:func:`run_segment`),
    with ``at[AT_EVENT]`` the event whose advance it interrupted.
    """
    sub = int(q[Q_SUB])
    h = q[Q_H]
    for e in range(at[AT_EVENT], ev_index.size):
        at[AT_EVENT] = e
        n_todo = ev_index[e] * sub - at[AT_N]
        while n_todo > 0:
            bad = run_segment(y, clock, m, cmd, q, at, n_todo, out, idx, w, tangents, stats,
                                  seg)
            if bad >= 0:
                return bad
            n_todo = ev_index[e] * sub - at[AT_N]
        kind = ev_kind[e]
        if kind == EV_TORQUE:
            cmd[CMD_TARGET] = ev_value[e]
        elif kind == EV_SPEED:
            cmd[CMD_SPEED] = ev_value[e]
        elif kind == EV_RAMP:
            goal = q[Q_Z1] * ev_value[e] / q[Q_OMEGA_N]
            n_end = ev_end[e] * sub
            cmd[CMD_ALPHA] = (goal - clock[K.C_OMEGA]) / ((n_end - at[AT_N]) * h)
            cmd[CMD_END] = n_end
            cmd[CMD_GOAL] = goal
            cmd[CMD_RAMP] = 1.0
            cmd[CMD_SPEED] = ev_value[e]
    at[AT_EVENT] = ev_index.size
    return -1
