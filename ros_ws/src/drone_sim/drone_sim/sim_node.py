"""`sim`: the arena and the drone as a ROS 2 node (a thin shell around drone_sim.env).

Topics (drone_sim.interfaces; names relative, so ``-r __ns:=/uav1`` moves them all
to /uav1/...; without a namespace they are the names below):

- publishes ``/drone/pose`` (geometry_msgs/PoseStamped, frame ``map``) after every step and
  on a timer at ``rate`` Hz, and with each pose ``/drone/odom`` (nav_msgs/Odometry, REP 105:
  frame ``map``, child the body frame, twist the finite difference of the last two poses in
  m/s) and the transform map → body frame on ``/tf`` (tf2_msgs/TFMessage; the pip wheels
  lack tf2_msgs and `make` builds it into the venv; without it the sim says so once at start).
  The body frame is ``interfaces.base_frame(namespace)``: 'base_link', 'uav1/base_link' under
  /uav1 (/tf stays absolute: one tree, map shared). With the parameter ``odom_frame`` true
  the sim publishes REP 105's chain map → odom → body frame instead, the odom frame being
  ``interfaces.odom_frame(namespace)`` ('odom', 'uav1/odom'): each /tf message holds map →
  odom, the identity (the sim has no drift: odom coincides with map), then odom → body
  frame, the pose, both stamped as the pose; drone/odom's frame is then the odom frame (the
  same numbers, as odom is map). The tree then has the shape a localiser (map → odom) and
  an odometry source (odom → body frame) give a real vehicle, the sim standing in for both.
  ``/drone/pose`` stays in map either way. Also ``/arena/markers``
  (visualization_msgs/MarkerArray, latched: TRANSIENT_LOCAL, depth 1); ``/drone/event``
  (std_msgs/String, an ``Event`` value, latched: 'none' after a start or reset, then the
  terminal event when the flight ends);
- subscribes ``/drone/heading`` (geometry_msgs/Vector3: one ``ARENA.step`` move along its
  horizontal direction per message) and ``/planner/path`` (nav_msgs/Path, latched like the
  planner's publisher, so a sim started or restarted after the plan was published still gets
  it: its waypoints are followed with the shared heading set, one step per timer tick
  (``follow.follow_step``: back onto the leg first when pushed off it); a new
  path replaces the old, joined at its segment nearest to the drone (``follow.join_index``), so
  a plan made from a pose the drone has since left is not flown backward).
- service ``~/reset`` (std_srvs/Empty): back to the start, event 'none'.

After a terminal event the drone does not move (headings and paths are ignored, with a
warning) until ``~/reset``.

A path with a waypoint outside the free arena (``ARENA.free_bounds()``: drone-centre
positions whose hull touches no wall) is refused whole, not clipped: one warning names the
first such waypoint and the bounds, and the drone keeps whatever it was doing (hovering, or
the previous path). Flying toward such a waypoint could only end in a wall, and a clipped
path would be one the planner never made. A path with NaN or infinite waypoints is refused
the same way, and so is a path whose header.frame_id is not ``map`` (empty included; the
header's frame is the path's, as RViz reads it), with a warning at most once a second.

Parameters (``drone_sim.sim_params.PARAMETERS``, shown by ``sim --help``): goal_x, goal_y,
obstacle_x, obstacle_y (the layout; when the goal is not given, the layout is sampled from
layout_seed), start_x, start_y (default: drawn from the start distribution), mode
(kinematic|dynamic), rate (Hz), gust_prob, seed, n_headings, odom_frame (bool, default
false: the frames above).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from geometry_msgs.msg import PoseStamped, Vector3
from nav_msgs.msg import Odometry, Path
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.node import Node
from std_msgs.msg import String
from std_srvs.srv import Empty
from visualization_msgs.msg import MarkerArray

from drone_sim.arena import ARENA, DEFAULT_N_HEADINGS, Event, Layout, LayoutError, sample_layout
from drone_sim.env import DroneEnv
from drone_sim.follow import follow_step, join_index
from drone_sim.interfaces import (
    EVENT_TOPIC,
    FRAME,
    HEADING_TOPIC,
    MARKERS_TOPIC,
    ODOM_TOPIC,
    PATH_TOPIC,
    POSE_TOPIC,
    TF_TOPIC,
    base_frame,
    frame_problem,
    latched_qos,
    odom_frame,
    stream_qos,
    tf_qos,
)
from drone_sim.nodes import run_node
from drone_sim.ros_msgs import layout_markers, odom_msg, pose_msg, transform_msg
from drone_sim.seeds import layout_rng, node_episode_seed
from drone_sim.sim_config import SimConfig
from drone_sim.sim_params import PARAMETERS

LATCHED = latched_qos()


@dataclasses.dataclass(frozen=True)
class SimNodeConfig:
    """The node's parameters as plain data: layout, start (x, y) or None, env settings, and
    odom_frame (publish map → odom → base_link rather than map → base_link)."""

    layout: Layout
    start: tuple[float, float] | None = None
    mode: str = 'kinematic'
    rate: float = 20.0
    gust_prob: float = 0.0
    seed: int = 0
    n_headings: int = DEFAULT_N_HEADINGS
    odom_frame: bool = False

    def __post_init__(self):
        if not (math.isfinite(self.rate) and self.rate >= 20.0):
            raise ValueError(f'rate must be >= 20 Hz, got {self.rate}')
        if not isinstance(self.odom_frame, bool):
            raise ValueError(f'odom_frame must be true or false, got {self.odom_frame!r}')
        self.sim_config()  # validates mode, gust_prob, n_headings

    def sim_config(self) -> SimConfig:
        return SimConfig(mode=self.mode, n_headings=self.n_headings, gust_prob=self.gust_prob)


def config_from_params(params: dict) -> SimNodeConfig:
    """SimNodeConfig from a parameter dict (NaN = not given); ValueError on bad values."""
    p = {}
    kinds = {'mode': str, 'seed': int, 'layout_seed': int, 'n_headings': int,
             'odom_frame': bool}
    for name, v in params.items():
        kind = kinds.get(name, float)
        try:
            if kind is int and (isinstance(v, bool) or float(v) != int(float(v))):
                raise ValueError
            if kind is bool and not isinstance(v, bool):   # bool('false') would be True
                raise ValueError
            p[name] = kind(int(float(v)) if kind is int else v)
        except (TypeError, ValueError):
            what = 'true or false' if kind is bool else kind.__name__
            raise ValueError(f'parameter {name} must be {what}, got {v!r}') from None

    def given(name):
        v = p.get(name)
        return v is not None and not (isinstance(v, float) and math.isnan(v))

    goal = [given('goal_x'), given('goal_y')]
    obstacle = [given('obstacle_x'), given('obstacle_y')]
    if any(goal) and not all(goal):
        raise ValueError('give both goal_x and goal_y (or neither, to sample the layout)')
    if any(obstacle) and not all(obstacle):
        raise ValueError('give both obstacle_x and obstacle_y')
    if all(goal) != all(obstacle):
        raise ValueError('give the goal and the obstacle corner together (or neither)')
    try:
        if all(goal):
            layout = Layout(goal=(float(p['goal_x']), float(p['goal_y'])),
                            obstacle=(float(p['obstacle_x']), float(p['obstacle_y'])))
            layout.check_passable()
        else:
            layout = sample_layout(layout_rng(int(p.get('layout_seed', 0))))
    except (LayoutError, TypeError) as e:
        raise ValueError(f'bad layout: {e}') from None
    start = None
    if given('start_x') or given('start_y'):
        if not (given('start_x') and given('start_y')):
            raise ValueError('give both start_x and start_y')
        start = (float(p['start_x']), float(p['start_y']))
    return SimNodeConfig(layout=layout, start=start, mode=str(p.get('mode', 'kinematic')),
                         rate=float(p.get('rate', 20.0)),
                         gust_prob=float(p.get('gust_prob', 0.0)), seed=int(p.get('seed', 0)),
                         n_headings=int(p.get('n_headings', DEFAULT_N_HEADINGS)),
                         odom_frame=p.get('odom_frame', False))


def path_problem(waypoints: np.ndarray) -> str | None:
    """Why a path (N, 2) cannot be flown, or None: a non-finite waypoint, or one outside the
    free arena (``ARENA.free_bounds()``), naming the first such waypoint and the bounds."""
    x_lo, x_hi, y_lo, y_hi = ARENA.free_bounds()
    eps = 1e-9  # rounding of a planner's on-the-bound waypoints
    for i, (x, y) in enumerate(waypoints):
        if not (math.isfinite(x) and math.isfinite(y)):
            return f'waypoint {i} ({x}, {y}) is NaN or infinite'
        if not (x_lo - eps <= x <= x_hi + eps and y_lo - eps <= y <= y_hi + eps):
            return (f'waypoint {i} ({x:.3f}, {y:.3f}) lies outside the arena: the drone centre '
                    f'must stay in x [{x_lo:.4f}, {x_hi:.4f}], y [{y_lo:.4f}, {y_hi:.4f}] m')
    return None


class SimNode(Node):
    """Node 'sim': see the module docstring."""

    def __init__(self):
        super().__init__('sim')
        params = {n: self.declare_parameter(
            n, d, ParameterDescriptor(description=text, dynamic_typing=True)).value
            for n, (d, text) in PARAMETERS.items()}
        self.config = config_from_params(params)
        self.env = DroneEnv(self.config.sim_config())
        self.pose_pub = self.create_publisher(PoseStamped, POSE_TOPIC, stream_qos())
        self.odom_pub = self.create_publisher(Odometry, ODOM_TOPIC, stream_qos())
        self.base_frame = base_frame(self.get_namespace())
        #: the frame of drone/odom and /tf's parent of the body frame: odom or map
        self.odom_frame = (odom_frame(self.get_namespace()) if self.config.odom_frame
                           else FRAME)
        self.tf_pub, self._tf_msg = self._tf_publisher()
        self._last_pose: tuple[int, np.ndarray] | None = None   # (t_ns, xyz) last published
        self.markers_pub = self.create_publisher(MarkerArray, MARKERS_TOPIC, LATCHED)
        self.event_pub = self.create_publisher(String, EVENT_TOPIC, LATCHED)
        self.create_subscription(Vector3, HEADING_TOPIC, self.on_heading, stream_qos())
        self.create_subscription(Path, PATH_TOPIC, self.on_path, LATCHED)
        self.create_service(Empty, '~/reset', self.on_reset)
        self._path = np.zeros((0, 2))
        self._k = 0
        self._episode = 0
        self.restart()
        self.markers_pub.publish(layout_markers(self.config.layout, self._now()))
        self.create_timer(1.0 / self.config.rate, self.on_timer)
        (gx, gy), (ox, oy) = self.config.layout.goal, self.config.layout.obstacle
        x, y, _ = self.env.pose
        self.get_logger().info(f'arena ready: goal ({gx:.3f}, {gy:.3f}) obstacle corner '
                               f'({ox:.3f}, {oy:.3f}) start ({x:.3f}, {y:.3f}) '
                               f'mode {self.config.mode}')

    def _now(self) -> int:
        return self.get_clock().now().nanoseconds

    def _tf_publisher(self):
        """(/tf publisher, TFMessage class), or (None, None) without tf2_msgs (logged once)."""
        try:
            from tf2_msgs.msg import TFMessage
        except ImportError:
            self.get_logger().info(f'tf2_msgs is not installed: no {TF_TOPIC}; the same '
                                   f'transform is on {self.odom_pub.topic_name}')
            return None, None
        return self.create_publisher(TFMessage, TF_TOPIC, tf_qos()), TFMessage

    def restart(self) -> None:
        seed = node_episode_seed(self.config.seed, self._episode)
        self._episode += 1
        self.env.reset(self.config.layout, seed=seed, start=self.config.start)
        self._path = np.zeros((0, 2))
        self._k = 0
        self._last_pose = None
        self.event_pub.publish(String(data=Event.NONE.value))
        self.publish_pose()

    def publish_pose(self) -> None:
        """The pose, the odometry and the /tf entries (map → odom → body frame with
        odom_frame, else map → body frame), all of one instant."""
        now, xyz = self._now(), np.array(self.env.pose, dtype=float)
        x, y, z = xyz
        velocity = np.zeros(3)
        if self._last_pose is not None and now > self._last_pose[0]:
            velocity = (xyz - self._last_pose[1]) / ((now - self._last_pose[0]) * 1e-9)
        self._last_pose = (now, xyz)
        self.pose_pub.publish(pose_msg(x, y, z, now))
        self.odom_pub.publish(odom_msg(x, y, z, now, self.base_frame, velocity,
                                       frame=self.odom_frame))
        if self.tf_pub is not None:
            transforms = [transform_msg(x, y, z, now, self.base_frame, parent=self.odom_frame)]
            if self.config.odom_frame:      # map → odom first: the identity
                transforms.insert(0, transform_msg(0.0, 0.0, 0.0, now, self.odom_frame))
            self.tf_pub.publish(self._tf_msg(transforms=transforms))

    def fly(self, action) -> None:
        """One step; publishes the pose and, when the flight ends, the event."""
        _, event = self.env.step(action)
        self.publish_pose()
        if event.terminal:
            self._path = np.zeros((0, 2))
            self.event_pub.publish(String(data=event.value))
            self.get_logger().info(f'flight ended: {event.value} after {self.env.steps} steps')

    def on_heading(self, msg: Vector3) -> None:
        if self.env.event.terminal:
            self.get_logger().warning(f'ignoring heading: flight ended ({self.env.event.value});'
                                      ' call ~/reset', throttle_duration_sec=1.0)
            return
        try:
            self.fly(np.array([msg.x, msg.y, msg.z]))
        except ValueError as e:
            self.get_logger().warning(f'ignoring heading: {e}')

    def on_path(self, msg: Path) -> None:
        wrong_frame = frame_problem(msg.header.frame_id)
        if wrong_frame is not None:
            self.get_logger().warning(f'ignoring path of {len(msg.poses)} waypoints: '
                                      f'{wrong_frame}', throttle_duration_sec=1.0)
            return
        if self.env.event.terminal:
            self.get_logger().warning(f'ignoring path: flight ended ({self.env.event.value});'
                                      ' call ~/reset')
            return
        pts = np.array([[ps.pose.position.x, ps.pose.position.y] for ps in msg.poses],
                       dtype=float).reshape(-1, 2)
        problem = path_problem(pts)
        if problem is not None:
            self.get_logger().warning(f'ignoring path of {len(pts)} waypoints: {problem}')
            return
        self._path, self._k = pts, join_index(self.env.pose, pts)
        self.get_logger().info(f'following a path of {len(pts)} waypoints')

    def on_timer(self) -> None:
        if len(self._path) and not self.env.event.terminal:
            self._k, a = follow_step(self.env.pose, self._path, self._k, self.env.headings)
            if a is None:
                self._path = np.zeros((0, 2))
            else:
                self.fly(a)
                return
        self.publish_pose()

    def on_reset(self, request, response):
        self.restart()
        self.get_logger().info('reset to the start')
        return response

    def destroy_node(self):
        self.env.close()
        return super().destroy_node()


def run(ros_args=None) -> int:
    """Spin the node with ``ros_args`` (``--ros-args ...``; the console script is
    drone_sim.sim_cli.main, which parses the command line first)."""
    return run_node('sim', SimNode, ros_args)
