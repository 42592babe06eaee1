"""Launch the simulated closed loop (sim_base, estimator, controller) with config/*.yaml.

``ros2 launch active_sfm_lines active_sfm_lines.launch.py [sim:=false]``: with sim:=false the
line_tracker replaces sim_base (a robot provides odom and consumes cmd_vel).
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.conditions import IfCondition, UnlessCondition
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node


def generate_launch_description():
    share = get_package_share_directory('active_sfm_lines')

    def config(name):
        return os.path.join(share, 'config', name + '.yaml')

    sim = LaunchConfiguration('sim')
    return LaunchDescription([
        DeclareLaunchArgument('sim', default_value='true',
                              description='run sim_base instead of line_tracker'),
        Node(package='active_sfm_lines', executable='sim_base', name='sim_base',
             parameters=[config('sim_base')], condition=IfCondition(sim)),
        Node(package='active_sfm_lines', executable='line_tracker', name='line_tracker',
             parameters=[config('line_tracker')], condition=UnlessCondition(sim)),
        Node(package='active_sfm_lines', executable='estimator', name='estimator',
             parameters=[config('estimator')]),
        Node(package='active_sfm_lines', executable='controller', name='controller',
             parameters=[config('controller')]),
    ])
