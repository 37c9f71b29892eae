"""Parameter sets of the spiral bevel gear pair model (Li, Li & Zheng, 2010).

Two frozen dataclasses describe the same gear pair:

* :class:`DimensionlessParams` -- the dimensionless set of the reduced equations (2.9), with the
  keys of MODEL.md's table (``zeta_1x``, ``k_hm1``, ``f_1m``, ...); the integrators use it.
* :class:`PhysicalParams` -- the SI gear set (masses in kg, stiffness in N/m, torque in N*m, ...),
  with its exact conversion to the dimensionless set (:meth:`PhysicalParams.to_dimensionless`) and
  the :class:`Scaling` that turns dimensionless outputs back into metres, newtons and seconds.

Every field is validated in ``__post_init__``; a bad value raises :class:`ParameterError` naming
the key, the value and the allowed range
(:mod:`gear_dynamics.model.validation`); the geometry is :mod:`gear_dynamics.model.geometry`,
the named sets :mod:`gear_dynamics.model.presets`.
"""

from __future__ import annotations

from collections.abc import Mapping
import dataclasses
from dataclasses import dataclass, field
import functools
import math
import typing
from typing import Any

import numpy as np

from gear_dynamics.model.faults import (
    FAULT_KEYS,
    FAULT_PREFIX,
    MAX_DEVIATION,
    parse_fault,
    ToothFaults,
)
from gear_dynamics.model.geometry import BEARING_AXES, Geometry, GEOMETRY_KEYS, mesh_hz
from gear_dynamics.model.validation import check_real, check_series, FieldSpec, ParameterError

# Dimensionless bearing stiffness k_ij. The paper does not state it; 1.0 means each bearing support
# is 4x as stiff as the mean mesh (K_ij = k_ij m_i wn^2 = 8e8 N/m for the physical set), a typical
# rolling-bearing value, and puts the uncoupled bearing modes (sqrt(k_ij) = 1) inside the swept
# band just as the paper's figures show several resonances there. See README, 'Model choices'.
DEFAULT_K_BEARING = 1.0


#: Mean pinion torque of MODEL.md's physical set at the paper's light load f_1m = 0.25, N*m
#: (T_1m = f_1m rm1 b khm = 0.25 * 0.055 * 35e-6 * 2e8): the node's default operating point.
DEFAULT_TORQUE = 96.25
#: Pinion speed of the node's default operating point, rad/s (3 750 rpm: mesh 2 250 Hz).
DEFAULT_SPEED = 392.7


def _phases(key: str, phases: tuple[float, ...], n: int) -> tuple[float, ...]:
    """Broadcast a phase list to ``n`` harmonics (a single value, or one per harmonic)."""
    if len(phases) == n:
        return phases
    if len(phases) <= 1:
        return (phases[0] if phases else 0.0,) * n
    raise ParameterError(key, phases, f'one phase, or {n} (one per harmonic)')


class _FlatDict:
    """``as_dict`` for the parameter dataclasses."""

    def as_dict(self) -> dict[str, Any]:
        """All fields as a flat, JSON-friendly dict (geometry keys inlined, tuples as lists)."""
        out: dict[str, Any] = {}
        for f in dataclasses.fields(self):  # type: ignore[arg-type]
            v = getattr(self, f.name)
            if isinstance(v, Geometry):
                out.update(dataclasses.asdict(v))
            elif isinstance(v, ToothFaults):
                out.update(v.as_dict())           # nothing for a healthy pair
            elif isinstance(v, tuple):
                out[f.name] = list(v)
            else:
                out[f.name] = v
        return out

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> Any:
        """The inverse of :meth:`as_dict`: ``cls.from_dict(p.as_dict()) == p`` exactly.

        Raises ParameterError naming a key that is not one of the class's.
        """
        fields = {f.name for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
        kw: dict[str, Any] = {}
        geometry: dict[str, Any] = {}
        faults: dict[str, Any] = {}
        for key, value in d.items():
            if 'geometry' in fields and key in GEOMETRY_KEYS:
                geometry[key] = value
            elif 'faults' in fields and key.startswith(FAULT_PREFIX):
                faults[key] = value
            elif key in fields and key != 'geometry':
                kw[key] = tuple(value) if isinstance(value, list) else value
            else:
                raise ParameterError(key, value, f'a key of {cls.__name__}')
        if 'geometry' in fields:
            kw['geometry'] = Geometry(**geometry)
        if faults:
            kw['faults'] = ToothFaults.from_dict(faults)
        return cls(**kw)


@dataclass(frozen=True)
class DimensionlessParams(_FlatDict):
    """Dimensionless parameters of the reduced equations (2.9) (MODEL.md's table of keys).

    Lengths are scaled by the half backlash l = b, time by the natural frequency omega_n
    (tau = omega_n t), forces by m_e l omega_n^2.

    Parameters
    ----------
    zeta_1x, zeta_1y, zeta_1z, zeta_2x, zeta_2y, zeta_2z : float
        Bearing damping ratios zeta_ij = C_ij / (2 m_i omega_n), >= 0.
    k_1x, k_1y, k_1z, k_2x, k_2y, k_2z : float
        Bearing stiffness k_ij = K_ij / (m_i omega_n^2), > 0.
    zeta_1h, zeta_2h : float
        Mesh damping seen by each body, zeta_ih = c_h / (2 m_i omega_n), >= 0.
    k_1h, k_2h : float
        Mesh stiffness seen by each body, k_ih = k_hm / (m_i omega_n^2), >= 0.
    zeta_h : float
        Mesh damping ratio of the lambda equation, zeta_h = c_h / (2 m_e omega_n), >= 0.
    k_hm1, k_hm2 : float
        Mean mesh stiffness of the drive / coast flank, relative to k_hm, > 0.
    k_hr1, k_hr2 : tuple of float
        Harmonic amplitudes k_har_j (r = 1, 2, ...) of the flank stiffness, relative to k_hm.
    phi_hr1, phi_hr2 : tuple of float
        Phases phi_hr_j of those harmonics, rad (one value, or one per harmonic).
    f_1m : float
        Mean load f_1m = F_1m / (m_e l omega_n^2); negative loads the coast flank.
    f_1v : tuple of float
        Ripple load amplitudes f_1v,r at r * omega_T.
    omega_T : float
        Ripple load base frequency, relative to omega_n, >= 0.
    F_e : tuple of float
        Static transmission error amplitudes e_r / l (r = 1, 2, ...).
    phi_e : tuple of float
        Phases phi_e,r of the transmission error harmonics, rad.
    b : float
        Half backlash, relative to l (1 by definition of the scaling), > 0.
    geometry : Geometry
        Pressure angle, spiral angle, tooth numbers, shaft angle.
    faults : ToothFaults
        Tooth faults (:mod:`gear_dynamics.model.faults`), lengths relative to l; healthy by
        default.
    """

    zeta_1x: float = 0.01
    zeta_1y: float = 0.01
    zeta_1z: float = 0.01
    zeta_2x: float = 0.01
    zeta_2y: float = 0.01
    zeta_2z: float = 0.01
    k_1x: float = DEFAULT_K_BEARING
    k_1y: float = DEFAULT_K_BEARING
    k_1z: float = DEFAULT_K_BEARING
    k_2x: float = DEFAULT_K_BEARING
    k_2y: float = DEFAULT_K_BEARING
    k_2z: float = DEFAULT_K_BEARING
    zeta_1h: float = 0.0125
    zeta_2h: float = 0.0125
    k_1h: float = 0.25
    k_2h: float = 0.25
    zeta_h: float = 0.05
    k_hm1: float = 1.0
    k_hm2: float = 1.0
    k_hr1: tuple[float, ...] = (0.2,)
    k_hr2: tuple[float, ...] = (0.2,)
    phi_hr1: tuple[float, ...] = (0.0,)
    phi_hr2: tuple[float, ...] = (0.0,)
    f_1m: float = 0.25
    f_1v: tuple[float, ...] = ()
    omega_T: float = 0.0
    F_e: tuple[float, ...] = (0.5,)
    phi_e: tuple[float, ...] = (0.0,)
    b: float = 1.0
    geometry: Geometry = field(default_factory=Geometry)
    faults: ToothFaults = field(default_factory=ToothFaults)

    def __post_init__(self) -> None:
        for axis in BEARING_AXES:
            _set(self, f'zeta_{axis}', check_real(f'zeta_{axis}', getattr(self, f'zeta_{axis}'),
                                                   lo=0.0, hi=10.0))
            _set(self, f'k_{axis}', check_real(f'k_{axis}', getattr(self, f'k_{axis}'),
                                                lo=0.0, hi=1e8, lo_open=True))
        for key in ('zeta_1h', 'zeta_2h', 'zeta_h'):
            _set(self, key, check_real(key, getattr(self, key), lo=0.0, hi=10.0))
        for key in ('k_1h', 'k_2h'):
            _set(self, key, check_real(key, getattr(self, key), lo=0.0, hi=1e3))
        for key in ('k_hm1', 'k_hm2'):
            _set(self, key, check_real(key, getattr(self, key), lo=0.0, hi=1e3, lo_open=True))
        _set(self, 'f_1m', check_real('f_1m', self.f_1m, lo=-1e4, hi=1e4))
        _set(self, 'omega_T', check_real('omega_T', self.omega_T, lo=0.0, hi=1e3))
        _set(self, 'b', check_real('b', self.b, lo=0.0, hi=1e3, lo_open=True))
        for amp, ph in (('k_hr1', 'phi_hr1'), ('k_hr2', 'phi_hr2'), ('F_e', 'phi_e')):
            a = check_series(amp, getattr(self, amp))
            _set(self, amp, a)
            _set(self, ph, _phases(ph, check_series(ph, getattr(self, ph)), len(a)))
        _set(self, 'f_1v', check_series('f_1v', self.f_1v))
        for j in (1, 2):
            # A flank whose stiffness can go negative would pull the teeth together.
            k_hm = getattr(self, f'k_hm{j}')
            swing = sum(abs(a) for a in getattr(self, f'k_hr{j}'))
            if swing >= k_hm:
                raise ParameterError(f'k_hr{j}', getattr(self, f'k_hr{j}'),
                                     f'sum of |amplitudes| < k_hm{j} = {k_hm:g} '
                                     '(the flank stiffness must stay positive)')
        if not isinstance(self.geometry, Geometry):
            raise ParameterError('geometry', self.geometry, 'a Geometry instance')
        _check_faults(self.faults, self.geometry)

    def replace(self, **changes: Any) -> DimensionlessParams:
        """Return a copy with some keys changed (group keys ``zeta_ij``, ``k_ij`` allowed)."""
        return with_overrides(self, changes)

    @property
    def directions(self) -> tuple[float, float, float]:
        """Mesh direction cosines (a1, a2, a3)."""
        return self.geometry.directions


def _bearing_specs() -> dict[str, FieldSpec]:
    out = {}
    for a in BEARING_AXES:
        body = 'pinion' if a[0] == '1' else 'gear'
        out[f'K_{a}'] = FieldSpec(f'bearing stiffness of the {body} along {a[1].upper()}', 'N/m',
                                  0.0, 1e14, True)
        out[f'C_{a}'] = FieldSpec(f'bearing damping of the {body} along {a[1].upper()}', 'N*s/m',
                                  0.0, 1e9)
    return out


PHYSICAL_SPEC: dict[str, FieldSpec] = {
    'rm1': FieldSpec('mean pitch radius of the pinion', 'm', 0.0, 10.0, True),
    'rm2': FieldSpec('mean pitch radius of the gear', 'm', 0.0, 10.0, True),
    'm1': FieldSpec('mass of the pinion', 'kg', 0.0, 1e6, True),
    'm2': FieldSpec('mass of the gear', 'kg', 0.0, 1e6, True),
    'I1x': FieldSpec('moment of inertia of the pinion about its axis', 'kg*m^2', 0.0, 1e6, True),
    'I2y': FieldSpec('moment of inertia of the gear about its axis', 'kg*m^2', 0.0, 1e6, True),
    **_bearing_specs(),
    'khm1': FieldSpec('mean mesh stiffness of the drive flank', 'N/m', 0.0, 1e13, True),
    'khm2': FieldSpec('mean mesh stiffness of the coast flank', 'N/m', 0.0, 1e13, True),
    'khr1': FieldSpec('drive-flank stiffness harmonics, r = 1, 2, ...', 'N/m', series=True),
    'khr2': FieldSpec('coast-flank stiffness harmonics, r = 1, 2, ...', 'N/m', series=True),
    'phi_hr1': FieldSpec('phases of the drive-flank stiffness harmonics', 'rad', series=True),
    'phi_hr2': FieldSpec('phases of the coast-flank stiffness harmonics', 'rad', series=True),
    'ch': FieldSpec('mesh damping', 'N*s/m', 0.0, 1e9),
    # At least 1 nm: b is the length scale of the model, and a vanishing one (1e-308 m) turns
    # every other length into an overflow.
    'backlash_half': FieldSpec('half backlash b', 'm', 1e-9, 0.01),
    'e_r': FieldSpec('static transmission error harmonics, r = 1, 2, ...', 'm', series=True),
    'phi_e': FieldSpec('phases of the static transmission error harmonics', 'rad', series=True),
    'T1v': FieldSpec('input torque ripple amplitudes at r * omega_T', 'N*m', series=True),
    'omega_T': FieldSpec('torque ripple base frequency', 'rad/s', 0.0, 1e7),
}


@dataclass(frozen=True)
class PhysicalParams(_FlatDict):
    """The physical (SI) gear set; defaults are MODEL.md's set matching the paper's values.

    Parameters
    ----------
    rm1, rm2 : float
        Mean pitch radii of pinion and gear, m.
    m1, m2 : float
        Masses of pinion and gear, kg.
    I1x, I2y : float
        Polar moments of inertia of pinion and gear about their axes, kg*m^2.
    K_1x ... K_2z : float
        Bearing stiffness, N/m.
    C_1x ... C_2z : float
        Bearing damping, N*s/m.
    khm1, khm2 : float
        Mean mesh stiffness of the drive / coast flank, N/m.
    khr1, khr2 : tuple of float
        Mesh stiffness harmonic amplitudes (r = 1, 2, ...), N/m.
    phi_hr1, phi_hr2 : tuple of float
        Their phases, rad.
    ch : float
        Mesh damping c_h, N*s/m.
    backlash_half : float
        Half backlash b, m.
    e_r : tuple of float
        Static transmission error amplitudes (r = 1, 2, ...), m.
    phi_e : tuple of float
        Their phases, rad.
    T1v : tuple of float
        Torque ripple amplitudes at r * omega_T, N*m.
    omega_T : float
        Torque ripple base frequency, rad/s.
    khm_ref : float or None
        Reference mesh stiffness of the scaling, N/m; None means MODEL.md's (khm1 + khm2) / 2.
    geometry : Geometry
        Pressure angle, spiral angle, tooth numbers, shaft angle.
    faults : ToothFaults
        Tooth faults (:mod:`gear_dynamics.model.faults`), lengths in m; healthy by default.
    """

    rm1: float = 0.055
    rm2: float = 0.055 * 40 / 36
    m1: float = 4.0
    m2: float = 4.0
    I1x: float = 2.0 * 0.055**2
    I2y: float = 2.0 * (0.055 * 40 / 36)**2
    K_1x: float = DEFAULT_K_BEARING * 4.0 * 2e8
    K_1y: float = DEFAULT_K_BEARING * 4.0 * 2e8
    K_1z: float = DEFAULT_K_BEARING * 4.0 * 2e8
    K_2x: float = DEFAULT_K_BEARING * 4.0 * 2e8
    K_2y: float = DEFAULT_K_BEARING * 4.0 * 2e8
    K_2z: float = DEFAULT_K_BEARING * 4.0 * 2e8
    C_1x: float = 0.08 * math.sqrt(2e8)
    C_1y: float = 0.08 * math.sqrt(2e8)
    C_1z: float = 0.08 * math.sqrt(2e8)
    C_2x: float = 0.08 * math.sqrt(2e8)
    C_2y: float = 0.08 * math.sqrt(2e8)
    C_2z: float = 0.08 * math.sqrt(2e8)
    khm1: float = 2e8
    khm2: float = 2e8
    khr1: tuple[float, ...] = (0.4e8,)
    khr2: tuple[float, ...] = (0.4e8,)
    phi_hr1: tuple[float, ...] = (0.0,)
    phi_hr2: tuple[float, ...] = (0.0,)
    ch: float = 0.1 * math.sqrt(2e8)
    backlash_half: float = 35e-6
    e_r: tuple[float, ...] = (17.5e-6,)
    phi_e: tuple[float, ...] = (0.0,)
    T1v: tuple[float, ...] = ()
    omega_T: float = 0.0
    khm_ref: float | None = None
    geometry: Geometry = field(default_factory=Geometry)
    faults: ToothFaults = field(default_factory=ToothFaults)

    def __post_init__(self) -> None:
        for key, spec in PHYSICAL_SPEC.items():
            value = getattr(self, key)
            if spec.series:
                _set(self, key, check_series(key, value, lo=spec.lo))
            else:
                _set(self, key, spec.check(key, value))
        if self.khm_ref is not None:
            _set(self, 'khm_ref', check_real('khm_ref', self.khm_ref, lo=0.0, hi=1e13,
                                              lo_open=True))
        for amp, ph in (('khr1', 'phi_hr1'), ('khr2', 'phi_hr2'), ('e_r', 'phi_e')):
            _set(self, ph, _phases(ph, getattr(self, ph), len(getattr(self, amp))))
        if not isinstance(self.geometry, Geometry):
            raise ParameterError('geometry', self.geometry, 'a Geometry instance')
        _check_faults(self.faults, self.geometry)
        self.faults.check_deviations(MAX_DEVIATION)
        for j in (1, 2):
            # Checked here in SI keys, so that a refusal names what the user set.
            khm, khr = getattr(self, f'khm{j}'), getattr(self, f'khr{j}')
            if sum(abs(a) for a in khr) >= khm:
                raise ParameterError(f'khr{j}', khr, f'sum of |amplitudes| < khm{j} = {khm:g} N/m '
                                     '(the flank stiffness must stay positive)')
        self.to_dimensionless()  # any remaining cross-key check of the scaled set

    def joints(self, mesh_phase: float, pinion_speed: float,
               torque: float) -> tuple[tuple[float, float], ...]:
        """Pinion and gear as joints: the gear kinematics of the pair, rigid shafts.

        Parameters
        ----------
        mesh_phase : float
            Mesh phase phi, rad (pinion angle times Z1).
        pinion_speed : float
            Omega_1, rad/s.
        torque : float
            Mean pinion torque T_1, N*m.

        Returns
        -------
        tuple
            ((pinion, gear) angles in rad, speeds in rad/s, torques in N*m): phi / Z_i,
            Omega_1 Z1 / Z2, T_1 rm2 / rm1.
        """
        z1, z2 = self.geometry.z1, self.geometry.z2
        return ((mesh_phase / z1, mesh_phase / z2), (pinion_speed, pinion_speed * z1 / z2),
                (torque, torque * self.rm2 / self.rm1))

    def bearing_forces(self, y: np.ndarray) -> np.ndarray:
        """The force each bearing transmits to the housing, F = K x + C dx/dt per axis, N.

        Parameters
        ----------
        y : numpy.ndarray
            Dimensionless states, shape (..., 14): x1, y1, z1, x2, y2, z2 (in units of b) at
            0-5, their rates d/dtau at 7-12 (tau = omega_n t).

        Returns
        -------
        numpy.ndarray
            Shape (..., 6): pinion X, Y, Z, then gear X, Y, Z (the paper's frame), N. At
            static equilibrium the pinion's equal the mesh force on it (a1 F, -a2 F, -a3 F)
            and the gear's their opposite.
        """
        stiffness, damping = self._bearing_coefficients
        y = np.asarray(y, dtype=float)
        return stiffness * y[..., 0:6] + damping * y[..., 7:13]

    def bearing_force_rates(self, y: np.ndarray, body_acceleration: np.ndarray) -> np.ndarray:
        """Time derivatives of :meth:`bearing_forces`, dF/dt = K dx/dt + C d2x/dt2, N/s.

        Parameters
        ----------
        y : numpy.ndarray
            Dimensionless states, shape (..., 14), as :meth:`bearing_forces` takes them.
        body_acceleration : numpy.ndarray
            The bodies' translational accelerations, m/s^2, shape (..., 6)
            (:meth:`body_accelerations`).
        """
        stiffness, damping = self._bearing_coefficients
        omega_n = self.scaling.omega_n
        y = np.asarray(y, dtype=float)
        return (stiffness * omega_n * y[..., 7:13]
                + damping / (self.scaling.length * omega_n) * body_acceleration)

    @functools.cached_property
    def _bearing_coefficients(self) -> tuple[np.ndarray, np.ndarray]:
        """K l and C l omega_n per bearing axis: N per unit of the dimensionless state."""
        s = self.scaling
        return (s.length * np.array([getattr(self, f'K_{a}') for a in BEARING_AXES]),
                s.length * s.omega_n * np.array([getattr(self, f'C_{a}') for a in BEARING_AXES]))

    def body_accelerations(self, bearing_force: np.ndarray,
                           mesh_force: np.ndarray) -> np.ndarray:
        """Translational accelerations of the pinion and the gear, m/s^2 (shape (..., 6)).

        Newton on each body: m1 a1 = (a1 F, -a2 F, -a3 F) - F_b1 and m2 a2 = -(...) - F_b2,
        with F the normal mesh force (N, shape (...)) and F_b :meth:`bearing_forces`.
        """
        per_newton, inverse_mass = self._newton_coefficients
        return (np.asarray(mesh_force, dtype=float)[..., None] * per_newton
                - np.asarray(bearing_force, dtype=float) * inverse_mass)

    @functools.cached_property
    def _newton_coefficients(self) -> tuple[np.ndarray, np.ndarray]:
        """Per body axis: the mesh force's share over the mass (1/kg), and 1/mass (1/kg)."""
        d1, d2, d3 = self.geometry.directions
        inverse_mass = 1.0 / np.repeat([self.m1, self.m2], 3)
        return np.array([d1, -d2, -d3, -d1, d2, d3]) * inverse_mass, inverse_mass

    @property
    def scaling(self) -> Scaling:
        """The scales that connect this set to its dimensionless form."""
        me = self.I1x * self.I2y / (self.I1x * self.rm2**2 + self.I2y * self.rm1**2)
        khm = self.khm_ref if self.khm_ref is not None else 0.5 * (self.khm1 + self.khm2)
        return Scaling(m_e=me, k_hm=khm, length=self.backlash_half, rm1=self.rm1, rm2=self.rm2,
                       z1=self.geometry.z1, c_h=self.ch)

    def to_dimensionless(self, torque: float = 0.0,
                         scaling: Scaling | None = None) -> DimensionlessParams:
        """Exact conversion to the dimensionless set (MODEL.md, Scaling).

        Parameters
        ----------
        torque : float
            Mean pinion torque T_1m of the operating point, N*m (negative loads the coast
            flank); it becomes ``f_1m``. The load is an input, not part of the gear set.
        scaling : Scaling, optional
            Scales to use instead of the set's own (:attr:`scaling`): another set's, with the
            same m_e, so that a stiffness or the backlash moves only its own dimensionless
            value (b = backlash_half / l is then not 1). The sensitivities hold the scales
            (:mod:`gear_dynamics.model.sensitivity`).
        """
        own = self.scaling
        s = own if scaling is None else scaling
        if scaling is not None and not math.isclose(s.m_e, own.m_e, rel_tol=1e-12):
            raise ParameterError('scaling.m_e', s.m_e, f"the set's own m_e {own.m_e:.9g} kg "
                                 '(the dimensionless equations assume it)')
        wn = s.omega_n
        kw = {}
        for axis in BEARING_AXES:
            m = self.m1 if axis[0] == '1' else self.m2
            kw[f'k_{axis}'] = getattr(self, f'K_{axis}') / (m * wn**2)
            kw[f'zeta_{axis}'] = getattr(self, f'C_{axis}') / (2.0 * m * wn)
        f_scale = s.force
        return DimensionlessParams(
            **kw,
            zeta_1h=self.ch / (2.0 * self.m1 * wn), zeta_2h=self.ch / (2.0 * self.m2 * wn),
            k_1h=s.k_hm / (self.m1 * wn**2), k_2h=s.k_hm / (self.m2 * wn**2),
            zeta_h=self.ch / (2.0 * s.m_e * wn),
            k_hm1=self.khm1 / s.k_hm, k_hm2=self.khm2 / s.k_hm,
            k_hr1=tuple(a / s.k_hm for a in self.khr1), k_hr2=tuple(a / s.k_hm for a in self.khr2),
            phi_hr1=self.phi_hr1, phi_hr2=self.phi_hr2,
            f_1m=check_real('torque', torque, lo=-1e7, hi=1e7) / self.rm1 / f_scale,
            f_1v=tuple(t / self.rm1 / f_scale for t in self.T1v),
            omega_T=self.omega_T / wn,
            F_e=tuple(e / s.length for e in self.e_r), phi_e=self.phi_e,
            b=1.0 if scaling is None else self.backlash_half / s.length, geometry=self.geometry,
            faults=self.faults.scaled(1.0 / s.length),
        )

    @classmethod
    def from_dimensionless(cls, d: DimensionlessParams, *, omega_n: float, m_e: float = 1.0,
                           backlash_half: float = 35e-6, rm1: float = 0.055) -> PhysicalParams:
        """Build the SI set that has the dimensionless form ``d`` (the inverse of the scaling).

        Parameters
        ----------
        d : DimensionlessParams
            The dimensionless set; ``k_1h``, ``k_2h``, ``zeta_1h``, ``zeta_2h`` and ``zeta_h``
            must be those of one pair of bodies (k_ih = m_e/m_i, zeta_ih = zeta_h m_e/m_i).
        omega_n : float
            Natural frequency sqrt(k_hm/m_e), rad/s.
        m_e : float
            Equivalent mass of the mesh, kg.
        backlash_half : float
            Half backlash b, m (the length scale).
        rm1 : float
            Pinion mean radius, m; the gear's follows from the tooth ratio.

        Notes
        -----
        The load ``d.f_1m`` is an operating point, not part of the gear set:
        ``phys.scaling.torque(d.f_1m)`` is its pinion torque, and
        ``phys.to_dimensionless(torque)`` gives ``d`` back.
        """
        omega_n = check_real('omega_n', omega_n, lo=0.0, lo_open=True)
        m_e = check_real('m_e', m_e, lo=0.0, lo_open=True)
        if d.k_1h <= 0 or d.k_2h <= 0:
            raise ParameterError('k_1h', (d.k_1h, d.k_2h), '> 0 for a physical gear set')
        m1, m2 = m_e / d.k_1h, m_e / d.k_2h
        for key, zi, mi in (('zeta_1h', d.zeta_1h, m1), ('zeta_2h', d.zeta_2h, m2)):
            implied = d.zeta_h * m_e / mi
            if not math.isclose(zi, implied, rel_tol=1e-9, abs_tol=1e-15):
                raise ParameterError(key, zi, f'{implied:.6g} (= zeta_h m_e/m_i) for one mesh '
                                     'damper c_h shared by both bodies')
        rm2 = rm1 * d.geometry.ratio
        khm = m_e * omega_n**2
        kw = {}
        for axis in BEARING_AXES:
            m = m1 if axis[0] == '1' else m2
            kw[f'K_{axis}'] = getattr(d, f'k_{axis}') * m * omega_n**2
            kw[f'C_{axis}'] = getattr(d, f'zeta_{axis}') * 2.0 * m * omega_n
        force = m_e * backlash_half * omega_n**2
        return cls(
            rm1=rm1, rm2=rm2, m1=m1, m2=m2, I1x=2.0 * m_e * rm1**2, I2y=2.0 * m_e * rm2**2,
            **kw, khm1=d.k_hm1 * khm, khm2=d.k_hm2 * khm,
            khr1=tuple(a * khm for a in d.k_hr1), khr2=tuple(a * khm for a in d.k_hr2),
            phi_hr1=d.phi_hr1, phi_hr2=d.phi_hr2, ch=d.zeta_h * 2.0 * m_e * omega_n,
            backlash_half=backlash_half * d.b,
            e_r=tuple(e * backlash_half for e in d.F_e), phi_e=d.phi_e,
            T1v=tuple(f * force * rm1 for f in d.f_1v),
            omega_T=d.omega_T * omega_n, khm_ref=khm, geometry=d.geometry,
            faults=d.faults.scaled(backlash_half),
        )

    def replace(self, **changes: Any) -> PhysicalParams:
        """Return a copy with some fields changed (validated again)."""
        return dataclasses.replace(self, **changes)


@dataclass(frozen=True)
class Scaling:
    """Scales between the dimensionless model and SI units.

    Parameters
    ----------
    m_e : float
        Equivalent mass m_e = I1x I2y / (I1x rm2^2 + I2y rm1^2), kg.
    k_hm : float
        Reference mesh stiffness, N/m.
    length : float
        Length scale l = b (half backlash), m.
    rm1, rm2 : float
        Mean radii, m.
    z1 : int
        Pinion tooth number (mesh frequency = Z1 * pinion speed).
    c_h : float
        Mesh damping, N*s/m.
    """

    m_e: float
    k_hm: float
    length: float
    rm1: float
    rm2: float
    z1: int
    c_h: float = 0.0

    @property
    def omega_n(self) -> float:
        """Natural frequency omega_n = sqrt(k_hm / m_e), rad/s."""
        return math.sqrt(self.k_hm / self.m_e)

    @property
    def force(self) -> float:
        """Force scale m_e l omega_n^2 = k_hm l, N."""
        return self.k_hm * self.length

    def omega_h(self, pinion_speed: float) -> float:
        """Dimensionless mesh frequency omega_h = Z1 Omega_1 / omega_n for a speed in rad/s."""
        return self.z1 * pinion_speed / self.omega_n

    def pinion_speed(self, omega_h: float) -> float:
        """Pinion speed in rad/s for a dimensionless mesh frequency."""
        return omega_h * self.omega_n / self.z1

    def mesh_hz(self, pinion_speed: float) -> float:
        """Mesh frequency f_mesh = Z1 Omega_1 / (2 pi), Hz, for a pinion speed in rad/s."""
        return mesh_hz(self.z1, pinion_speed)

    def f_1m(self, torque: float) -> float:
        """Dimensionless mean load for a pinion torque in N*m."""
        return torque / self.rm1 / self.force

    def torque(self, f_1m: float) -> float:
        """Pinion torque in N*m for a dimensionless mean load."""
        return f_1m * self.force * self.rm1


def _set(obj: Any, key: str, value: Any) -> None:
    object.__setattr__(obj, key, value)


def _check_faults(faults: Any, geometry: Geometry) -> None:
    if not isinstance(faults, ToothFaults):
        raise ParameterError('faults', faults, 'a ToothFaults instance')
    faults.check_teeth(geometry.z1, geometry.z2)


# --------------------------------------------------------------------------- overrides and presets

_SERIES_KEYS = frozenset(name for name, hint in typing.get_type_hints(DimensionlessParams).items()
                         if typing.get_origin(hint) is tuple)
_SCALAR_KEYS = frozenset(f.name for f in dataclasses.fields(DimensionlessParams)
                         if f.name not in ('geometry', 'faults')) - _SERIES_KEYS
GROUP_KEYS = {
    'zeta_ij': tuple(f'zeta_{a}' for a in BEARING_AXES),
    'k_ij': tuple(f'k_{a}' for a in BEARING_AXES),
}
ALL_KEYS = tuple(sorted(_SCALAR_KEYS | _SERIES_KEYS | set(GROUP_KEYS) | set(GEOMETRY_KEYS)
                        | set(FAULT_KEYS)))


def parse_value(key: str, text: str) -> Any:
    """Parse the text of ``--set KEY=VALUE``: a number, or a comma list for harmonic series."""
    base = key
    if base not in ALL_KEYS:
        raise ParameterError(key, text, 'one of the keys ' + ', '.join(ALL_KEYS))
    if base in FAULT_KEYS:
        return parse_fault(key, text)
    try:
        if base in _SERIES_KEYS:
            text = text.strip()
            return tuple(float(t) for t in text.split(',')) if text else ()
        return float(text)
    except ValueError:
        kind = 'a comma list of numbers' if base in _SERIES_KEYS else 'a number'
        raise ParameterError(key, text, kind) from None


def with_overrides(base: DimensionlessParams,
                   overrides: Mapping[str, Any]) -> DimensionlessParams:
    """Return ``base`` with keys changed; group keys (``zeta_ij``, ``k_ij``) set all six.

    Values may be numbers or the text of ``--set`` (parsed with :func:`parse_value`).
    """
    changes: dict[str, Any] = {}
    geo: dict[str, Any] = {}
    faults: dict[str, Any] = {}
    for key, value in overrides.items():
        if isinstance(value, str):
            value = parse_value(key, value)
        elif key not in ALL_KEYS:
            raise ParameterError(key, value, 'one of the keys ' + ', '.join(ALL_KEYS))
        if key in GROUP_KEYS:
            for k in GROUP_KEYS[key]:
                changes[k] = value
        elif key in GEOMETRY_KEYS:
            geo[key] = value
        elif key in FAULT_KEYS:
            faults[key] = value
        else:
            changes[key] = value
    # Phases are broadcast against the new amplitude count, not the old one.
    for amp, ph in (('k_hr1', 'phi_hr1'), ('k_hr2', 'phi_hr2'), ('F_e', 'phi_e')):
        if amp in changes and ph not in changes:
            old = getattr(base, ph)
            changes[ph] = old[:1] if len(set(old)) <= 1 else old
    if geo:
        changes['geometry'] = dataclasses.replace(base.geometry, **geo)
    if faults:
        changes['faults'] = base.faults.replace(faults)
    return dataclasses.replace(base, **changes)
