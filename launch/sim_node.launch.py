"""Launch sim_node beside a rig: parameter file, namespace, sim time, recording, input topics.

Every argument has the default of ``ros2 run gear_dynamics sim_node``, so both put the topics in
the same place unless a namespace is asked for. ``use_sim_time``, ``record`` and ``record_path``
pass a value only when they are given: otherwise the parameter file's values hold.

    ros2 launch gear_dynamics sim_node.launch.py
    ros2 launch gear_dynamics sim_node.launch.py namespace:=rig1 record:=true \\
        record_path:=/data/bags torque_topic:=/rig/torque_setpoint speed_topic:=/rig/speed \\
        use_sim_time:=true
    ros2 launch gear_dynamics sim_node.launch.py params_file:=rig.yaml \\
        speed_measured_topic:=/drive/joint_states torque_measured_topic:=/flange/wrench
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from gear_dynamics.ros.launch_args import node_overrides, OVERRIDES
from launch import LaunchDescription


def _sim_node(context):
    """The node, with the parameter file and then only the launch arguments that were given."""
    arg = LaunchConfiguration
    parameters = [arg('params_file').perform(context)]
    overrides = node_overrides({name: arg(name).perform(context) for name in OVERRIDES})
    if overrides:
        parameters.append(overrides)
    return [Node(package='gear_dynamics', executable='sim_node', name='sim_node',
                 namespace=arg('namespace'), parameters=parameters,
                 remappings=[('torque_command', arg('torque_topic')),
                             ('speed_command', arg('speed_topic')),
                             ('speed_measured', arg('speed_measured_topic')),
                             ('torque_measured', arg('torque_measured_topic'))],
                 output='screen', emulate_tty=True)]


def generate_launch_description():
    default = os.path.join(get_package_share_directory('gear_dynamics'), 'config',
                           'sim_node.yaml')
    return LaunchDescription([
        DeclareLaunchArgument('params_file', default_value=default,
                              description='sim_node parameter file'),
        DeclareLaunchArgument('namespace', default_value='',
                              description="namespace of the topics ('' as ros2 run)"),
        *[DeclareLaunchArgument(name, default_value='', description=description)
          for name, (_, _, description) in OVERRIDES.items()],
        DeclareLaunchArgument('torque_topic', default_value='torque_command',
                              description="the rig's torque command topic (std_msgs/Float64)"),
        DeclareLaunchArgument('speed_topic', default_value='speed_command',
                              description="the rig's speed command topic (std_msgs/Float64)"),
        DeclareLaunchArgument('speed_measured_topic', default_value='speed_measured',
                              description="the drive's measured speed (sensor_msgs/JointState; "
                              'with inputs.speed_source: joint_state)'),
        DeclareLaunchArgument('torque_measured_topic', default_value='torque_measured',
                              description='the torque flange (geometry_msgs/WrenchStamped; '
                              'with inputs.torque_source: wrench)'),
        OpaqueFunction(function=_sim_node),
    ])
