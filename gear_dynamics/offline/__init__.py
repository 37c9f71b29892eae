"""Work on recordings and on the rig's runs, without ROS: above ``bag`` and ``realtime``.

``analysis`` (spectrum, A per window, order tracking, two recordings compared), ``plots``,
``export`` (CSV / Parquet), ``twin`` (a recording's events, its re-simulation, the twin of a
rig's bag), ``runup`` (a virtual run-up recorded as the node records), ``measurement`` (what
the rig measured, read from a recording), ``rig_inputs`` (a rig bag's measured speed and
torque) and ``calibrate`` (the twin fitted to a measurement). The parameter file they read is
:mod:`gear_dynamics.settings`.
"""

from gear_dynamics.dsp.spectrum import spectrum
from gear_dynamics.offline.analysis import analyze, compare_orders
from gear_dynamics.offline.export import export
from gear_dynamics.offline.plots import plot_analysis, plot_comparison, plot_condition
from gear_dynamics.offline.twin import recorded_events, resimulate

__all__ = ['analyze', 'compare_orders', 'export', 'plot_analysis', 'plot_comparison',
           'plot_condition', 'recorded_events', 'resimulate', 'spectrum']
