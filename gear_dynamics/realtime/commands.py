"""Command shaping: torque and speed commands become constant-input segments on the sample grid.

A torque command is a step, or with a slew limit a ramp of per-sample increments; a speed
command is a step of the mesh frequency, or an exact linear ramp of omega_h planned once
(slope, end step, goal) that ends on a sample boundary. Because a ramp is planned in integrator
steps and continued across calls, how a run is cut into calls cannot change a bit of it.
"""

from __future__ import annotations

from dataclasses import dataclass
import math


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


@dataclass
class CommandShaper:
    """The commanded and applied inputs, and the speed ramp in progress.

    Attributes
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

    torque: float
    torque_target: float
    speed_target: float
    ramp: tuple[float, int, float] | None = None

    def next_segment(self, n_todo: int, n: int, substeps: int, torque_per_sample: float,
                     omega_now: float, omega_goal: float, omega_rate: float,
                     h: float) -> Segment:
        """Plan the next segment from integrator step ``n``, at most ``n_todo`` steps long.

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
        steps = n_todo
        delta = self.torque_target - self.torque
        if delta:
            if abs(delta) <= torque_per_sample:
                self.torque = self.torque_target
            else:
                self.torque += math.copysign(torque_per_sample, delta)
                steps = min(steps, substeps)          # one sample per increment
        if self.ramp is not None and self.ramp[2] != omega_goal:
            self.ramp = None                          # a new target: plan again from here
        if self.ramp is None and omega_now != omega_goal:
            # A relative tolerance: the quotient of a round ramp is an integer up to the
            # rounding of the scaling, and the ramp length must not depend on the gear set.
            q = abs(omega_goal - omega_now) / (omega_rate * h * substeps)
            samples = int(math.ceil(q - 1e-9 * max(1.0, q)))
            if samples <= 0:
                return Segment(steps, self.torque, omega_start=omega_goal)
            alpha = (omega_goal - omega_now) / (samples * substeps * h)
            self.ramp = (alpha, n + samples * substeps, omega_goal)
        if self.ramp is None:
            return Segment(steps, self.torque)
        alpha, n_end, goal = self.ramp
        steps = min(steps, n_end - n)
        if n + steps == n_end:
            self.ramp = None
            return Segment(steps, self.torque, alpha, omega_end=goal)
        return Segment(steps, self.torque, alpha)
