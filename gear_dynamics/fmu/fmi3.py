"""The FMI 3.0 co-simulation slave (pythonfmu3): the script an FMU's resources import.

Only this module and ``build`` import pythonfmu3. Inside an FMU, the packager's own copy (in
its resources) is the one imported.
"""

from __future__ import annotations

from typing import Any

from pythonfmu3 import (
    DefaultExperiment,
    Float64,
    Fmi3Causality,
    Fmi3Slave,
    Fmi3Status,
    Fmi3StepResult,
    Fmi3Variability,
    Int32,
    String,
    Unit,
)

from gear_dynamics.fmu.adapter import DEFAULT_STEP, DEFAULT_STOP, GearPairAdapter
from gear_dynamics.fmu.description import MODEL_IDENTIFIER, set_ranges, UNITS, units_used
from gear_dynamics.fmu.interface import Variable
from gear_dynamics.fmu.pin import pin, PIN_NAME

_FMI3_TYPES = {'real': Float64, 'int': Int32, 'text': String}
#: A step's results (immutable: one each, not one a step).
_DONE = Fmi3StepResult(status=Fmi3Status.ok)
_REFUSED = Fmi3StepResult(status=Fmi3Status.error)


class GearPairFmi3(GearPairAdapter, Fmi3Slave):
    """The gear pair as an FMI 3.0 co-simulation slave (see :mod:`gear_dynamics.fmu.unit`)."""

    _ERROR = Fmi3Status.error
    _WARNING = Fmi3Status.warning

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        if kwargs.get('instance_name') == PIN_NAME:
            return
        # FMI 3.0 declares its independent variable: the communication time, s.
        self.register_variable(Float64('time', causality=Fmi3Causality.independent,
                                       variability=Fmi3Variability.continuous,
                                       description='simulation time', unit='s',
                                       getter=lambda: self.unit.time), nested=False)
        self._setup(**kwargs)
        self.default_experiment = DefaultExperiment(start_time=0.0, stop_time=DEFAULT_STOP,
                                                    step_size=DEFAULT_STEP)
        names = ['s'] + [u for u in units_used(self.unit.interface) if u != 's']
        self.register_units([Unit(name, **UNITS[name]) for name in names])
        try:        # pythonfmu3's library would release its guard twice at unload
            pin(kwargs.get('resources'), MODEL_IDENTIFIER)
        except (OSError, AttributeError, TypeError) as e:   # the FMU runs; its exit may not
            self._log_warning(f'could not pin the FMU library ({e}): a tool may crash at exit'
                              ' (see gear_dynamics.fmu.pin)')

    def _declare(self, var: Variable, getter: Any, setter: Any) -> Any:
        kw: dict[str, Any] = dict(causality=getattr(Fmi3Causality, var.causality),
                                  variability=getattr(Fmi3Variability, var.variability),
                                  description=var.description, getter=getter, setter=setter)
        if var.kind == 'real' and var.unit:
            kw['unit'] = var.unit
        return _FMI3_TYPES[var.kind](var.name, **kw)

    def _status(self, ok: bool) -> Fmi3StepResult:
        return _DONE if ok else _REFUSED

    def setup_experiment(self, start_time: float) -> None:
        """Take the start time (the twin's sample 0)."""
        self._start_time = float(start_time)

    def to_xml(self, model_options: dict[str, str] = {}) -> Any:  # noqa: B006 - the base's
        """The model description, with every range on its variable."""
        root = super().to_xml(model_options)
        set_ranges(root, self.unit.interface)
        return root
