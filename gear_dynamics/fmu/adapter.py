"""What both FMU adapters share: the unit, its variables, the step's status and the log.

:class:`GearPairAdapter` is mixed into a packager's slave class (``fmi3``: pythonfmu3's
``Fmi3Slave``; ``fmi2``: pythonfmu's ``Fmi2Slave``), which gives it ``register_variable`` and
``log``; the subclass says how a :class:`~gear_dynamics.fmu.interface.Variable` is declared in
its FMI version and how a step's status is returned. Nothing here raises into the importer: a
refused value is an error status with its one line in the FMU's log (an exception would be
the packager's fatal status).
"""

from __future__ import annotations

from typing import Any

from gear_dynamics import __version__
from gear_dynamics.fmu.description import MODEL_IDENTIFIER, read_settings
from gear_dynamics.fmu.interface import interface, Variable
from gear_dynamics.fmu.unit import CoSimulationUnit

DESCRIPTION = ('Spiral bevel gear pair (Li, Li & Zheng 2010): 8-DOF nonlinear mesh with '
               'time-varying drive/coast stiffness, backlash, static transmission error and '
               'bearing compliance; gear_dynamics ' + __version__)
#: The default experiment: 1 s at 1 ms communication steps.
DEFAULT_STOP = 1.0
DEFAULT_STEP = 1e-3


class GearPairAdapter:
    """The FMU's slave, whichever FMI version: a :class:`CoSimulationUnit` behind it."""

    log: Any
    register_variable: Any
    #: The packager's error and warning statuses (subclass).
    _ERROR: Any
    _WARNING: Any

    def _declare(self, var: Variable, getter: Any, setter: Any) -> Any:
        """The packager's variable object for ``var`` (subclass)."""
        raise NotImplementedError

    def _status(self, ok: bool) -> Any:
        """What ``do_step`` returns for a step done or refused (subclass)."""
        raise NotImplementedError

    def _setup(self, **kwargs: Any) -> None:
        settings, built_with = read_settings(kwargs.get('resources'))
        self.modelName = MODEL_IDENTIFIER
        self.description = DESCRIPTION
        self.author = 'gear_dynamics'
        self.version = __version__
        self.license = 'Apache-2.0'
        self.unit = CoSimulationUnit(interface(settings))
        self._start_time = 0.0
        if built_with != __version__:
            self._log_warning(f'built with gear_dynamics {built_with}, running on {__version__}:'
                              ' the engine may not give the same bits')
        for var in self.unit.interface.variables:
            setter = None if var.causality == 'output' else self._setter(var.name)
            self.register_variable(self._declare(var, self._getter(var.name), setter),
                                   nested=False)

    def _getter(self, name: str) -> Any:
        return lambda: self.unit.get(name)

    def _setter(self, name: str) -> Any:
        return lambda value: self.unit.set(name, value)

    def _log_error(self, message: str) -> None:
        self.log(message, self._ERROR)

    def _log_warning(self, message: str) -> None:
        self.log(message, self._WARNING)

    def exit_initialization_mode(self) -> None:
        """Build the twin from the start values; a refusal is logged, the first step fails."""
        message = self.unit.start(self._start_time)
        if message is not None:
            self._log_error(message)

    def do_step(self, current_time: float, step_size: float, *args: Any) -> Any:
        """Step the twin from ``current_time`` over ``step_size`` seconds."""
        message = self.unit.step(current_time, step_size)
        if message is not None:
            self._log_error(message)
            return self._status(False)
        return self._status(True)

    def terminate(self) -> None:
        """Free the twin and its buffers (the instance itself goes with the importer's free)."""
        self.unit.free()

    def _get_fmu_state(self) -> Any:
        return self.unit.snapshot()

    def _set_fmu_state(self, state: Any) -> None:
        self.unit.restore(state)
