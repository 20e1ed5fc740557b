"""The installed `sim` executable driven over real DDS by a test node (waits have deadlines)."""

from __future__ import annotations

import math
import subprocess
import threading
import time

import numpy as np
import pytest
import rclpy
from conftest import executable, ros_env
from geometry_msgs.msg import PoseStamped, Vector3
from nav_msgs.msg import Odometry, Path
from rclpy.executors import SingleThreadedExecutor
from rosbags.typesys import Stores, get_typestore
from std_msgs.msg import String
from std_srvs.srv import Empty
from tf2_msgs.msg import TFMessage  # built into the venv by make (interfaces/tf2_msgs)
from visualization_msgs.msg import MarkerArray

from drone_sim.arena import ARENA, Layout, headings
from drone_sim.follow import TRACK_TOLERANCE, follow_step, join_index, segment_distances
from drone_sim.interfaces import absolute, base_frame, frame_problem, odom_frame
from drone_sim.ros_msgs import markers_layout, transform_msg
from drone_sim.sim_node import LATCHED, config_from_params, path_problem

pytestmark = pytest.mark.ros

LAYOUT = Layout(goal=(5.5, 10.5), obstacle=(2.0, 4.0))
START = (3.5, 2.0)
DEADLINE = 20.0


def launch_sim(*ros_args, start=START):
    """The installed sim on LAYOUT at ``start``; its log lines collect in ``proc.log``."""
    args = [str(executable('drone_sim', 'sim')), '--ros-args',
            '-p', f'goal_x:={LAYOUT.goal[0]}', '-p', f'goal_y:={LAYOUT.goal[1]}',
            '-p', f'obstacle_x:={LAYOUT.obstacle[0]}', '-p', f'obstacle_y:={LAYOUT.obstacle[1]}',
            '-p', f'start_x:={start[0]}', '-p', f'start_y:={start[1]}', '-p', 'rate:=20.0',
            *ros_args]
    proc = subprocess.Popen(args, env=ros_env(), stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    proc.log = []           # the sim's log lines so far, read by a thread

    def read():
        for line in proc.stdout:
            proc.log.append(line.rstrip('\n'))
    threading.Thread(target=read, daemon=True).start()
    return proc


def stop(proc) -> None:
    proc.terminate()
    try:
        proc.wait(timeout=10)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait(timeout=10)


@pytest.fixture(scope='module')
def sim():
    proc = launch_sim()
    try:
        yield proc
    finally:
        stop(proc)


class Driver:
    """A test node in its own rclpy context: records poses/odometry/events, sends headings
    and paths (latched, as the planner does) to the sim of namespace ``ns`` ('' = none)."""

    def __init__(self, proc, ns: str = ''):
        self.proc = proc
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx)
        self.node = rclpy.create_node('sim_test_driver' + ns.replace('/', '_'),
                                      context=self.ctx)
        self.ex = SingleThreadedExecutor(context=self.ctx)
        self.ex.add_node(self.node)
        self.poses: list[tuple[float, np.ndarray]] = []
        self.odoms: list[Odometry] = []
        self.pose_msgs: list[PoseStamped] = []
        self.events: list[str] = []
        self.markers: list[MarkerArray] = []
        n = self.node
        n.create_subscription(PoseStamped, f'{ns}/drone/pose', self._pose, 50)
        n.create_subscription(Odometry, f'{ns}/drone/odom', self.odoms.append, 50)
        n.create_subscription(String, f'{ns}/drone/event', lambda m: self.events.append(m.data),
                              LATCHED)
        n.create_subscription(MarkerArray, f'{ns}/arena/markers', self.markers.append, LATCHED)
        self.heading = n.create_publisher(Vector3, f'{ns}/drone/heading', 10)
        self.path = n.create_publisher(Path, f'{ns}/planner/path', LATCHED)
        self.reset_client = n.create_client(Empty, f'{ns}/sim/reset')

    def _pose(self, msg):
        p = msg.pose.position
        assert msg.header.frame_id == 'map'
        self.poses.append((time.monotonic(), np.array([p.x, p.y, p.z])))
        self.pose_msgs.append(msg)

    def spin_until(self, pred, timeout=DEADLINE, what='condition'):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if pred():
                return
            if self.proc is not None and self.proc.poll() is not None:
                pytest.fail(f'sim exited ({self.proc.returncode}): {self.log_since(0)}')
            self.ex.spin_once(timeout_sec=0.05)
        pytest.fail(f'timed out after {timeout} s waiting for {what}')

    def log_since(self, n: int, phrase: str = '') -> list[str]:
        """The sim's log lines after the first n that contain phrase."""
        return [ln for ln in self.proc.log[n:] if phrase in ln]

    def send_path(self, points, frame: str = 'map', wait: bool = True) -> None:
        """Publish a path of (x, y) waypoints in ``frame``; ``wait``: for the sim to match."""
        if wait:
            self.spin_until(lambda: self.path.get_subscription_count() > 0,
                            what='the path subscription')
        msg = Path()
        msg.header.frame_id = frame
        for x, y in points:
            ps = PoseStamped()
            ps.header.frame_id = 'map'
            ps.pose.position.x, ps.pose.position.y = float(x), float(y)
            ps.pose.position.z = ARENA.altitude
            msg.poses.append(ps)
        self.path.publish(msg)

    @property
    def pose(self) -> np.ndarray:
        return self.poses[-1][1]

    def reset(self):
        self.spin_until(self.reset_client.service_is_ready, what='the ~/reset service')
        fut = self.reset_client.call_async(Empty.Request())
        self.spin_until(fut.done, what='the reset response')
        self.spin_until(lambda: self.events and self.events[-1] == 'none', what="event 'none'")
        self.spin_until(lambda: self.poses and np.allclose(self.pose[:2], START),
                        what='the start pose')

    def step(self, direction) -> np.ndarray:
        """Send one heading; return the new pose (the first pose that differs)."""
        self.spin_until(lambda: self.heading.get_subscription_count() > 0,
                        what='the heading subscription')
        before = self.pose.copy()
        n = len(self.poses)
        self.heading.publish(Vector3(x=float(direction[0]), y=float(direction[1]), z=0.0))
        self.spin_until(lambda: any(np.linalg.norm(p - before) > 1e-9
                                    for _, p in self.poses[n:])
                        or (self.events and self.events[-1] != 'none'),
                        what='the pose after a heading')
        time_ok = time.monotonic() + 0.15 # let the reply settle (pose, then maybe event)
        self.spin_until(lambda: time.monotonic() > time_ok, what='settling')
        return self.pose.copy()

    def close(self):
        self.ex.shutdown()
        self.node.destroy_node()
        rclpy.shutdown(context=self.ctx)


@pytest.fixture
def drv(sim):
    d = Driver(sim)
    try:
        d.spin_until(lambda: d.poses, what='a first pose')
        d.reset()
        yield d
    finally:
        d.close()


def test_latched_markers_and_pose_rate(drv):
    drv.spin_until(lambda: drv.markers, what='the latched /arena/markers')
    assert markers_layout(drv.markers[-1]) == LAYOUT
    t0 = time.monotonic()
    n0 = len(drv.poses)
    drv.spin_until(lambda: time.monotonic() - t0 > 2.0, what='two seconds of poses')
    stamps = np.array([t for t, _ in drv.poses[n0:]])
    assert len(stamps) >= 20, f'{len(stamps)} poses in 2 s'
    assert np.median(np.diff(stamps)) < 1.0 / 15  # the 20 Hz timer, with scheduling slack


def test_each_heading_moves_the_drone_one_step(drv):
    for d in [(1, 0), (0, 1), (-1, -1), (0, -3), (math.cos(1.0), math.sin(1.0))]:
        before = drv.pose.copy()
        after = drv.step(d)
        u = np.array(d, dtype=float) / np.hypot(*d)
        np.testing.assert_allclose(after[:2] - before[:2], ARENA.step * u, atol=1e-9)
        assert after[2] == pytest.approx(ARENA.altitude)
    assert drv.events[-1] == 'none'


def test_flying_into_the_obstacle_reports_a_contact_and_stops(drv):
    y_touch = LAYOUT.obstacle_box()[2] - ARENA.half_hull
    for _ in range(40):
        drv.step((0, 1))
        if drv.events[-1] != 'none':
            break
    assert drv.events[-1] == 'obstacle'
    assert drv.pose[1] == pytest.approx(y_touch, abs=0.005)
    stuck = drv.pose.copy()
    drv.heading.publish(Vector3(x=0.0, y=-1.0, z=0.0))  # ignored after the crash
    t0 = time.monotonic()
    drv.spin_until(lambda: time.monotonic() - t0 > 0.5, what='a pause')
    np.testing.assert_array_equal(drv.pose, stuck)
    drv.reset()
    np.testing.assert_allclose(drv.pose[:2], START)


def test_a_planner_path_is_flown_in_heading_steps(drv):
    drv.spin_until(lambda: drv.path.get_subscription_count() > 0, what='the path subscription')
    msg = Path()
    msg.header.frame_id = 'map'
    for x, y in [(3.5, 2.0), (2.0, 2.0), (1.2, 2.8), (1.2, 3.3)]:
        ps = PoseStamped()
        ps.header.frame_id = 'map'
        ps.pose.position.x, ps.pose.position.y, ps.pose.position.z = x, y, ARENA.altitude
        msg.poses.append(ps)
    n = len(drv.poses)
    drv.path.publish(msg)
    drv.spin_until(lambda: np.linalg.norm(drv.pose[:2] - (1.2, 3.3)) <= ARENA.step / 2 + 1e-9,
                   what='the end of the path')
    pts = np.array([p for _, p in drv.poses[n - 1:]])
    moves = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    moves = moves[moves > 1e-9]
    np.testing.assert_allclose(moves, ARENA.step, atol=1e-9)
    assert len(moves) >= 25 and drv.events[-1] == 'none'


def test_a_path_leaving_the_arena_is_refused_with_one_warning(drv):
    n_log, n = len(drv.proc.log), len(drv.poses)
    drv.send_path([(3.5, 2.0), (1.0, 2.0), (-0.5, 2.0), (1.0, 3.0)])
    drv.spin_until(lambda: drv.log_since(n_log, 'ignoring path'), what='the warning')
    t0 = time.monotonic()
    drv.spin_until(lambda: time.monotonic() - t0 > 1.0, what='a pause')
    (warning,) = drv.log_since(n_log, 'ignoring path')
    x_lo, x_hi, y_lo, y_hi = ARENA.free_bounds()
    assert '[WARN]' in warning
    assert 'waypoint 2 (-0.500, 2.000) lies outside the arena' in warning
    assert f'x [{x_lo:.4f}, {x_hi:.4f}], y [{y_lo:.4f}, {y_hi:.4f}]' in warning
    assert not drv.log_since(n_log, 'following a path')
    for _, p in drv.poses[n:]:                        # refused whole: the drone stays put
        np.testing.assert_allclose(p[:2], START)
    assert drv.events[-1] == 'none'
    drv.send_path([(3.5, 2.0), (3.5, 2.5)])            # the next good path is flown
    drv.spin_until(lambda: np.linalg.norm(drv.pose[:2] - (3.5, 2.5)) <= ARENA.step / 2 + 1e-9,
                   what='the end of the good path')
    assert len(drv.log_since(n_log, 'following a path of 2 waypoints')) == 1


def test_a_path_after_the_flight_ended_is_ignored(drv):
    n_log = len(drv.proc.log)
    drv.send_path([(3.5, 2.0), (3.5, 4.5)])            # through the obstacle
    drv.spin_until(lambda: drv.events[-1] == 'obstacle', what='the crash')
    drv.spin_until(lambda: drv.log_since(n_log, 'flight ended'), what="'flight ended'")
    n_end = len(drv.proc.log)
    stuck = drv.pose.copy()
    drv.send_path([(3.5, 2.0), (1.0, 2.0)])
    drv.spin_until(lambda: drv.log_since(n_end, 'ignoring path'), what='the warning')
    t0 = time.monotonic()
    drv.spin_until(lambda: time.monotonic() - t0 > 0.5, what='a pause')
    (warning,) = drv.log_since(n_end, 'ignoring path')
    assert 'flight ended (obstacle); call ~/reset' in warning
    assert not drv.log_since(n_end, 'following a path')
    np.testing.assert_array_equal(drv.pose, stuck)
    drv.reset()


def test_path_problem_names_the_first_bad_waypoint():
    x_lo, x_hi, y_lo, y_hi = ARENA.free_bounds()
    inside = np.array([[x_lo, y_lo], [x_hi, y_hi], [3.5, 6.0]])
    assert path_problem(inside) is None and path_problem(np.zeros((0, 2))) is None
    assert 'waypoint 1 (3.500, 12.500) lies outside' in path_problem(
        np.array([[3.5, 2.0], [3.5, 12.5], [8.0, 1.0]]))
    assert 'waypoint 0 (0.100, 2.000)' in path_problem(np.array([[0.1, 2.0]]))  # hull in wall
    assert 'NaN or infinite' in path_problem(np.array([[3.5, 2.0], [np.nan, 1.0]]))


def test_bad_parameters_exit_with_one_line():
    proc = subprocess.run([str(executable('drone_sim', 'sim')), '--ros-args', '-p',
                           'goal_x:=3.5'], env=ros_env(), capture_output=True, text=True,
                          timeout=60)
    assert proc.returncode == 2
    assert 'goal_y' in proc.stderr and 'Traceback' not in proc.stderr
    # exactly one line: no 'pybullet build time' banner before it (pybullet loads lazily)
    assert proc.stderr.strip().splitlines() == [
        'sim: give both goal_x and goal_y (or neither, to sample the layout)'], proc.stderr
    assert proc.stdout == ''
    proc = subprocess.run([str(executable('drone_sim', 'sim')), '--ros-args', '-p',
                           'start_x:=3.5', '-p', 'start_y:=5.0', '-p', 'obstacle_x:=2.0',
                           '-p', 'obstacle_y:=4.0', '-p', 'goal_x:=3.5', '-p', 'goal_y:=10.5'],
                          env=ros_env(), capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    assert 'contact with the obstacle' in proc.stderr and 'Traceback' not in proc.stderr
    proc = subprocess.run([str(executable('drone_sim', 'sim')), '--ros-args', '-p',
                           'odom_frame:=1'], env=ros_env(), capture_output=True, text=True,
                          timeout=60)
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines() == [
        'sim: parameter odom_frame must be true or false, got 1'], proc.stderr


def test_config_from_params_and_path_follower():
    cfg = config_from_params({'goal_x': 3, 'goal_y': 10.5, 'obstacle_x': 2.0,
                              'obstacle_y': 4.0, 'mode': 'dynamic', 'rate': 25})
    assert cfg.layout == Layout(goal=(3.0, 10.5), obstacle=(2.0, 4.0))
    assert cfg.mode == 'dynamic' and cfg.rate == 25.0 and cfg.start is None
    sampled = config_from_params({'layout_seed': 4})
    assert sampled.layout == config_from_params({'layout_seed': 4}).layout
    assert sampled.layout != config_from_params({'layout_seed': 5}).layout
    assert cfg.odom_frame is False
    assert config_from_params({'odom_frame': True}).odom_frame is True
    for bad, match in [({'rate': 5.0}, 'rate'), ({'mode': 'warp'}, 'mode'),
                       ({'seed': 1.5}, 'seed'), ({'start_x': 1.0}, 'start_y'),
                       ({'odom_frame': 1}, 'odom_frame must be true or false, got 1'),
                       ({'odom_frame': 'false'}, 'odom_frame must be true or false'),
                       ({'goal_x': 9.0, 'goal_y': 10.0, 'obstacle_x': 1.0,
                         'obstacle_y': 4.0}, 'layout')]:
        with pytest.raises(ValueError, match=match):
            config_from_params(bad)
    h = np.array([[1.0, 0, 0], [0, 1.0, 0], [-1.0, 0, 0], [0, -1.0, 0]])
    wps = np.array([[0.3, 0.0], [0.3, 0.2]])
    p, k, acts = np.zeros(2), 0, []
    for _ in range(10):
        k, a = follow_step(p, wps, k, h)
        if a is None:
            break
        acts.append(a)
        p = p + ARENA.step * h[a, :2]
    assert acts == [0, 0, 0, 1, 1] and np.allclose(p, (0.3, 0.2))


def test_a_follower_pushed_off_its_leg_returns_to_it():
    """Pushed 0.35 m off a long leg (a gust), the follower steers back onto the leg within a
    few steps, not along a line to the waypoint that keeps the offset for most of the leg
    (toward an obstacle beside the leg, that line is the contact), and then reaches the
    waypoint; on the leg it heads for the waypoint as before."""
    h = headings(8)
    wps = np.array([[0.0, 0.0], [3.0, 0.0]])

    def fly(p, k=1, steps=60):
        path = [np.asarray(p, dtype=float)]
        for _ in range(steps):
            k, a = follow_step(path[-1], wps, k, h)
            if a is None:
                break
            path.append(path[-1] + ARENA.step * h[a, :2])
        return np.array(path)

    path = fly((0.5, 0.35))
    off = [segment_distances(q, wps)[0] for q in path]
    assert off[4] <= TRACK_TOLERANCE                       # back on the leg after 4 steps
    assert max(off[4:]) <= TRACK_TOLERANCE + 1e-9 and max(off) <= 0.35 + 1e-9
    assert np.linalg.norm(path[-1] - wps[1]) <= ARENA.step / 2
    # (heading straight for the waypoint, the previous rule, held 0.35 m off for 17 steps)
    on_leg = fly((0.5, 0.05))                              # within the tolerance: as before
    assert np.allclose(on_leg[1] - on_leg[0], ARENA.step * h[0, :2])


def test_a_new_path_is_joined_at_its_nearest_segment():
    """A plan made from where the drone was a moment ago is joined ahead, not flown back to
    its first waypoint; a path far from the drone is flown from its start."""
    wps = np.array([[1.0, 1.0], [1.0, 3.0], [3.0, 3.0]])
    assert join_index((1.0, 1.0), wps) == 1            # at the first waypoint: toward the next
    assert join_index((1.05, 1.4), wps) == 1           # passed the first, on the first leg
    assert join_index((1.05, 2.9), wps) == 1           # nearest the first leg, near its end
    assert join_index((2.0, 3.1), wps) == 2            # on the second leg
    assert join_index((4.0, 0.0), wps) == 0            # far from the path: from its start
    assert join_index((5.0, 5.0), wps[:1]) == 0


def test_interfaces_names_frames():
    assert absolute('drone/pose') == '/drone/pose' and absolute('/tf', '/uav1') == '/tf'
    assert absolute('drone/pose', '/uav1') == '/uav1/drone/pose'
    assert absolute('planner/path', '/fleet/uav1/') == '/fleet/uav1/planner/path'
    assert base_frame() == base_frame('/') == 'base_link'
    assert base_frame('/uav1') == 'uav1/base_link'
    assert base_frame('/fleet/uav1') == 'fleet/uav1/base_link'
    assert odom_frame() == odom_frame('/') == 'odom'
    assert odom_frame('/uav1') == 'uav1/odom' and odom_frame('/fleet/uav1/') == 'fleet/uav1/odom'
    assert frame_problem('map') is None
    assert frame_problem('odom') == "frame 'odom', expected 'map'"
    assert frame_problem('') == "no frame_id (empty), expected 'map'"
    tf = transform_msg(1.0, 2.0, 3.0, 5, 'uav1/base_link')
    assert (tf.header.frame_id, tf.child_frame_id) == ('map', 'uav1/base_link')
    assert (tf.transform.translation.x, tf.transform.translation.z) == (1.0, 3.0)
    assert tf.transform.rotation.w == 1.0 and tf.header.stamp.nanosec == 5
    tf = transform_msg(1.0, 2.0, 3.0, 5, 'uav1/base_link', parent='uav1/odom')
    assert (tf.header.frame_id, tf.child_frame_id) == ('uav1/odom', 'uav1/base_link')


def test_odometry_and_tf_match_the_pose(drv):
    """drone/odom (REP 105): frame map, child base_link, the pose of the same instant, and a
    twist that is the finite difference of consecutive poses; /tf the same transform, as
    tf2_msgs/msg/TFMessage of ROS 2 Jazzy (its type hash as rosbags' Jazzy store computes it,
    so RViz and tf2 on a ROS install take it)."""
    tfs = []
    drv.node.create_subscription(TFMessage, '/tf', tfs.append, 100)
    drv.spin_until(lambda: drv.path.get_subscription_count() > 0, what='the path subscription')
    n_odom = len(drv.odoms)
    drv.send_path([(3.5, 2.0), (3.5, 3.5)])
    drv.spin_until(lambda: np.linalg.norm(drv.pose[:2] - (3.5, 3.5)) <= ARENA.step / 2 + 1e-9,
                   what='the end of the path')
    t0 = time.monotonic()
    drv.spin_until(lambda: time.monotonic() - t0 > 0.3, what='the last odometry')
    odoms = drv.odoms[n_odom:]
    poses = {(m.header.stamp.sec, m.header.stamp.nanosec): m.pose for m in drv.pose_msgs}
    assert len(odoms) >= 10
    for o in odoms:
        assert (o.header.frame_id, o.child_frame_id) == ('map', 'base_link')
        pose = poses[(o.header.stamp.sec, o.header.stamp.nanosec)]   # same stamp as a pose
        assert o.pose.pose == pose
    xyz = np.array([[o.pose.pose.position.x, o.pose.pose.position.y, o.pose.pose.position.z]
                    for o in odoms])
    t_ns = np.array([o.header.stamp.sec * 1_000_000_000 + o.header.stamp.nanosec
                     for o in odoms])
    v = np.array([[o.twist.twist.linear.x, o.twist.twist.linear.y, o.twist.twist.linear.z]
                  for o in odoms])
    np.testing.assert_allclose(v[1:], np.diff(xyz, axis=0) / (1e-9 * np.diff(t_ns))[:, None],
                               rtol=1e-9, atol=1e-9)
    assert np.abs(v[:, 1]).max() > 1.0        # one 0.1 m step per 20 Hz tick: 2 m/s
    assert len(tfs) >= 10
    jazzy = get_typestore(Stores.ROS2_JAZZY).hash_rihs01('tf2_msgs/msg/TFMessage')
    infos = drv.node.get_publishers_info_by_topic('/tf')
    assert infos and {(i.topic_type, str(i.topic_type_hash)) for i in infos} == {
        ('tf2_msgs/msg/TFMessage', jazzy)}
    for msg in tfs:
        (tf,) = msg.transforms
        assert (tf.header.frame_id, tf.child_frame_id) == ('map', 'base_link')
        pose = poses[(tf.header.stamp.sec, tf.header.stamp.nanosec)].position
        assert (tf.transform.translation.x, tf.transform.translation.y,
                tf.transform.translation.z) == (pose.x, pose.y, pose.z)



def test_odom_frame_publishes_map_odom_base_link():
    """With odom_frame true (REP 105's chain): every /tf message of the sim is map → odom, the
    identity, then odom → base_link, the pose, both of the pose's stamp; drone/odom is in
    odom, child base_link, the pose; drone/pose stays in map. Namespaced (/uav3, so that the
    module's sim, which may still run, is not driven too), the frames are 'uav3/odom' and
    'uav3/base_link', map shared; that sim's own map → base_link entries are told apart by
    their frames."""
    ns = '/uav3'
    odom, base = odom_frame(ns), base_frame(ns)
    assert (odom, base) == ('uav3/odom', 'uav3/base_link')
    proc = launch_sim('-p', 'odom_frame:=true', '-r', f'__ns:={ns}')
    drv = Driver(proc, ns)
    tfs = []
    drv.node.create_subscription(TFMessage, '/tf', tfs.append, 100)
    try:
        drv.spin_until(lambda: drv.poses and drv.odoms, what='a first pose and odometry')
        drv.send_path([(3.5, 2.0), (3.5, 3.0)])
        drv.spin_until(lambda: np.linalg.norm(drv.pose[:2] - (3.5, 3.0)) <= ARENA.step / 2
                       + 1e-9, what='the end of the path')
        t0 = time.monotonic()
        drv.spin_until(lambda: time.monotonic() - t0 > 0.3, what='the last messages')
        poses = {(m.header.stamp.sec, m.header.stamp.nanosec): m.pose for m in drv.pose_msgs}
        assert len(drv.odoms) >= 10
        for o in drv.odoms:
            assert (o.header.frame_id, o.child_frame_id) == (odom, base)
            assert o.pose.pose == poses[(o.header.stamp.sec, o.header.stamp.nanosec)]
        ours = [m for m in tfs if any(t.child_frame_id in (odom, base) for t in m.transforms)]
        assert len(ours) >= 10
        moved = set()
        for msg in ours:
            map_odom, odom_base = msg.transforms
            assert (map_odom.header.frame_id, map_odom.child_frame_id) == ('map', odom)
            t, r = map_odom.transform.translation, map_odom.transform.rotation
            assert (t.x, t.y, t.z, r.x, r.y, r.z, r.w) == (0, 0, 0, 0, 0, 0, 1)
            assert (odom_base.header.frame_id, odom_base.child_frame_id) == (odom, base)
            stamp = (odom_base.header.stamp.sec, odom_base.header.stamp.nanosec)
            assert (map_odom.header.stamp.sec, map_odom.header.stamp.nanosec) == stamp
            pose, t = poses[stamp], odom_base.transform.translation
            assert (t.x, t.y, t.z) == (pose.position.x, pose.position.y, pose.position.z)
            assert odom_base.transform.rotation == pose.orientation
            moved.add(round(t.y, 6))
        assert len(moved) >= 5                       # the pose it carries is the flown one
    finally:
        drv.close()
        stop(proc)

def test_a_path_in_another_frame_is_refused(drv):
    """A path whose header.frame_id is not 'map' (or is empty) is refused with a warning."""
    for frame in ('odom', ''):
        n_log, n = len(drv.proc.log), len(drv.poses)
        drv.send_path([(3.5, 2.0), (3.5, 3.0)], frame=frame)
        drv.spin_until(lambda n_log=n_log: drv.log_since(n_log, 'ignoring path'),
                       what='the warning')
        t0 = time.monotonic()
        drv.spin_until(lambda t0=t0: time.monotonic() - t0 > 1.1,
                       what='a pause')                                # longer than the throttle
        (warning,) = drv.log_since(n_log, 'ignoring path')
        assert '[WARN]' in warning and frame_problem(frame) in warning
        assert not drv.log_since(n_log, 'following a path')
        for _, p in drv.poses[n:]:
            np.testing.assert_allclose(p[:2], START)


def test_a_sim_started_after_the_plan_was_latched_flies_it():
    """The planner's path is latched: a sim that starts (or restarts) after it was published
    still gets it and flies toward it."""
    drv = Driver(None, '/late')
    proc = None
    try:
        drv.send_path([(3.5, 2.0), (1.2, 2.0)], wait=False)    # no sim yet
        t0 = time.monotonic()
        drv.spin_until(lambda: time.monotonic() - t0 > 1.0, what='a pause')
        proc = drv.proc = launch_sim('-r', '__ns:=/late')
        drv.spin_until(lambda: drv.poses, what='a first pose')
        first = drv.poses[0][1][:2]               # the start, or one step along the plan when
        assert first[1] == pytest.approx(START[1])          # the sim moved before it arrived
        assert START[0] - ARENA.step - 1e-9 <= first[0] <= START[0] + 1e-9, first
        drv.spin_until(lambda: drv.pose[0] < START[0] - 0.5, what='a move along the plan')
        assert drv.log_since(0, 'following a path of 2 waypoints')
        np.testing.assert_allclose(drv.pose[1], START[1])
    finally:
        drv.close()
        if proc is not None:
            stop(proc)


def test_two_namespaced_sims_side_by_side():
    """-r __ns:=/uav1 and /uav2: each pose topic carries its own start, the odometry its own
    body frame; a path sent to /uav1 moves uav1 only."""
    starts = {'/uav1': (3.5, 2.0), '/uav2': (5.0, 1.5)}
    procs = {ns: launch_sim('-r', f'__ns:={ns}', start=xy) for ns, xy in starts.items()}
    drvs = {ns: Driver(proc, ns) for ns, proc in procs.items()}
    try:
        for ns, d in drvs.items():
            d.spin_until(lambda d=d: d.poses and d.odoms, what=f'{ns} pose and odometry')
            np.testing.assert_allclose(d.pose[:2], starts[ns])
            assert d.odoms[-1].child_frame_id == f'{ns[1:]}/base_link'
            d.spin_until(lambda d=d, ns=ns: d.log_since(0, f'[{ns[1:]}.sim]: arena ready'),
                         what='the log line of the namespaced node')
        uav1, uav2 = drvs['/uav1'], drvs['/uav2']
        uav1.send_path([(3.5, 2.0), (3.5, 3.5)])
        uav1.spin_until(lambda: uav1.pose[1] > 2.0 + 0.5, what='uav1 moving')
        n = len(uav2.poses)
        uav2.spin_until(lambda: len(uav2.poses) > n + 10, what='more uav2 poses')
        for _, p in uav2.poses:
            np.testing.assert_allclose(p[:2], starts['/uav2'])
        assert not uav2.log_since(0, 'following a path')
    finally:
        for d in drvs.values():
            d.close()
        for proc in procs.values():
            stop(proc)
