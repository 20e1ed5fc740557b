"""Launch the `sim` on a bag's layout and `adapt` on that bag: the planner flies the task.

    ros2 launch micrl_planner adapt_sim.launch.py bag:=/path/to/bag [prior:=PRIOR]
        [method:=micrl] [mode:=kinematic] [rate:=20.0] [start:=X,Y]

The layout (goal centre, obstacle corner) comes from the bag's /arena/markers, so the sim
flies the task that was demonstrated; the sim starts at ``start`` if given, else at the
demonstration's first pose. `adapt` then plans from the sim's /drone/pose, publishes
/planner/path, and re-plans when the drone is pushed off the plan (gusts in dynamic mode).
"""

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node


def _nodes(context):
    from demo_recorder.loader import read_poses

    bag = LaunchConfiguration('bag').perform(context)
    _, xyz, layout = read_poses(bag)
    if layout is None:
        raise RuntimeError(f'{bag}: no /arena/markers, the sim needs the layout')
    start = LaunchConfiguration('start').perform(context)
    x, y = (float(v) for v in start.split(',')) if start else (xyz[0, 0], xyz[0, 1])
    sim_params = {'goal_x': layout.goal[0], 'goal_y': layout.goal[1],
                  'obstacle_x': layout.obstacle[0], 'obstacle_y': layout.obstacle[1],
                  'start_x': float(x), 'start_y': float(y),
                  'mode': LaunchConfiguration('mode').perform(context),
                  'rate': float(LaunchConfiguration('rate').perform(context))}
    args = [bag, '--method', LaunchConfiguration('method').perform(context)]
    prior = LaunchConfiguration('prior').perform(context)
    if prior:
        args += ['--prior', prior]
    return [
        Node(package='drone_sim', executable='sim', name='sim', parameters=[sim_params],
             output='screen'),
        Node(package='micrl_planner', executable='adapt', name='adapt', arguments=args,
             parameters=[{'pose_timeout_s': 20.0}], output='screen'),
    ]


def generate_launch_description():
    return LaunchDescription([
        DeclareLaunchArgument('bag', description='demonstration bag (rosbag2 dir or .mcap)'),
        DeclareLaunchArgument('prior', default_value='', description='prior checkpoint'),
        DeclareLaunchArgument('method', default_value='micrl'),
        DeclareLaunchArgument('mode', default_value='kinematic'),
        DeclareLaunchArgument('rate', default_value='20.0'),
        DeclareLaunchArgument('start', default_value='', description='sim start X,Y'),
        OpaqueFunction(function=_nodes),
    ])
