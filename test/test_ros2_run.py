"""The `ros2 run gear_dynamics sim_node` contract, without ros2cli.

Builds the package with colcon (from PyPI) into a temporary workspace, resolves the executable as
ros2run does (the ament index gives the package prefix, then lib/<package>/<executable>), starts
it from a shell that sourced install/setup.bash, sees its topics, and stops it with a signal.
"""

import os
import random
import shutil
import signal
import subprocess
import sys
import time

from domains import domain  # noqa: E402
import pytest

rclpy = pytest.importorskip('rclpy')

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
pytestmark = pytest.mark.ros


@pytest.fixture(scope='module')
def workspace(tmp_path_factory):
    colcon = shutil.which('colcon', path=os.path.dirname(sys.executable)) or shutil.which('colcon')
    if colcon is None:
        pytest.skip('colcon is not installed')
    ws = tmp_path_factory.mktemp('ws')
    r = subprocess.run([colcon, 'build', '--base-paths', ROOT, '--build-base', str(ws / 'build'),
                        '--install-base', str(ws / 'install')], cwd=ws, capture_output=True,
                       text=True, timeout=600)
    assert r.returncode == 0, r.stdout + r.stderr
    return ws


def resolve_like_ros2run(install, monkeypatch):
    """ros2run: get_package_prefix(package) from the ament index, then lib/<pkg>/<exe>."""
    from ament_index_python.packages import get_package_prefix
    # What `source install/setup.bash` puts on AMENT_PREFIX_PATH for this workspace.
    monkeypatch.setenv('AMENT_PREFIX_PATH', str(install / 'gear_dynamics'))
    prefix = get_package_prefix('gear_dynamics')
    exe = os.path.join(prefix, 'lib', 'gear_dynamics', 'sim_node')
    assert os.path.isfile(exe) and os.access(exe, os.X_OK)
    return exe


def test_colcon_install_layout(workspace):
    share = workspace / 'install' / 'gear_dynamics' / 'share'
    assert (share / 'ament_index' / 'resource_index' / 'packages' / 'gear_dynamics').exists()
    assert (share / 'gear_dynamics' / 'package.xml').exists()
    assert (share / 'gear_dynamics' / 'config' / 'sim_node.yaml').exists()
    assert (share / 'gear_dynamics' / 'launch' / 'sim_node.launch.py').exists()


@pytest.mark.parametrize('sig', [signal.SIGINT, signal.SIGTERM])
def test_ros2_run_sim_node_starts_publishes_and_stops_cleanly(workspace, monkeypatch, sig):
    install = workspace / 'install'
    exe = resolve_like_ros2run(install, monkeypatch)
    dom = domain(40 + random.randint(0, 9))
    config = install / 'gear_dynamics' / 'share' / 'gear_dynamics' / 'config' / 'sim_node.yaml'
    env = {k: v for k, v in os.environ.items() if k not in ('PYTHONPATH', 'AMENT_PREFIX_PATH')}
    env['ROS_DOMAIN_ID'] = str(dom)
    cmd = (f'source {install}/setup.bash && exec {exe} --ros-args -r __ns:=/contract '
           f'--params-file {config}')
    started = time.monotonic()
    proc = subprocess.Popen(['bash', '-c', cmd], env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=dom)
    try:
        from std_msgs.msg import Float64
        node = rclpy.create_node('contract_probe', context=ctx)
        got = []
        node.create_subscription(Float64, '/contract/dte', got.append, 10)
        from rclpy.executors import SingleThreadedExecutor
        ex = SingleThreadedExecutor(context=ctx)
        ex.add_node(node)
        end = time.monotonic() + 60
        topics = set()
        first = None
        while time.monotonic() < end and (len(got) < 5 or not topics):
            ex.spin_once(timeout_sec=0.1)
            if got and first is None:
                first = time.monotonic() - started
            topics = {n for n, _ in node.get_topic_names_and_types()}
            assert proc.poll() is None, proc.stdout.read()
        for t in ('dte', 'mesh_force', 'impact_state', 'joint_states', 'dte_samples'):
            assert f'/contract/{t}' in topics
        assert '/diagnostics' in topics
        assert len(got) >= 5
        proc.send_signal(sig)
        out, _ = proc.communicate(timeout=30)
        assert proc.returncode == 0, out
        assert 'Traceback' not in out
        # colcon build compiled the kernels into the install's cache: none compile at start.
        assert 'kernels loaded from the numba cache' in out, out
        print(f'\nfirst dte message {first:.2f} s after the start (fresh colcon build)')
    finally:
        if proc.poll() is None:
            proc.kill()
        ex.shutdown()
        node.destroy_node()
        rclpy.shutdown(context=ctx)
