"""The virtual gear pair on a physical time grid: what the ROS node steps, without ROS.

``VirtualGearPair`` (``gear_pair``: the stepper; ``measured``: its measured inputs' schedule;
``replay``: its replay of a run; ``outputs``: its per-tick outputs, regime and orders), its
``TimeGrid`` (``time_grid``: sample index <-> integer ns), the command shaping (``commands``),
the impact window (``window``), the speed filter and the inputs' counters (``inputs``),
``RealtimeConfig`` with the command limits
and the stability check of the fixed step (``config``), the ``Batch`` of samples it returns and
the ``RunEvent`` log (``events``). Imports ``gear_dynamics.model`` and ``gear_dynamics.dsp``.
"""

from gear_dynamics.realtime.config import (
    check_step,
    RealtimeConfig,
    spectral_radius,
    STABILITY_LIMIT,
    STEP_KEY,
    TICK_RATE,
)
from gear_dynamics.realtime.events import Batch, Health, RunEvent
from gear_dynamics.realtime.gear_pair import compile_kernels, VirtualGearPair
from gear_dynamics.realtime.window import ImpactWindow

__all__ = ['Batch', 'check_step', 'compile_kernels', 'Health', 'ImpactWindow', 'RealtimeConfig',
           'RunEvent', 'spectral_radius', 'STABILITY_LIMIT', 'STEP_KEY', 'TICK_RATE',
           'VirtualGearPair']
