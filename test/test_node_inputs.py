"""sim_node's edges as a new user meets them: real parameter files and command lines.

Each case starts the executable in a subprocess (killed in a ``finally``) and reads what it
says: a wrong type is one line naming the parameter, the value and the expected type (exit 2);
an integer for a real is taken; a misspelled name is warned about with the closest declared one.
"""

import os
import signal
import subprocess
import sys
import threading
import time

from domains import domain  # noqa: E402
import pytest

pytest.importorskip('rclpy')

pytestmark = pytest.mark.ros
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


NODE_DOMAIN = domain(10)


def start(*args, until='publishing at', timeout=60):
    """Run sim_node until it logs ``until`` (then SIGINT) or exits; returns (rc, stderr)."""
    env = dict(os.environ, PYTHONPATH=ROOT, ROS_DOMAIN_ID=str(NODE_DOMAIN))
    proc = subprocess.Popen([sys.executable, '-m', 'gear_dynamics.ros.run', *args], env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    lines = []
    reader = threading.Thread(target=lambda: lines.extend(proc.stderr), daemon=True)
    reader.start()
    try:
        end = time.monotonic() + timeout
        while time.monotonic() < end and proc.poll() is None:
            if until and until in ''.join(lines):
                proc.send_signal(signal.SIGINT)
                break
            time.sleep(0.02)
        proc.wait(timeout=30)
        reader.join(timeout=5)
        return proc.returncode, ''.join(lines)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=10)


def params_file(tmp_path, text, name='p.yaml'):
    path = tmp_path / name
    path.write_text(text)
    return str(path)


@pytest.mark.parametrize('body,needle', [
    ('gear: {khm1: "stiff"}', "gear.khm1 = 'stiff': expected a real number in N/m"),
    ('gear: {z1: 36.5}', 'gear.z1 = 36.5: expected an integer'),
    ('operating_point: {speed: 5000.0}', 'operating_point.speed = 5000.0 rad/s'),
    ('gear: {khm1: 1.0e+12}', 'gear.khm1: refused, the fixed real-time step would be unstable'),
    ('gear: {khr1: [5.0e+9]}', 'gear.khr1 = [5000000000.0] N/m is not allowed'),
    ('limits: {speed_min: 5.0, speed_max: 0.5}', 'limits.speed_max = 0.5'),
])
def test_a_bad_value_in_a_parameter_file_is_one_line_and_exit_2(tmp_path, body, needle):
    f = params_file(tmp_path, f'sim_node:\n  ros__parameters:\n    {body}\n')
    rc, err = start('--ros-args', '--params-file', f, until=None)
    assert rc == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith('sim_node: error: '), err
    assert needle in lines[0], err


@pytest.mark.parametrize('args,needle', [
    # Out of the declared range: rclpy itself would raise a 20-line traceback (exit 1).
    (('-p', 'gear.backlash_half:=35.0'),
     'gear.backlash_half = 35.0 m is out of range: allowed from 1e-09 to 0.01 m'),
    (('-p', 'gear.khm1:=1.0e+30'), 'gear.khm1 = 1e+30 N/m is out of range: allowed from 0 to '
     '1e+13 N/m'),
    (('-p', 'operating_point.speed:=-100.0'),
     'operating_point.speed = -100.0 rad/s is out of range: allowed from 0 to 100000 rad/s'),
    (('-p', 'operating_point.speed:=1.0e+9'), 'operating_point.speed = 1000000000.0 rad/s is '
     'out of range'),
    (('-p', 'rates.sample_rate:=1.0e+12'), 'rates.sample_rate = 1000000000000.0 Hz is out of '
     'range: allowed from 10 to 1e+07 Hz'),
    ('sim_node:\n  ros__parameters:\n    gear: {backlash_half: 35}\n',
     'gear.backlash_half = 35.0 m is out of range'),
    ('sim_node:\n  ros__parameters:\n    gear: {khm1: -2.0e+8}\n',
     'gear.khm1 = -200000000.0 N/m is out of range: allowed from 0 to 1e+13 N/m'),
    ('sim_node:\n  ros__parameters:\n    rates: {substeps: 0}\n',
     'rates.substeps = 0 is out of range: allowed from 1 to 1000'),
])
def test_a_value_out_of_range_at_start_is_one_line_and_exit_2(tmp_path, args, needle):
    if isinstance(args, str):
        args = ('--params-file', params_file(tmp_path, args))
    rc, err = start('--ros-args', *args, until=None)
    assert rc == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith('sim_node: error: '), err
    assert needle in lines[0], err


def test_integers_for_reals_are_accepted(tmp_path):
    f = params_file(tmp_path, 'sim_node:\n  ros__parameters:\n    operating_point: '
                    '{torque: 100}\n    gear: {khr1: [40000000]}\n')
    rc, err = start('--ros-args', '--params-file', f, '-p', 'gear.khm1:=300000000')
    assert rc == 0, err
    assert '100 N*m' in err and 'Traceback' not in err


def test_misspelled_names_are_warned_with_the_closest_declared_one(tmp_path):
    f = params_file(tmp_path, 'sim_node:\n  ros__parameters:\n    gear: {khm_1: 3.0e+8}\n')
    rc, err = start('--ros-args', '--params-file', f, '-p', 'limits.speed_mx:=100.0')
    assert rc == 0, err
    assert "unknown parameter 'gear.khm_1' is ignored (did you mean 'gear.khm1'?)" in err
    assert "unknown parameter 'limits.speed_mx' is ignored (did you mean 'limits.speed_max'?)" \
        in err


def test_a_name_as_close_to_two_declared_ones_suggests_both(tmp_path):
    f = params_file(tmp_path, 'sim_node:\n  ros__parameters:\n    gear: {khm: 3.0e+8}\n')
    rc, err = start('--ros-args', '--params-file', f)
    assert rc == 0, err
    assert "unknown parameter 'gear.khm' is ignored (did you mean 'gear.khm1' or 'gear.khm2'?)" \
        in err


def test_a_parameter_file_for_another_node_is_warned_about(tmp_path):
    f = params_file(tmp_path, 'other_node:\n  ros__parameters:\n    gear: {khm1: 3.0e+8}\n')
    rc, err = start('--ros-args', '--params-file', f)
    assert rc == 0, err
    assert 'has no section for /sim_node' in err and 'other_node' in err


def test_the_shipped_parameter_file_and_a_wildcard_file_raise_no_warning(tmp_path):
    f = params_file(tmp_path, '/**:\n  ros__parameters:\n    gear: {khm1: 3.0e+8}\n')
    rc, err = start('--ros-args', '--params-file', os.path.join(ROOT, 'config', 'sim_node.yaml'),
                    '--params-file', f)
    assert rc == 0, err
    assert 'WARN' not in err, err


def test_unknown_command_line_arguments_are_an_error():
    rc, err = start('--foo', until=None)
    assert rc == 2
    assert err.strip().splitlines() == [
        'sim_node: error: unknown argument(s) --foo (ROS arguments go after --ros-args, e.g. '
        '--ros-args -p gear.khm1:=3.0e+8)']


def test_the_shipped_parameter_file_declares_exactly_the_node_parameters():
    import yaml

    from gear_dynamics.ros.parameters import declarations
    with open(os.path.join(ROOT, 'config', 'sim_node.yaml')) as f:
        doc = yaml.safe_load(f)['/**']['ros__parameters']

    def flat(d, prefix=''):
        for k, v in d.items():
            if isinstance(v, dict):
                yield from flat(v, f'{prefix}{k}.')
            else:
                yield f'{prefix}{k}', v
    in_file = dict(flat(doc))
    declared = {name: default for name, default, _ in declarations()}
    assert set(in_file) == set(declared)
    for name, value in in_file.items():
        if isinstance(value, float):
            assert value == pytest.approx(declared[name], rel=1e-12), name


def test_the_kernel_loading_is_announced_before_it_runs():
    """A first start waits for the compilation: one line says so before it, one after."""
    rc, err = start('--ros-args', '-p', 'rates.publish_rate:=50.0')
    assert rc == 0, err
    before = err.index('loading the numba kernels before the time grid starts')
    after = err.index('] [sim_node]: kernels ')
    assert before < after < err.index('publishing at'), err
