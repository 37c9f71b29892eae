"""The rclpy glue: sim_node and what runs beside it (replay, live command and monitor).

Thin over the core: messages, parameters, timers and services translated to core calls. Only
this layer imports rclpy (``diagnostics`` is pure logic, kept beside the node it serves).
"""
