"""The FMI 2.0 co-simulation slave (pythonfmu): for tools that take 2.0 only (fmi_adapter).

Only this module and ``build`` import pythonfmu. pythonfmu declares neither units nor ranges;
they are added to its model description here (``UnitDefinitions``, ``unit``, ``min``,
``max``).
"""

from __future__ import annotations

from typing import Any
from xml.etree.ElementTree import Element

from pythonfmu import (
    DefaultExperiment,
    Fmi2Causality,
    Fmi2Slave,
    Fmi2Variability,
    Integer,
    Real,
    String,
)
from pythonfmu.enums import Fmi2Status

from gear_dynamics.fmu.adapter import DEFAULT_STEP, DEFAULT_STOP, GearPairAdapter
from gear_dynamics.fmu.description import set_ranges, unit_element, units_used
from gear_dynamics.fmu.interface import Variable

_FMI2_TYPES = {'real': Real, 'int': Integer, 'text': String}


class GearPairFmi2(GearPairAdapter, Fmi2Slave):
    """The gear pair as an FMI 2.0 co-simulation slave (see :mod:`gear_dynamics.fmu.unit`)."""

    _ERROR = Fmi2Status.error
    _WARNING = Fmi2Status.warning

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self._setup(**kwargs)
        self.default_experiment = DefaultExperiment(start_time=0.0, stop_time=DEFAULT_STOP,
                                                    step_size=DEFAULT_STEP)

    def _declare(self, var: Variable, getter: Any, setter: Any) -> Any:
        # The integer outputs are Real in 2.0: fmi_adapter, the FMI 2.0 importer of ROS,
        # reads every output as a Real (a std_msgs/Float64 topic), and pythonfmu refuses a
        # Real read of an Integer as a fatal error. 0, 1, 2 are exact either way.
        kind = 'real' if var.kind == 'int' and var.causality == 'output' else var.kind
        return _FMI2_TYPES[kind](var.name, causality=getattr(Fmi2Causality, var.causality),
                                variability=getattr(Fmi2Variability, var.variability),
                                description=var.description, getter=getter, setter=setter)

    def _status(self, ok: bool) -> bool:
        # pythonfmu 0.7 turns False into fmi2Discard with fmi2Terminated set (its strongest
        # status short of an exception, which is fmi2Fatal): the importer stops, cleanly.
        return ok

    def setup_experiment(self, start_time: float, stop_time: float | None = None,
                         tolerance: float | None = None) -> None:
        """Take the start time (the twin's sample 0)."""
        self._start_time = float(start_time)

    def to_xml(self, model_options: dict[str, str] = {}) -> Any:  # noqa: B006 - the base's
        """The model description, with the units and every range on its variable."""
        root = super().to_xml(model_options)
        iface = self.unit.interface
        units = Element('UnitDefinitions')
        for name in units_used(iface):
            units.append(unit_element(name))
        root.insert(list(root).index(root.find('CoSimulation')) + 1, units)
        by_name = iface.by_name
        for node in root.find('ModelVariables'):
            var = by_name.get(node.get('name'))
            if var is not None and var.kind == 'real' and var.unit:
                node[0].set('unit', var.unit)
        set_ranges(root, iface)
        # Every output is calculated at initialization (from the start values): FMI 2.0 lists
        # them as initial unknowns too (pythonfmu lists them as outputs only).
        structure = root.find('ModelStructure')
        initial = Element('InitialUnknowns')
        for unknown in structure.find('Outputs'):
            initial.append(Element('Unknown', {'index': unknown.get('index')}))
        structure.append(initial)
        return root

