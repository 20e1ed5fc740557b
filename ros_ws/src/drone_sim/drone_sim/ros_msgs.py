"""Conversions between the arena's plain data and ROS messages (common_interfaces only).

Used by the sim node (pose, odometry, /tf entry), the recorder, the dataset generator and
the bag loader, so the /arena/markers encoding of a layout exists once. Imports ROS message
types, not rclpy.
"""

from __future__ import annotations

from builtin_interfaces.msg import Time
from geometry_msgs.msg import PoseStamped, TransformStamped, Vector3
from nav_msgs.msg import Odometry
from visualization_msgs.msg import Marker, MarkerArray

from drone_sim.arena import Layout, scene
from drone_sim.interfaces import FRAME


def stamp(t_ns: int) -> Time:
    return Time(sec=int(t_ns // 1_000_000_000), nanosec=int(t_ns % 1_000_000_000))


def pose_msg(x: float, y: float, z: float, t_ns: int) -> PoseStamped:
    """PoseStamped in `map`, level attitude (the hull does not yaw)."""
    msg = PoseStamped()
    msg.header.frame_id = FRAME
    msg.header.stamp = stamp(t_ns)
    msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = float(x), float(y), float(z)
    msg.pose.orientation.w = 1.0
    return msg


def odom_msg(x: float, y: float, z: float, t_ns: int, child: str,
             velocity=(0.0, 0.0, 0.0), frame: str = FRAME) -> Odometry:
    """nav_msgs/Odometry (REP 105): ``child`` at (x, y, z) in ``frame`` (`map`, or an odom
    frame whose axes are map's), level attitude; twist ``velocity`` (m/s) in ``child``, whose
    axes are map's too (the hull does not yaw)."""
    msg = Odometry()
    msg.header = pose_msg(x, y, z, t_ns).header
    msg.header.frame_id = frame
    msg.child_frame_id = child
    msg.pose.pose = pose_msg(x, y, z, t_ns).pose
    msg.twist.twist.linear = heading_msg(velocity)
    return msg


def transform_msg(x: float, y: float, z: float, t_ns: int, child: str,
                  parent: str = FRAME) -> TransformStamped:
    """TransformStamped ``parent`` (default `map`) → ``child`` (one /tf entry): ``child``'s
    origin at (x, y, z) in ``parent``, level attitude."""
    msg = TransformStamped()
    msg.header = pose_msg(x, y, z, t_ns).header
    msg.header.frame_id = parent
    msg.child_frame_id = child
    msg.transform.translation = heading_msg((x, y, z))
    msg.transform.rotation.w = 1.0
    return msg


def heading_msg(direction) -> Vector3:
    return Vector3(x=float(direction[0]), y=float(direction[1]), z=float(direction[2]))


def _box(ns: str, idx: int, centre, size, rgba, t_ns: int) -> Marker:
    m = Marker()
    m.header.frame_id = FRAME
    m.header.stamp = stamp(t_ns)
    m.ns, m.id, m.type, m.action = ns, idx, Marker.CUBE, Marker.ADD
    m.pose.position.x, m.pose.position.y, m.pose.position.z = (float(v) for v in centre)
    m.pose.orientation.w = 1.0
    m.scale.x, m.scale.y, m.scale.z = (float(v) for v in size)
    m.color.r, m.color.g, m.color.b, m.color.a = (float(v) for v in rgba)
    return m


def layout_markers(layout: Layout, t_ns: int = 0) -> MarkerArray:
    """MarkerArray with namespaces `goal`, `obstacle`, `walls`: ``arena.scene``."""
    count: dict[str, int] = {}
    markers = []
    for box in (*scene(layout)[4:], *scene()):          # goal, obstacle, then the walls
        i = count[box.name] = count.get(box.name, -1) + 1
        markers.append(_box(box.name, i, box.centre, box.size, box.rgba, t_ns))
    return MarkerArray(markers=markers)


def markers_layout(msg) -> Layout | None:
    """The Layout encoded by a MarkerArray from `layout_markers`, or None if it lacks one.

    Accepts any object with the MarkerArray fields (rclpy messages or rosbags' dataclasses).
    """
    goal = obstacle = None
    for m in msg.markers:
        if m.ns == 'goal':
            goal = (m.pose.position.x, m.pose.position.y)
        elif m.ns == 'obstacle':
            obstacle = (m.pose.position.x - m.scale.x / 2, m.pose.position.y - m.scale.y / 2)
    if goal is None or obstacle is None:
        return None
    return Layout(goal=goal, obstacle=obstacle)
