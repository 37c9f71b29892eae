"""gear_dynamics: nonlinear dynamics of a spiral bevel gear pair as a ROS 2 virtual sensor.

The core (``params``, ``model``, ``engine``, ``analysis``, ``sweep``) is pure Python + numpy +
numba and knows nothing of ROS; ``gear_dynamics.ros`` holds the thin rclpy glue.
"""

__version__ = '0.1.0'
