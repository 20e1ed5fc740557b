"""Launch `adapt` alone, for a real vehicle (no sim): plan from its pose, send it each plan.

    ros2 launch micrl_planner adapt.launch.py bag:=/path/to/bag [namespace:=uav1]
        [pose_topic:=/mocap/uav1/pose] [sink:=path|px4|mavlink] [mavlink:=URL]
        [mavlink_mode:=mission|setpoints] [params_file:=my_adapt.yaml]
        [use_sim_time:=false] [method:=micrl] [prior:=PRIOR]

sink: path publishes /planner/path only; px4 plans from PX4's fmu/out/vehicle_odometry and
streams offboard setpoints to fmu/in (a uXRCE-DDS agent must run; PX4's namespace is the
node's); mavlink sends each plan to the autopilot at ``mavlink``. pose_topic remaps the
node's drone/pose (a mocap driver's, MAVROS's local_position/pose). params_file (default: the
shipped share/micrl_planner/config/adapt.yaml) sets every other parameter: the arena's place
(origin_*, arena_*, local_frame), the mission's end, the re-planning rule. The arguments are
checked by micrl_planner.cli.launch_args.adapt_node_args (one line, no node started, when one
is bad). When `adapt` exits, the launch shuts down.
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction, RegisterEventHandler, Shutdown
from launch.event_handlers import OnProcessExit
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from micrl_planner.cli.launch_args import SINK_CHOICES, adapt_node_args
from micrl_planner.learning import methods

ARGUMENTS = (
    ('bag', None, 'demonstration bag (rosbag2 dir or .mcap)'),
    ('namespace', '', "the vehicle's namespace (uav1: /uav1/planner/path, /uav1/fmu/...)"),
    ('pose_topic', '', "the vehicle's pose (PoseStamped or best effort); empty: drone/pose"),
    ('sink', 'path', f'where plans go: {", ".join(SINK_CHOICES)}'),
    ('mavlink', '', 'sink:=mavlink: the autopilot URL (udpin:0.0.0.0:14550, tcp:HOST:PORT)'),
    ('mavlink_mode', 'mission', 'sink:=mavlink: mission or setpoints'),
    ('params_file', '', "adapt's parameters; empty: the shipped config/adapt.yaml"),
    ('use_sim_time', 'false', 'true: the node runs on /clock'),
    ('method', 'micrl', methods.describe()),
    ('prior', '', "prior checkpoint; empty: the method's shipped one"),
)


def _nodes(context):
    values = {name: LaunchConfiguration(name).perform(context) for name, _, _ in ARGUMENTS}
    if not values['params_file']:
        values['params_file'] = os.path.join(
            get_package_share_directory('micrl_planner'), 'config', 'adapt.yaml')
    args = adapt_node_args(**values)
    adapt = Node(package='micrl_planner', executable='adapt', name='adapt',
                 namespace=args.namespace, parameters=args.parameters,
                 remappings=args.remappings, output='screen')
    return [adapt, RegisterEventHandler(OnProcessExit(target_action=adapt, on_exit=[
        Shutdown(reason='adapt exited')]))]


def generate_launch_description():
    return LaunchDescription([
        *[DeclareLaunchArgument(name, description=text) if default is None else
          DeclareLaunchArgument(name, default_value=default, description=text)
          for name, default, text in ARGUMENTS],
        OpaqueFunction(function=_nodes),
    ])
