"""The gear-pair model of MODEL.md: backlash, asymmetric mesh stiffness, TE, equilibrium.

Pure numpy functions for inspection and tests, plus :class:`PackedModel`, the flat arrays the
compiled kernels of :mod:`gear_dynamics.model.kernels` read.
"""

from __future__ import annotations

from dataclasses import dataclass
import enum

import numpy as np

from gear_dynamics.model import kernels as K
from gear_dynamics.model import tooth_kernels as TK
from gear_dynamics.model.geometry import BEARING_AXES
from gear_dynamics.model.params import DimensionlessParams

STATE_NAMES = ('x1', 'y1', 'z1', 'x2', 'y2', 'z2', 'lambda')
LAMBDA = K.Y_LAMBDA            # index of lambda in the state vector
LAMBDA_DOT = K.Y_LAMBDA_DOT    # and of its rate


class MeshPhase(enum.IntEnum):
    """Which flank is in contact: the region of lambda relative to the half backlash b."""

    COAST = -1       # lambda < -b: coast (back) flank in contact
    SEPARATED = 0    # |lambda| <= b: teeth apart
    DRIVE = 1        # lambda > b: drive flank in contact

    @classmethod
    def of(cls, lam: float, b: float) -> MeshPhase:
        """The mesh phase of a dynamic transmission error lambda (same units as b)."""
        return cls(K.region_of(float(lam), float(b)))


def backlash(lam: np.ndarray | float, b: float) -> np.ndarray:
    """Backlash function f(lambda): lambda - b above b, lambda + b below -b, 0 in between."""
    lam = np.asarray(lam, dtype=float)
    return np.where(lam > b, lam - b, np.where(lam < -b, lam + b, 0.0))


def mesh_stiffness(phase: np.ndarray | float, params: DimensionlessParams,
                   flank: MeshPhase) -> np.ndarray:
    """Dimensionless flank stiffness g_j(phi) = k_hmj + sum_r k_har_j cos(r phi + phi_hr_j).

    Parameters
    ----------
    phase : array_like
        Mesh phase phi, rad.
    params : DimensionlessParams
        The parameter set.
    flank : MeshPhase
        DRIVE (j = 1) or COAST (j = 2); SEPARATED gives 0.
    """
    phase = np.asarray(phase, dtype=float)
    if flank == MeshPhase.SEPARATED:
        return np.zeros_like(phase)
    j = 1 if flank == MeshPhase.DRIVE else 2
    g = np.full_like(phase, getattr(params, f'k_hm{j}'))
    for r, (a, ph) in enumerate(zip(getattr(params, f'k_hr{j}'), getattr(params, f'phi_hr{j}')),
                                start=1):
        g = g + a * np.cos(r * phase + ph)
    if not params.faults.healthy:
        g = g * _faults_at(phase, params, int(flank))[1]   # a crack on this flank
    return g


def _faults_at(phase: np.ndarray, params: DimensionlessParams, region: int) -> np.ndarray:
    """The faults at each phase: TE / l, crack factor, spall shift; shape (3,) + phase.shape.

    The TE is the pitch errors' and the runout's; the crack factor and the spalls' shift those
    of flank ``region``.
    """
    flat = np.ascontiguousarray(phase, dtype=float).reshape(-1)
    out = np.empty((3, flat.size))
    TK.fault_te(flat, np.full(flat.size, region, dtype=np.int64),
                params.faults.packed(params.geometry.z1, params.geometry.z2), out)
    return out.reshape((3,) + np.shape(phase))


def static_te(phase: np.ndarray | float, params: DimensionlessParams) -> np.ndarray:
    """Static transmission error e(phi)/l = sum_r F_e,r cos(r phi + phi_e,r), dimensionless.

    With tooth faults, the pitch errors' and the runout's TE is added (a spall shifts its
    flank's contact instead: :func:`flank_shift`).
    """
    phase = np.asarray(phase, dtype=float)
    e = np.zeros_like(phase)
    for r, (a, ph) in enumerate(zip(params.F_e, params.phi_e), start=1):
        e = e + a * np.cos(r * phase + ph)
    if not params.faults.healthy:
        e = e + _faults_at(phase, params, 0)[0]
    return e


def flank_shift(phase: np.ndarray | float, params: DimensionlessParams,
                flank: MeshPhase) -> np.ndarray:
    """The spalls' deviation of a flank's surface, / l: its contact is at lambda - shift = +-b.

    0 for a healthy pair, for a flank without a spall and for SEPARATED.
    """
    phase = np.asarray(phase, dtype=float)
    if params.faults.healthy or flank == MeshPhase.SEPARATED:
        return np.zeros_like(phase)
    return _faults_at(phase, params, int(flank))[2]


def rotation_te(y: np.ndarray, phase: np.ndarray | float,
                params: DimensionlessParams) -> np.ndarray:
    """The rotational part of the DTE: (rm1 theta_1x - rm2 theta_2y) / l, dimensionless.

    What two encoders measure (the bearings' translations and the static TE taken out of
    lambda_n = a1 (X2 - X1) + a2 (Y1 - Y2) + a3 (Z1 - Z2 + rm1 theta_1x - rm2 theta_2y) - e):
    ``(lambda + e/l - a1 (x2 - x1) - a2 (y1 - y2) - a3 (z1 - z2)) / a3``.

    Parameters
    ----------
    y : numpy.ndarray
        States, shape (..., 14) or (..., 7) (x1, y1, z1, x2, y2, z2, lambda first).
    phase : numpy.ndarray or float
        Mesh phase phi at those states, rad.
    params : DimensionlessParams
        The model (directions a1..a3, static TE).
    """
    a1, a2, a3 = params.directions
    y = np.asarray(y, dtype=float)
    return (y[..., LAMBDA] + static_te(phase, params) - _translation(y, params)) / a3


def rotation_te_tangent(s: np.ndarray, params: DimensionlessParams) -> np.ndarray:
    """:func:`rotation_te`'s part linear in the state, dimensionless: of a tangent ``s``.

    ``(lambda - a1 (x2 - x1) - a2 (y1 - y2) - a3 (z1 - z2)) / a3`` of s (..., 14 or 7): the
    derivative of the rotational TE along s where the static TE itself does not move.
    """
    s = np.asarray(s, dtype=float)
    return (s[..., LAMBDA] - _translation(s, params)) / params.directions[2]


def _translation(y: np.ndarray, params: DimensionlessParams) -> np.ndarray:
    """The bearings' translations' share of lambda, a1 (x2 - x1) + a2 (y1 - y2) + a3 (z1 - z2)."""
    a1, a2, a3 = params.directions
    return (a1 * (y[..., 3] - y[..., 0]) + a2 * (y[..., 1] - y[..., 4])
            + a3 * (y[..., 2] - y[..., 5]))


def mesh_load(lam: np.ndarray | float, phase: np.ndarray | float,
              params: DimensionlessParams) -> np.ndarray:
    """Elastic mesh load P = g(lambda) f(lambda), dimensionless (force / (k_hm l)).

    With spalls, each flank's contact is at lambda - shift = +-b (:func:`flank_shift`).
    """
    lam = np.asarray(lam, dtype=float)
    drive = mesh_stiffness(phase, params, MeshPhase.DRIVE)
    coast = mesh_stiffness(phase, params, MeshPhase.COAST)
    ld = lam - flank_shift(phase, params, MeshPhase.DRIVE)
    lc = lam - flank_shift(phase, params, MeshPhase.COAST)
    b = params.b
    return np.where(ld > b, drive * (ld - b), np.where(lc < -b, coast * (lc + b), 0.0))


def _series(amps: tuple[float, ...], phases: tuple[float, ...]) -> np.ndarray:
    # Rows (A cos psi, A sin psi): the kernels rebuild cos(r phi + psi) by angle addition.
    # Harmonics beyond the last non-zero amplitude cost kernel time and change nothing.
    a = np.asarray(amps, dtype=float).reshape(-1)
    ph = np.asarray(phases, dtype=float).reshape(-1)
    n = int(np.flatnonzero(a)[-1]) + 1 if np.any(a) else 0
    return np.ascontiguousarray(np.column_stack([a[:n] * np.cos(ph[:n]),
                                                 a[:n] * np.sin(ph[:n])]))


@dataclass(eq=False)
class PackedModel:
    """A parameter set packed into the flat arrays the kernels read.

    The gear set is fixed once packed; the mean load is the operating point and changes through
    :meth:`set_load`, which keeps ``params`` and the packed scalars in step.

    Attributes
    ----------
    params : DimensionlessParams
        The source parameter set, with the load applied now (``f_1m``).
    p : numpy.ndarray
        Scalars, laid out as the ``P_*`` indices of :mod:`gear_dynamics.model.kernels`.
    kh1, kh2, te, rip : numpy.ndarray
        (n, 2) harmonic series as rows (A_r cos psi_r, A_r sin psi_r): drive and coast flank
        stiffness, static TE, ripple load.
    flt : numpy.ndarray
        The tooth faults (:meth:`ToothFaults.packed`), empty for a healthy pair.
    """

    params: DimensionlessParams
    p: np.ndarray
    kh1: np.ndarray
    kh2: np.ndarray
    te: np.ndarray
    rip: np.ndarray
    flt: np.ndarray

    @classmethod
    def from_params(cls, params: DimensionlessParams) -> PackedModel:
        """Pack a dimensionless parameter set."""
        p = np.zeros(K.N_PARAMS)
        for i, axis in enumerate(BEARING_AXES):
            p[K.P_ZETA + i] = getattr(params, f'zeta_{axis}')
            p[K.P_K + i] = getattr(params, f'k_{axis}')
        p[K.P_ZETA_1H] = params.zeta_1h
        p[K.P_ZETA_2H] = params.zeta_2h
        p[K.P_K_1H] = params.k_1h
        p[K.P_K_2H] = params.k_2h
        p[K.P_ZETA_H] = params.zeta_h
        p[K.P_A1], p[K.P_A2], p[K.P_A3] = params.directions
        p[K.P_B] = params.b
        p[K.P_F_1M] = params.f_1m
        p[K.P_K_HM1] = params.k_hm1
        p[K.P_K_HM2] = params.k_hm2
        p[K.P_OMEGA_T] = params.omega_T
        return cls(params, p, _series(params.k_hr1, params.phi_hr1),
                   _series(params.k_hr2, params.phi_hr2), _series(params.F_e, params.phi_e),
                   _series(params.f_1v, (0.0,) * len(params.f_1v)),
                   params.faults.packed(params.geometry.z1, params.geometry.z2))

    @property
    def arrays(self) -> tuple[np.ndarray, ...]:
        """(p, kh1, kh2, te, rip, flt): the one argument every kernel reads the model through."""
        return self.p, self.kh1, self.kh2, self.te, self.rip, self.flt

    @property
    def load(self) -> float:
        """The mean load f_1m the kernels read (dimensionless force)."""
        return float(self.p[K.P_F_1M])

    def set_load(self, f_1m: float) -> None:
        """Apply a mean load f_1m (dimensionless; F_1m / (m_e b omega_n^2) of MODEL.md)."""
        if f_1m != self.params.f_1m:
            # The load is an operating point (its limits are the caller's torque limits), not a
            # gear-set field to validate again in every tick: copy the set, set the field.
            params = object.__new__(type(self.params))     # a shallow copy (copy.copy: 4x)
            params.__dict__.update(self.params.__dict__)
            object.__setattr__(params, 'f_1m', float(f_1m))
            self.params = params
        # Written always: a compiled segment loop writes the packed scalar itself.
        self.p[K.P_F_1M] = self.params.f_1m

    def rhs(self, tau: float, y: np.ndarray, phase: float, omega: float, region: int,
            alpha: float = 0.0) -> tuple[np.ndarray, float]:
        """Evaluate the right-hand side in a given region; returns (dy/dtau, P)."""
        dy = np.empty(K.N_STATE)
        load = K.rhs(tau, phase, omega, alpha, np.ascontiguousarray(y, dtype=float), int(region),
                     self.arrays, dy)
        return dy, load


def static_deflection(params: DimensionlessParams, f_1m: float) -> float:
    """The mesh deflection beyond the backlash under a static load f_1m (dimensionless).

    f_1m / (a3 k_hm1) on the drive flank (f_1m >= 0), f_1m / (a3 k_hm2) on the coast flank:
    lambda at rest is +-b plus this.
    """
    a3 = params.directions[2]
    return f_1m / (a3 * (params.k_hm1 if f_1m >= 0 else params.k_hm2))


def equilibrium(params: DimensionlessParams, f_1m: float | None = None) -> np.ndarray:
    """MODEL.md's default initial state: static equilibrium under the mean load, at rest.

    lambda = +-b + f_1m / (a3 k_hmj) on the loaded flank (j = 1 for f_1m >= 0), bearings deflected
    by the static mesh load, all velocities zero.

    Parameters
    ----------
    params : DimensionlessParams
        The parameter set.
    f_1m : float, optional
        Mean load to use instead of ``params.f_1m``.
    """
    f = params.f_1m if f_1m is None else f_1m
    a1, a2, a3 = params.directions
    y = np.zeros(K.N_STATE)
    y[LAMBDA] = (params.b if f >= 0 else -params.b) + static_deflection(params, f)
    load = f / a3   # P at rest balances a3 f_1m in the lambda equation
    k1, k2 = params.k_1h * load, params.k_2h * load
    y[0] = a1 * k1 / params.k_1x
    y[1] = -a2 * k1 / params.k_1y
    y[2] = -a3 * k1 / params.k_1z
    y[3] = -a1 * k2 / params.k_2x
    y[4] = a2 * k2 / params.k_2y
    y[5] = a3 * k2 / params.k_2z
    return y
