"""The twin's sensors: what a rig measures, computed from the model's full-rate states.

Pure core (no ROS): the housing accelerometers (:mod:`.accelerometer`), the shaft encoders and
a tachometer (:mod:`.encoders`). Each takes the full-rate arrays a
:class:`gear_dynamics.realtime.Batch` carries and keeps its own state from one batch to the
next, so that a signal is the same however it is cut into ticks.
"""

from gear_dynamics.sensors.accelerometer import (
    Accelerometer,
    AccelerometerBank,
    accelerometers_from,
    DEFAULT_ACCELEROMETERS,
    HousingMode,
    levels,
)
from gear_dynamics.sensors.encoders import (
    DEFAULT_TACHOMETER,
    shaft_angles,
    Tachometer,
    TachometerSpec,
)

__all__ = ['Accelerometer', 'AccelerometerBank', 'DEFAULT_ACCELEROMETERS', 'HousingMode',
           'levels', 'accelerometers_from', 'DEFAULT_TACHOMETER', 'shaft_angles', 'Tachometer',
           'TachometerSpec']
