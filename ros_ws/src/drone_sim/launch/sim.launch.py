"""Launch the `sim` node with config/sim.yaml and the arguments mode, layout and start.

    ros2 launch drone_sim sim.launch.py [mode:=kinematic|dynamic]
        [layout:=GX,GY,OX,OY | layout:=SEED] [start:=X,Y]

layout: goal centre and obstacle lower-left corner (m), or the seed of a sampled layout;
left out, the sim samples one from config/sim.yaml's layout_seed. start: left out, it is
drawn from the start distribution. The arguments are checked by
drone_sim.launch_args.sim_parameters (one line, no node started, when one is bad).
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from drone_sim.launch_args import sim_arguments, sim_parameters


def _sim(context):
    config = os.path.join(get_package_share_directory('drone_sim'), 'config', 'sim.yaml')
    params = sim_parameters(*(LaunchConfiguration(name).perform(context)
                              for name in ('mode', 'layout', 'start')))
    return [Node(package='drone_sim', executable='sim', name='sim',
                 parameters=[config, params], output='screen')]


def generate_launch_description():
    return LaunchDescription([
        *[DeclareLaunchArgument(name, default_value=default, description=text)
          for name, default, text in sim_arguments('sim.yaml', 'the start distribution')],
        OpaqueFunction(function=_sim),
    ])
