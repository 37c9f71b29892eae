"""The fit keys: what can be fitted, in which unit, and a gear set with fitted values in.

Shared by the offline fit (``calibrate``) and the tracker (``track``, live and offline).

``gear.*`` names, series entries (``e_r[0]``) and the compared channel's housing modes.
"""

from __future__ import annotations

from collections.abc import Sequence
import dataclasses
import re

from gear_dynamics.model.params import PHYSICAL_SPEC, PhysicalParams
from gear_dynamics.model.validation import ParameterError
from gear_dynamics.sensors import Accelerometer, HousingMode
from gear_dynamics.settings.params_file import GEAR_PREFIX

_SERIES_KEY = re.compile(r'^([A-Za-z_0-9]+)\[(\d+)\]$')


#: Fit keys of the compared accelerometer channel's housing modes: ``housing.gain[0]`` is the
#: modal gain of its first mode ((m/s^2)/N), ``housing.frequency[k]`` (Hz) and
#: ``housing.damping[k]`` the others (``--signal accel:NAME`` only).
HOUSING_PREFIX = 'housing.'


_HOUSING_KEY = re.compile(r'^housing\.(frequency|damping|gain)\[(\d+)\]$')


#: The unit of each housing field.
HOUSING_UNITS = {'frequency': 'Hz', 'damping': '1', 'gain': '(m/s^2)/N'}


def display_key(key: str) -> str:
    """A fit key as the user writes it: ``gear.khm1``, ``housing.frequency[0]``."""
    return key if key.startswith(HOUSING_PREFIX) else GEAR_PREFIX + key


def key_unit(key: str) -> str:
    """The SI unit of a fit key's value."""
    m = _HOUSING_KEY.match(key)
    if m:
        return HOUSING_UNITS[m.group(1)]
    return PHYSICAL_SPEC[key.split('[')[0]].unit


def fit_keys(text: str | Sequence[str]) -> list[str]:
    """Core keys of the parameters to fit, from ``gear.khm1,gear.ch,e_r[0]`` (``gear.`` optional).

    A scalar key of :class:`PhysicalParams` or one harmonic of a series (``khr1[0]``); raises
    ParameterError naming the key otherwise. Phases and the geometry are not fitted.
    """
    items = text.split(',') if isinstance(text, str) else list(text)
    out = []
    for raw in items:
        key = raw.strip().removeprefix(GEAR_PREFIX)
        if key.startswith(HOUSING_PREFIX):
            if not _HOUSING_KEY.match(key):
                raise ParameterError('--fit', raw.strip(), 'housing.frequency[k], '
                                     'housing.damping[k] or housing.gain[k]: mode k of the '
                                     'compared accelerometer channel')
            if key in out:
                raise ParameterError('--fit', raw.strip(), 'each parameter once')
            out.append(key)
            continue
        m = _SERIES_KEY.match(key)
        base = m.group(1) if m else key
        spec = PHYSICAL_SPEC.get(base)
        if spec is None or base.startswith('phi_') or base == 'omega_T' or \
                (spec.series and not m) or (m and not spec.series):
            scalars = [k for k, s in PHYSICAL_SPEC.items() if not s.series and k != 'omega_T']
            raise ParameterError('--fit', raw.strip(), 'a positive gear parameter: one of '
                                 + ', '.join(scalars) + ', or a harmonic khr1[0], e_r[0], ...')
        if key in out:
            raise ParameterError('--fit', raw.strip(), 'each parameter once')
        out.append(key)
    if not out:
        raise ParameterError('--fit', text, 'at least one parameter')
    return out


def value_of(phys: PhysicalParams, key: str, sensor: Accelerometer | None = None) -> float:
    """The value of a fit key in a gear set, or in the channel ``sensor``'s modes (SI)."""
    h = _HOUSING_KEY.match(key)
    if h:
        i = int(h.group(2))
        if sensor is None or i >= len(sensor.modes):
            raise ParameterError('--fit', key, 'a mode of the compared accelerometer channel ('
                                 + (f'{sensor.name} has {len(sensor.modes)}' if sensor else
                                    'none: --signal accel:NAME') + ')')
        return float(getattr(sensor.modes[i], h.group(1)))
    m = _SERIES_KEY.match(key)
    if m:
        series = getattr(phys, m.group(1))
        i = int(m.group(2))
        return float(series[i]) if i < len(series) else 0.0
    return float(getattr(phys, key))


def with_values(phys: PhysicalParams, keys: Sequence[str],
                values: Sequence[float]) -> PhysicalParams:
    """The gear set with ``keys`` set to ``values`` (SI; validated); housing keys are not its."""
    d = phys.as_dict()
    for key, v in zip(keys, values):
        if key.startswith(HOUSING_PREFIX):
            continue
        m = _SERIES_KEY.match(key)
        if m:
            series = list(d[m.group(1)])
            i = int(m.group(2))
            series += [0.0] * (i + 1 - len(series))
            series[i] = float(v)
            d[m.group(1)] = series
        else:
            d[key] = float(v)
    return PhysicalParams.from_dict(d)


def sensor_with(sensor: Accelerometer | None, keys: Sequence[str],
                values: Sequence[float]) -> Accelerometer | None:
    """The channel with its housing keys among ``keys`` set to ``values`` (validated)."""
    changes = [(_HOUSING_KEY.match(k), v) for k, v in zip(keys, values)]
    changes = [(m, v) for m, v in changes if m]
    if sensor is None or not changes:
        return sensor
    modes = [m.to_dict() for m in sensor.modes]
    for m, v in changes:
        modes[int(m.group(2))][m.group(1)] = float(v)
    return dataclasses.replace(sensor, modes=tuple(HousingMode(**m) for m in modes))
