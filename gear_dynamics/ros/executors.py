"""The executor sim_node spins in, the spin loop that ends on a signal, and the input drain.

Measured side by side (``bench/bench_inputs.py``, README: Every measured input taken): the
single-threaded executor with every measured input's callback draining its subscription
(:func:`drain`) took every input of a rig's 1 kHz streams over ten minutes, quiet and beside two
busy processes; rclpy's EventsExecutor took every input quiet but stalled on a loaded machine.
``GEAR_DYNAMICS_EXECUTOR`` picks one.
"""

from __future__ import annotations

from collections.abc import Callable
import gc
import sys
from typing import Any

from rclpy.context import Context
from rclpy.executors import Executor, MultiThreadedExecutor, SingleThreadedExecutor
from rclpy.subscription import Subscription

from gear_dynamics.ros.node_parameters import StartupError
from gear_dynamics.ros.signals import SignalGate

#: The executors ``GEAR_DYNAMICS_EXECUTOR`` selects (README: Executor, measured side by side).
EXECUTORS = ('single', 'multi', 'events')
#: The one sim_node spins in unless told otherwise. The EventsExecutor takes every input of a
#: rig's 1 kHz streams on a quiet machine, but on a loaded one it was measured to stop delivering
#: the subscriptions (2.5-3.3 % taken over 10 minutes, the inputs then stale) while its timers
#: ran on; the single-threaded one, its inputs drained, took all of them and never stalled.
DEFAULT_EXECUTOR = 'single'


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
                  'single-threaded executor (the default)',
                  file=sys.stderr)
            return SingleThreadedExecutor(context=context)
        return EventsExecutor(context=context)
    raise StartupError(f"GEAR_DYNAMICS_EXECUTOR = {name!r}: one of {', '.join(EXECUTORS)}")


def spin_until_signal(executor: Executor, gate: SignalGate,
                      wake_period: float = 0.05) -> None:
    """Spin until ``gate`` has seen a signal (or the context shuts down).

    ``rcl_wait`` returns at least every ``wake_period`` seconds, so a signal that arrives while
    nothing else wakes the executor (use_sim_time with a stopped /clock) still ends the loop.

    The process's start-up (modules, compiled kernels, the node) is frozen out of the cyclic
    collector first (``gc.freeze``): a full pass over it took 70-140 ms on a 2-core EPYC,
    holding the interpreter lock through a tick (with tracking on, two missed deadlines in
    every 30 s run, each at a full pass); a pass then scans what the run made since. What is
    garbage already is collected first, so that nothing dead stays frozen.
    """
    gc.collect()
    gc.freeze()
    gate.open()
    while not gate.requested and executor.context.ok():
        executor.spin_once(timeout_sec=wake_period)


def drain(subscription: Subscription, on_message: Callable[[Any], None],
          most: int | None = None) -> int:
    """Hand ``on_message`` what is already queued on ``subscription``, ``most`` at the most.

    ``most`` defaults to the subscription's history depth. Called from the subscription's
    callback (:func:`drained`): the executor gave it one message; the others that arrived
    meanwhile are taken here, in the same wake, rather than a wait-set rebuild each (what the
    single-threaded executor costs per message; a node that fell behind catches up a history
    at a time, measured in ``bench/bench_inputs.py``). Uses the subscription handle's
    ``take_message`` as rclpy's own executors call it (no public equivalent in Jazzy's rclpy
    7.1; ``test_node_measured`` pins it). Returns how many.
    """
    if most is None:
        most = max(subscription.qos_profile.depth, 1)
    handle = subscription.handle
    with handle:
        for n in range(most):
            taken = handle.take_message(subscription.msg_type, subscription.raw)
            if taken is None:
                return n
            on_message(taken[0])
    return most


def drained(subscription: Subscription) -> Subscription:
    """``subscription`` with its callback now also taking what queued behind each message.

    The callback (one argument: the message) is wrapped once, through rclpy's public
    ``Subscription.callback`` setter: every message it is handed is followed by
    :func:`drain` of the rest.
    """
    on_message = subscription.callback

    def callback(first: Any) -> None:
        on_message(first)
        drain(subscription, on_message)
    subscription.callback = callback
    return subscription
