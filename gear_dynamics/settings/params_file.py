"""The node's parameter file without rclpy: which sections apply, the gear set it gives.

The same file ``sim_node --ros-args --params-file`` takes: YAML with a ``ros__parameters``
mapping under node names with rcl's wildcards (``/**``, ``/*/sim_node``, ``sim_node``), nested
keys joined with dots as ROS does. The one owner of the ``gear.*`` names: the node declares its
gear set through :data:`GEAR_PREFIX` and builds it with :func:`gear_set`, as the command line
does. Only plain YAML is read here; the node itself checks every type and range.
"""

from __future__ import annotations

from collections.abc import Mapping
import math
import re
from typing import Any

from gear_dynamics.model.faults import (
    DEFAULT_CONTACT_RATIO,
    FAULT_KEYS,
    FAULT_PREFIX,
    MAX_DEVIATION,
    ToothFaults,
)
from gear_dynamics.model.geometry import GEOMETRY_KEYS
from gear_dynamics.model.params import DEFAULT_SPEED, DEFAULT_TORQUE, PHYSICAL_SPEC, PhysicalParams
from gear_dynamics.model.validation import ParameterError
from gear_dynamics.realtime.config import RealtimeConfig
from gear_dynamics.realtime.inputs import InputConfig, SPEED_SOURCES, TORQUE_SOURCES
from gear_dynamics.sensors import (
    Accelerometer,
    accelerometers_from,
    DEFAULT_ACCELEROMETERS,
    DEFAULT_TACHOMETER,
    TachometerSpec,
)

#: The node's gear-set parameters are ``gear.<key>``, a key of :class:`PhysicalParams`.
GEAR_PREFIX = 'gear.'
#: The node's fully qualified name by default.
NODE = '/sim_node'


def section_applies(key: str, fqn: str) -> bool:
    """Whether a parameter file's top-level ``key`` applies to the node ``fqn`` (rcl's rules).

    ``/**`` matches every node, ``*`` one name token, ``/**/`` any namespace; a key without a
    leading slash is absolute as well, and a bare node name matches that node in any namespace
    only when written without one.
    """
    if not key.startswith('/'):
        key = '/' + key
    pattern = re.escape(key).replace(r'/\*\*', '(/[^/]+)*').replace(r'\*', '[^/]+')
    return re.fullmatch(pattern, fqn) is not None or key.rsplit('/', 1)[-1] == fqn.rsplit(
        '/', 1)[-1] and key.count('/') == 1


def _flatten(d: dict[str, Any], prefix: str = '') -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out.update(_flatten(v, f'{prefix}{k}.'))
        else:
            out[f'{prefix}{k}'] = v
    return out


def load(path: str, fqn: str = NODE) -> dict[str, Any]:
    """The flat parameters a parameter file gives the node ``fqn``.

    Every section that applies (:func:`section_applies`), in the file's order: a later one
    overrides an earlier one, as rcl applies them. Raises OSError for an unreadable file and
    ValueError for one that is not a parameter file or has no section for the node.
    """
    import yaml
    with open(path) as f:
        try:
            doc = yaml.safe_load(f)
        except yaml.YAMLError as e:
            raise ValueError(f'{path}: not YAML ({e.__class__.__name__})') from None
    if not isinstance(doc, dict):
        raise ValueError(f'{path}: not a ROS 2 parameter file (no node sections)')
    values: dict[str, Any] = {}
    found = False
    for key, section in doc.items():
        if not section_applies(str(key), fqn):
            continue
        if isinstance(section, dict) and isinstance(section.get('ros__parameters'), dict):
            values.update(_flatten(section['ros__parameters']))
            found = True
    if not found:
        raise ValueError(f'{path}: no ros__parameters for {fqn} (nor /**)')
    return values


def gear_set(values: dict[str, Any]) -> PhysicalParams:
    """The SI gear set of a parameter file: MODEL.md's defaults with its ``gear.*`` values.

    And its tooth faults, the ``faults.*`` values. Raises ParameterError naming a ``gear.*``
    or ``faults.*`` key that is unknown or out of range.
    """
    base = PhysicalParams().as_dict()
    faults = {}
    for key, value in values.items():
        if key.startswith(GEAR_PREFIX):
            name = key[len(GEAR_PREFIX):]
            if name not in base:
                raise ParameterError(key, value, 'a gear.* parameter of sim_node')
            base[name] = value
        elif key.startswith(FAULT_PREFIX):
            if key not in FAULT_KEYS:
                raise ParameterError(key, value, 'a faults.* parameter of sim_node: '
                                     + ', '.join(FAULT_KEYS))
            faults[key] = value
    return PhysicalParams.from_dict({**base, **ToothFaults.from_dict(faults).as_dict()})


#: The tooth-fault parameters of each member, ``faults.<pinion|gear>.<field>``:
#: field -> (default, description, unit, (lo, hi) or None). ``faults.contact_ratio`` is
#: :data:`CONTACT_RATIO_PARAM`.
FAULT_PARAMS: dict[str, tuple[Any, str, str, tuple[float, float] | None]] = {
    'tooth': (0, 'the damaged tooth, 1..Z (0: none); the crack and the spall are on it', '',
              (0, 500)),
    'stiffness_loss': (0.0, "crack: fraction of the flank's mesh stiffness lost at the tooth's "
                       'full load share', '1', (0.0, 0.95)),
    'flank': ('drive', "the flank of the crack and the spall: 'drive', 'coast' or 'both'", '',
              None),
    'spall_depth': (0.0, "spall (pitting): the deviation of the tooth's flank surface (a TE on "
                    'that flank) at its full load share', 'm', (-MAX_DEVIATION, MAX_DEVIATION)),
    'pitch_errors': ([0.0], 'pitch error of every tooth, Z values ([0.0]: none)', 'm', None),
    'runout': (0.0, 'runout: amplitude of the once-per-revolution TE', 'm',
               (0.0, MAX_DEVIATION)),
}
CONTACT_RATIO_PARAM = (FAULT_PREFIX + 'contact_ratio', DEFAULT_CONTACT_RATIO,
                       'total contact ratio: mesh cycles a tooth stays in mesh (the load shares '
                       'of the tooth faults)', '1', (1.0, 4.0))


def fault_values(phys: PhysicalParams) -> dict[str, Any]:
    """The ``faults.*`` parameter values of a gear set (``[0.0]`` for no pitch errors)."""
    return {k: (v or [0.0]) if isinstance(v, list) else v
            for k, v in phys.faults.all_keys().items()}


def gear_values(phys: PhysicalParams) -> dict[str, Any]:
    """The ``gear.*`` parameter values of a gear set (series as lists of float, SI)."""
    out: dict[str, Any] = {}
    for key, spec in PHYSICAL_SPEC.items():
        v = getattr(phys, key)
        out[GEAR_PREFIX + key] = [float(x) for x in v] if spec.series else float(v)
    for key in GEOMETRY_KEYS:
        out[GEAR_PREFIX + key] = getattr(phys.geometry, key)
    return out


#: RealtimeConfig field -> the ROS parameter it comes from (0 for a slew limit means none).
CONFIG_PARAMS = {
    'sample_rate': 'rates.sample_rate', 'substeps': 'rates.substeps',
    'window_periods': 'impact_window_periods', 'max_catch_up': 'limits.max_catch_up',
    'torque_limit': 'limits.torque_max', 'speed_min': 'limits.speed_min',
    'speed_max': 'limits.speed_max', 'torque_slew': 'limits.torque_slew',
    'speed_slew': 'limits.speed_slew', 'standstill_speed': 'limits.standstill_speed',
}
#: InputConfig field -> its ROS parameter.
INPUT_PARAMS = {'delay': 'inputs.delay', 'stale_after': 'inputs.stale_after',
                'speed_time_constant': 'inputs.speed_time_constant'}
#: Measured-input sources: ROS parameter -> the values it takes (the first: the default).
SOURCES = {'inputs.speed_source': SPEED_SOURCES, 'inputs.torque_source': TORQUE_SOURCES}
_SLEWS = ('torque_slew', 'speed_slew')


def realtime_config(values: Mapping[str, Any]) -> RealtimeConfig:
    """The real-time settings of the node's parameters (the core's defaults for the others).

    Raises ParameterError naming the core key.
    """
    kw = {key: values[name] for key, name in CONFIG_PARAMS.items() if name in values}
    for key in _SLEWS:
        if key in kw:
            kw[key] = kw[key] or math.inf
    return RealtimeConfig(**kw)


def input_config(values: Mapping[str, Any]) -> InputConfig:
    """How measured inputs are applied (delay s, staleness s, speed filter time constant s).

    Raises ParameterError for a source that is not one of :data:`SOURCES` or a value out of
    range.
    """
    for name, allowed in SOURCES.items():
        if values.get(name, allowed[0]) not in allowed:
            raise ParameterError(name, values[name], 'one of ' + ', '.join(allowed))
    return InputConfig(**{key: values[name] for key, name in INPUT_PARAMS.items()
                          if name in values})


def operating_speed(values: Mapping[str, Any]) -> float:
    """``operating_point.speed`` of a parameter file, rad/s (default 392.7)."""
    return float(values.get('operating_point.speed', DEFAULT_SPEED))


def operating_torque(values: Mapping[str, Any]) -> float:
    """``operating_point.torque`` of a parameter file, N*m (default 96.25)."""
    return float(values.get('operating_point.torque', DEFAULT_TORQUE))


def dump(phys: PhysicalParams, path: str, comments: list[str] = (),
         accelerometer: Accelerometer | None = None) -> None:
    """Write a gear set as a parameter file ``sim_node --ros-args --params-file`` runs as it is.

    Every ``gear.*`` parameter of the node under ``/**``, in SI; ``comments`` go on top, one
    ``#`` line each. :func:`gear_set` reads it back (an empty series as ``[0.0]``, the same
    gear set). With ``accelerometer``, that channel as the only one (``accelerometers.names``
    and its ``accelerometers.NAME.*``: a fitted housing; :func:`accelerometer_channels` reads
    it back).
    """
    import yaml
    # An empty list carries no type in ROS parameters: 'no harmonics' is [0.0].
    gear = {key.removeprefix(GEAR_PREFIX): (value or [0.0]) if isinstance(value, list) else value
            for key, value in gear_values(phys).items()}
    params: dict[str, Any] = {'gear': gear}
    if not phys.faults.healthy:
        params['faults'] = _nested({k.removeprefix(FAULT_PREFIX): v
                                    for k, v in fault_values(phys).items()})
    if accelerometer is not None:
        params['accelerometers'] = {'names': [accelerometer.name],
                                    accelerometer.name: _nested(channel_values(accelerometer))}
    text = yaml.safe_dump({'/**': {'ros__parameters': params}}, sort_keys=False)
    with open(path, 'w') as f:
        f.writelines(f'# {line}\n' for line in comments)
        f.write(text)


#: The accelerometer parameters: ``accelerometers.names`` lists the channels (``['']`` for
#: none), each channel ``NAME`` has ``accelerometers.NAME.<field>`` (:data:`CHANNEL_PARAMS`).
ACCEL_PREFIX = 'accelerometers.'
#: Channel field -> (description, unit) of its ROS parameter.
CHANNEL_PARAMS = {
    'bearing': ("whose bearing housing it sits on: 'pinion' or 'gear'", ''),
    'direction': ("measuring direction in the paper's frame (X, Y, Z)", '1'),
    'housing': ("'modal' (the modes below) or 'rigid' (no modes: the body acceleration)", ''),
    'modes.frequency': ('natural frequencies of the housing modes', 'Hz'),
    'modes.damping': ('their damping ratios (0 < zeta <= 1)', '1'),
    'modes.gain': ('their modal gains: accelerance above the resonance, 1/modal mass',
                   '(m/s^2)/N'),
    'sensitivity': ('sensor sensitivity; 0 gives the signal in m/s^2, otherwise in V', 'mV/g'),
    'noise': ('RMS of white sensor noise at the sample rate', 'm/s^2'),
    'bandwidth': ('the sensor -3 dB low-pass, second-order Butterworth (0: none)', 'Hz'),
}
HOUSINGS = ('modal', 'rigid')


def channel_defaults(name: str) -> dict[str, Any]:
    """The parameter values of channel ``name``.

    A default channel's, else those of a pinion radial channel with the default housing mode.
    """
    return channel_values(next((c for c in DEFAULT_ACCELEROMETERS if c.name == name),
                               Accelerometer(name, modes=DEFAULT_ACCELEROMETERS[0].modes)))


def channel_values(channel: Accelerometer) -> dict[str, Any]:
    """A channel's ``accelerometers.NAME.*`` values (:data:`CHANNEL_PARAMS`' fields)."""
    modes = channel.modes or DEFAULT_ACCELEROMETERS[0].modes      # kept, unused when rigid
    return {'bearing': channel.bearing, 'direction': [float(v) for v in channel.direction],
            'housing': 'modal' if channel.modes else 'rigid',
            'modes.frequency': [m.frequency for m in modes],
            'modes.damping': [m.damping for m in modes],
            'modes.gain': [m.gain for m in modes],
            'sensitivity': channel.sensitivity, 'noise': channel.noise,
            'bandwidth': channel.bandwidth}


def _nested(flat: dict[str, Any]) -> dict[str, Any]:
    """``{'a.b': 1}`` as ``{'a': {'b': 1}}`` (a YAML parameter file's nesting)."""
    out: dict[str, Any] = {}
    for key, value in flat.items():
        *parents, last = key.split('.')
        node = out
        for part in parents:
            node = node.setdefault(part, {})
        node[last] = value
    return out


def accelerometer_names(values: Mapping[str, Any]) -> list[str]:
    """The channel names of ``accelerometers.names``.

    Default: those of :data:`DEFAULT_ACCELEROMETERS`; ``['']`` or ``[]``: none.
    """
    names = values.get(ACCEL_PREFIX + 'names')
    if names is None:
        return [c.name for c in DEFAULT_ACCELEROMETERS]
    if isinstance(names, str) or not all(isinstance(n, str) for n in names):
        raise ParameterError(ACCEL_PREFIX + 'names', names, 'a list of channel names')
    return [n for n in names if n]


def accelerometer_channels(values: Mapping[str, Any]) -> tuple[tuple[Accelerometer, ...], int]:
    """The accelerometer channels of the node's parameters and the seed of their noise.

    Raises ParameterError naming the ``accelerometers.*`` parameter that is out of range.
    """
    out = []
    for name in accelerometer_names(values):
        v = channel_defaults(name)
        v.update({k: values[f'{ACCEL_PREFIX}{name}.{k}'] for k in CHANNEL_PARAMS
                  if f'{ACCEL_PREFIX}{name}.{k}' in values})
        key = f'{ACCEL_PREFIX}{name}'
        if v['housing'] not in HOUSINGS:
            raise ParameterError(f'{key}.housing', v['housing'], ' or '.join(HOUSINGS))
        modes = ()
        if v['housing'] == 'modal':
            lists = [list(v[f'modes.{k}']) for k in ('frequency', 'damping', 'gain')]
            if len({len(x) for x in lists}) != 1:
                raise ParameterError(f'{key}.modes', lists, 'frequency, damping and gain '
                                     'lists of one length')
            modes = tuple({'frequency': f, 'damping': d, 'gain': g} for f, d, g in zip(*lists))
        out.append({'name': name, 'bearing': v['bearing'], 'direction': list(v['direction']),
                    'modes': modes, **{k: v[k] for k in ('sensitivity', 'noise', 'bandwidth')}})
    seed = values.get(ACCEL_PREFIX + 'seed', 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ParameterError(ACCEL_PREFIX + 'seed', seed, 'an integer >= 0')
    return accelerometers_from(out), seed


def tachometer_spec(values: Mapping[str, Any]) -> TachometerSpec | None:
    """The tachometer of ``tachometer.shaft`` / ``tachometer.pulses_per_rev`` (None: 'none').

    Default: 10 pulses per pinion revolution. Raises ParameterError naming the parameter.
    """
    shaft = values.get('tachometer.shaft', 'pinion')
    if shaft == 'none':
        return None
    return TachometerSpec(shaft, values.get('tachometer.pulses_per_rev',
                                            DEFAULT_TACHOMETER.pulses_per_rev))
