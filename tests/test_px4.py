"""PX4 over uXRCE-DDS and Nav2's ComputePathToPose, against the installed `adapt`.

The peer is PX4-shaped: a test node in its own rclpy context that publishes
px4_msgs/VehicleOdometry on /fmu/out/vehicle_odometry with PX4's publisher QoS (best effort,
transient local) and reads /fmu/in/* with PX4's subscriber QoS (best effort, volatile), its
local frame NED about an EKF origin that is not the arena corner (offset and yawed). The
conversions themselves are checked first, without ROS.
"""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
import rclpy
from conftest import INSTALL
from nav_msgs.msg import Path
from px4_msgs.msg import (
    OffboardControlMode,
    TrajectorySetpoint,
    VehicleCommand,
    VehicleLocalPosition,
    VehicleOdometry,
)
from rclpy.action import ActionClient
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from test_adapt_ros import DEADLINE, LATCHED, LAYOUT, Proc, adapt_cmd, bag, episode  # noqa: F401

from drone_sim.arena import ARENA
from drone_sim.ros_msgs import pose_msg
from micrl_planner.vehicle import px4
from micrl_planner.vehicle.geo import GeoError, LocalPlacement
from micrl_planner.vehicle.stream import path_yaws

#: the arena corner 2 m north, 1.5 m west and 0.5 m below the EKF origin, x 30° from east
PLACEMENT = LocalPlacement(north=2.0, east=-1.5, down=0.5, yaw=30.0)
PLACEMENT_ARGS = ('--origin-yaw', '30', '--ros-args', '-p', 'arena_north:=2.0',
                  '-p', 'arena_east:=-1.5', '-p', 'arena_down:=0.5')
START = (3.5, 1.0)
PX4_OUT = QoSProfile(depth=1, history=HistoryPolicy.KEEP_LAST,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL,
                     reliability=ReliabilityPolicy.BEST_EFFORT)
PX4_IN = QoSProfile(depth=10, history=HistoryPolicy.KEEP_LAST,
                    durability=DurabilityPolicy.VOLATILE,
                    reliability=ReliabilityPolicy.BEST_EFFORT)


# ----------------------------------------------------------------- conversions, no ROS
def test_placement_maps_the_arena_into_a_yawed_offset_ned_frame():
    # map x is 30° from east: its unit vector is (e, n) = (cos 30°, sin 30°)
    c, s = math.cos(math.radians(30)), math.sin(math.radians(30))
    ned = PLACEMENT.to_ned([[1.0, 0.0, 0.0], [0.0, 1.0, 2.0], [0.0, 0.0, 0.0]])
    assert np.allclose(ned[0], [2.0 + s, -1.5 + c, 0.5])
    assert np.allclose(ned[1], [2.0 + c, -1.5 - s, 0.5 - 2.0])
    assert np.allclose(ned[2], [2.0, -1.5, 0.5])      # the corner itself
    pts = np.random.default_rng(0).uniform(0, 10, (50, 3))
    assert np.allclose(PLACEMENT.from_ned(PLACEMENT.to_ned(pts)), pts, atol=1e-12)
    # a heading along map x is a compass bearing of 60°; along map y, of −30°
    assert PLACEMENT.yaw_ned(0.0) == pytest.approx(math.radians(60))
    assert PLACEMENT.yaw_ned(math.pi / 2) == pytest.approx(math.radians(-30))
    assert LocalPlacement().yaw_ned(math.pi) == pytest.approx(-math.pi / 2)
    with pytest.raises(GeoError, match='north must be a finite number'):
        LocalPlacement(north=math.nan)


def test_path_yaws_follow_the_path_and_the_last_keeps_the_one_before():
    pts = np.array([[0, 0, 1.5], [0.1, 0, 1.5], [0.1, 0.1, 1.5]], dtype=float)
    yaws = path_yaws(pts, LocalPlacement())
    assert np.allclose(yaws, [math.pi / 2, 0.0, 0.0])   # east, then north, held
    assert np.isnan(path_yaws(pts[:1], LocalPlacement())).all()


def _odometry(ned, frame=VehicleOdometry.POSE_FRAME_NED) -> VehicleOdometry:
    return VehicleOdometry(pose_frame=frame, position=[float(v) for v in ned],
                           q=[1.0, 0.0, 0.0, 0.0])


def test_px4_poses_convert_to_map_and_bad_ones_are_refused():
    xyz = np.array([3.5, 1.0, 1.5])
    ned = PLACEMENT.to_ned([xyz])[0]
    for frame in (VehicleOdometry.POSE_FRAME_NED, VehicleOdometry.POSE_FRAME_FRD):
        got = px4.pose_of_odometry(_odometry(ned, frame), PLACEMENT)
        assert np.allclose(got, xyz, atol=1e-5)          # float32 on the wire
    with pytest.raises(px4.Px4PoseError, match='neither NED'):
        px4.pose_of_odometry(_odometry(ned, VehicleOdometry.POSE_FRAME_UNKNOWN), PLACEMENT)
    with pytest.raises(px4.Px4PoseError, match='NaN'):
        px4.pose_of_odometry(_odometry([math.nan, 0.0, 0.0]), PLACEMENT)
    local = VehicleLocalPosition(xy_valid=True, z_valid=True, x=float(ned[0]),
                                 y=float(ned[1]), z=float(ned[2]))
    assert np.allclose(px4.pose_of_local_position(local, PLACEMENT), xyz, atol=1e-5)
    local.xy_valid = False
    with pytest.raises(px4.Px4PoseError, match='invalid'):
        px4.pose_of_local_position(local, PLACEMENT)


def test_px4_config_refuses_what_px4_would_fail_safe_on():
    with pytest.raises(px4.Px4PoseError, match='over 2 Hz|below 2 Hz'):
        px4.Px4Config(rate_hz=2.0)
    with pytest.raises(px4.Px4PoseError, match='pose must be one of'):
        px4.Px4Config(pose='gps')
    from micrl_planner.cli.adapt_config import AdaptConfig, AdaptError

    with pytest.raises(AdaptError, match='rate_hz'):
        AdaptConfig(bag='b', px4=True, px4_rate_hz=1.0)
    with pytest.raises(AdaptError, match='east must be a finite number'):
        AdaptConfig(bag='b', arena_east=math.inf)


# ----------------------------------------------------------------- the PX4-shaped peer
class Px4Peer:
    """The vehicle side: odometry out at 50 Hz (a hovering drone at ``at``, map), setpoints,
    offboard modes and commands in, each kept with its arrival time; topics under ``ns``."""

    def __init__(self, at, ns=''):
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx)
        self.node = rclpy.create_node('px4_peer', context=self.ctx)
        self.ex = SingleThreadedExecutor(context=self.ctx)
        self.ex.add_node(self.node)
        self.setpoints: list[tuple[float, TrajectorySetpoint]] = []
        self.modes: list[OffboardControlMode] = []
        self.commands: list[tuple[int, VehicleCommand]] = []
        self.paths: list[Path] = []
        self.dense: list[Path] = []
        n = self.node
        n.create_subscription(TrajectorySetpoint, f'{ns}/fmu/in/trajectory_setpoint',
                              lambda m: self.setpoints.append((time.monotonic(), m)), PX4_IN)
        n.create_subscription(OffboardControlMode, f'{ns}/fmu/in/offboard_control_mode',
                              self.modes.append, PX4_IN)
        n.create_subscription(VehicleCommand, f'{ns}/fmu/in/vehicle_command',
                              lambda m: self.commands.append((len(self.setpoints), m)), PX4_IN)
        n.create_subscription(Path, f'{ns}/planner/path', self.paths.append, LATCHED)
        n.create_subscription(Path, f'{ns}/planner/dense_path', self.dense.append, LATCHED)
        self.odometry = n.create_publisher(VehicleOdometry, f'{ns}/fmu/out/vehicle_odometry',
                                           PX4_OUT)
        self._ned = PLACEMENT.to_ned([[*at, ARENA.altitude]])[0]
        n.create_timer(0.02, self._publish)

    def _publish(self):
        msg = _odometry(self._ned)
        msg.timestamp = self.node.get_clock().now().nanoseconds // 1000
        self.odometry.publish(msg)

    def spin_until(self, pred, timeout: float, what: str, procs=()) -> None:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if pred():
                return
            self.ex.spin_once(timeout_sec=0.01)
        logs = '\n'.join(p.output[-3000:] for p in procs)
        pytest.fail(f'{what} not within {timeout} s\n{logs}')

    def close(self) -> None:
        self.ex.shutdown()
        self.node.destroy_node()
        self.ctx.try_shutdown()


@pytest.fixture(scope='module')
def px4_run(bag):  # noqa: F811
    """`adapt --px4 --px4-offboard` planning from the peer's odometry, running."""
    peer = Px4Peer(START)
    adapt = Proc(adapt_cmd(bag, '--px4', '--px4-offboard', *PLACEMENT_ARGS,
                           '-p', 'pose_timeout_s:=30.0'))
    try:
        peer.spin_until(lambda: peer.dense and len(peer.setpoints) >= 40, DEADLINE,
                        '40 PX4 setpoints', [adapt])
        yield peer, adapt
    finally:
        peer.close()
        adapt.kill()


def _xyz(path: Path) -> np.ndarray:
    return np.array([[p.pose.position.x, p.pose.position.y, p.pose.position.z]
                     for p in path.poses])


@pytest.mark.ros
def test_px4_pose_in_and_the_plan_out_as_ned_setpoints_at_10_hz(px4_run):
    peer, adapt = px4_run
    assert 'fmu/out/vehicle_odometry' in adapt.output
    dense = _xyz(peer.dense[-1])
    # planned from the peer's pose, converted from its yawed, offset NED frame
    assert np.allclose(dense[0, :2], START, atol=1e-4), dense[0]
    assert np.allclose(_xyz(peer.paths[-1])[0], dense[0])
    want = PLACEMENT.to_ned(dense)
    got = np.array([m.position for _, m in peer.setpoints], dtype=float)
    # every setpoint is a point of the plan in NED, in the plan's order, from its start
    idx = np.array([int(np.argmin(np.linalg.norm(want - g, axis=1))) for g in got])
    assert np.linalg.norm(want[idx] - got, axis=1).max() < 1e-4
    assert np.all(np.diff(idx) >= 0) and idx[0] <= 1       # one plan, from its start
    assert adapt.output.count('plan from') == 1
    yaws = np.array([m.yaw for _, m in peer.setpoints])
    assert np.allclose(yaws, path_yaws(dense, PLACEMENT)[idx], atol=1e-5)
    assert all(math.isnan(v) for _, m in peer.setpoints for v in m.velocity)
    # the rate, by PX4's stamps (µs) and by arrival
    stamps = np.array([m.timestamp for _, m in peer.setpoints], dtype=float) * 1e-6
    assert (len(stamps) - 1) / (stamps[-1] - stamps[0]) >= 9.9
    arrivals = np.array([t for t, _ in peer.setpoints])
    assert np.diff(arrivals).max() < 0.3
    assert peer.modes and all(m.position and not m.velocity for m in peer.modes)


@pytest.mark.ros
def test_px4_offboard_is_asked_for_once_setpoints_stream(px4_run):
    peer, _ = px4_run
    kinds = [(m.command, m.param1, m.param2) for _, m in peer.commands]
    assert kinds == [(VehicleCommand.VEHICLE_CMD_DO_SET_MODE, 1.0, 6.0),
                     (VehicleCommand.VEHICLE_CMD_COMPONENT_ARM_DISARM, 1.0, 0.0)]
    assert all(m.target_system == 1 and m.from_external for _, m in peer.commands)
    assert peer.commands[0][0] >= 5        # setpoints were streaming before the switch


@pytest.mark.ros
def test_a_nav2_client_gets_a_path_inside_the_goal_region_and_error_codes_outside(px4_run):
    """ComputePathToPose on the running adapt: a goal in the demonstration's goal region gets
    the path to it; others get Nav2's error codes."""
    from nav2_msgs.action import ComputePathToPose

    peer, adapt = px4_run
    R = ComputePathToPose.Result
    client = ActionClient(peer.node, ComputePathToPose, '/compute_path_to_pose')
    assert client.wait_for_server(timeout_sec=DEADLINE)

    def ask(goal_xy, start_xy=None, frame='map', planner=''):
        goal = ComputePathToPose.Goal(goal=pose_msg(*goal_xy, ARENA.altitude, 0),
                                      planner_id=planner, use_start=start_xy is not None)
        goal.goal.header.frame_id = frame
        if start_xy is not None:
            goal.start = pose_msg(*start_xy, ARENA.altitude, 0)
        sent = client.send_goal_async(goal)
        peer.spin_until(sent.done, 30.0, 'goal accepted', [adapt])
        res = sent.result().get_result_async()
        peer.spin_until(res.done, 30.0, 'the result', [adapt])
        return res.result().result

    ok = ask(LAYOUT.goal)
    assert ok.error_code == R.NONE, ok.error_msg
    pts = _xyz(ok.path)
    assert ok.path.header.frame_id == 'map'
    assert np.allclose(pts[0, :2], START, atol=1e-4)          # from the latest pose
    assert np.allclose(pts[-1, :2], LAYOUT.goal)
    assert np.linalg.norm(np.diff(pts[:-1, :2], axis=0), axis=1).max() < 0.15
    from_start = ask(LAYOUT.goal, start_xy=(1.0, 2.0))
    assert from_start.error_code == R.NONE
    assert np.allclose(_xyz(from_start.path)[0, :2], (1.0, 2.0))
    x0, x1, y0, y1 = LAYOUT.goal_box()
    cases = {
        'outside the goal region': (ask((5.0, 3.0)), R.NO_VALID_PATH, 'goal region'),
        'outside the arena': (ask((20.0, 3.0)), R.GOAL_OUTSIDE_MAP, 'outside the free arena'),
        'in the obstacle': (ask(LAYOUT.obstacle), R.GOAL_OCCUPIED, 'obstacle'),
        'start in the obstacle': (ask(LAYOUT.goal, start_xy=LAYOUT.obstacle),
                                  R.START_OCCUPIED, 'obstacle'),
        'another frame': (ask(LAYOUT.goal, frame='odom'), R.TF_ERROR, "frame 'odom'"),
        'another planner': (ask(LAYOUT.goal, planner='GridBased'), R.INVALID_PLANNER,
                            'GridBased'),
    }
    for what, (res, code, text) in cases.items():
        assert (res.error_code, text in res.error_msg) == (code, True), (what, res.error_msg)
        assert not res.path.poses, what
    assert x0 < LAYOUT.goal[0] < x1 and y0 < LAYOUT.goal[1] < y1


def _first_path(cmd, pose_topic: str, path_topic: str, pose) -> tuple[Path, Proc]:
    """Run ``cmd`` (an installed adapt), publish ``pose`` (PoseStamped, best effort) on
    ``pose_topic`` until a path comes on ``path_topic``; (that path, the finished Proc)."""
    from geometry_msgs.msg import PoseStamped
    from test_adapt_ros import Listener

    listener = Listener()      # in a namespace of its own: the module's adapt runs beside it
    paths: list[Path] = []
    listener.node.create_subscription(Path, path_topic, paths.append, LATCHED)
    pub = listener.node.create_publisher(PoseStamped, pose_topic, PX4_OUT)
    adapt = Proc(cmd)

    def planned():
        pub.publish(pose)
        return paths
    try:
        listener.spin_until(planned, DEADLINE, path_topic, [adapt])
    finally:
        listener.close()
        adapt.kill()
    return paths[-1], adapt


@pytest.mark.ros
def test_a_mavros_local_pose_is_placed_through_the_arena_placement(bag):  # noqa: F811
    """MAVROS's local_position/pose is ENU about the EKF origin: with local_frame naming its
    frame, adapt plans from the pose placed into map, not from the raw numbers."""
    from test_adapt_ros import path_points

    n, e, d = PLACEMENT.to_ned([[*START, ARENA.altitude]])[0]
    local = pose_msg(e, n, -d, 0)              # the same point as ENU about the EKF origin
    local.header.frame_id = 'local_enu'
    path, adapt = _first_path(
        adapt_cmd(bag, *PLACEMENT_ARGS, '-p', 'local_frame:=local_enu',
                  '-p', 'pose_timeout_s:=30.0', '-r', '__ns:=/mavros'),
        '/mavros/drone/pose', '/mavros/planner/path', local)
    assert np.allclose(path_points(path)[0, :2], START, atol=1e-4), adapt.output
    assert 'plan from /mavros/drone/pose at (3.50, 1.00)' in adapt.output


@pytest.mark.ros
def test_adapt_launch_arguments_run_the_installed_adapt_for_a_mocap_vehicle(bag):  # noqa: F811
    """What adapt.launch.py hands launch_ros (bag as a parameter, the shipped adapt.yaml, a
    namespace, a mocap pose topic), run as the installed executable's --ros-args."""
    from test_adapt_ros import executable, path_points

    from micrl_planner.cli.launch_args import adapt_node_args, ros_args

    shipped = INSTALL / 'micrl_planner/share/micrl_planner/config/adapt.yaml'
    args = adapt_node_args(str(bag), namespace='uav1', pose_topic='/mocap/uav1/pose',
                           params_file=str(shipped))
    path, adapt = _first_path(
        [executable('micrl_planner', 'adapt'), *ros_args(args), '-p', 'linger_s:=5.0',
         '-p', 'pose_timeout_s:=30.0'],
        '/mocap/uav1/pose', '/uav1/planner/path', pose_msg(*START, ARENA.altitude, 0))
    assert np.allclose(path_points(path)[0, :2], START, atol=1e-4), adapt.output
    assert 'plan from /mocap/uav1/pose at (3.50, 1.00)' in adapt.output
