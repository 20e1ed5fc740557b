"""Launch the `sim` node with config/sim.yaml (ros2 launch drone_sim sim.launch.py)."""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch_ros.actions import Node


def generate_launch_description():
    config = os.path.join(get_package_share_directory('drone_sim'), 'config', 'sim.yaml')
    return LaunchDescription([
        Node(package='drone_sim', executable='sim', name='sim', parameters=[config],
             output='screen'),
    ])
