"""The stack's shared interfaces: topic names, frames, QoS profiles, simulator modes, headings.

Every node, the recorder, the bag reader and the planner import these from here; no other
file spells a topic, a frame or a QoS profile (the list below). Importable
without rclpy: the QoS profiles are plain data (``QosSpec``: LATCHED, STREAM, SENSOR, TF),
built as rclpy profiles on first use (``latched_qos``, ``stream_qos``, ``sensor_qos``,
``tf_qos``).

    drone/pose      geometry_msgs/PoseStamped   the drone, frame ``map`` (sim → all)
    drone/odom      nav_msgs/Odometry           the same, map (or odom) → base_link (REP 105)
    drone/heading   geometry_msgs/Vector3       a heading command (→ sim)
    drone/event     std_msgs/String             'none' | 'goal' | 'obstacle' | ... (latched)
    arena/markers   visualization_msgs/MarkerArray   the layout (latched)
    planner/path    nav_msgs/Path               the adapted plan (latched)
    /tf             tf2_msgs/TFMessage          map → base_link, or map → odom → base_link
                                                (sim odom_frame; make builds tf2_msgs)
    planner/dense_path  nav_msgs/Path           the plan's 0.1 m path (latched)
    planner/cost_map, planner/reward_map  nav_msgs/OccupancyGrid  the adapted model (latched)
    compute_path_to_pose  nav2_msgs/action/ComputePathToPose   plan to a pose (adapt)
    fmu/out/vehicle_odometry, fmu/out/vehicle_local_position   PX4's pose (→ adapt --px4)
    fmu/in/trajectory_setpoint, fmu/in/offboard_control_mode, fmu/in/vehicle_command
                                                PX4 offboard setpoints (adapt --px4 →)

Namespaces: the topic names are relative, so a node resolves them under its namespace
(``--ros-args -r __ns:=/uav1`` → /uav1/drone/pose) and, without one, to exactly /drone/pose
and the other names above; ``absolute(name, namespace)`` is that resolution for code outside
a node (bags store absolute names: demo_recorder.bag). /tf is absolute on purpose: one tree
for every vehicle, in which each vehicle's frames carry its namespace as a prefix
(``base_frame('/uav1')`` = 'uav1/base_link'); ``map`` is shared and never prefixed.

Frames: every pose and path exchanged is in ``FRAME`` ('map'); a message in another frame,
or with an empty frame_id, is refused with a warning (``frame_problem``).

PX4's topics (px4_msgs, make builds them) are PX4's uXRCE-DDS names, relative like ours (a
PX4 namespace, ``uxrce_dds_client start -n uav1``, is the node's: ``-r __ns:=/uav1``); PX4
publishes them best effort, so they are read with ``sensor_qos``, and reads best effort, which
a reliable ``stream_qos`` publisher matches.

QoS: publishers of poses stay reliable; pose subscribers use ``sensor_qos`` (best effort),
which matches reliable and best-effort publishers alike (MAVROS, the uXRCE-DDS bridge, mocap
drivers). Latched topics are published and subscribed with ``latched_qos`` on both ends, so a
late or restarted subscriber still gets the last message.
"""

from __future__ import annotations

import dataclasses

from drone_sim.arena import DEFAULT_N_HEADINGS, SUPPORTED_N_HEADINGS

__all__ = ['POSE_TOPIC', 'ODOM_TOPIC', 'HEADING_TOPIC', 'EVENT_TOPIC', 'MARKERS_TOPIC',
           'PATH_TOPIC', 'DENSE_PATH_TOPIC', 'COST_MAP_TOPIC', 'REWARD_MAP_TOPIC',
           'PLAN_ACTION',
           'PX4_ODOMETRY_TOPIC', 'PX4_LOCAL_POSITION_TOPIC', 'PX4_SETPOINT_TOPIC',
           'PX4_OFFBOARD_MODE_TOPIC', 'PX4_COMMAND_TOPIC', 'DEMONSTRATION_TOPIC', 'TF_TOPIC',
           'DIAGNOSTICS_TOPIC', 'FRAME', 'ODOM_FRAME',
           'BASE_FRAME', 'MODES', 'DEFAULT_N_HEADINGS', 'SUPPORTED_N_HEADINGS', 'QosSpec',
           'LATCHED', 'STREAM', 'SENSOR', 'TF', 'latched_qos', 'stream_qos', 'sensor_qos',
           'tf_qos', 'POSE_TYPE', 'MARKERS_TYPE', 'PATH_TYPE', 'absolute', 'base_frame',
           'odom_frame', 'frame_problem']

#: relative names: resolved under the node's namespace (module docstring)
POSE_TOPIC = 'drone/pose'
ODOM_TOPIC = 'drone/odom'
HEADING_TOPIC = 'drone/heading'
EVENT_TOPIC = 'drone/event'
MARKERS_TOPIC = 'arena/markers'
PATH_TOPIC = 'planner/path'
#: nav_msgs/Path: the plan's whole 0.1 m path (PATH_TOPIC has its waypoints)
DENSE_PATH_TOPIC = 'planner/dense_path'
#: nav2_msgs/action/ComputePathToPose, Nav2's planner-server action name
PLAN_ACTION = 'compute_path_to_pose'
#: PX4's uXRCE-DDS topics (module docstring)
PX4_ODOMETRY_TOPIC = 'fmu/out/vehicle_odometry'
PX4_LOCAL_POSITION_TOPIC = 'fmu/out/vehicle_local_position'
PX4_SETPOINT_TOPIC = 'fmu/in/trajectory_setpoint'
PX4_OFFBOARD_MODE_TOPIC = 'fmu/in/offboard_control_mode'
PX4_COMMAND_TOPIC = 'fmu/in/vehicle_command'
COST_MAP_TOPIC = 'planner/cost_map'
#: nav_msgs/OccupancyGrid: the adapted reward over the lattice, 0 (least) … 100 (most)
REWARD_MAP_TOPIC = 'planner/reward_map'
#: nav_msgs/Path: a new demonstration for a running `adapt` (poses in map, in time order)
DEMONSTRATION_TOPIC = 'planner/demonstration'
#: absolute: one transform tree for all vehicles (their frames are prefixed instead)
TF_TOPIC = '/tf'
#: absolute, as the ROS diagnostics aggregator expects it: each node's status, once a second
DIAGNOSTICS_TOPIC = '/diagnostics'
#: message types of the recorded topics, as rosbag2 names them
POSE_TYPE = 'geometry_msgs/msg/PoseStamped'
MARKERS_TYPE = 'visualization_msgs/msg/MarkerArray'
PATH_TYPE = 'nav_msgs/msg/Path'
#: the fixed frame: ENU, origin at the arena's lower-left floor corner (arena.py)
FRAME = 'map'
#: the drone's body frame (REP 105), prefixed by the namespace (``base_frame``)
BASE_FRAME = 'base_link'
#: the drone's odometry frame (REP 105: map → odom → base_link), prefixed like BASE_FRAME
ODOM_FRAME = 'odom'
#: simulator modes (sim_config.SimConfig.mode)
MODES = ('kinematic', 'dynamic')


def absolute(name: str, namespace: str = '/') -> str:
    """``name`` as a node in ``namespace`` resolves it (no remapping): absolute('drone/pose')
    is '/drone/pose', absolute('drone/pose', '/uav1') '/uav1/drone/pose'; '/x' stays '/x'."""
    if name.startswith('/'):
        return name
    return f"{namespace.rstrip('/')}/{name}"


def base_frame(namespace: str = '/') -> str:
    """The body frame of the vehicle in ``namespace``: 'base_link', or 'uav1/base_link' for
    '/uav1' (the namespace without its leading slash, then '/')."""
    prefix = namespace.strip('/')
    return f'{prefix}/{BASE_FRAME}' if prefix else BASE_FRAME


def odom_frame(namespace: str = '/') -> str:
    """The odometry frame of the vehicle in ``namespace``, prefixed as ``base_frame`` is:
    'odom', or 'uav1/odom' for '/uav1'."""
    prefix = namespace.strip('/')
    return f'{prefix}/{ODOM_FRAME}' if prefix else ODOM_FRAME


def frame_problem(frame_id: str) -> str | None:
    """Why a message with header.frame_id ``frame_id`` is refused, or None when it is FRAME."""
    if frame_id == FRAME:
        return None
    if not frame_id:
        return f"no frame_id (empty), expected '{FRAME}'"
    return f"frame '{frame_id}', expected '{FRAME}'"


@dataclasses.dataclass(frozen=True)
class QosSpec:
    """A QoS profile as plain data (keep last ``depth``, reliable or best effort, volatile or
    transient local): what rclpy's profile is built from (``profile``) and what a bag stores
    as a topic's offered profile (demo_recorder.bag), without importing rclpy."""

    depth: int
    reliable: bool = True
    transient_local: bool = False

    def profile(self):
        """The rclpy QoSProfile."""
        from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

        return QoSProfile(depth=self.depth, history=HistoryPolicy.KEEP_LAST,
                          durability=(DurabilityPolicy.TRANSIENT_LOCAL if self.transient_local
                                      else DurabilityPolicy.VOLATILE),
                          reliability=(ReliabilityPolicy.RELIABLE if self.reliable
                                       else ReliabilityPolicy.BEST_EFFORT))


#: reliable, transient local, depth 1: a late subscriber still gets the last message
LATCHED = QosSpec(depth=1, transient_local=True)
#: reliable, volatile, keep last 10: poses and commands (the sim publishes and subscribes
#: them so; episode bags store it as the poses' offered profile)
STREAM = QosSpec(depth=10)
#: best effort, volatile, keep last 5 (rclpy's qos_profile_sensor_data): pose subscriptions,
#: which then match best-effort publishers as well as reliable ones
SENSOR = QosSpec(depth=5, reliable=False)
#: /tf: reliable, volatile, keep last 100 (tf2_ros's TransformBroadcaster default)
TF = QosSpec(depth=100)


def latched_qos():
    """rclpy's profile of ``LATCHED``."""
    return LATCHED.profile()


def stream_qos(depth: int = STREAM.depth):
    """rclpy's profile of ``STREAM`` (keep last ``depth``)."""
    return dataclasses.replace(STREAM, depth=depth).profile()


def tf_qos():
    """rclpy's profile of ``TF``."""
    return TF.profile()


def sensor_qos(depth: int = SENSOR.depth):
    """rclpy's profile of ``SENSOR`` (keep last ``depth``)."""
    return dataclasses.replace(SENSOR, depth=depth).profile()
