"""The launch file passes the parameter file and only the launch arguments that were given.

``launch`` is not on PyPI: the decision lives in ``gear_dynamics.ros.launch_args`` (tested on
any machine); where ``launch`` and ``launch_ros`` are importable (a ROS install), the launch
description itself is evaluated too.
"""

import importlib.util
import os
import pathlib
import py_compile

import pytest

from gear_dynamics.ros.launch_args import node_overrides, OVERRIDES

LAUNCH_FILE = pathlib.Path(__file__).resolve().parents[1] / 'launch' / 'sim_node.launch.py'


def test_arguments_not_given_pass_nothing_so_the_parameter_file_holds():
    assert node_overrides({name: '' for name in OVERRIDES}) == {}
    assert node_overrides({}) == {}


def test_arguments_given_pass_their_parameters():
    assert node_overrides({'record': 'true', 'record_path': '/data/bags', 'use_sim_time': ''}) \
        == {'record.enabled': True, 'record.path': '/data/bags'}
    assert node_overrides({'record': 'False', 'use_sim_time': 'true'}) == {
        'record.enabled': False, 'use_sim_time': True}


def test_a_boolean_argument_that_is_not_true_or_false_is_one_line():
    with pytest.raises(ValueError, match=r"record:='maybe': expected true or false"):
        node_overrides({'record': 'maybe'})


def test_launch_file_compiles():
    py_compile.compile(str(LAUNCH_FILE), doraise=True)


def _evaluate(arguments):
    """The Node action the launch file makes for ``arguments``, and its parameters."""
    pytest.importorskip('launch')
    pytest.importorskip('launch_ros')
    pytest.importorskip('ament_index_python')
    from launch.actions import DeclareLaunchArgument, OpaqueFunction

    from launch import LaunchContext
    if not os.environ.get('AMENT_PREFIX_PATH'):
        pytest.skip('no ament prefix: the launch file looks up the package share')
    spec = importlib.util.spec_from_file_location('sim_node_launch', LAUNCH_FILE)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    context = LaunchContext()
    context.launch_configurations.update(arguments)
    nodes = []
    for entity in module.generate_launch_description().entities:
        if isinstance(entity, DeclareLaunchArgument):
            entity.visit(context)
        elif isinstance(entity, OpaqueFunction):
            nodes += entity.execute(context)
    assert len(nodes) == 1
    return nodes[0]._Node__parameters


def test_the_launch_description_without_arguments_passes_only_the_file(tmp_path):
    params = _evaluate({'params_file': str(tmp_path / 'rig.yaml')})
    assert len(params) == 1


def test_the_launch_description_with_record_passes_it_after_the_file(tmp_path):
    params = _evaluate({'params_file': str(tmp_path / 'rig.yaml'), 'record': 'true'})
    assert len(params) == 2 and params[1] == {'record.enabled': True}
