"""`adapt` over real DDS: the installed executable, alone and with the installed `sim`.

A bag made by the expert pilot (drone_sim.expert.demonstrate + write_episode_bag) is adapted
with the shipped M-ICRL prior (the default method); a test node in its own rclpy context
receives /planner/path and /drone/event. Every wait has a deadline; every process is
killed in `finally`.
"""

from __future__ import annotations

import pathlib
import socket
import subprocess
import threading
import time

import numpy as np
import pytest
import rclpy
from conftest import executable, ros_env
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Path
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import String
from test_mavlink import Autopilot, free_port

from demo_recorder.bag import write_episode_bag, write_pose_bag
from demo_recorder.loader import demonstration_of_stream, load_demonstration
from drone_sim.arena import Layout
from drone_sim.env import DroneEnv
from drone_sim.episode import goal_box_of
from drone_sim.expert import demonstrate
from drone_sim.ros_msgs import pose_msg
from drone_sim.sim_config import SimConfig
from micrl_planner.planning.plan import GoalRegion
from micrl_planner.vehicle import geo
from micrl_planner.vehicle import mavlink as mv
from micrl_planner.vehicle import mission as ms

pytestmark = pytest.mark.ros

LAYOUT = Layout(goal=(2.0, 10.5), obstacle=(3.2, 4.3))
DEADLINE = 90.0
#: The default: M-ICRL from the shipped prior (what `adapt BAG` does).
METHOD_ARGS = ()
LATCHED = QoSProfile(depth=1, history=HistoryPolicy.KEEP_LAST,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL,
                     reliability=ReliabilityPolicy.RELIABLE)


@pytest.fixture(scope='module')
def episode():
    with DroneEnv(SimConfig()) as env:
        return demonstrate(env, LAYOUT, seed=11)


@pytest.fixture(scope='module')
def bag(tmp_path_factory, episode) -> pathlib.Path:
    return write_episode_bag(tmp_path_factory.mktemp('adapt-ros') / 'demo', episode)


@pytest.fixture(scope='module')
def vicon_bag(tmp_path_factory, episode) -> pathlib.Path:
    """The same flight as a real drone's bag: 100 Hz poses, 1 mm noise, no /arena/markers."""
    rng = np.random.default_rng(5)
    path = episode.path
    hover = np.repeat(path[:1], 50, axis=0)  # half a second on the pad
    fine = np.concatenate([path[k] + np.linspace(0, 1, 10, endpoint=False)[:, None]
                           * (path[k + 1] - path[k]) for k in range(len(path) - 1)])
    xyz = np.concatenate([hover, fine, path[-1:]])
    xyz[:, :2] += rng.normal(0.0, 0.001, (len(xyz), 2))
    t = np.arange(len(xyz)) * 10_000_000
    return write_pose_bag(tmp_path_factory.mktemp('adapt-vicon') / 'vicon', t, xyz)


def env_2_threads() -> dict:
    env = ros_env()
    env['OMP_NUM_THREADS'] = '2'  # the machine is shared: keep torch to two threads
    return env


class Proc:
    """An installed executable in its own process; output collected by a reader thread."""

    def __init__(self, args):
        self.p = subprocess.Popen([str(a) for a in args], env=env_2_threads(),
                                  stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        self.lines: list[str] = []
        self._t = threading.Thread(target=self._read, daemon=True)
        self._t.start()

    def _read(self):
        for line in self.p.stdout:
            self.lines.append(line)

    @property
    def output(self) -> str:
        return ''.join(self.lines)

    def wait_for(self, text: str, timeout: float) -> None:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if text in self.output:
                return
            if self.p.poll() is not None:
                time.sleep(0.2)
                break
            time.sleep(0.05)
        if text not in self.output:
            pytest.fail(f'{text!r} not seen (within {timeout} s or before the exit); '
                        f'output:\n{self.output[-3000:]}')

    def kill(self) -> None:
        if self.p.poll() is None:
            self.p.terminate()
            try:
                self.p.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.p.kill()
                self.p.wait(timeout=10)
        self._t.join(timeout=5)


class Listener:
    """Test node: records /planner/path (latched QoS) and /drone/event."""

    def __init__(self):
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx)
        self.node = rclpy.create_node('adapt_test_listener', context=self.ctx)
        self.ex = SingleThreadedExecutor(context=self.ctx)
        self.ex.add_node(self.node)
        self.paths: list[Path] = []
        self.events: list[str] = []
        self.node.create_subscription(Path, '/planner/path', self.paths.append, LATCHED)
        self.node.create_subscription(String, '/drone/event',
                                      lambda m: self.events.append(m.data), LATCHED)

    def spin_until(self, pred, timeout: float, what: str, procs=()) -> None:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if pred():
                return
            self.ex.spin_once(timeout_sec=0.05)
        logs = '\n'.join(p.output[-2000:] for p in procs)
        pytest.fail(f'{what} not within {timeout} s\n{logs}')

    def close(self) -> None:
        self.ex.shutdown()
        self.node.destroy_node()
        self.ctx.try_shutdown()


def path_points(msg: Path) -> np.ndarray:
    assert msg.header.frame_id == 'map'
    assert all(ps.header.frame_id == 'map' for ps in msg.poses)
    return np.array([[ps.pose.position.x, ps.pose.position.y, ps.pose.position.z]
                     for ps in msg.poses])


def adapt_cmd(bag, *extra, linger_s: float = 5.0):
    """The installed adapt; a ``--once`` plan stays latched ``linger_s`` (5 s: discovery on a
    loaded CI box; 0 where no subscriber waits for it)."""
    return [executable('micrl_planner', 'adapt'), bag, *METHOD_ARGS, *extra,
            '--ros-args', '-p', f'linger_s:={linger_s}']


def start_sim(demo, rate: float, *params: str) -> 'Proc':
    """The installed sim on LAYOUT, its drone at the demonstration's first state; ``params``:
    more ``name:=value`` parameters."""
    x0, y0 = (float(v) for v in demo.states[0, :2])
    return Proc([executable('drone_sim', 'sim'), '--ros-args',
                 '-p', f'goal_x:={LAYOUT.goal[0]}', '-p', f'goal_y:={LAYOUT.goal[1]}',
                 '-p', f'obstacle_x:={LAYOUT.obstacle[0]}',
                 '-p', f'obstacle_y:={LAYOUT.obstacle[1]}',
                 '-p', f'start_x:={x0!r}', '-p', f'start_y:={y0!r}', '-p', f'rate:={rate}',
                 *(a for v in params for a in ('-p', v))])


def test_latched_plan_reaches_a_late_subscriber(bag):
    """No sim, no pose: the plan starts at the demo start; a subscriber made later gets it."""
    demo = load_demonstration(bag)
    adapt = Proc(adapt_cmd(bag, '--ros-args', '-p', 'pose_timeout_s:=0.5'))
    listener = None
    try:
        adapt.wait_for('plan from the demonstration start', DEADLINE)
        listener = Listener()  # joins after the plan was published
        listener.spin_until(lambda: listener.paths, 10.0, 'latched /planner/path', [adapt])
        pts = path_points(listener.paths[0])
        assert len(pts) >= 2
        assert np.allclose(pts[0], demo.states[0], atol=1e-9)
        assert LAYOUT.in_goal(pts[-1, 0], pts[-1, 1])
        adapt.wait_for('reaches the goal', 10.0)
        assert adapt.p.poll() is None  # without --once the node keeps spinning
    finally:
        if listener is not None:
            listener.close()
        adapt.kill()


def test_adapt_and_sim_fly_the_plan_to_the_goal(bag):
    """sim (started at the demo's start) + adapt: adapt plans from /drone/pose, sim flies it."""
    demo = load_demonstration(bag)
    sim = start_sim(demo, rate=100.0)
    listener = Listener()
    adapt = None
    try:
        sim.wait_for('arena ready', DEADLINE)
        listener.spin_until(lambda: listener.events, 20.0, 'the first sim event', [sim])
        adapt = Proc(adapt_cmd(bag, '--once', '--ros-args', '-p', 'pose_timeout_s:=20.0'))
        listener.spin_until(lambda: listener.paths, DEADLINE, '/planner/path', [adapt, sim])
        pts = path_points(listener.paths[0])
        adapt.wait_for('plan from /drone/pose', 10.0)
        assert np.allclose(pts[0, :2], demo.states[0, :2], atol=1e-6)
        assert LAYOUT.in_goal(pts[-1, 0], pts[-1, 1])
        listener.spin_until(lambda: listener.events[-1] != 'none', DEADLINE,
                            'the end of the flight', [adapt, sim])
        assert listener.events[-1] == 'goal', sim.output[-2000:]
        assert adapt.p.wait(timeout=DEADLINE) == 0, adapt.output
    finally:
        listener.close()
        if adapt is not None:
            adapt.kill()
        sim.kill()


def test_dynamic_sim_with_gusts_reaches_the_goal_without_contact(bag):
    """sim in dynamic mode (PyBullet, the controller tracking each step) with a gust on a
    third of the steps, adapt re-planning from /drone/pose by its rule: separate processes
    over DDS; the drone reaches the goal without touching anything, after re-planning."""
    demo = load_demonstration(bag)
    sim = start_sim(demo, 20.0, 'mode:=dynamic', 'gust_prob:=0.33', 'seed:=5')
    listener = Listener()
    adapt = None
    try:
        sim.wait_for('arena ready', DEADLINE)
        listener.spin_until(lambda: listener.events, 20.0, 'the first sim event', [sim])
        adapt = Proc(adapt_cmd(bag, '--ros-args', '-p', 'pose_timeout_s:=20.0',
                               '-p', 'replan_distance:=0.15', '-p', 'replan_period_s:=0.5'))
        listener.spin_until(lambda: listener.events[-1] != 'none', 4 * DEADLINE,
                            'the end of the flight', [adapt, sim])
        assert listener.events[-1] == 'goal', sim.output[-2000:] + adapt.output[-2000:]
        assert 'm off the plan' in adapt.output, adapt.output[-2000:]     # pushed, re-planned
    finally:
        listener.close()
        if adapt is not None:
            adapt.kill()
        sim.kill()


def test_replans_when_the_drone_is_far_from_the_plan(bag):
    """A first plan from --start 2 m away from the sim's drone; adapt re-plans from its pose."""
    demo = load_demonstration(bag)
    sim = start_sim(demo, rate=20.0)
    listener = Listener()
    adapt = None
    try:
        sim.wait_for('arena ready', DEADLINE)
        adapt = Proc(adapt_cmd(bag, '--start', '1.0,2.0', '--ros-args',
                               '-p', 'replan_period_s:=0.2', '-p', 'replan_distance:=0.5'))
        # The path topic is latched with depth 1: a listener that matches the publisher after
        # a fast re-plan only sees the newest plan, so the first plan is checked in the log.
        adapt.wait_for('plan from --start at (1.00, 2.00)', DEADLINE)

        def replanned():
            return any(np.hypot(*(path_points(m)[0, :2] - [1.0, 2.0])) > 0.5
                       for m in listener.paths)

        listener.spin_until(replanned, DEADLINE, 'a plan from the pose', [adapt, sim])
        adapt.wait_for('m off the plan', 10.0)
        listener.spin_until(lambda: listener.events and listener.events[-1] != 'none',
                            DEADLINE, 'the end of the flight', [adapt, sim])
        assert listener.events[-1] == 'goal', sim.output[-2000:]
    finally:
        listener.close()
        if adapt is not None:
            adapt.kill()
        sim.kill()


def test_replanning_runs_on_sim_time_under_use_sim_time(bag):
    """use_sim_time:=true: the re-planning period is counted on /clock. A pose 2 m off the
    plan, with /clock held still, is not planned from however long it lasts (wall time);
    once /clock moves past replan_period_s it is. /clock starts only after the first plan,
    made at ROS time 0: the period counts from /clock's first reading, not from 0."""
    from rosgraph_msgs.msg import Clock

    listener = Listener()
    clock = listener.node.create_publisher(Clock, '/clock', 10)
    pose = listener.node.create_publisher(PoseStamped, '/drone/pose', 10)
    sim_s = [100.0]

    def tick():
        if not listener.paths:
            return
        clock.publish(Clock(clock=rclpy.time.Time(seconds=sim_s[0]).to_msg()))
        pose.publish(pose_msg(4.0, 8.0, 1.0, int(sim_s[0] * 1e9)))
    listener.node.create_timer(0.05, tick)
    adapt = Proc(adapt_cmd(bag, '--start', '3.5,1.0', '--ros-args', '-p', 'use_sim_time:=true',
                           '-p', 'replan_period_s:=1.0', '-p', 'replan_distance:=0.5'))
    try:
        listener.spin_until(lambda: listener.paths, DEADLINE, 'the first plan', [adapt])
        held = time.monotonic() + 3.0
        listener.spin_until(lambda: time.monotonic() > held, 10.0, 'three seconds')
        assert adapt.output.count('plan from') == 1, adapt.output[-2000:]
        sim_s[0] += 1.5
        listener.spin_until(lambda: 'm off the plan' in adapt.output, 20.0,
                            'a re-plan once /clock moved', [adapt])
    finally:
        listener.close()
        adapt.kill()
    assert 'plan from /drone/pose' in adapt.output


def test_once_with_mavlink_uploads_the_published_waypoints(bag):
    """--once --start --mavlink over TCP to a vehicle in ArduPilot's manner: the fence and
    the global-frame mission from the --origin-* given convert back to the plan (0.05 m)."""
    port = free_port(socket.SOCK_STREAM)
    ap = Autopilot(f'tcpin:127.0.0.1:{port}', not_ready_s=1.0, deadline_s=DEADLINE)
    ap.start()
    origin = geo.GeoOrigin(lat=51.4779, lon=-0.0015, alt=45.0, yaw=20.0)
    listener = Listener()
    adapt = None
    try:
        adapt = Proc(adapt_cmd(bag, '--once', '--start', '1.5,2.0',
                               '--mavlink', f'tcp:127.0.0.1:{port}',
                               '--origin-lat', origin.lat, '--origin-lon', origin.lon,
                               '--origin-alt', origin.alt, '--origin-yaw', origin.yaw))
        listener.spin_until(lambda: listener.paths, DEADLINE, '/planner/path', [adapt])
        pts = path_points(listener.paths[0])
        assert np.allclose(pts[0, :2], [1.5, 2.0])
        assert adapt.p.wait(timeout=DEADLINE) == 0, adapt.output
        assert ap.acked
        mission = ap.stored[mv.MAV_MISSION_TYPE_MISSION]
        assert mission[0].frame == mv.MAV_FRAME_GLOBAL_INT     # home first, for ArduPilot
        assert [it.command for it in mission[1:3]] == [mv.MAV_CMD_NAV_TAKEOFF,
                                                       mv.MAV_CMD_DO_CHANGE_SPEED]
        assert mission[-1].command == mv.MAV_CMD_NAV_LAND
        got = ms.item_positions(ms.waypoint_items(mission), origin)
        assert got.shape == pts.shape and np.abs(got - pts).max() < 0.05
        fence = ms.item_positions(ap.stored[mv.MAV_MISSION_TYPE_FENCE], origin)
        zone = ms.obstacle_polygon(load_demonstration(bag).layout)     # the bag's obstacle
        assert np.abs(fence[:, :2] - np.concatenate([ms.fence_polygon(), zone])).max() < 0.05
        assert (mv.MAV_CMD_DO_FENCE_ENABLE, 1.0, 0.0) in ap.commands
        adapt.wait_for('accepted by system 1', 10.0)
    finally:
        listener.close()
        if adapt is not None:
            adapt.kill()
        ap.stop.set()
        ap.join(timeout=5)


def test_silent_autopilot_gives_a_clear_error_and_exit_1(bag):
    port = free_port()
    adapt = Proc(adapt_cmd(bag, '--once', '--start', '3.5,1.0',
                           '--mavlink', f'udpout:127.0.0.1:{port}',
                           '--ros-args', '-p', 'mavlink_timeout_s:=1.0'))
    try:
        rc = adapt.p.wait(timeout=DEADLINE)
        assert rc == 1, adapt.output
        assert f'adapt: udpout:127.0.0.1:{port}: no HEARTBEAT from an autopilot within 1 s' \
            in adapt.output
        assert 'Traceback' not in adapt.output and 'adapted to' not in adapt.output
    finally:
        adapt.kill()


def test_a_talkative_autopilot_cannot_keep_adapt_alive(bag):
    """A vehicle that answers every MISSION_COUNT by requesting item 0 again and again: the
    upload ends at mavlink_exchange_s with one line and exit 1."""
    port = free_port()
    ap = Autopilot(f'udpin:127.0.0.1:{port}', hostile='rerequest', deadline_s=DEADLINE)
    ap.start()
    adapt = Proc(adapt_cmd(bag, '--once', '--start', '3.5,1.0',
                           '--mavlink', f'udpout:127.0.0.1:{port}',
                           '--ros-args', '-p', 'mavlink_exchange_s:=2.0', linger_s=0.0))
    try:
        rc = adapt.p.wait(timeout=DEADLINE)
        assert rc == 1, adapt.output
        assert (f'udpout:127.0.0.1:{port}: fence upload not finished within the 2 s '
                'deadline') in adapt.output
        assert 'Traceback' not in adapt.output and ap.counts_seen >= 1
    finally:
        adapt.kill()
        ap.stop.set()
        ap.join(timeout=5)


def test_markerless_bag_plans_to_the_last_pose_and_streams_setpoints(vicon_bag):
    """A bag of poses only: the goal is the square past the last pose; setpoints over UDP."""
    demo = load_demonstration(vicon_bag)
    assert demo.layout is None
    goal = GoalRegion(goal_box_of(demo))
    port = free_port()
    ap = Autopilot(f'udpin:127.0.0.1:{port}', deadline_s=DEADLINE)
    ap.start()
    listener = Listener()
    adapt = None
    try:
        adapt = Proc(adapt_cmd(vicon_bag, '--once', '--mavlink', f'udpout:127.0.0.1:{port}',
                               '--mavlink-mode', 'setpoints', '--ros-args',
                               '-p', 'pose_timeout_s:=0.2', '-p', 'mavlink_rate_hz:=100.0'))
        listener.spin_until(lambda: listener.paths, DEADLINE, '/planner/path', [adapt])
        pts = path_points(listener.paths[0])
        assert np.allclose(pts[0], demo.states[0], atol=1e-9)
        assert goal.in_goal(pts[-1, 0], pts[-1, 1])
        assert adapt.p.wait(timeout=DEADLINE) == 0, adapt.output
        adapt.wait_for('poses only', 10.0)
        adapt.wait_for('streamed', 10.0)
        sp = geo.ned_to_map(np.array([[m.x, m.y, m.z] for m in ap.setpoints]))
        steps = np.linalg.norm(np.diff(sp[:, :2], axis=0), axis=1)
        end = int(np.argmax(steps < 1e-9))              # the path, then its last point held
        assert end > len(pts) and np.allclose(steps[:end], 0.1, atol=1e-5)
        assert np.allclose(steps[end:], 0.0) and len(steps) > end
        assert np.allclose(sp[0], pts[0], atol=1e-5) and np.allclose(sp[-1], pts[-1], atol=1e-5)
        assert all(np.min(np.linalg.norm(sp - w, axis=1)) < 1e-5 for w in pts)
    finally:
        listener.close()
        if adapt is not None:
            adapt.kill()
        ap.stop.set()
        ap.join(timeout=5)


def test_plans_from_a_best_effort_pose_publisher(bag):
    """A best-effort /drone/pose publisher (MAVROS, the uXRCE-DDS bridge, a mocap driver):
    adapt, which subscribes best effort, plans from its pose."""
    listener = Listener()
    best_effort = QoSProfile(depth=5, history=HistoryPolicy.KEEP_LAST,
                             reliability=ReliabilityPolicy.BEST_EFFORT)
    pub = listener.node.create_publisher(PoseStamped, '/drone/pose', best_effort)
    adapt = Proc(adapt_cmd(bag, '--ros-args', '-p', 'pose_timeout_s:=30.0'))

    def planned():
        pub.publish(pose_msg(1.5, 2.0, 0.0, 0))         # 20 Hz, while waiting
        return listener.paths
    try:
        listener.spin_until(planned, DEADLINE, '/planner/path', [adapt])
        adapt.wait_for('plan from /drone/pose at (1.50, 2.00)', 10.0)
        assert np.allclose(path_points(listener.paths[-1])[0, :2], [1.5, 2.0])
    finally:
        listener.close()
        adapt.kill()


def test_a_pose_in_another_frame_is_not_planned_from(bag):
    """A /drone/pose in frame 'odom' is ignored with a warning: the plan starts at the
    demonstration's start after pose_timeout_s, not at that pose."""
    demo = load_demonstration(bag)
    listener = Listener()
    pub = listener.node.create_publisher(PoseStamped, '/drone/pose', 10)   # reliable
    msg = pose_msg(1.5, 2.0, 0.0, 0)
    msg.header.frame_id = 'odom'
    adapt = Proc(adapt_cmd(bag, '--ros-args', '-p', 'pose_timeout_s:=3.0'))

    def planned():
        pub.publish(msg)
        return listener.paths
    try:
        listener.spin_until(planned, DEADLINE, '/planner/path', [adapt])
        adapt.wait_for('plan from the demonstration start', 10.0)
        assert "ignoring a /drone/pose pose: frame 'odom', expected 'map'" in adapt.output
        assert '[WARN]' in next(ln for ln in adapt.lines if 'ignoring a /drone/pose' in ln)
        assert 'plan from /drone/pose' not in adapt.output
        assert np.allclose(path_points(listener.paths[-1])[0], demo.states[0], atol=1e-9)
    finally:
        listener.close()
        adapt.kill()


@pytest.mark.expensive   # 32 s: make test-all; read_config's precedence: tests/test_adapt.py
def test_params_file_takes_effect_and_an_option_wins_over_it(bag, tmp_path):
    """The installed config/adapt.yaml, then a file of one's own: its once and start are
    used (the node exits after one plan), except where the command line gave the option."""
    import yaml
    from conftest import INSTALL

    shipped = INSTALL / 'micrl_planner/share/micrl_planner/config/adapt.yaml'
    assert shipped.exists(), 'run `make build` first'
    mine = tmp_path / 'mine.yaml'
    mine.write_text(yaml.safe_dump({'/**/adapt': {'ros__parameters': {
        'once': True, 'start': '1.5,2.0', 'linger_s': 5.0, 'pose_timeout_s': 0.2}}}))
    listener = Listener()
    procs = []
    try:
        for extra, start in [((), (1.5, 2.0)), (('--start', '2.5,2.0'), (2.5, 2.0))]:
            listener.paths.clear()
            adapt = Proc([executable('micrl_planner', 'adapt'), bag, *extra, '--ros-args',
                          '--params-file', shipped, '--params-file', mine])
            procs.append(adapt)
            listener.spin_until(lambda: listener.paths, DEADLINE, '/planner/path', [adapt])
            assert np.allclose(path_points(listener.paths[-1])[0, :2], start)
            assert adapt.p.wait(timeout=DEADLINE) == 0, adapt.output  # once: from the file
    finally:
        listener.close()
        for p in procs:
            p.kill()


def test_parameters_are_described_read_only_or_applied_live(bag):
    """A running adapt: every parameter has a description and its type; one read once
    (seed) refuses a change; a live one (replan_distance) refuses, by its descriptor, a value
    that is not a number and one out of its range, and takes a good one; a value given on the
    command line is what the parameter shows."""
    from rcl_interfaces.msg import Parameter as ParameterMsg
    from rcl_interfaces.msg import ParameterType, ParameterValue
    from rcl_interfaces.srv import DescribeParameters, GetParameters, SetParameters

    listener = Listener()
    adapt = Proc(adapt_cmd(bag, '--start', '3.5,1.0', '--seed', '3'))
    node = listener.node

    def call(kind, name, request):
        cli = node.create_client(kind, f'/adapt/{name}')
        assert cli.wait_for_service(timeout_sec=DEADLINE), name
        future = cli.call_async(request)
        listener.spin_until(future.done, 30.0, name, [adapt])
        return future.result()

    def value(**kw):
        return ParameterValue(**kw)

    try:
        listener.spin_until(lambda: listener.paths, DEADLINE, '/planner/path', [adapt])
        names = ['seed', 'replan_distance', 'mavlink_exchange_s']
        desc = call(DescribeParameters, 'describe_parameters',
                    DescribeParameters.Request(names=names)).descriptors
        assert [d.read_only for d in desc] == [True, False, True]
        assert all(d.description for d in desc) and 'seed of the adaptation' in desc[0].description
        assert [d.type for d in desc] == [ParameterType.PARAMETER_INTEGER,
                                          ParameterType.PARAMETER_DOUBLE,
                                          ParameterType.PARAMETER_DOUBLE]
        assert (desc[0].integer_range[0].to_value, desc[1].floating_point_range[0].to_value) \
            == (2**32 - 1, 20.0)
        got = call(GetParameters, 'get_parameters', GetParameters.Request(names=['seed']))
        assert got.values[0].integer_value == 3                    # the command line's
        results = []
        for name, v in (('seed', value(type=ParameterType.PARAMETER_INTEGER, integer_value=5)),
                        ('replan_distance', value(type=ParameterType.PARAMETER_STRING,
                                                  string_value='not a number')),
                        ('replan_distance', value(type=ParameterType.PARAMETER_DOUBLE,
                                                  double_value=-1.0)),
                        ('replan_distance', value(type=ParameterType.PARAMETER_DOUBLE,
                                                  double_value=0.8))):
            res = call(SetParameters, 'set_parameters',
                       SetParameters.Request(parameters=[ParameterMsg(name=name, value=v)]))
            results.append(res.results[0])
        assert [r.successful for r in results] == [False, False, False, True], results
        assert 'read' in results[0].reason and 'type' in results[1].reason
        assert 'out of range' in results[2].reason, results[2].reason
        got = call(GetParameters, 'get_parameters',
                   GetParameters.Request(names=['replan_distance']))
        assert got.values[0].double_value == 0.8
    finally:
        listener.close()
        adapt.kill()


def test_diagnostics_report_a_dead_autopilot_link_within_its_timeout(bag):
    """/diagnostics: OK while the autopilot's HEARTBEATs come on the setpoint link; ERROR
    ('no HEARTBEAT …') within mavlink_timeout_s (1 s) + 2 s of the autopilot going silent."""
    from diagnostic_msgs.msg import DiagnosticArray

    port = free_port()
    ap = Autopilot(f'udpin:127.0.0.1:{port}', deadline_s=DEADLINE)
    ap.start()
    listener = Listener()
    seen: list = []
    listener.node.create_subscription(
        DiagnosticArray, '/diagnostics',
        lambda m: seen.extend(s for s in m.status if s.name == 'adapt: planner'), 10)
    adapt = Proc([*adapt_cmd(bag, '--start', '3.5,1.0', '--mavlink', f'udpout:127.0.0.1:{port}',
                             '--mavlink-mode', 'setpoints'), '-p', 'mavlink_timeout_s:=1.0'])
    try:
        listener.spin_until(lambda: any(s.message == 'planning' for s in seen), DEADLINE,
                            'an OK planning status', [adapt])
        ok = next(s for s in seen if s.message == 'planning')
        assert ok.level == b'\x00'
        values = {kv.key: kv.value for kv in ok.values}
        assert values['last plan'] == 'reaches the goal' and float(
            values['autopilot heartbeat age (s)']) < 1.0
        ap.silent = True                                # no more HEARTBEATs
        t0 = time.monotonic()
        listener.spin_until(lambda: any(s.level == b'\x02' for s in seen), 10.0,
                            'an ERROR status', [adapt])
        took = time.monotonic() - t0
        err = next(s for s in seen if s.level == b'\x02')
        assert err.message.startswith('no HEARTBEAT from the autopilot for') and took < 3.0
    finally:
        listener.close()
        adapt.kill()
        ap.stop.set()
        ap.join(timeout=5)


def test_the_learned_cost_is_a_latched_occupancy_grid_of_the_lattice(bag):
    """planner/cost_map: nav_msgs/OccupancyGrid in map, the policy lattice's cells and
    resolution, 0…100; the cells in the bag's obstacle cost more than the free ones.
    planner/reward_map: the same lattice, 0…100, the goal's cells more rewarded on average."""
    from nav_msgs.msg import OccupancyGrid

    from micrl_planner.cli.adapt_config import AdaptConfig
    from micrl_planner.cli.adapt_inputs import load_prior
    from micrl_planner.learning.methods import adapt as adapt_model

    listener = Listener()
    grids: list = []
    rewards: list = []
    listener.node.create_subscription(OccupancyGrid, '/planner/cost_map', grids.append,
                                      LATCHED)
    listener.node.create_subscription(OccupancyGrid, '/planner/reward_map', rewards.append,
                                      LATCHED)
    adapt = Proc(adapt_cmd(bag, '--once', '--start', '3.5,1.0'))
    try:
        listener.spin_until(lambda: grids and rewards, DEADLINE, 'the cost and reward maps',
                            [adapt])
        assert adapt.p.wait(timeout=DEADLINE) == 0, adapt.output
    finally:
        listener.close()
        adapt.kill()
    g = grids[0]
    demo = load_demonstration(bag)
    lat = adapt_model('micrl', demo, load_prior(AdaptConfig(bag=str(bag))), seed=0).model.lattice
    assert g.header.frame_id == 'map' and (g.info.height, g.info.width) == lat.shape
    assert g.info.resolution == pytest.approx(lat.resolution)
    data = np.array(g.data, dtype=int).reshape(lat.shape)
    assert data.min() >= 0 and data.max() == 100
    xs = g.info.origin.position.x + (np.arange(g.info.width) + 0.5) * g.info.resolution
    ys = g.info.origin.position.y + (np.arange(g.info.height) + 0.5) * g.info.resolution
    x0, x1, y0, y1 = demo.layout.obstacle_box()
    inside = np.outer((ys > y0) & (ys < y1), (xs > x0) & (xs < x1))
    far = np.outer(ys > y1 + 2.0, np.ones_like(xs, dtype=bool))
    assert data[inside].mean() > data[far].mean() + 20
    r = rewards[0]
    assert r.header.frame_id == 'map' and (r.info.height, r.info.width) == lat.shape
    reward = np.array(r.data, dtype=int).reshape(lat.shape)
    assert reward.max() == 100 and reward[reward >= 0].min() == 0
    gx0, gx1, gy0, gy1 = demo.layout.goal_box()
    goal = np.outer((ys > gy0) & (ys < gy1), (xs > gx0) & (xs < gx1))
    assert reward[goal].mean() > reward[~goal & (reward >= 0)].mean() + 10


def test_the_replan_service_plans_and_sends_now(bag):
    """~/replan (std_srvs/Trigger) on a running adapt: a new plan from the demonstration start
    (no pose has come) is published at once, and the answer says whether it reaches the goal."""
    from std_srvs.srv import Trigger

    listener = Listener()
    adapt = Proc(adapt_cmd(bag, '--start', '3.5,1.0'))
    try:
        listener.spin_until(lambda: listener.paths, DEADLINE, '/planner/path', [adapt])
        cli = listener.node.create_client(Trigger, '/adapt/replan')
        assert cli.wait_for_service(timeout_sec=DEADLINE)
        t0 = time.monotonic()
        future = cli.call_async(Trigger.Request())
        listener.spin_until(future.done, 30.0, 'the ~/replan answer', [adapt])
        res = future.result()
        listener.spin_until(lambda: len(listener.paths) >= 2, 10.0, 'the new plan', [adapt])
        took = time.monotonic() - t0
    finally:
        listener.close()
        adapt.kill()
    assert res.success and 'reaches the goal' in res.message, res.message
    demo = load_demonstration(bag)
    assert np.allclose(path_points(listener.paths[1])[0, :2], demo.states[0, :2], atol=1e-6)
    assert took < 5.0


def _path_of(states, frame: str = 'map') -> Path:
    """A nav_msgs/Path of demonstration states, stamped 0.1 s apart, in ``frame``."""
    msg = Path()
    msg.header.frame_id = frame
    msg.poses = [pose_msg(*s, int(i * 1e8)) for i, s in enumerate(states)]
    for p in msg.poses:
        p.header.frame_id = ''              # as many publishers leave it: the path's frame
    return msg


def test_anytime_first_plan_then_refined_and_a_new_demonstration(bag):
    """``--first-budget 1``: the first plan goes out after one solver call and the adaptation
    goes on to the prior's steps (logged); a nav_msgs/Path on planner/demonstration is a new
    demonstration, planned from its own start into the square past its last pose; a path
    that cannot be one (NaN, another frame) is refused in one line and the node serves on."""
    with DroneEnv(SimConfig()) as env:
        other = demonstrate(env, Layout(goal=(5.5, 10.5), obstacle=(0.5, 4.5)), seed=3)
    states = other.demonstration().states
    goal = GoalRegion(goal_box_of(demonstration_of_stream(np.zeros(len(states)), states, '')))
    listener = Listener()
    pub = listener.node.create_publisher(Path, '/planner/demonstration', 1)
    adapt = Proc(adapt_cmd(bag, '--start', '3.5,1.0', '--first-budget', '1'))
    try:
        listener.spin_until(lambda: listener.paths, DEADLINE, '/planner/path', [adapt])
        adapt.wait_for('solver calls; plans', 10.0)
        adapt.wait_for('refined: 11 solver calls', DEADLINE)
        listener.spin_until(lambda: pub.get_subscription_count() > 0, DEADLINE,
                            'the demonstration subscriber', [adapt])
        bad = _path_of(states)
        bad.poses[5].pose.position.x = float('nan')
        pub.publish(bad)
        adapt.wait_for('planner/demonstration: ignored, pose 5 is NaN', DEADLINE)
        pub.publish(_path_of(states, 'odom'))
        adapt.wait_for("ignored, frame 'odom', expected 'map'", DEADLINE)
        n = len(listener.paths)
        pub.publish(_path_of(states))
        listener.spin_until(lambda: len(listener.paths) > n, DEADLINE, 'the new plan', [adapt])
        adapt.wait_for('adapted to a new demonstration on /planner/demonstration', 10.0)
        pts = path_points(listener.paths[n])
        assert adapt.p.poll() is None, adapt.output
    finally:
        listener.close()
        adapt.kill()
    assert np.allclose(pts[0, :2], states[0, :2], atol=1e-6)
    assert goal.in_goal(pts[-1, 0], pts[-1, 1])
