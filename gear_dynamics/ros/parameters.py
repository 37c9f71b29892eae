"""ROS parameters of sim_node: declarations (with descriptors) and their translation to core types.

The gear set lives under ``gear.*`` with the field names of
:class:`gear_dynamics.model.params.PhysicalParams` (SI units); descriptions and ranges come from
:data:`gear_dynamics.settings.gear_parameters.GEAR_PARAMETERS`, built from the tables that
validate them.
"""

from __future__ import annotations

import difflib
import math
import re
from typing import Any

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, ParameterType
from rclpy.node import Node
from rclpy.parameter import Parameter
import yaml

from gear_dynamics.model.geometry import GEOMETRY_KEYS
from gear_dynamics.model.params import DEFAULT_SPEED, DEFAULT_TORQUE, PHYSICAL_SPEC, PhysicalParams
from gear_dynamics.model.presets import PRESETS
from gear_dynamics.model.validation import ParameterError
from gear_dynamics.realtime import RealtimeConfig, STEP_KEY, TICK_RATE
from gear_dynamics.realtime.inputs import InputConfig
from gear_dynamics.realtime.outputs import ORDERS_RATE
from gear_dynamics.realtime.rig_condition import DEFAULT_ALARMS
from gear_dynamics.sensors import DEFAULT_ACCELEROMETERS, DEFAULT_TACHOMETER
from gear_dynamics.settings.gear_parameters import GEAR_PARAMETERS
from gear_dynamics.settings.params_file import (
    ACCEL_PREFIX,
    accelerometer_names,
    channel_defaults,
    CHANNEL_PARAMS,
    CONFIG_PARAMS,
    GEAR_PREFIX,
    INPUT_PARAMS,
    section_applies,
)
from gear_dynamics.tracking import TrackSettings

_DEFAULT_RT = RealtimeConfig()
_DEFAULT_IN = InputConfig()
_DEFAULT_TRACK = TrackSettings()

# name: (default, description, unit, (lo, hi) or None, read_only)
NODE_PARAMS: dict[str, tuple[Any, str, str, tuple[float, float] | None, bool]] = {
    'operating_point.torque': (DEFAULT_TORQUE, 'mean pinion torque until the first '
                               'torque_command (negative loads the coast flank)', 'N*m',
                               (-1e7, 1e7), False),
    'operating_point.speed': (DEFAULT_SPEED, 'pinion speed until the first speed_command', 'rad/s',
                              (0.0, 1e5), False),
    'rates.sample_rate': (_DEFAULT_RT.sample_rate, 'full-rate DTE samples per second', 'Hz',
                          (10.0, 1e7), True),
    'rates.substeps': (_DEFAULT_RT.substeps, 'integrator steps per full-rate sample', '1',
                       (1, 1000), True),
    'rates.publish_rate': (TICK_RATE, 'timer rate: scalar topics and sample batches', 'Hz',
                           (1.0, 2000.0), True),
    'rates.diagnostics_rate': (1.0, 'diagnostics publish rate', 'Hz', (0.1, 100.0), True),
    'rates.orders_rate': (ORDERS_RATE, 'order_amplitudes publish rate (DTE orders 1-5 and A '
                          'over the impact window)', 'Hz', (0.1, 100.0), True),
    'limits.torque_max': (_DEFAULT_RT.torque_limit, 'largest accepted |torque command| (> 0)',
                          'N*m',
                          (0.0, 1e7), False),
    'limits.speed_min': (_DEFAULT_RT.speed_min, 'smallest accepted speed command (0: down to '
                         'standstill)', 'rad/s', (0.0, 1e5), False),
    'limits.standstill_speed': (_DEFAULT_RT.standstill_speed, 'speeds below this are '
                                'standstill: applied as 0, the mesh phase holds', 'rad/s',
                                (0.0, 100.0), False),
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
    'inputs.speed_source': ('command', "what drives the speed: 'command' (speed_command, "
                            "std_msgs/Float64) or 'joint_state' (speed_measured, "
                            'sensor_msgs/JointState, velocity of inputs.speed_joint)', '', None,
                            True),
    'inputs.speed_joint': ('pinion', 'joint of speed_measured whose velocity is the pinion '
                           'speed', '', None, False),
    'inputs.torque_source': ('command', "what drives the torque: 'command' (torque_command, "
                             "std_msgs/Float64) or 'wrench' (torque_measured, "
                             'geometry_msgs/WrenchStamped, torque.x)', '', None, True),
    'inputs.delay': (_DEFAULT_IN.delay, 'transport delay: a measured input acts at its stamp '
                     'plus this', 's', (0.0, 10.0), False),
    'inputs.stale_after': (_DEFAULT_IN.stale_after, 'a measured input older than this is stale: '
                           'the last value holds, /diagnostics warns', 's', (1e-3, 3600.0), False),
    'inputs.speed_time_constant': (_DEFAULT_IN.speed_time_constant, 'time constant of the '
                                   'first-order filter of the measured speed (0: none)', 's',
                                   (0.0, 100.0), False),
    'impact_window_periods': (_DEFAULT_RT.window_periods, 'mesh periods in the sliding window '
                              'of impact_state and A', '1', (1.0, 1e5), True),
    'publish.reduction': ('mean', "dte and mesh_force per tick: 'mean' of its full-rate samples "
                          "(no aliasing of the mesh frequency) or the 'last' one", '', None,
                          False),
    'full_rate.per_sample_topic': (False, 'also publish every sample on dte_full '
                                   '(Vector3Stamped; costs CPU)', '', None, True),
    'full_rate.bearings': (False, 'also publish the bearing forces: pinion_bearing and '
                           'gear_bearing per tick, bearing_samples at full rate (costs CPU)', '',
                           None, True),
    'accelerometers.names': ([c.name for c in DEFAULT_ACCELEROMETERS],
                             'the virtual accelerometer channels (accel_samples, accel_rms), '
                             "each set by accelerometers.NAME.* ('' for none)", '', None, True),
    'accelerometers.seed': (0, 'seed of the sensor noise (the same seed, the same noise)', '',
                            (0, 2**31 - 1), True),
    'tachometer.shaft': (DEFAULT_TACHOMETER.shaft, "the shaft of the tachometer: 'pinion', "
                         "'gear' or 'none'", '', None, True),
    'tachometer.pulses_per_rev': (DEFAULT_TACHOMETER.pulses_per_rev,
                                  'tachometer pulses per revolution', '1',
                                  (1, 100_000), True),
    'full_rate.encoders': (False, 'also publish encoder_samples: both shaft angles with their '
                           'vibratory rotation at every full-rate sample (costs CPU)', '', None,
                           True),
    'condition.enabled': (True, 'publish the condition indicators of the DTE per shaft (rms, '
                          'kurtosis, crest factor, FM0, FM4, NA4, M6A, SER, the peak tooth) on '
                          '/diagnostics once a record', '', None, True),
    'condition.record_s': (1.0, 'seconds of samples per condition record (at least 4 '
                           'revolutions of the gear)', 's', (0.1, 60.0), True),
    'condition.rig.signal': ('', "a rig's accelerometer whose condition indicators sim_node "
                             "computes live beside the twin's: accel:TOPIC.FIELD of an Imu "
                             '(linear_acceleration.x|y|z), AccelStamped (accel.linear.x|y|z) or '
                             "Float64, or accel:TOPIC.CHANNEL of PointCloud2 batches ('' for "
                             'none)', '', None, True),
    'condition.rig.angle': ('', "the rig's shaft angle for condition.rig.signal: "
                            'tach:TOPIC:N[:SHAFT] (a TimeReference a pulse, or batches of pulse '
                            'times; N pulses a revolution) or encoder:TOPIC[:JOINT[:SHAFT]] '
                            '(JointState position)', '', None, True),
    'condition.rig.speed_band': (0.05, "a rig's record is steady while the measured shaft's "
                                 'speed stays within this fraction of its median', '1',
                                 (0.001, 0.5), True),
    'condition.alarm.fm4': (list(DEFAULT_ALARMS['fm4']), "WARN and ERROR levels of FM4 of a "
                            "rig's record (3 for a healthy gear; 0: none)", '1', None, True),
    'condition.alarm.na4': (list(DEFAULT_ALARMS['na4']), "WARN and ERROR levels of NA4 of a "
                            "rig's record (3 for a healthy gear; 0: none; its trend form "
                            'assumes a steady operating point)', '1', None, True),
    'condition.alarm.ser': (list(DEFAULT_ALARMS['ser']), "WARN and ERROR levels of SER of a "
                            "rig's record (from the rig's healthy baseline; 0: none)", '1', None,
                            True),
    'condition.alarm.hysteresis': (0.1, 'an alarm clears once its indicator falls this '
                                   'fraction below the level', '1', (0.0, 0.9), True),
    'track.enabled': (False, "fit track.parameters to the rig's encoders while the twin runs "
                      '(README: Tracking): estimates on track, alarms on /diagnostics', '',
                      None, True),
    'track.parameters': ([f'gear.{k}' for k in _DEFAULT_TRACK.keys], 'the gear parameters '
                         'tracked: stiffnesses, dampings, the backlash, harmonics (gear.khm1, '
                         'gear.ch, gear.backlash_half, gear.e_r[0], ...)', '', None, True),
    'track.signal': ('', "the rig's two shaft encoders: encoders:TOPIC[:PINION,GEAR] "
                     '(JointState naming both joints, or PointCloud2 batches of both)', '',
                     None, True),
    'track.window': (_DEFAULT_TRACK.window, 'seconds of signal each estimate is fitted to (at '
                     'least a mesh period)', 's', (0.0001, 600.0), True),
    'track.every': (_DEFAULT_TRACK.every, 'seconds between estimates', 's', (0.001, 600.0),
                    True),
    'track.skip': (_DEFAULT_TRACK.skip, "seconds run before each window and not compared (the "
                   "window's start transient)", 's', (0.0, 10.0), True),
    'track.drift': (_DEFAULT_TRACK.drift, 'the random walk an estimate may take, relative per '
                    'sqrt(s) (larger follows a drift sooner, noisier)', '1/sqrt(s)', (0.0, 1.0),
                    True),
    'track.max_se': (_DEFAULT_TRACK.max_se, "a parameter whose window's relative standard "
                     'error exceeds this is not determined there: held', '1', (1e-6, 1.0),
                     True),
    'track.max_residual': (_DEFAULT_TRACK.max_residual, 'a window whose residual rms exceeds '
                           "this fraction of the signal's is one the model does not follow: "
                           'held', '1', (1e-6, 10.0), True),
    'track.max_correlation': (_DEFAULT_TRACK.max_correlation, "a window whose residual's lag-1 "
                              'autocorrelation exceeds this is one the model does not follow '
                              "(what is left is structure, not the sensors' noise): held", '1',
                              (-1.0, 1.0), True),
    'track.cusum_k': (_DEFAULT_TRACK.cusum_k, "the change detector's reference value, in "
                      'standard errors', '1', (0.0, 10.0), True),
    'track.false_alarm_days': (_DEFAULT_TRACK.false_alarm_days, 'days of healthy running per '
                               "false detection (sets the detector's threshold)", 'd',
                               (0.001, 1e5), True),
    'track.alarm.warn': (_DEFAULT_TRACK.warn, 'relative change from the parameter file that '
                         'raises a WARN once a change is detected', '1', (1e-4, 10.0), True),
    'track.alarm.error': (_DEFAULT_TRACK.error, 'relative change that raises an ERROR', '1',
                          (1e-4, 10.0), True),
    'track.alarm.hysteresis': (_DEFAULT_TRACK.hysteresis, 'an alarm clears once the change '
                               'falls this fraction below its level', '1', (0.0, 0.99), True),
    'track.signal_timeout': (_DEFAULT_TRACK.signal_timeout, 'seconds the twin runs past a '
                             "window's end without the signal before the window is given up",
                             's', (0.0, 3600.0), True),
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
    'record.per_sample': (False, 'also write every full-rate sample as its own stamped message '
                          '(dte_full, for viewers that cannot plot a batch: 20 000 messages a '
                          'second; dte_samples holds every sample already)', '', None, False),
    'record.topics': ([''], "the rig's topics to record in the bag too, any installed message "
                      "type, e.g. [/rig/encoders, /rig/te] ('' for none)", '', None, False),
    'preset.name': ('', "'' uses gear.*; paper-light or paper-heavy runs that dimensionless "
                    'case as a physical set with natural frequency preset.omega_n', '', None,
                    True),
    'preset.omega_n': (math.sqrt(2e8), 'natural frequency of the preset case', 'rad/s',
                       (1.0, 1e7), True),
    'preset.omega_h': (1.0, 'dimensionless mesh frequency of the preset case (sets the speed)',
                       '1', (0.01, 100.0), True),
}

#: The range bound of a gear.* key that has none (a descriptor range needs both ends).
_UNBOUNDED = 1e300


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


def declarations(accelerometers: list[str] | None = None
                 ) -> list[tuple[str, Any, ParameterDescriptor]]:
    """Every parameter of sim_node: (name, default, descriptor).

    With ``accelerometers.NAME.*`` for every channel name in ``accelerometers`` (default: the
    default channels), read-only: the channels are fixed for a run.
    """
    out = []
    for name, (default, desc, unit, rng, ro) in NODE_PARAMS.items():
        out.append((name, default, _descriptor(name, desc, unit, rng, ro, default)))
    names = accelerometer_names({} if accelerometers is None
                                else {ACCEL_PREFIX + 'names': accelerometers})
    for channel in names:
        for key, default in channel_defaults(channel).items():
            desc, unit = CHANNEL_PARAMS[key]
            name = f'{ACCEL_PREFIX}{channel}.{key}'
            out.append((name, default, _descriptor(name, f'{channel}: {desc}', unit, None, True,
                                                   default)))
    for p in GEAR_PARAMETERS:
        if p.kind == 'series':
            # An empty list carries no type in ROS parameters: 'no harmonics' is [0.0].
            default = list(p.default) or [0.0]
            d = ParameterDescriptor(name=p.name, type=ParameterType.PARAMETER_DOUBLE_ARRAY,
                                    description=f'{p.description} [{p.unit}]',
                                    read_only=p.fixed)
        elif p.kind == 'text':
            default = p.default
            d = _descriptor(p.name, p.description, p.unit, None, p.fixed, default)
        else:
            default = p.default
            rng = (p.lo if p.lo is not None else -_UNBOUNDED,
                   p.hi if p.hi is not None else _UNBOUNDED)
            # A descriptor range is closed: an excluded bound is said in the description.
            desc = (p.description + (f' (> {p.lo:g})' if p.lo_open else '')
                    + (f' (< {p.hi:g})' if p.hi_open else ''))
            d = _descriptor(p.name, desc, p.unit, rng, p.fixed, default)
        out.append((p.name, default, d))
    return out


def preset_physical(name: str, omega_n: float) -> PhysicalParams:
    """A paper preset as a physical gear set with natural frequency omega_n (rad/s)."""
    if name not in PRESETS:
        raise ParameterError('preset.name', name, "'' or one of " + ', '.join(sorted(PRESETS)))
    return PhysicalParams.from_dimensionless(PRESETS[name], omega_n=omega_n)


# ---------------------------------------------------------------- names across the boundary

#: Core keys -> ROS parameter names: the config's, and the inputs of VirtualGearPair. Gear-set
#: keys map to ``gear.<key>``. The one table that lets every refusal name what the user set.
CORE_TO_ROS = {
    **CONFIG_PARAMS, **INPUT_PARAMS, 'torque_command': 'operating_point.torque',
    'speed_command': 'operating_point.speed', 'torque': 'operating_point.torque',
}


def ros_name(core_key: str) -> str:
    """The ROS parameter a core key comes from (``khr1[0]`` -> ``gear.khr1[0]``)."""
    base, bracket, rest = core_key.partition('[')
    if base in CORE_TO_ROS:
        name = CORE_TO_ROS[base]
    elif base in PHYSICAL_SPEC or base in GEOMETRY_KEYS:
        name = GEAR_PREFIX + base
    else:
        name = base
    return name + bracket + rest


def unit_of(name: str) -> str:
    """The SI unit of a ROS parameter ('' if it has none)."""
    name = name.partition('[')[0]
    if name.startswith(GEAR_PREFIX) and name[len(GEAR_PREFIX):] in PHYSICAL_SPEC:
        return PHYSICAL_SPEC[name[len(GEAR_PREFIX):]].unit
    if name in NODE_PARAMS:
        unit = NODE_PARAMS[name][2]
        return '' if unit in ('', '1') else unit
    return ''


def refusal(e: Exception, changed: list[str] | tuple[str, ...] = ()) -> str:
    """One line for a refused value, naming the ROS parameter, the value in SI and the rule.

    ``changed`` names the parameters being set; it names the culprit of a cross-check (the
    stability of the fixed step) that no single core key owns.
    """
    if not isinstance(e, ParameterError):
        return str(e)
    if e.key == STEP_KEY:
        culprits = ', '.join(changed) or 'the gear set'
        return f'{culprits}: refused, the fixed real-time step would be unstable ({e.allowed})'
    name = ros_name(e.key)
    value = list(e.value) if isinstance(e.value, tuple) else e.value
    unit = unit_of(name)
    return f'{name} = {value!r}{" " + unit if unit else ""} is not allowed: {ros_words(e.allowed)}'


_CORE_NAMES = re.compile(r'(?<![\w.])(' + '|'.join(CONFIG_PARAMS) + r')\b')


def ros_words(rule: str) -> str:
    """A core rule as the ROS user reads it: ``torque_limit`` -> ``limits.torque_max``."""
    return _CORE_NAMES.sub(lambda m: CONFIG_PARAMS[m.group(1)], rule)


# ------------------------------------------------------------------------ overrides

_TYPE_WORDS = {
    ParameterType.PARAMETER_BOOL: 'a boolean', ParameterType.PARAMETER_INTEGER: 'an integer',
    ParameterType.PARAMETER_DOUBLE: 'a real number',
    ParameterType.PARAMETER_STRING: 'a string',
    ParameterType.PARAMETER_DOUBLE_ARRAY: 'a list of real numbers',
    ParameterType.PARAMETER_INTEGER_ARRAY: 'a list of integers',
}


class ParameterTypeError(ValueError):
    """A parameter given with a value of the wrong type (one line for the user)."""


def declared_type(default: Any, descriptor: ParameterDescriptor) -> int:
    """The ParameterType a declaration fixes (from the descriptor, else from the default)."""
    if descriptor.type != ParameterType.PARAMETER_NOT_SET:
        return descriptor.type
    return Parameter.Type.from_parameter_value(default).value


def coerce(name: str, value: Any, expected: int) -> Any:
    """Return ``value`` as the declared type of parameter ``name``.

    An integer is accepted as a real (and integer lists as real lists); any other mismatch
    raises :class:`ParameterTypeError` naming the parameter, the value and the type.
    """
    got = Parameter.Type.from_parameter_value(value).value
    if got == expected:
        return value
    if expected == ParameterType.PARAMETER_DOUBLE and got == ParameterType.PARAMETER_INTEGER:
        return float(value)
    if expected == ParameterType.PARAMETER_DOUBLE_ARRAY and got in (
            ParameterType.PARAMETER_INTEGER_ARRAY, ParameterType.PARAMETER_DOUBLE,
            ParameterType.PARAMETER_INTEGER):
        return [float(v) for v in (value if isinstance(value, (list, tuple)) else [value])]
    if expected == ParameterType.PARAMETER_STRING_ARRAY and (
            got == ParameterType.PARAMETER_STRING or value == []):
        return [value] if isinstance(value, str) else ['']   # one name, or none
    unit = unit_of(name)
    hint = ''
    if expected == ParameterType.PARAMETER_DOUBLE and isinstance(value, str):
        hint = (' (YAML 1.1 reads 3e8 as a string: write 3.0e+8)'
                if _looks_like_number(value) else '')
    raise ParameterTypeError(f'{name} = {value!r}: expected {_TYPE_WORDS.get(expected, "?")}'
                             f'{" in " + unit if unit else ""}{hint}')


def _looks_like_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def closest(name: str, names: list[str]) -> str:
    """' (did you mean X?)' naming every declared name about as close to a misspelled one, or ''.

    ``gear.khm`` is as close to ``gear.khm1`` as to ``gear.khm2``: both are named.
    """
    scores = sorted(((difflib.SequenceMatcher(None, name, n).ratio(), n) for n in names),
                    reverse=True)
    best = scores[0][0] if scores else 0.0
    if best < 0.6:
        return ''
    match = sorted(n for score, n in scores[:4] if score >= best - 0.02)
    return f" (did you mean {' or '.join(repr(m) for m in match)}?)"


def range_refusal(name: str, value: Any, descriptor: ParameterDescriptor) -> str:
    """One line if ``value`` is outside the descriptor's range of parameter ``name``, else ''.

    rclpy raises InvalidParameterValueException (a traceback) for an override out of its
    declared range; this names the parameter, the value, its unit and the allowed range instead.
    """
    ranges = list(descriptor.floating_point_range) or list(descriptor.integer_range)
    if not ranges or isinstance(value, (bool, str, list, tuple)):
        return ''
    lo, hi = ranges[0].from_value, ranges[0].to_value
    if lo <= value <= hi:
        return ''
    unit = unit_of(name)
    u = f' {unit}' if unit else ''
    if hi >= _UNBOUNDED:
        allowed = f'>= {lo:g}{u}'
    elif lo <= -_UNBOUNDED:
        allowed = f'<= {hi:g}{u}'
    else:
        allowed = f'from {lo:g} to {hi:g}{u}'
    return f'{name} = {value!r}{u} is out of range: allowed {allowed}'


def parameter_overrides(node: Node) -> dict[str, Parameter]:
    """The overrides a node was started with (command line, parameter files, constructor).

    A live view: replacing an entry changes the value its declaration will take. rclpy
    (Jazzy, 7.1) has no public API that shows the overrides before ``declare_parameter`` reads
    them: ``Node.__init__`` keeps them in ``Node._parameter_overrides`` (filled from the private
    C++ node) and only ``declare_parameter`` consults it, raising a traceback for a wrong type
    or a value out of range where a person who mistyped a value needs one line, and the
    accelerometer channels' parameters are declared for the names given. This is the one place
    that reads it; ``test_parameters.py`` pins it and fails when rclpy changes it.
    """
    return node._parameter_overrides  # noqa: SLF001 - no public API (see above)


def ros_args_files(argv: list[str]) -> list[str]:
    """The ``--params-file`` arguments inside ``--ros-args`` sections."""
    files, inside, i = [], False, 0
    while i < len(argv):
        a = argv[i]
        if a == '--ros-args':
            inside = True
        elif a == '--':
            inside = False
        elif inside and a == '--params-file' and i + 1 < len(argv):
            files.append(argv[i + 1])
            i += 1
        i += 1
    return files


def params_file_warnings(paths: list[str] | tuple[str, ...], fqn: str) -> list[str]:
    """A warning for every parameter file none of whose sections applies to node ``fqn``."""
    out = []
    for path in paths:
        try:
            with open(path) as f:
                doc = yaml.safe_load(f)
        except (OSError, yaml.YAMLError):
            continue                      # rcl has read it already, or refused it
        keys = list(doc) if isinstance(doc, dict) else []
        if not any(section_applies(str(k), fqn) for k in keys):
            out.append(f'parameter file {path} has no section for {fqn} (its sections: '
                       f"{', '.join(map(str, keys)) or 'none'}): none of its values apply; "
                       f"use '{fqn}:' or '/**:' above 'ros__parameters:'")
    return out
