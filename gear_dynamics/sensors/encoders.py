"""Shaft encoders and a tachometer: the angles a rig measures, with their vibration.

The reduced model integrates the relative rotation only (``rotation_te`` = rm1 theta_1x -
rm2 theta_2y, the transmission error two encoders measure); the common rotation of both
shafts is its rigid-body mode. With the constant torques of the 8-DOF equations (T2 = T1
rm2/rm1) that mode is free: the torsional equations give I1 theta_1'' / rm1 + I2 theta_2'' /
rm2 = 0, so the vibratory rotations split as

    d_theta_1 =  q rm1 I2 / (rm1^2 I2 + rm2^2 I1),
    d_theta_2 = -q rm2 I1 / (rm1^2 I2 + rm2^2 I1),      q = rm1 theta_1x - rm2 theta_2y,

on top of the rigid angles phi / Z1 and phi / Z2 (phi the mesh phase). Each shaft's angle
increases in its own direction of rotation (as ``joint_states``), so that rm1 theta_1 -
rm2 theta_2 of the two encoders is ``rotation_te`` again (rm1 / Z1 = rm2 / Z2: the rigid parts
cancel).

A tachometer gives N pulses per revolution of one shaft: pulse k when that shaft's angle
(with its vibration) passes 2 pi k / N, its time interpolated linearly between the full-rate
samples around it (the angle changes by omega / f_s per sample and curves by the vibration
only: at 20 kHz the times are within 16 ns of a four times finer grid's, measured in
``test/test_encoders.py``; a rig's tachometer sampled at 66.7 kHz resolves 15 us).
"""

from __future__ import annotations

from dataclasses import dataclass
import math
from typing import Any

import numpy as np

from gear_dynamics.model.validation import ParameterError
from gear_dynamics.sensors.kernels import pulse_crossings

#: The shafts, as ``joint_states`` names them.
SHAFTS = ('pinion', 'gear')
#: Most pulses per revolution of a tachometer (a fine encoder's line count).
MAX_PULSES_PER_REV = 100_000
#: Most pulses one batch can give (a second's batch at 10 kHz of pulses is 1e4): beyond it the
#: shaft angle is a runaway state's, not a shaft's, and the batch gives none.
MAX_PULSES_PER_BATCH = 10_000_000


def shaft_angles(phys: Any, mesh_phase: np.ndarray,
                 rotation_te: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pinion and gear angles with their vibratory rotation, rad.

    Parameters
    ----------
    phys : PhysicalParams
        The gear set (Z1, Z2, rm1, rm2 in m, I1x, I2y in kg m^2).
    mesh_phase : numpy.ndarray
        The mesh phase phi, rad.
    rotation_te : numpy.ndarray
        rm1 theta_1x - rm2 theta_2y, m (``Batch.rotation_te``).
    """
    geo = phys.geometry
    den = phys.rm1 ** 2 * phys.I2y + phys.rm2 ** 2 * phys.I1x
    q = np.asarray(rotation_te, dtype=float)
    phi = np.asarray(mesh_phase, dtype=float)
    return (phi / geo.z1 + q * (phys.rm1 * phys.I2y / den),
            phi / geo.z2 - q * (phys.rm2 * phys.I1x / den))


@dataclass(frozen=True)
class TachometerSpec:
    """A tachometer: ``pulses_per_rev`` pulses per revolution of ``shaft``.

    Parameters
    ----------
    shaft : str
        ``pinion`` or ``gear``.
    pulses_per_rev : int
        Pulses per revolution, 1 .. :data:`MAX_PULSES_PER_REV`.
    """

    shaft: str = 'pinion'
    pulses_per_rev: int = 10

    def __post_init__(self) -> None:
        if self.shaft not in SHAFTS:
            raise ParameterError('tachometer.shaft', self.shaft, ' or '.join(SHAFTS))
        n = self.pulses_per_rev
        if isinstance(n, bool) or not isinstance(n, int) or not 1 <= n <= MAX_PULSES_PER_REV:
            raise ParameterError('tachometer.pulses_per_rev', n,
                                 f'an integer from 1 to {MAX_PULSES_PER_REV}')

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready."""
        return {'shaft': self.shaft, 'pulses_per_rev': self.pulses_per_rev}


#: The node's default tachometer: 10 pulses per pinion revolution (the PHM 2009 rig's).
DEFAULT_TACHOMETER = TachometerSpec()


class Tachometer:
    """The pulses of one tachometer, batch by batch on the full-rate grid.

    Keeps the last sample of a batch so that a pulse between two batches is found; a batch
    that does not follow the last one on the grid (skipped samples) starts afresh.
    """

    def __init__(self, spec: TachometerSpec, phys: Any) -> None:
        self.spec = spec
        self.phys = phys
        self._last: tuple[int, int, float] | None = None     # index, ns, angle

    def pulses(self, batch: Any) -> tuple[np.ndarray, np.ndarray]:
        """The pulses in a batch: their times (int ns) and numbers k (angle 2 pi k / N).

        ``batch``: a :class:`gear_dynamics.realtime.Batch` (``index``, ``t_ns``,
        ``mesh_phase``, ``rotation_te``).
        """
        if batch.index.size == 0:
            return np.empty(0, np.int64), np.empty(0, np.int64)
        angles = shaft_angles(self.phys, batch.mesh_phase, batch.rotation_te)
        return self.pulses_at(batch.index, batch.t_ns, angles[SHAFTS.index(self.spec.shaft)])

    def pulses_at(self, index: np.ndarray, t_ns: np.ndarray,
                  angle: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The pulses of a shaft angle (rad) at samples ``index`` / ``t_ns`` (ns)."""
        per_rad = self.spec.pulses_per_rev / (2.0 * math.pi)
        t = np.asarray(t_ns, dtype=np.int64)
        a = np.asarray(angle, dtype=float)
        last = self._last
        if last is not None and int(index[0]) == last[0] + 1:
            t = np.concatenate([[last[1]], t])
            a = np.concatenate([[last[2]], a])
        self._last = (int(index[-1]), int(t[-1]), float(a[-1]))
        if a.size < 2:
            return np.empty(0, np.int64), np.empty(0, np.int64)
        # At most one pulse per level between the lowest and highest count, per sample pair.
        turned = float(np.abs(np.diff(a)).sum()) * per_rad
        if not turned <= MAX_PULSES_PER_BATCH or not float(np.abs(a).max()) * per_rad < 2.0**52:
            # A state running away within its batch (a shaft angle of 1e110 rad was seen
            # before the model's health check caught it): no pulse to count, and no
            # allocation of that size. NaN lands here too. Beyond 2^52 pulses a count is no
            # longer an exact float (k + 1 == k): the compiled loop would never end its level
            # and write past its buffer (a segfault in an input storm, with small steps).
            return np.empty(0, np.int64), np.empty(0, np.int64)
        # One pulse per level crossed, and one more per sample pair for the rounding of the
        # products (a floor of each end).
        cap = int(turned) + 2 * a.size
        out_t, out_k = np.empty(cap, np.int64), np.empty(cap, np.int64)
        n = pulse_crossings(np.ascontiguousarray(t), np.ascontiguousarray(a), per_rad, out_t,
                            out_k)
        return out_t[:n], out_k[:n]
