"""The stack's shared interfaces: topic names, frame, QoS profiles, simulator modes, headings.

Every node, the recorder, the bag reader and the planner import these from here; no other
file spells a topic, the frame or a QoS profile (shared/design.md, "Interfaces"). Importable
without rclpy: the QoS profiles are built on first use (``latched_qos``, ``stream_qos``).

    /drone/pose      geometry_msgs/PoseStamped   the drone, frame ``map`` (sim → all)
    /drone/heading   geometry_msgs/Vector3       a heading command (→ sim)
    /drone/event     std_msgs/String             'none' | 'goal' | 'obstacle' | ... (latched)
    /arena/markers   visualization_msgs/MarkerArray   the layout (latched)
    /planner/path    nav_msgs/Path               the adapted plan (latched)
"""

from __future__ import annotations

from drone_sim.arena import DEFAULT_N_HEADINGS, SUPPORTED_N_HEADINGS

__all__ = ['POSE_TOPIC', 'HEADING_TOPIC', 'EVENT_TOPIC', 'MARKERS_TOPIC', 'PATH_TOPIC',
           'FRAME', 'MODES', 'DEFAULT_N_HEADINGS', 'SUPPORTED_N_HEADINGS', 'latched_qos',
           'stream_qos', 'POSE_TYPE', 'MARKERS_TYPE']

POSE_TOPIC = '/drone/pose'
HEADING_TOPIC = '/drone/heading'
EVENT_TOPIC = '/drone/event'
MARKERS_TOPIC = '/arena/markers'
PATH_TOPIC = '/planner/path'
#: message types of the recorded topics, as rosbag2 names them
POSE_TYPE = 'geometry_msgs/msg/PoseStamped'
MARKERS_TYPE = 'visualization_msgs/msg/MarkerArray'
#: the fixed frame: ENU, origin at the arena's lower-left floor corner (arena.py)
FRAME = 'map'
#: simulator modes (env.SimConfig.mode)
MODES = ('kinematic', 'dynamic')


def latched_qos():
    """Reliable, transient-local, depth 1: a late subscriber still gets the last message."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    return QoSProfile(depth=1, history=HistoryPolicy.KEEP_LAST,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL,
                      reliability=ReliabilityPolicy.RELIABLE)


def stream_qos(depth: int = 10):
    """Reliable, volatile, keep last ``depth``: poses and commands."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    return QoSProfile(depth=depth, history=HistoryPolicy.KEEP_LAST,
                      durability=DurabilityPolicy.VOLATILE,
                      reliability=ReliabilityPolicy.RELIABLE)
