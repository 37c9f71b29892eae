"""The executor sim_node spins in, and the spin loop that ends on a signal.

Measured side by side (``bench/bench_inputs.py``, README: Executor): rclpy's EventsExecutor takes
every measured input of a rig's 1 kHz streams where the single-threaded one drops a tenth to a
half; ``GEAR_DYNAMICS_EXECUTOR`` picks another for a comparison or a rclpy without it.
"""

from __future__ import annotations

import sys

from rclpy.context import Context
from rclpy.executors import Executor, MultiThreadedExecutor, SingleThreadedExecutor

from gear_dynamics.ros.node_parameters import StartupError
from gear_dynamics.ros.signals import SignalGate

#: The executors ``GEAR_DYNAMICS_EXECUTOR`` selects (README: Executor, measured side by side).
EXECUTORS = ('single', 'multi', 'events')
#: The one sim_node spins in unless told otherwise: the only one that takes every input.
DEFAULT_EXECUTOR = 'events'


def make_executor(name: str, context: Context | None = None) -> Executor:
    """The executor ``name`` (one of :data:`EXECUTORS`) of ``context`` (default: rclpy's).

    StartupError naming them for another name.
    """
    if name == 'single':
        return SingleThreadedExecutor(context=context)
    if name == 'multi':
        # Measured for comparison only: the node's callbacks share its default (mutually
        # exclusive) group, so two threads take turns, at the cost of their hand-overs.
        return MultiThreadedExecutor(num_threads=2, context=context)
    if name == 'events':
        try:
            from rclpy.experimental import EventsExecutor
        except ImportError:     # an rclpy older than Jazzy's 7.1 releases that carry it
            print('sim_node: rclpy has no EventsExecutor (rclpy.experimental); spinning the '
                  'single-threaded executor, which drops measured inputs at 1 kHz',
                  file=sys.stderr)
            return SingleThreadedExecutor(context=context)
        return EventsExecutor(context=context)
    raise StartupError(f"GEAR_DYNAMICS_EXECUTOR = {name!r}: one of {', '.join(EXECUTORS)}")


def spin_until_signal(executor: Executor, gate: SignalGate,
                      wake_period: float = 0.05) -> None:
    """Spin until ``gate`` has seen a signal (or the context shuts down).

    ``rcl_wait`` returns at least every ``wake_period`` seconds, so a signal that arrives while
    nothing else wakes the executor (use_sim_time with a stopped /clock) still ends the loop.
    """
    gate.open()
    while not gate.requested and executor.context.ok():
        executor.spin_once(timeout_sec=wake_period)


