"""Gear-pair geometry: teeth, cone and spiral angles, the mesh frequency and the mesh direction.

MODEL.md, Geometry: the pitch cone angle delta_1 from the teeth and the shaft angle, and the
direction cosines (a1, a2, a3) of the mesh normal that project the mesh force on the bearings.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
import functools
import math

from gear_dynamics.model.validation import check_real, ParameterError

# The six bearing coordinates, in the order of the state vector.
BEARING_AXES = ('1x', '1y', '1z', '2x', '2y', '2z')


#: rad/s per rpm: the one conversion of the speeds a rig reads in rpm.
RPM = 2.0 * math.pi / 60.0
#: The speed units a user types or reads: rad/s per unit.
SPEED_UNITS = {'rad/s': 1.0, 'rpm': RPM}


def mesh_hz(z1: int, pinion_speed: float) -> float:
    """Mesh frequency f_mesh = Z1 Omega_1 / (2 pi), Hz, of a pinion with Z1 teeth at Omega_1 rad/s.

    The one formula of the gear kinematics: the real-time core, the node and the offline tools
    all ask here.
    """
    return z1 * pinion_speed / (2.0 * math.pi)


def pitch_cone_angle(z1: float, z2: float, shaft_angle: float) -> float:
    """Pinion pitch cone angle delta_1 in rad: atan2(sin S, Z2/Z1 + cos S), S in rad."""
    return math.atan2(math.sin(shaft_angle), z2 / z1 + math.cos(shaft_angle))


def mesh_direction(alpha_n: float, beta_m: float, delta1: float) -> tuple[float, float, float]:
    """Direction cosines (a1, a2, a3) of the mesh normal; angles in rad (MODEL.md, Geometry)."""
    sa, ca = math.sin(alpha_n), math.cos(alpha_n)
    sb, cb = math.sin(beta_m), math.cos(beta_m)
    sd, cd = math.sin(delta1), math.cos(delta1)
    return (sa * sd + ca * sb * cd, sa * cd - ca * sb * sd, ca * cb)


@dataclass(frozen=True)
class Geometry:
    """Gear-pair geometry shared by both parameter sets.

    Parameters
    ----------
    alpha_n_deg : float
        Normal pressure angle alpha_n, degrees, in (0, 45).
    beta_m_deg : float
        Mean spiral angle beta_m, degrees, in [0, 60].
    z1, z2 : int
        Tooth numbers Z1 (pinion) and Z2 (gear), 5 to 500.
    shaft_angle_deg : float
        Shaft angle Sigma, degrees, in (0, 180).
    """

    alpha_n_deg: float = 20.0
    beta_m_deg: float = 35.0
    z1: int = 36
    z2: int = 40
    shaft_angle_deg: float = 90.0

    def __post_init__(self) -> None:
        check_real('alpha_n_deg', self.alpha_n_deg, lo=0.0, hi=45.0, lo_open=True, hi_open=True)
        check_real('beta_m_deg', self.beta_m_deg, lo=0.0, hi=60.0)
        check_real('shaft_angle_deg', self.shaft_angle_deg, lo=0.0, hi=180.0,
                    lo_open=True, hi_open=True)
        for key in ('z1', 'z2'):
            v = getattr(self, key)
            if isinstance(v, bool) or not float(v).is_integer() or not 5 <= v <= 500:
                raise ParameterError(key, v, 'a whole number of teeth from 5 to 500')
            object.__setattr__(self, key, int(v))

    @property
    def delta1(self) -> float:
        """Pinion pitch cone angle delta_1, rad."""
        return pitch_cone_angle(self.z1, self.z2, math.radians(self.shaft_angle_deg))

    @functools.cached_property
    def directions(self) -> tuple[float, float, float]:
        """Mesh direction cosines (a1, a2, a3), dimensionless (computed once per geometry)."""
        return mesh_direction(math.radians(self.alpha_n_deg), math.radians(self.beta_m_deg),
                              self.delta1)

    @property
    def teeth(self) -> dict[str, int]:
        """Teeth per member: {'pinion': Z1, 'gear': Z2} (the members in the faults' order)."""
        return {'pinion': self.z1, 'gear': self.z2}

    @property
    def ratio(self) -> float:
        """Gear ratio Z2/Z1."""
        return self.z2 / self.z1


GEOMETRY_KEYS = tuple(f.name for f in dataclasses.fields(Geometry))

