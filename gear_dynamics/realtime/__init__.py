"""The virtual gear pair on a physical time grid: what the ROS node steps, without ROS.

``VirtualGearPair`` (the stepper, its command shaping and time grid), ``RealtimeConfig`` and the
stability check of its fixed step, the ``Batch`` of samples it returns and the ``RunEvent`` log
that replays a run. Imports only ``gear_dynamics.model``.
"""

from gear_dynamics.realtime.config import (
    check_step,
    RealtimeConfig,
    spectral_radius,
    STABILITY_LIMIT,
    STEP_KEY,
)
from gear_dynamics.realtime.events import Batch, Health, RunEvent
from gear_dynamics.realtime.gear_pair import VirtualGearPair
from gear_dynamics.realtime.window import ImpactWindow

__all__ = ['Batch', 'check_step', 'Health', 'ImpactWindow', 'RealtimeConfig', 'RunEvent',
           'spectral_radius', 'STABILITY_LIMIT', 'STEP_KEY', 'VirtualGearPair']
