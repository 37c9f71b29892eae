"""ROS parameters of sim_node: declarations (with descriptors) and their translation to core types.

The gear set lives under ``gear.*`` with the field names of
:class:`gear_dynamics.params.PhysicalParams` (SI units); descriptions and ranges come from
:data:`gear_dynamics.params.PHYSICAL_SPEC`, the same table that validates them.
"""

from __future__ import annotations

from collections.abc import Mapping
import math
from typing import Any

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, ParameterType

from gear_dynamics.params import _GEOMETRY_KEYS, Geometry, PHYSICAL_SPEC, PhysicalParams, PRESETS
from gear_dynamics.realtime import RealtimeConfig

_DEFAULT_PHYS = PhysicalParams()
_DEFAULT_RT = RealtimeConfig()

# name: (default, description, unit, (lo, hi) or None, read_only)
NODE_PARAMS: dict[str, tuple[Any, str, str, tuple[float, float] | None, bool]] = {
    'operating_point.torque': (_DEFAULT_PHYS.T1m, 'mean pinion torque until the first '
                               'torque_command (negative loads the coast flank)', 'N*m',
                               (-1e7, 1e7), False),
    'operating_point.speed': (392.7, 'pinion speed until the first speed_command', 'rad/s',
                              (0.0, 1e5), False),
    'rates.sample_rate': (_DEFAULT_RT.sample_rate, 'full-rate DTE samples per second', 'Hz',
                          (10.0, 1e7), True),
    'rates.substeps': (_DEFAULT_RT.substeps, 'integrator steps per full-rate sample', '1',
                       (1, 1000), True),
    'rates.publish_rate': (100.0, 'timer rate: scalar topics and sample batches', 'Hz',
                           (1.0, 2000.0), True),
    'rates.diagnostics_rate': (1.0, 'diagnostics publish rate', 'Hz', (0.1, 100.0), True),
    'limits.torque_max': (_DEFAULT_RT.torque_limit, 'largest accepted |torque command|', 'N*m',
                          (0.0, 1e7), False),
    'limits.speed_min': (_DEFAULT_RT.speed_min, 'smallest accepted speed command', 'rad/s',
                         (0.0, 1e5), False),
    'limits.speed_max': (_DEFAULT_RT.speed_max, 'largest accepted speed command', 'rad/s',
                         (0.0, 1e5), False),
    'limits.torque_slew': (0.0, 'torque slew-rate limit (0: none, commands are steps)', 'N*m/s',
                           (0.0, 1e9), False),
    'limits.speed_slew': (0.0, 'speed slew-rate limit (0: none, commands are steps)', 'rad/s^2',
                          (0.0, 1e9), False),
    'limits.max_catch_up': (_DEFAULT_RT.max_catch_up, 'most simulated time integrated per tick',
                            's', (1e-4, 10.0), False),
    'limits.max_lag': (1.0, 'lag behind the clock beyond which the simulation skips ahead', 's',
                       (0.01, 60.0), False),
    'impact_window_periods': (_DEFAULT_RT.window_periods, 'mesh periods in the sliding window '
                              'of impact_state and A', '1', (1.0, 1e5), True),
    'full_rate.per_sample_topic': (False, 'also publish every sample on dte_full '
                                   '(Vector3Stamped; costs CPU)', '', None, True),
    'record.enabled': (False, 'record every topic, the full-rate samples and the applied '
                       'commands to MCAP (also ~/set_recording)', '', None, False),
    'record.path': ('recordings', 'directory of the MCAP files (named by start time)', '', None,
                    False),
    'record.compression': ('zstd', 'chunk compression: zstd, lz4 or none', '', None, False),
    'record.chunk_size': (1 << 20, 'chunk size before compression', 'bytes', (1024, 1 << 30),
                          False),
    'record.split_size': (0, 'start a new file beyond this size (0: never)', 'bytes',
                          (0, 1 << 40), False),
    'record.split_duration': (0.0, 'start a new file after this long (0: never)', 's',
                              (0.0, 1e6), False),
    'record.per_sample': (True, 'also write every full-rate sample as its own stamped message '
                          '(dte_full, plottable in Foxglove / PlotJuggler)', '', None, False),
    'preset.name': ('', "'' uses gear.*; paper-light or paper-heavy runs that dimensionless "
                    'case as a physical set with natural frequency preset.omega_n', '', None,
                    True),
    'preset.omega_n': (math.sqrt(2e8), 'natural frequency of the preset case', 'rad/s',
                       (1.0, 1e7), True),
    'preset.omega_h': (1.0, 'dimensionless mesh frequency of the preset case (sets the speed)',
                       '1', (0.01, 100.0), True),
}

GEAR_PREFIX = 'gear.'
_SERIES = {k for k, s in PHYSICAL_SPEC.items() if s.series}


def _descriptor(name: str, description: str, unit: str, rng: tuple[float, float] | None,
                read_only: bool, value: Any) -> ParameterDescriptor:
    d = ParameterDescriptor(name=name, description=f'{description} [{unit}]' if unit else
                            description, read_only=read_only)
    if rng is not None:
        if isinstance(value, bool):
            pass
        elif isinstance(value, int):
            d.integer_range = [IntegerRange(from_value=int(rng[0]), to_value=int(rng[1]),
                                            step=1)]
        else:
            d.floating_point_range = [FloatingPointRange(from_value=float(rng[0]),
                                                         to_value=float(rng[1]), step=0.0)]
    return d


def declarations() -> list[tuple[str, Any, ParameterDescriptor]]:
    """Every parameter of sim_node: (name, default, descriptor)."""
    out = []
    for name, (default, desc, unit, rng, ro) in NODE_PARAMS.items():
        out.append((name, default, _descriptor(name, desc, unit, rng, ro, default)))
    for key, spec in PHYSICAL_SPEC.items():
        default = getattr(_DEFAULT_PHYS, key)
        if spec.series:
            # An empty list carries no type in ROS parameters: 'no harmonics' is [0.0].
            default = [float(v) for v in default] or [0.0]
            d = ParameterDescriptor(name=GEAR_PREFIX + key,
                                    type=ParameterType.PARAMETER_DOUBLE_ARRAY,
                                    description=f'{spec.description} [{spec.unit}]')
        else:
            rng = (spec.lo if spec.lo is not None else -1e300,
                   spec.hi if spec.hi is not None else 1e300)
            d = _descriptor(GEAR_PREFIX + key, spec.description, spec.unit, rng, False, 1.0)
        out.append((GEAR_PREFIX + key, default, d))
    geo = Geometry()
    for key in _GEOMETRY_KEYS:
        default = getattr(geo, key)
        out.append((GEAR_PREFIX + key, default, ParameterDescriptor(
            name=GEAR_PREFIX + key, read_only=True,
            description=f'gear geometry: {key} [deg or teeth]')))
    return out


def physical_from(values: Mapping[str, Any]) -> PhysicalParams:
    """Build the gear set from ``gear.*`` values (raises ParameterError naming the key)."""
    kw = {}
    for key in PHYSICAL_SPEC:
        v = values[GEAR_PREFIX + key]
        kw[key] = tuple(v) if key in _SERIES else v
    geo = Geometry(**{k: values[GEAR_PREFIX + k] for k in _GEOMETRY_KEYS})
    return PhysicalParams(**kw, geometry=geo)


def physical_to(phys: PhysicalParams) -> dict[str, Any]:
    """``gear.*`` values of a gear set."""
    out = {}
    for key in PHYSICAL_SPEC:
        v = getattr(phys, key)
        out[GEAR_PREFIX + key] = [float(x) for x in v] if key in _SERIES else float(v)
    for key in _GEOMETRY_KEYS:
        out[GEAR_PREFIX + key] = getattr(phys.geometry, key)
    return out


def preset_physical(name: str, omega_n: float) -> PhysicalParams:
    """A paper preset as a physical gear set with natural frequency omega_n (rad/s)."""
    if name not in PRESETS:
        from gear_dynamics.params import ParameterError
        raise ParameterError('preset.name', name, "'' or one of " + ', '.join(sorted(PRESETS)))
    return PhysicalParams.from_dimensionless(PRESETS[name], omega_n=omega_n)


def config_from(values: Mapping[str, Any]) -> RealtimeConfig:
    """The real-time settings (raises ParameterError naming the key)."""
    slew = {k: (values[f'limits.{k}'] or math.inf) for k in ('torque_slew', 'speed_slew')}
    return RealtimeConfig(
        sample_rate=values['rates.sample_rate'], substeps=values['rates.substeps'],
        window_periods=values['impact_window_periods'],
        max_catch_up=values['limits.max_catch_up'], torque_limit=values['limits.torque_max'],
        speed_min=values['limits.speed_min'], speed_max=values['limits.speed_max'],
        torque_slew=slew['torque_slew'], speed_slew=slew['speed_slew'])

