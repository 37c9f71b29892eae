"""sim_node's parameters checked: overrides at start, a set refused with a reason, counted.

The validation side of the node's parameters (:class:`ParameterChecks`, mixed into
:class:`gear_dynamics.ros.sim_node.SimNode`): integers taken for reals, a wrong type or a value
out of range said in one line at start, a set of parameters refused with the reason the core
gives (the ROS names), and every refusal counted. Applying an accepted set is the node's own.
"""

from __future__ import annotations

from rcl_interfaces.msg import SetParametersResult
from rclpy.parameter import Parameter

from gear_dynamics.bag.writer import COMPRESSIONS
from gear_dynamics.model.faults import FAULT_PREFIX
from gear_dynamics.model.validation import ParameterError
from gear_dynamics.realtime import check_step
from gear_dynamics.ros.parameters import (
    closest,
    coerce,
    parameter_overrides,
    ParameterTypeError,
    range_refusal,
    refusal,
)
from gear_dynamics.settings.params_file import (
    GEAR_PREFIX,
    gear_set,
    input_config,
    realtime_config,
)

#: The input that each source parameter selects, and the topic of the other one.
MEASURED = {'speed': ('inputs.speed_source', 'joint_state', 'speed_measured'),
            'torque': ('inputs.torque_source', 'wrench', 'torque_measured')}


class StartupError(ValueError):
    """A parameter the node cannot start with (one line for the user, exit code 2)."""


#: Node parameters that rclpy itself declares or reads: not misspellings of ours.
_ROS_OWN = ('use_sim_time', 'start_type_description_service')
REDUCTIONS = ('mean', 'last')


class ParameterChecks:
    """The checks of :class:`SimNode`'s parameters (its ``_types``, ``_descriptors``)."""

    def _values(self) -> dict:
        return {n: self.get_parameter(n).value for n in self._names}

    def _check_overrides(self) -> None:
        """Take integers for reals; tell wrong types, values out of range, unknown names.

        Each in one line. The overrides are those of the command line and parameter files
        (:func:`parameter_overrides`: why rclpy's own store is read).
        """
        overrides = parameter_overrides(self)
        for name, param in list(overrides.items()):
            if name not in self._types:
                if name not in _ROS_OWN and not name.startswith('qos_overrides.'):
                    self.get_logger().warning(
                        f"unknown parameter '{name}' is ignored{closest(name, self._names)}")
                continue
            try:
                value = coerce(name, param.value, self._types[name])
            except ParameterTypeError as e:
                raise StartupError(str(e)) from None
            reason = range_refusal(name, value, self._descriptors[name])
            if reason:
                raise StartupError(reason)
            if value is not param.value:
                overrides[name] = Parameter(name, value=value)

    def _refusal(self, values: dict, changed: list[str]) -> str:
        """Why ``values`` cannot run ('' if they can), naming the ROS parameters."""
        try:
            cfg = realtime_config(values)
            phys = gear_set(values)
            if any(n.startswith((GEAR_PREFIX, FAULT_PREFIX, 'rates.')) for n in changed):
                check_step(phys, cfg)
            cfg.check_torque(values['operating_point.torque'], 'torque')
            cfg.check_speed(values['operating_point.speed'])
            if values['record.compression'] not in COMPRESSIONS:
                raise ParameterError('record.compression', values['record.compression'],
                                     'one of ' + ', '.join(COMPRESSIONS))
            input_config(values)
            if values['publish.reduction'] not in REDUCTIONS:
                raise ParameterError('publish.reduction', values['publish.reduction'],
                                     'one of ' + ', '.join(REDUCTIONS))
        except (ParameterError, TypeError, ValueError) as e:
            return refusal(e, [n for n in changed if n.startswith((GEAR_PREFIX, FAULT_PREFIX))]
                           or changed)
        return ''

    def _validate_parameters(self, params: list[Parameter]) -> SetParametersResult:
        values = self._values()
        values.update({p.name: p.value for p in params})
        names = [p.name for p in params]
        reason = self._refusal(values, names)
        for kind in MEASURED if hasattr(self, 'sim') else ():    # after the start only
            name = f'operating_point.{kind}'
            if not reason and name in names and self.sources[kind] != 'command':
                reason = self._two_sources(kind, name)
        return SetParametersResult(successful=not reason, reason=reason)

    def set_parameters_atomically(self, parameter_list: list[Parameter]) -> SetParametersResult:
        """Take integers for reals, name what is refused, and count every refusal.

        The parameter services call this; rclpy refuses descriptor violations before the
        on-set callback runs, so the count lives here.
        """
        unknown = [p.name for p in parameter_list if p.name not in self._types]
        try:
            if unknown:
                raise ParameterTypeError('undeclared parameter(s) ' + ', '.join(
                    f"'{n}'{closest(n, self._names)}" for n in unknown))
            parameter_list = [Parameter(p.name, value=coerce(p.name, p.value,
                                                             self._types[p.name]))
                              for p in parameter_list]
        except ParameterTypeError as e:
            result = SetParametersResult(successful=False, reason=str(e))
        else:
            # Out of the declared range: the same line as at start (parameter, value, unit and
            # range), not rclpy's own wording.
            reason = '; '.join(filter(None, (range_refusal(p.name, p.value,
                                                           self._descriptors[p.name])
                                             for p in parameter_list)))
            result = (SetParametersResult(successful=False, reason=reason) if reason else
                      super().set_parameters_atomically(parameter_list))
        if not result.successful:
            self._count_rejected_parameter()
            self.get_logger().warning(f'refused parameters: {result.reason}',
                                      throttle_duration_sec=1.0)
        return result

    def _count_rejected_parameter(self) -> None:
        self.rejected['parameters'] += 1
        self.stats.interval_rejected += 1

