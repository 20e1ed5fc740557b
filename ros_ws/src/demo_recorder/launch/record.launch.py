"""The recorder with the shipped parameters.

    ros2 launch demo_recorder record.launch.py out:=BAG

Needs a ROS 2 install with `launch` and `launch_ros` (not part of the pip venv, where
`micrl record --out BAG` does the same).
"""

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution
from launch_ros.actions import Node
from launch_ros.substitutions import FindPackageShare


def generate_launch_description():
    params = PathJoinSubstitution([FindPackageShare('demo_recorder'), 'config', 'record.yaml'])
    return LaunchDescription([
        DeclareLaunchArgument('out', description='bag directory to create (must not exist)'),
        Node(package='demo_recorder', executable='record', name='recorder', output='screen',
             arguments=['--out', LaunchConfiguration('out')], parameters=[params]),
    ])
