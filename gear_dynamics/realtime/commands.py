"""Command shaping: torque and speed commands become constant-input segments on the sample grid.

A torque command is a step, or with a slew limit a ramp of per-sample increments; a speed
command is a step of the mesh frequency, or an exact linear ramp of omega_h planned once
(slope, end step, goal) that ends on a sample boundary. Because a ramp is planned in integrator
steps and continued across calls, how a run is cut into calls cannot change a bit of it. The
planning itself is compiled (:func:`gear_dynamics.realtime.kernels.plan_segment`).
"""

from __future__ import annotations

from dataclasses import dataclass
import math
from typing import Any

import numpy as np

from gear_dynamics.realtime import kernels as RK


@dataclass(frozen=True)
class Segment:
    """The next stretch of constant inputs.

    Attributes
    ----------
    steps : int
        Integrator steps in it (whole samples).
    torque : float
        Mean pinion torque during it, N*m.
    alpha : float
        d(omega_h)/dtau during it (0: constant speed).
    omega_start : float or None
        Set omega_h to this before the segment (a speed step), else None.
    omega_end : float or None
        omega_h lands exactly on this after the segment (the end of a ramp), else None.
    """

    steps: int
    torque: float
    alpha: float = 0.0
    omega_start: float | None = None
    omega_end: float | None = None


class _Slot:
    """A float attribute kept in its owner's ``state`` array at ``index``."""

    def __init__(self, index: int) -> None:
        self.index = index

    def __get__(self, obj: CommandShaper | None, owner: type | None = None) -> Any:
        return self if obj is None else float(obj.state[self.index])

    def __set__(self, obj: CommandShaper, value: float) -> None:
        obj.state[self.index] = value


class CommandShaper:
    """The commanded and applied inputs, and the speed ramp in progress.

    Held in one float array, ``state`` (the ``CMD_*`` layout of
    :mod:`gear_dynamics.realtime.kernels`), which the compiled segment loop reads and moves on.

    Parameters
    ----------
    torque : float
        Torque applied now, N*m.
    torque_target : float
        Commanded torque, N*m.
    speed_target : float
        Commanded pinion speed, rad/s.
    ramp : tuple or None
        The speed ramp in progress: (alpha, integrator step it ends at, goal omega_h).
    """

    def __init__(self, torque: float, torque_target: float, speed_target: float,
                 ramp: tuple[float, int, float] | None = None) -> None:
        self.state = np.zeros(RK.N_CMD)
        self.torque = torque
        self.torque_target = torque_target
        self.speed_target = speed_target
        self.ramp = ramp

    torque = _Slot(RK.CMD_TORQUE)
    torque_target = _Slot(RK.CMD_TARGET)
    speed_target = _Slot(RK.CMD_SPEED)

    @property
    def ramp(self) -> tuple[float, int, float] | None:
        """The speed ramp in progress: (d(omega_h)/dtau, the step it ends at, goal omega_h)."""
        s = self.state
        if not s[RK.CMD_RAMP]:
            return None
        return float(s[RK.CMD_ALPHA]), int(s[RK.CMD_END]), float(s[RK.CMD_GOAL])

    @ramp.setter
    def ramp(self, value: tuple[float, int, float] | None) -> None:
        if value is None:
            self.state[RK.CMD_RAMP] = 0.0
        else:
            self.state[RK.CMD_RAMP] = 1.0
            self.state[RK.CMD_ALPHA], self.state[RK.CMD_END], self.state[RK.CMD_GOAL] = value

    def __repr__(self) -> str:
        return (f'CommandShaper(torque={self.torque!r}, torque_target={self.torque_target!r}, '
                f'speed_target={self.speed_target!r}, ramp={self.ramp!r})')

    def next_segment(self, n_todo: int, n: int, substeps: int, torque_per_sample: float,
                     omega_now: float, omega_goal: float, omega_rate: float,
                     h: float) -> Segment:
        """Plan the next segment from integrator step ``n``, at most ``n_todo`` steps long.

        The Python face of :func:`gear_dynamics.realtime.kernels.plan_segment`, the one
        planner (the twin's compiled segment loop calls it directly).

        Parameters
        ----------
        n_todo : int
            Steps still to integrate (whole samples).
        n : int
            Integrator steps since sample 0.
        substeps : int
            Integrator steps per sample.
        torque_per_sample : float
            Largest torque change per sample, N*m (inf: steps).
        omega_now, omega_goal : float
            omega_h now and for the commanded speed.
        omega_rate : float
            Largest d(omega_h)/dtau (inf: steps).
        h : float
            Integrator step in tau.

        Returns
        -------
        Segment
            Its length and inputs. The shaper moves on to it: ``torque`` is the segment's, and
            a planned or finished ramp is remembered.
        """
        seg = np.empty(RK.N_SEG)
        RK.plan_segment(self.state, int(n_todo), int(n), int(substeps), float(torque_per_sample),
                        float(omega_now), float(omega_goal), float(omega_rate), float(h), seg)
        start, end = seg[RK.SEG_START], seg[RK.SEG_END]
        return Segment(int(seg[RK.SEG_STEPS]), self.torque, float(seg[RK.SEG_ALPHA]),
                       None if math.isnan(start) else float(start),
                       None if math.isnan(end) else float(end))
