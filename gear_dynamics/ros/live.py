"""Command and watch a running sim_node with rclpy alone (``gear-dynamics command`` / ``monitor``).

For a machine with the PyPI wheels and no ``ros2`` command line: what ``ros2 param set``,
``ros2 service call`` and ``ros2 topic echo`` would do, through the node's own parameter
services and topics. Torque and speed go through ``operating_point.torque`` / ``.speed``, so the
node's answer (accepted, or refused with the reason) comes back in one line.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
import math
import time
from typing import Any, TextIO

from diagnostic_msgs.msg import DiagnosticArray
from rcl_interfaces.srv import SetParameters
import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_srvs.srv import SetBool, Trigger
import yaml

from gear_dynamics.bag.layout import TOPIC_NAMES, TOPICS
from gear_dynamics.model.geometry import RPM
from gear_dynamics.ros.diagnostics import (
    CONDITION_STATUS,
    NODE_STATUS,
    RIG_CONDITION_STATUS,
    TRACKING_STATUS,
)
from gear_dynamics.ros.messages import qos


def node_name(target: str) -> str:
    """The fully qualified name of a node given as ``sim_node``, ``/rig1/sim_node``, ..."""
    target = target.strip()
    return target if target.startswith('/') else '/' + target


def namespace_of(fqn: str) -> str:
    """The namespace of a fully qualified node name ('' for the root)."""
    return fqn.rsplit('/', 1)[0]


def parse_value(text: str) -> Any:
    """A parameter value typed on a command line: YAML, except that ``3e8`` is a real.

    YAML 1.1 (what ``ros2 param set`` uses) reads ``3e8`` as a string; a person means a number.
    """
    value = yaml.safe_load(text)
    if isinstance(value, str):
        try:
            return float(value)
        except ValueError:
            return value
    return value


@dataclass(frozen=True)
class Answer:
    """One request and the node's answer to it."""

    request: str
    ok: bool
    message: str

    def line(self) -> str:
        """The answer as one line."""
        return f"{self.request}: {'ok' if self.ok else 'refused'}" + (
            f': {self.message}' if self.message else '')


def _call(node: Node, executor: SingleThreadedExecutor, client: Any, request: Any,
          timeout: float) -> Any:
    if not client.wait_for_service(timeout_sec=timeout):
        raise TimeoutError(f'no service {client.srv_name} after {timeout:g} s (is sim_node '
                           'running, in this ROS_DOMAIN_ID?)')
    future = client.call_async(request)
    executor.spin_until_future_complete(future, timeout_sec=timeout)
    if not future.done():
        raise TimeoutError(f'{client.srv_name} did not answer in {timeout:g} s')
    return future.result()


def command(node: Node, executor: SingleThreadedExecutor, target: str,
            parameters: Mapping[str, Any], *, reset: bool = False, record: bool | None = None,
            timeout: float = 10.0) -> list[Answer]:
    """Set parameters of, reset and switch the recording of the sim_node named ``target``.

    Parameters
    ----------
    node, executor : rclpy node and executor
        Where the clients live.
    target : str
        The node's name (``/sim_node``, ``/rig1/sim_node``).
    parameters : mapping
        ROS parameter name -> value; torque (``operating_point.torque``, N*m) and speed
        (``operating_point.speed``, rad/s) among them act as commands.
    reset : bool
        Call ``~/reset`` (back to the static equilibrium) after the parameters.
    record : bool or None
        Call ``~/set_recording`` with it (None: leave the recording as it is).
    timeout : float
        Longest wait for each service, s.

    Returns
    -------
    list of Answer
        One per request, in order.
    """
    fqn = node_name(target)
    out = []
    if parameters:
        client = node.create_client(SetParameters, f'{fqn}/set_parameters')
        req = SetParameters.Request(parameters=[
            Parameter(k, value=v).to_parameter_msg() for k, v in parameters.items()])
        results = _call(node, executor, client, req, timeout).results
        out += [Answer(f'{k} = {v!r}', r.successful, r.reason)
                for (k, v), r in zip(parameters.items(), results)]
    if reset:
        res = _call(node, executor, node.create_client(Trigger, f'{fqn}/reset'),
                    Trigger.Request(), timeout)
        out.append(Answer('reset', res.success, res.message))
    if record is not None:
        res = _call(node, executor, node.create_client(SetBool, f'{fqn}/set_recording'),
                    SetBool.Request(data=record), timeout)
        out.append(Answer(f"recording {'on' if record else 'off'}", res.success, res.message))
    return out


def _number(values: Mapping[str, str], key: str) -> float:
    try:
        return float(values.get(key, 'nan'))
    except ValueError:
        return math.nan


def view(fqn: str, level: str, message: str, values: Mapping[str, str],
         orders: JointState | None) -> list[str]:
    """The monitor's lines for one diagnostics status and the latest order amplitudes."""
    speed, torque = _number(values, 'pinion_speed_rad_s'), _number(values, 'torque_nm')
    a = _number(values, 'A_m')
    lines = [
        f'{fqn}  {level} {message}',
        f"  real-time factor {_number(values, 'real_time_factor'):.3f}   lag "
        f"{_number(values, 'lag_ms'):.2f} ms (max {_number(values, 'lag_max_ms'):.2f})   "
        f"missed deadlines {values.get('missed_deadlines', '?')}   ticks "
        f"{values.get('ticks', '?')}",
        f'  speed {speed:.2f} rad/s ({speed / RPM:.0f} rpm) from '
        f"{values.get('speed_source', '?')}   torque {torque:.2f} N*m from "
        f"{values.get('torque_source', '?')}",
        f"  A {a * 1e6:.3f} um   regime {values.get('regime', '?')}   integrator resets "
        f"{values.get('integrator_resets', '?')}   rejected inputs "
        f"{values.get('rejected_inputs', '?')}",
    ]
    if orders is not None:
        amp = dict(zip(orders.name, orders.position))
        mesh = dict(zip(orders.name, orders.velocity)).get('order_1', math.nan)
        lines.append(f'  mesh {mesh:.1f} Hz   DTE orders (um): ' + '  '.join(
            f'{n.removeprefix("order_")}x {amp[n] * 1e6:.3g}' for n in orders.name
            if n.startswith('order_')))
    lines.append(f"  recording {values.get('recording', '?')}")
    return lines


def level_name(status: Any) -> str:
    """A DiagnosticStatus's level by name (its ``level`` is one byte)."""
    return {0: 'OK', 1: 'WARN', 2: 'ERROR', 3: 'STALE'}.get(status.level[0], '?')


class Monitor:
    """Keeps the newest diagnostics status of one sim_node and its order amplitudes."""

    def __init__(self, node: Node, target: str) -> None:
        self.fqn = node_name(target)
        self.status = None
        self.condition = None
        #: The rig's own condition and the tracking, where the node runs them.
        self.rig_condition = None
        self.tracking = None
        self.orders: JointState | None = None
        self.updates = 0
        node.create_subscription(DiagnosticArray, TOPIC_NAMES['diagnostics'], self._on_diag,
                                 qos(TOPICS['diagnostics']))
        ns = namespace_of(self.fqn)
        node.create_subscription(JointState, f"{ns}/{TOPIC_NAMES['order_amplitudes']}",
                                 self._on_orders, qos(TOPICS['order_amplitudes']))

    def _on_diag(self, msg: DiagnosticArray) -> None:
        for status in msg.status:                 # statuses of other nodes are theirs
            if status.name == f'{self.fqn}: {NODE_STATUS}':
                self.status = status
                self.updates += 1
            elif status.name == f'{self.fqn}: {CONDITION_STATUS}':
                self.condition = status
            elif status.name == f'{self.fqn}: {RIG_CONDITION_STATUS}':
                self.rig_condition = status
            elif status.name == f'{self.fqn}: {TRACKING_STATUS}':
                self.tracking = status

    def _on_orders(self, msg: JointState) -> None:
        self.orders = msg

    def lines(self) -> list[str]:
        """The current view ([] before the first status)."""
        if self.status is None:
            return []
        level = level_name(self.status)
        lines = view(self.fqn, level, self.status.message,
                     {kv.key: kv.value for kv in self.status.values}, self.orders)
        if self.condition is not None:
            lines.append(f'  condition {self.condition.message}')
        for label, status in (('rig', self.rig_condition), ('tracking', self.tracking)):
            if status is not None:
                lines.append(f'  {label} [{level_name(status)}] {status.message}')
        return lines


def monitor(node: Node, executor: SingleThreadedExecutor, target: str, out: TextIO, *,
            once: bool = False, duration: float = math.inf, timeout: float = 10.0,
            clear: bool = True) -> int:
    """Show the node's status once per diagnostics message; returns the exit code.

    ``once`` prints the first view and returns; ``clear`` redraws in place (a terminal),
    otherwise each view is printed after the last. Raises TimeoutError if no status came in
    ``timeout`` seconds (wall clock).
    """
    mon = Monitor(node, target)
    start = time.monotonic()
    shown = 0
    while time.monotonic() - start < duration:
        executor.spin_once(timeout_sec=0.1)
        if mon.updates == shown:
            if not shown and time.monotonic() - start > timeout:
                raise TimeoutError(f'no diagnostics from {mon.fqn} in {timeout:g} s (is '
                                   'sim_node running, in this ROS_DOMAIN_ID?)')
            continue
        shown = mon.updates
        text = '\n'.join(mon.lines())
        out.write(('\x1b[H\x1b[J' if clear else '') + text + '\n')
        out.flush()
        if once:
            break
    return 0


def run(action: str, target: str, args: Sequence[str] | None = None, **kwargs: Any) -> Any:
    """Init rclpy, run ``command`` or ``monitor`` on a node of its own, shut down.

    Ctrl-C ends a monitor (exit code 0).
    """
    context = rclpy.Context()
    rclpy.init(args=args, context=context)
    node = rclpy.create_node(f'gear_dynamics_{action}', context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    try:
        if action == 'command':
            return command(node, executor, target, **kwargs)
        return monitor(node, executor, target, **kwargs)
    except (KeyboardInterrupt, ExternalShutdownException):
        return 0
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=context)
