"""What an FMU says of itself: the SI units, the ranges, the settings file in its resources.

Shared by both adapters: the units a model description defines (base-unit exponents, as FMI
2.0 and 3.0 write them alike), the ``min`` / ``max`` of every ranged variable, and the file
that carries the parameter file's values from ``gear-dynamics fmu`` to the instance.
"""

from __future__ import annotations

import json
import math
import os
from typing import Any
from xml.etree.ElementTree import Element

from gear_dynamics import __version__
from gear_dynamics.fmu.interface import Interface, interface

#: The settings file inside an FMU's resources: the parameter file's values, and the version
#: of gear_dynamics that built it.
SETTINGS_FILE = 'gear_pair_settings.json'
#: The model identifier (the class, the binary's name inside the FMU).
MODEL_IDENTIFIER = 'GearPair'

#: Unit -> its exponents of the SI base units (and factor), as FMI's ``BaseUnit`` writes them.
UNITS: dict[str, dict[str, float]] = {
    '1': {},
    's': {'s': 1},
    'm': {'m': 1},
    'm/s': {'m': 1, 's': -1},
    'm/s^2': {'m': 1, 's': -2},
    'N': {'kg': 1, 'm': 1, 's': -2},
    'N*m': {'kg': 1, 'm': 2, 's': -2},
    'N/m': {'kg': 1, 's': -2},
    'N*s/m': {'kg': 1, 's': -1},
    'kg': {'kg': 1},
    'kg*m^2': {'kg': 1, 'm': 2},
    'rad': {'rad': 1},
    'rad/s': {'rad': 1, 's': -1},
    'Hz': {'s': -1},
    'deg': {'rad': 1, 'factor': math.pi / 180.0},
    'V': {'kg': 1, 'm': 2, 's': -3, 'A': -1},
}


def units_used(iface: Interface) -> list[str]:
    """The units the variables use, in first-use order; raises KeyError for an unknown one."""
    out: list[str] = []
    for v in iface.variables:
        if v.unit and v.unit not in out:
            UNITS[v.unit]
            out.append(v.unit)
    return out


def unit_element(name: str) -> Element:
    """``<Unit name=...><BaseUnit .../></Unit>`` of a unit of :data:`UNITS`."""
    unit = Element('Unit', {'name': name})
    base = {k: (repr(v) if k == 'factor' else str(int(v))) for k, v in UNITS[name].items()}
    unit.append(Element('BaseUnit', base))
    return unit


def set_ranges(root: Element, iface: Interface) -> None:
    """Write ``min`` / ``max`` on every ranged variable of a model description (both versions).

    FMI 3.0 puts them on the ``<Float64>`` / ``<Int32>`` element; FMI 2.0 on the type element
    inside ``<ScalarVariable>``. An open bound is written as the bound (FMI has no open
    ranges); the check at the step refuses the bound itself.
    """
    by_name = iface.by_name
    for node in root.find('ModelVariables'):
        var = by_name.get(node.get('name'))
        if var is None:
            continue
        target = node if root.get('fmiVersion', '').startswith('3') else node[0]
        for attr, value in (('min', var.lo), ('max', var.hi)):
            if value is not None:
                target.set(attr, str(int(value)) if var.kind == 'int' else repr(float(value)))


def write_settings(values: dict[str, Any], folder: str, fmi: int) -> str:
    """Write the settings file of an FMU in ``folder``; returns its path.

    Checks the values first: raises ParameterError for a key of the parameter file that is out
    of range (the FMU would refuse to start).
    """
    interface(values)
    path = os.path.join(folder, SETTINGS_FILE)
    with open(path, 'w') as f:
        json.dump({'settings': values, 'version': __version__, 'fmi': fmi}, f, indent=1)
    return path


def read_settings(resources: str | None) -> tuple[dict[str, Any], str]:
    """The parameter file's values in an FMU's resources, and the version that built it.

    No resources (a tool that gives none) or no file: the defaults.
    """
    path = os.path.join(resources or '', SETTINGS_FILE)
    if not resources or not os.path.exists(path):
        return {}, __version__
    with open(path) as f:
        doc = json.load(f)
    return dict(doc['settings']), str(doc.get('version', ''))
