"""Every ``gear.*`` and ``faults.*`` parameter: its name, default, description, SI unit, range.

The one table both interfaces of the gear set are declared from: the node's ROS parameter
descriptors (``gear_dynamics.ros.parameters``) and the FMU's model variables
(``gear_dynamics.fmu``). The ranges are those that validate the values
(:data:`gear_dynamics.model.params.PHYSICAL_SPEC`, :class:`~gear_dynamics.model.geometry.Geometry`,
:data:`gear_dynamics.settings.params_file.FAULT_PARAMS`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from gear_dynamics.model.faults import FAULT_PREFIX, FLANKS, MEMBERS
from gear_dynamics.model.geometry import Geometry
from gear_dynamics.model.params import PHYSICAL_SPEC, PhysicalParams
from gear_dynamics.model.validation import check_real, ParameterError
from gear_dynamics.settings.params_file import CONTACT_RATIO_PARAM, FAULT_PARAMS, GEAR_PREFIX

#: The kinds of value a parameter takes.
KINDS = ('real', 'series', 'int', 'text')


@dataclass(frozen=True)
class GearParameter:
    """One parameter of the gear set as an interface declares it.

    Parameters
    ----------
    name : str
        The parameter's name, ``gear.<key>`` or ``faults.<member>.<field>``.
    default : object
        The value of the default gear set (MODEL.md's, healthy).
    description : str
        What it is (without the unit).
    unit : str
        SI unit ('' for none, '1' for a ratio).
    lo, hi : float or None
        The allowed range (None: unbounded on that side).
    lo_open, hi_open : bool
        Whether the bound itself is excluded.
    kind : str
        ``real``, ``series`` (a list of reals, one per harmonic or per tooth), ``int`` or
        ``text``.
    fixed : bool
        Set before a run only (the geometry): the node declares it read-only.
    choices : tuple of str
        The values a ``text`` parameter takes.
    """

    name: str
    default: Any
    description: str
    unit: str
    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False
    hi_open: bool = False
    kind: str = 'real'
    fixed: bool = False
    choices: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ParameterError('kind', self.kind, 'one of ' + ', '.join(KINDS))

    def check(self, value: Any, name: str | None = None) -> Any:
        """``value`` if this parameter (or one element of a series) takes it.

        Raises ParameterError naming ``name`` (default: the parameter's), the value and the
        range.
        """
        name = name or self.name
        if self.kind == 'text':
            if value not in self.choices:
                raise ParameterError(name, value, 'one of ' + ', '.join(self.choices))
            return value
        if self.kind == 'int':
            if isinstance(value, bool) or not float(value).is_integer() \
                    or not self.lo <= value <= self.hi:
                raise ParameterError(name, value, f'a whole number from {self.lo:g} to '
                                     f'{self.hi:g}')
            return int(value)
        return check_real(name, value, lo=self.lo, hi=self.hi, lo_open=self.lo_open,
                          hi_open=self.hi_open)


#: Geometry key -> (description, unit, lo, hi, lo_open, hi_open, kind).
_GEOMETRY = {
    'alpha_n_deg': ('normal pressure angle alpha_n', 'deg', 0.0, 45.0, True, True, 'real'),
    'beta_m_deg': ('mean spiral angle beta_m', 'deg', 0.0, 60.0, False, False, 'real'),
    'z1': ('number of teeth Z1 of the pinion', '1', 5, 500, False, False, 'int'),
    'z2': ('number of teeth Z2 of the gear', '1', 5, 500, False, False, 'int'),
    'shaft_angle_deg': ('shaft angle Sigma', 'deg', 0.0, 180.0, True, True, 'real'),
}


def _table() -> tuple[GearParameter, ...]:
    phys = PhysicalParams()
    out = []
    for key, spec in PHYSICAL_SPEC.items():
        default = getattr(phys, key)
        out.append(GearParameter(
            GEAR_PREFIX + key, [float(v) for v in default] if spec.series else float(default),
            spec.description, spec.unit, spec.lo, spec.hi, spec.lo_open,
            kind='series' if spec.series else 'real'))
    geo = Geometry()
    for key, (desc, unit, lo, hi, lo_open, hi_open, kind) in _GEOMETRY.items():
        out.append(GearParameter(GEAR_PREFIX + key, getattr(geo, key), 'gear geometry: ' + desc,
                                 unit, lo, hi, lo_open, hi_open, kind=kind, fixed=True))
    name, default, desc, unit, (lo, hi) = CONTACT_RATIO_PARAM
    out.append(GearParameter(name, default, desc, unit, lo, hi))
    for member in MEMBERS:
        for field, (default, desc, unit, rng) in FAULT_PARAMS.items():
            lo, hi = rng if rng is not None else (None, None)
            kind = ('series' if isinstance(default, list) else 'text' if isinstance(default, str)
                    else 'int' if isinstance(default, int) else 'real')
            out.append(GearParameter(
                f'{FAULT_PREFIX}{member}.{field}', default, f'{member}: {desc}', unit, lo, hi,
                kind=kind, choices=tuple(FLANKS) if kind == 'text' else ()))
    return tuple(out)


#: Every ``gear.*`` and ``faults.*`` parameter, in declaration order.
GEAR_PARAMETERS: tuple[GearParameter, ...] = _table()
#: The same, by name.
BY_NAME: dict[str, GearParameter] = {p.name: p for p in GEAR_PARAMETERS}
