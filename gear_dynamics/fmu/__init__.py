"""The twin as an FMI co-simulation unit, for bench models outside ROS.

``interface`` (the model variables: inputs, outputs and every ``gear.*`` / ``faults.*``
parameter, with units and ranges), ``unit`` (:class:`CoSimulationUnit`: FMI's life cycle over
:class:`gear_dynamics.realtime.VirtualGearPair`, without FMI), ``description`` (the model
description's units, ranges and the settings file inside an FMU), the adapters ``fmi3``
(pythonfmu3, FMI 3.0) and ``fmi2`` (pythonfmu, FMI 2.0), and ``build`` (``gear-dynamics fmu``).
Imports ``model``, ``realtime``, ``sensors`` and ``settings``; the packagers only in the
adapters and ``build``, so the rest runs without them.
"""

from gear_dynamics.fmu.interface import Interface, interface, Variable
from gear_dynamics.fmu.unit import CoSimulationUnit

__all__ = ['CoSimulationUnit', 'Interface', 'interface', 'Variable']
