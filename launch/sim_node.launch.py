"""Launch sim_node with the installed default parameters (or params_file:=...)."""

import os

from ament_index_python.packages import get_package_share_directory
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from launch import LaunchDescription


def generate_launch_description():
    default = os.path.join(get_package_share_directory('gear_dynamics'), 'config',
                           'sim_node.yaml')
    return LaunchDescription([
        DeclareLaunchArgument('params_file', default_value=default,
                              description='sim_node parameter file'),
        DeclareLaunchArgument('namespace', default_value='gear',
                              description='namespace of the topics'),
        Node(package='gear_dynamics', executable='sim_node', name='sim_node',
             namespace=LaunchConfiguration('namespace'),
             parameters=[LaunchConfiguration('params_file')], output='screen',
             emulate_tty=True),
    ])
