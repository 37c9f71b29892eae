"""The node's parameter file (ROS 2 YAML) read into the core's parameter sets, without rclpy.

One layer below both of its readers: the ROS glue (``sim_node``) and the offline tools (``twin``,
``calibrate``, ``dataset``) take the same file with the same keys, units and ranges.
"""
