"""The executor sim_node spins in, and the spin loop that ends on a signal.

Measured side by side (``bench/bench_inputs.py``, README: Executor): rclpy's EventsExecutor takes
every measured input of a rig's 1 kHz streams where the single-threaded one drops a tenth to a
half; ``GEAR_DYNAMICS_EXECUTOR`` picks another for a comparison or a rclpy without it.
"""

from __future__ import annotations

from rclpy.executors import (
    Executor,
    MultiThreadedExecutor,
    SingleThreadedExecutor,
)

from gear_dynamics.ros.node_parameters import StartupError
from gear_dynamics.ros.signals import SignalGate

#: The executors ``GEAR_DYNAMICS_EXECUTOR`` selects (README: Executor, measured side by side).
EXECUTORS = ('single', 'multi', 'events')


DEFAULT_EXECUTOR = 'events'


def make_executor(name: str) -> Executor:
    """The executor ``name`` (one of :data:`EXECUTORS`); StartupError naming them otherwise."""
    if name == 'single':
        return SingleThreadedExecutor()
    if name == 'multi':
        # The tick, the inputs and the services in their own groups (SimNode's callback
        # groups): an input is taken while a tick integrates.
        return MultiThreadedExecutor(num_threads=2)
    if name == 'events':
        from rclpy.experimental import EventsExecutor
        return EventsExecutor()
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


