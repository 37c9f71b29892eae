"""Recordings: the rosbag2 bag layout, the MCAP writer, the reader and the offline tools.

No rclpy: imports ``model``, ``study`` and ``realtime`` only. ``layout`` owns what a recording
contains (topics, sample fields, metadata schema), ``mcap_writer`` and ``writer`` write bags,
``reader`` reads them back, ``tools`` analyzes, exports and re-simulates them.
"""

from gear_dynamics.bag.reader import (
           bad_input_errors,
           bag_files,
           read,
           read_bag,
           Recording,
           RecordingError,
)
from gear_dynamics.bag.tools import (
           analyze,
           compare_orders,
           export,
           plot_analysis,
           plot_comparison,
           recorded_events,
           resimulate,
           spectrum,
)

__all__ = ['analyze', 'bad_input_errors', 'bag_files', 'compare_orders', 'export',
           'plot_analysis', 'plot_comparison', 'read',
           'read_bag', 'recorded_events', 'Recording', 'RecordingError', 'resimulate',
           'spectrum']
