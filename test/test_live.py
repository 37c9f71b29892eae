"""``gear-dynamics command`` and ``monitor``: the twin commanded and watched with rclpy alone.

A person with only ``.venv`` (no ``ros2`` command line) starts sim_node, sets its torque, speed
and a gear parameter, sees a refusal with the node's reason, and watches the live view.
"""

import os
import signal
import subprocess
import sys
import time

from domains import domain  # noqa: E402
import pytest

pytest.importorskip('rclpy')

from gear_dynamics.ros.live import parse_value  # noqa: E402

pytestmark = pytest.mark.ros
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
DOMAIN = domain(20)


def test_values_typed_on_a_command_line():
    assert parse_value('3e8') == 3e8 and isinstance(parse_value('3e8'), float)   # YAML: a str
    assert parse_value('3.0e+8') == 3e8
    assert parse_value('20') == 20 and parse_value('true') is True
    assert parse_value('[1.0, 2.0]') == [1.0, 2.0]
    assert parse_value('zstd') == 'zstd'


def _cli(*args, timeout=120):
    env = dict(os.environ, PYTHONPATH=ROOT, ROS_DOMAIN_ID=str(DOMAIN))
    return subprocess.run([sys.executable, '-m', 'gear_dynamics', *args], env=env,
                          capture_output=True, text=True, timeout=timeout)


@pytest.fixture(scope='module')
def node():
    env = dict(os.environ, PYTHONPATH=ROOT, ROS_DOMAIN_ID=str(DOMAIN))
    proc = subprocess.Popen([sys.executable, '-m', 'gear_dynamics.ros.run', '--ros-args',
                             '-r', '__ns:=/rig1'], env=env, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    try:
        yield proc
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
            try:
                proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(timeout=10)


def test_monitor_shows_the_running_node(node):
    r = _cli('monitor', '--node', '/rig1/sim_node', '--once', '--timeout', '90')
    assert r.returncode == 0, r.stderr
    lines = r.stdout.splitlines()
    # OK, or WARN for a deadline a loaded machine made it miss: the view's first line is the
    # node and its level either way.
    assert lines[0].startswith(('/rig1/sim_node  OK', '/rig1/sim_node  WARN 1 missed',
                                '/rig1/sim_node  WARN 2 missed')), r.stdout
    assert 'speed 392.70 rad/s (3750 rpm) from /rig1/speed_command' in r.stdout
    assert 'torque 96.25 N*m' in r.stdout and 'regime ' in r.stdout
    assert 'real-time factor' in r.stdout and 'recording off' in r.stdout


def test_command_sets_torque_speed_and_a_gear_parameter_and_says_what_was_refused(node):
    r = _cli('command', '--node', '/rig1/sim_node', '--torque', '250', '--speed', '450',
             '--set', 'gear.khm1=3e8', '--timeout', '90')
    assert r.returncode == 0, r.stderr
    assert r.stdout.splitlines() == ['operating_point.torque = 250.0: ok',
                                     'operating_point.speed = 450.0: ok',
                                     'gear.khm1 = 300000000.0: ok']
    r = _cli('command', '--node', '/rig1/sim_node', '--torque', '1e9', '--timeout', '90')
    assert r.returncode == 1
    assert 'operating_point.torque = 1000000000.0: refused' in r.stderr
    assert 'limits.torque_max' in r.stderr or 'out of' in r.stderr, r.stderr
    r = _cli('command', '--node', '/rig1/sim_node', '--speed', '1e6', '--timeout', '90')
    assert r.returncode == 1 and r.stderr.strip() == (
        'operating_point.speed = 1000000.0: refused: operating_point.speed = 1000000.0 rad/s '
        'is out of range: allowed from 0 to 100000 rad/s')
    # The view after the commands shows them.
    deadline = time.monotonic() + 60
    while True:
        m = _cli('monitor', '--node', '/rig1/sim_node', '--once', '--timeout', '90')
        if 'torque 250.00 N*m' in m.stdout or time.monotonic() > deadline:
            break
    assert 'speed 450.00 rad/s' in m.stdout and 'torque 250.00 N*m' in m.stdout, m.stdout


def test_a_node_that_is_not_there_is_one_line_and_exit_1():
    r = _cli('monitor', '--node', '/nobody/sim_node', '--once', '--timeout', '2')
    assert r.returncode == 1
    assert r.stderr.strip().splitlines() == [
        'gear-dynamics: error: no diagnostics from /nobody/sim_node in 2 s (is sim_node '
        'running, in this ROS_DOMAIN_ID?)']
    r = _cli('command', '--node', '/nobody/sim_node', '--reset', '--timeout', '2')
    assert r.returncode == 1 and 'no service /nobody/sim_node/reset after 2 s' in r.stderr
