"""The FMU's model variables: its inputs, outputs and parameters, with SI units and ranges.

One table for both FMI versions and for the unit that steps the twin
(:class:`gear_dynamics.fmu.unit.CoSimulationUnit`). The parameters are every ``gear.*`` and
``faults.*`` key of :data:`gear_dynamics.settings.gear_parameters.GEAR_PARAMETERS`, with the
description, unit and range that validate them; a list (a harmonic series, the pitch errors)
is one scalar variable per element, ``gear.khr1[1]``, ``gear.khr1[2]``, ... (FMI 2.0 has no
arrays), as many as the parameter file given to ``gear-dynamics fmu`` has (at least one).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from gear_dynamics.model.faults import MEMBERS
from gear_dynamics.model.params import PhysicalParams
from gear_dynamics.settings.gear_parameters import GEAR_PARAMETERS, GearParameter
from gear_dynamics.settings.params_file import (
    accelerometer_channels,
    fault_values,
    gear_set,
    gear_values,
    operating_speed,
    operating_torque,
    realtime_config,
)

#: The DTE's mesh orders given as outputs, ``dte_order[1]`` .. ``dte_order[DTE_ORDERS]``.
DTE_ORDERS = 5
#: The bearing force outputs, in :meth:`PhysicalParams.bearing_forces` order.
BEARING_OUTPUTS = tuple(f'bearing_force.{m}.{a}' for m in MEMBERS for a in 'xyz')


@dataclass(frozen=True)
class Variable:
    """One model variable of the FMU.

    Parameters
    ----------
    name : str
        Its name in the model description.
    kind : str
        ``real``, ``int``, ``bool`` or ``text``.
    causality : str
        ``parameter``, ``input`` or ``output``.
    variability : str
        ``fixed`` or ``tunable`` (parameters), ``continuous`` or ``discrete``.
    description : str
        What it is.
    unit : str
        SI unit ('' for none).
    start : object
        Start value (parameters and inputs: from the parameter file).
    lo, hi : float or None
        The allowed range, for the model description's ``min`` / ``max``.
    parameter : GearParameter or None
        The gear-set parameter it sets (a parameter's own range and check).
    """

    name: str
    kind: str
    causality: str
    variability: str
    description: str
    unit: str = ''
    start: Any = None
    lo: float | None = None
    hi: float | None = None
    parameter: GearParameter | None = None


#: The inputs: (name, description, unit); their start values are the file's operating point.
INPUTS = (
    ('pinion_speed', 'drive speed: the pinion speed imposed on the pair (the rotation is '
     'kinematic in the model: a speed, not a torque, drives it)', 'rad/s'),
    ('pinion_torque', 'load: the mean pinion torque the mesh carries (negative loads the coast '
     'flank; the gear carries it times rm2 / rm1)', 'N*m'),
)

#: The real outputs besides the bearing forces, the accelerometers and the orders.
REAL_OUTPUTS = (
    ('dte', 'dynamic transmission error lambda_n at the last sample', 'm'),
    ('dte_rate', 'its time derivative', 'm/s'),
    ('mesh_force', 'normal mesh force F_n (positive: drive flank)', 'N'),
    ('mesh_torque', 'moment of the mesh force about the pinion axis (the torque the pair takes '
     'from the drive)', 'N*m'),
    ('rotation_te', 'the transmission error two encoders measure, rm1 theta_1x - rm2 theta_2y',
     'm'),
    ('mesh_phase', 'mesh phase phi (pinion angle times Z1)', 'rad'),
    ('dte_peak_to_peak', 'peak-to-peak DTE A over the impact window', 'm'),
    ('mesh_frequency', 'mesh frequency', 'Hz'),
    ('applied_speed', 'the pinion speed the model runs at (after the slew limit)', 'rad/s'),
    ('applied_torque', 'the pinion torque the model carries (after the slew limit)', 'N*m'),
)

#: The integer outputs.
INT_OUTPUTS = (
    ('contact', 'which flank is in contact at the last sample: 1 drive, 0 apart, -1 coast '
     '(MeshPhase)'),
    ('impact_state', 'impact regime over the impact window: 0 none, 1 single-sided, '
     '2 double-sided (the impact_state topic)'),
    ('orders_defined', 'how many of the dte_order outputs are defined (orders above a quarter '
     'of the sample rate are not; 0 before a whole mesh period is in the window)'),
    ('resets', 'restarts from the static equilibrium after a non-finite or runaway state'),
)


def _series_slots(value: Any) -> int:
    return max(1, len(value))


def slot_name(name: str, i: int) -> str:
    """The variable of element ``i`` (0-based) of a list parameter: ``name[i + 1]``."""
    return f'{name}[{i + 1}]'


@dataclass(frozen=True)
class Interface:
    """Every variable of one FMU, and the parameter file values it was built from.

    Build it with :func:`interface`.
    """

    variables: tuple[Variable, ...]
    settings: Mapping[str, Any]
    channels: tuple[Any, ...]
    seed: int

    @property
    def by_name(self) -> dict[str, Variable]:
        """The variables by name."""
        return {v.name: v for v in self.variables}

    def of(self, causality: str) -> tuple[Variable, ...]:
        """The variables of one causality, in declaration order."""
        return tuple(v for v in self.variables if v.causality == causality)

    @property
    def start_values(self) -> dict[str, Any]:
        """The start values of the parameters and inputs."""
        return {v.name: v.start for v in self.variables if v.causality != 'output'}

    def gear_values(self, values: Mapping[str, Any]) -> dict[str, Any]:
        """The ``gear.*`` / ``faults.*`` parameter-file values of these variable values.

        Each value is checked against its parameter's range first; raises ParameterError
        naming the variable (``gear.khr1[2]``), the value and the range.
        """
        out: dict[str, Any] = {}
        for p in GEAR_PARAMETERS:
            if p.kind == 'series':
                n = sum(1 for v in self.variables if v.parameter is p)
                out[p.name] = [p.check(values[slot_name(p.name, i)], slot_name(p.name, i))
                               for i in range(n)]
            else:
                out[p.name] = p.check(values[p.name])
        return out


def _limits(p: GearParameter) -> tuple[float | None, float | None]:
    if p.kind in ('text', 'series'):
        return None, None
    return p.lo, p.hi


def interface(settings: Mapping[str, Any]) -> Interface:
    """The FMU's variables for a parameter file's flat values (:func:`params_file.load`).

    Start values come from the file (its gear set, faults and operating point); the outputs
    include one ``accel.<name>`` per accelerometer channel it declares. Raises ParameterError
    naming a ``gear.*``, ``faults.*`` or ``accelerometers.*`` key of the file that is out of
    range.
    """
    phys: PhysicalParams = gear_set(dict(settings))
    start = {**gear_values(phys), **fault_values(phys)}
    channels, seed = accelerometer_channels(settings)
    out: list[Variable] = []
    speed, torque = operating_speed(settings), operating_torque(settings)
    cfg = realtime_config(settings)
    ranges = ((cfg.speed_min, cfg.speed_max), (-cfg.torque_limit, cfg.torque_limit))
    for (name, desc, unit), value, (lo, hi) in zip(INPUTS, (speed, torque), ranges):
        out.append(Variable(name, 'real', 'input', 'continuous', desc, unit, float(value),
                            lo, hi))
    for p in GEAR_PARAMETERS:
        variability = 'fixed' if p.fixed else 'tunable'
        value = start[p.name]
        if p.kind == 'series':
            value = list(value) or [0.0]
            for i in range(_series_slots(value)):
                out.append(Variable(slot_name(p.name, i), 'real', 'parameter', variability,
                                    f'{p.description} (element {i + 1})', p.unit,
                                    float(value[i]), parameter=p))
            continue
        kind = {'real': 'real', 'int': 'int', 'text': 'text'}[p.kind]
        desc = p.description + (f" ({', '.join(p.choices)})" if p.choices else '')
        lo, hi = _limits(p)
        out.append(Variable(p.name, kind, 'parameter', variability, desc,
                            '' if p.unit == '1' and kind == 'int' else p.unit,
                            value, lo, hi, parameter=p))
    for name, desc, unit in REAL_OUTPUTS:
        out.append(Variable(name, 'real', 'output', 'continuous', desc, unit))
    for name in BEARING_OUTPUTS:
        _, member, axis = name.split('.')
        out.append(Variable(name, 'real', 'output', 'continuous',
                            f'force the {member} bearing transmits to the housing along '
                            f'{axis.upper()} (K x + C dx/dt)', 'N'))
    for ch in channels:
        volts = ch.sensitivity > 0.0
        out.append(Variable(f'accel.{ch.name}', 'real', 'output', 'continuous',
                            f'accelerometer {ch.name} on the {ch.bearing} bearing housing'
                            + (' (sensor output)' if volts else ''),
                            'V' if volts else 'm/s^2'))
    for k in range(1, DTE_ORDERS + 1):
        out.append(Variable(f'dte_order[{k}]', 'real', 'output', 'discrete',
                            f'amplitude of mesh order {k} of the DTE over the impact window '
                            '(0 where orders_defined < k)', 'm'))
    for name, desc in INT_OUTPUTS:
        out.append(Variable(name, 'int', 'output', 'discrete', desc))
    return Interface(tuple(out), dict(settings), tuple(channels), seed)
