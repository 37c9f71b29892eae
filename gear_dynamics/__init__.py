"""gear_dynamics: nonlinear dynamics of a spiral bevel gear pair as a ROS 2 virtual sensor.

The layers, each a subpackage (README, Layout): ``model`` (parameters, the gear-pair model, its
kernels and integrators) and ``dsp`` (order tracking) at the ground; ``study`` (sweeps,
periodic orbits, the paper's figures) and ``realtime`` (the virtual gear pair on a physical
time grid) on them; ``bag`` (the recording format); ``offline`` (analysis, export,
re-simulation, run-ups and calibration of recordings); ``ros`` (the thin rclpy glue: sim_node,
replay, live) and ``cli`` (``gear-dynamics``). Only ``ros`` needs rclpy.
"""

__version__ = '0.1.0'
