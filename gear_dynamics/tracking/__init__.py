"""Tracking: the twin fitted to the rig while it runs, and told when the gear pair changes.

A layer of its own, below the ROS glue and the offline tools, which run the same tracker:
``settings`` (what is tracked, the windows, the detector's levels), ``estimator`` (a window's
Gauss-Newton step with the exact sensitivities; the tracked estimate's update), ``detector``
(the CUSUM and the alarms), ``tracker`` (windows fed from a running twin, their records).
"""

from gear_dynamics.tracking.detector import ChangeDetector, ParameterAlarm
from gear_dynamics.tracking.estimator import track_update, window_fit, WindowFit
from gear_dynamics.tracking.settings import cusum_arl, cusum_threshold, TrackSettings
from gear_dynamics.tracking.tracker import (
    alarm_lines,
    EncoderTE,
    run_tracker,
    Tracker,
    TrackRecord,
)

__all__ = ['alarm_lines', 'ChangeDetector', 'cusum_arl', 'cusum_threshold', 'EncoderTE',
           'ParameterAlarm', 'run_tracker', 'track_update', 'Tracker', 'TrackRecord',
           'TrackSettings', 'window_fit', 'WindowFit']
