"""Settings of the real-time stepping and the stability check of its fixed step."""

from __future__ import annotations

from collections.abc import Mapping
import dataclasses
from dataclasses import dataclass
import math
from typing import Any

import numpy as np

from gear_dynamics.model.params import DimensionlessParams, PhysicalParams
from gear_dynamics.model.validation import check_real, ParameterError

# RK4's stability region reaches |h lambda| = 2.785 on the real axis and 2.83 on the imaginary
# one; keep a margin.
STABILITY_LIMIT = 2.0
#: How often the node publishes its scalar topics and sample batches by default, Hz (its timer
#: rate, ``rates.publish_rate``); a run-up without ROS writes at the same rate.
TICK_RATE = 100.0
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
        Accepted pinion speed commands, rad/s (0: down to standstill).
    torque_slew : float
        Largest torque change rate, N*m/s (inf: a step).
    speed_slew : float
        Largest pinion speed change rate, rad/s^2 (inf: a step).
    runaway_limit : float
        |lambda| / (b + static deflection under the load + static TE amplitude) beyond which
        the state counts as runaway and is reset.
    standstill_speed : float
        Speeds below this are standstill, rad/s: applied as exactly 0 (the mesh phase holds and
        the model settles to the static equilibrium of the load at that phase); a measured
        speed down to ``-standstill_speed`` (encoder noise at rest) counts as 0.
    """

    sample_rate: float = 20000.0
    substeps: int = 4
    window_periods: float = 20.0
    max_catch_up: float = 0.1
    torque_limit: float = 2000.0
    speed_min: float = 0.0
    speed_max: float = 2000.0
    torque_slew: float = math.inf
    speed_slew: float = math.inf
    runaway_limit: float = 1e3
    standstill_speed: float = 0.05

    def __post_init__(self) -> None:
        check_real('sample_rate', self.sample_rate, lo=10.0, hi=1e7)
        if isinstance(self.substeps, bool) or int(self.substeps) != self.substeps \
                or not 1 <= self.substeps <= 1000:
            raise ParameterError('substeps', self.substeps, 'an integer from 1 to 1000')
        object.__setattr__(self, 'substeps', int(self.substeps))
        check_real('window_periods', self.window_periods, lo=1.0, hi=1e5)
        check_real('max_catch_up', self.max_catch_up, lo=1e-4, hi=10.0)
        check_real('torque_limit', self.torque_limit, lo=0.0, hi=1e7, lo_open=True)
        check_real('speed_min', self.speed_min, lo=0.0, hi=1e5)
        check_real('speed_max', self.speed_max, lo=self.speed_min, hi=1e5)
        for key in ('torque_slew', 'speed_slew'):
            v = getattr(self, key)
            if not (isinstance(v, (int, float)) and v > 0 and not math.isnan(v)):
                raise ParameterError(key, v, 'a number > 0 (inf for no limit)')
        check_real('runaway_limit', self.runaway_limit, lo=10.0, hi=1e9)
        check_real('standstill_speed', self.standstill_speed, lo=0.0, hi=100.0)

    @property
    def dt(self) -> float:
        """Integrator step, s."""
        return 1.0 / (self.sample_rate * self.substeps)

    def check_torque(self, torque: Any, key: str = 'torque_command') -> float:
        """A torque command, N*m, within the torque limit (else ParameterError naming ``key``)."""
        value = check_real(key, torque)
        if abs(value) > self.torque_limit:
            raise ParameterError(key, torque,
                                 f'|torque| <= torque_limit = {self.torque_limit:g} N*m')
        return value

    def check_speed(self, speed: Any, key: str = 'speed_command',
                    measured: bool = False) -> float:
        """A speed command or measurement, rad/s, as applied: 0 below the standstill speed.

        A measured speed a little below 0 (within ``standstill_speed``: encoder noise about
        standstill) is 0; a negative one is refused, as is one outside [speed_min, speed_max].
        """
        speed = check_real(key, speed)
        if measured and -self.standstill_speed <= speed < 0.0:
            speed = 0.0
        if speed < 0.0:
            raise ParameterError(key, speed, 'a speed >= 0 rad/s: reverse rotation is not '
                                 'modelled (the mesh phase and the flank profiles run forward; '
                                 'a negative torque loads the coast flank)')
        if not self.speed_min <= speed <= self.speed_max:
            raise ParameterError(key, speed, f'within [speed_min, speed_max] = '
                                 f'[{self.speed_min:g}, {self.speed_max:g}] rad/s')
        return 0.0 if speed < self.standstill_speed else speed

    def refused_torques(self, torques: np.ndarray) -> np.ndarray:
        """Which torques (N*m) :meth:`check_torque` refuses, as a boolean mask."""
        return ~(np.abs(torques) <= self.torque_limit)

    def refused_speeds(self, speeds: np.ndarray, measured: bool = False) -> np.ndarray:
        """Which speeds (rad/s) :meth:`check_speed` refuses, as a boolean mask.

        ``measured``: a speed a little below 0 (within ``standstill_speed``) is taken as 0.
        """
        if measured:
            speeds = np.where((speeds < 0.0) & (speeds >= -self.standstill_speed), 0.0, speeds)
        return ~((speeds >= max(self.speed_min, 0.0)) & (speeds <= self.speed_max))

    def check_torques(self, torques: np.ndarray) -> np.ndarray:
        """:meth:`check_torque` of many torque commands at once (N*m): the first refused raises."""
        bad = self.refused_torques(torques)
        if bad.any():
            self.check_torque(float(torques[np.argmax(bad)]))
        return torques

    def check_speeds(self, speeds: np.ndarray) -> np.ndarray:
        """:meth:`check_speed` of many speed commands at once, rad/s, as applied.

        The first refused one raises; those below the standstill speed are 0.
        """
        bad = self.refused_speeds(speeds)
        if bad.any():
            self.check_speed(float(speeds[np.argmax(bad)]))
        return np.where(speeds < self.standstill_speed, 0.0, speeds)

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
