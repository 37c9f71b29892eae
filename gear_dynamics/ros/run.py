"""The ``sim_node`` executable: signal handling first, then the imports, then the node.

``ros2 run gear_dynamics sim_node`` starts here. The imports of rclpy, numpy and numba take a
second; a SIGINT or SIGTERM during them (or during the kernel compilation) still exits with 0.
"""

from __future__ import annotations

import sys


def main(args: list[str] | None = None) -> int:
    """Install the signal gate, import the node, run it; returns the exit code."""
    from gear_dynamics.ros.signals import SignalGate
    gate = SignalGate()                  # records a signal during the imports
    from gear_dynamics.ros import sim_node
    return sim_node.main(args, gate)


if __name__ == '__main__':
    sys.exit(main())
