"""Plan sinks (micrl_planner.vehicle.sinks) on real parts: rclpy over DDS, pymavlink over
127.0.0.1.

Each sink gets plans of its own making (no adaptation), except the last test, which runs the
AdaptNode in this process with one extra sink kind registered: the way a new output target
is added.
"""

from __future__ import annotations

import time

import numpy as np
import pytest
import rclpy
from nav_msgs.msg import Path
from rclpy.executors import SingleThreadedExecutor
from test_mavlink import ORIGIN, Autopilot, free_port, received_positions, run_with

from demo_recorder.bag import write_episode_bag
from drone_sim.arena import Layout
from drone_sim.env import DroneEnv
from drone_sim.expert import demonstrate
from drone_sim.sim_config import SimConfig
from micrl_planner.cli.adapt_config import AdaptConfig, parser
from micrl_planner.planning.plan import Plan
from micrl_planner.vehicle import geo
from micrl_planner.vehicle import mavlink as mv
from micrl_planner.vehicle import mission as ms
from micrl_planner.vehicle.sinks import (
    LATCHED,
    SINKS,
    MissionSink,
    PathSink,
    PlanSink,
    SetpointSink,
    SinkError,
    make_sinks,
)

pytestmark = pytest.mark.ros

DEADLINE = 60.0  # discovery and the adaptation on a loaded 2-core machine
WAYPOINTS = np.array([[3.5, 1.0, 1.0], [3.5, 3.2, 1.0], [5.9, 5.6, 1.0], [5.9, 10.45, 1.0]])


def plan_along(waypoints) -> Plan:
    """A Plan whose path is the waypoints' polyline in 0.1 m steps, (T + 1, 3)."""
    wps = np.asarray(waypoints, dtype=float)
    legs = [wps[k] + np.linspace(0, 1, max(round(np.linalg.norm(wps[k + 1] - wps[k]) / 0.1), 1),
                                 endpoint=False)[:, None] * (wps[k + 1] - wps[k])
            for k in range(len(wps) - 1)]
    return Plan(path=np.concatenate([*legs, wps[-1:]]), waypoints=wps, reached=True)


class Ros:
    """A node and an executor in an rclpy context of their own."""

    def __init__(self, name: str):
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx)
        self.node = rclpy.create_node(name, context=self.ctx)
        self.ex = SingleThreadedExecutor(context=self.ctx)
        self.ex.add_node(self.node)

    def spin_until(self, pred, what: str, timeout: float = DEADLINE) -> None:
        deadline = time.monotonic() + timeout
        while not pred():
            if time.monotonic() > deadline:
                pytest.fail(f'{what} not within {timeout} s')
            self.ex.spin_once(timeout_sec=0.05)

    def close(self) -> None:
        self.ex.shutdown()
        self.node.destroy_node()
        self.ctx.try_shutdown()


@pytest.fixture
def ros():
    r = Ros('sink_test')
    yield r
    r.close()


def mavlink_config(port: int, **kw) -> AdaptConfig:
    return AdaptConfig(bag='unused', mavlink=f'udpout:127.0.0.1:{port}', **kw)


def test_factory_builds_the_wanted_kinds_in_order(ros):
    port = free_port()
    kinds = [[type(s) for s in make_sinks(cfg, ros.node)] for cfg in (
        AdaptConfig(bag='unused'), mavlink_config(port),
        mavlink_config(port, mavlink_mode='setpoints'))]
    assert kinds == [[PathSink], [PathSink, MissionSink], [PathSink, SetpointSink]]


def test_path_sink_latches_the_waypoints_for_a_late_reader(ros):
    sink = PathSink(AdaptConfig(bag='unused'), ros.node)
    sink.open()
    sink.send(plan_along(WAYPOINTS))
    reader = Ros('sink_test_reader')  # created after the plan was published
    try:
        got: list[Path] = []
        reader.node.create_subscription(Path, '/planner/path', got.append, LATCHED)
        reader.spin_until(lambda: got, 'the latched /planner/path')
        msg = got[0]
        pts = np.array([[p.pose.position.x, p.pose.position.y, p.pose.position.z]
                        for p in msg.poses])
        assert msg.header.frame_id == 'map' and all(p.header.frame_id == 'map'
                                                    for p in msg.poses)
        assert np.allclose(pts, WAYPOINTS)
        sink.wait()  # the reader has acknowledged it: no warning, no wait
        assert not sink.failed
    finally:
        sink.close()
        reader.close()


def test_mission_sink_probes_then_uploads_each_plan(ros):
    port = free_port()
    ap = Autopilot(f'udpin:127.0.0.1:{port}', deadline_s=DEADLINE)
    sink = MissionSink(mavlink_config(port), ros.node)

    def run():
        sink.open()
        for wps in (WAYPOINTS, WAYPOINTS[::-1]):
            sink.send(plan_along(wps))  # returns on the MISSION_ACK: every item is stored
            assert not sink.failed
            assert np.abs(received_positions(ap) - wps).max() < 0.05
            fence = ap.stored[mv.MAV_MISSION_TYPE_FENCE]
            assert np.abs(ms.item_positions(fence)[:, :2] - ms.fence_polygon()).max() < 0.05

    run_with(ap, run)
    assert ap.counts_seen == 4 and not sink.failed   # a fence and a mission per plan


def test_silent_autopilot_fails_open_within_its_deadline(ros):
    port = free_port()
    ap = Autopilot(f'udpin:127.0.0.1:{port}', silent=True, deadline_s=DEADLINE)
    sink = MissionSink(mavlink_config(port, mavlink_timeout_s=0.5), ros.node)
    t0 = time.monotonic()
    with pytest.raises(SinkError) as err:
        run_with(ap, sink.open)
    assert time.monotonic() - t0 < 2.5
    assert str(err.value) == (f'udpout:127.0.0.1:{port}: no HEARTBEAT from an autopilot '
                              f'within 0.5 s')


def test_rejected_mission_marks_the_sink_failed(ros):
    port = free_port()
    ap = Autopilot(f'udpin:127.0.0.1:{port}', ack=2, deadline_s=DEADLINE)  # UNSUPPORTED_FRAME
    sink = MissionSink(mavlink_config(port), ros.node)
    run_with(ap, lambda: sink.send(plan_along(WAYPOINTS)))  # logged, not raised
    assert sink.failed


def wait_until(pred, what: str, timeout: float = DEADLINE) -> None:
    deadline = time.monotonic() + timeout
    while not pred():
        if time.monotonic() > deadline:
            pytest.fail(f'{what} not within {timeout} s')
        time.sleep(0.02)


def test_setpoint_sink_streams_holds_and_replans_without_a_gap(ros):
    """One link from open to close: the path, then its last point held; three re-plans take
    over with no gap over 0.3 s between setpoints; close stops the stream at once."""
    port = free_port()
    ap = Autopilot(f'udpin:127.0.0.1:{port}', deadline_s=DEADLINE)
    first = plan_along(WAYPOINTS)
    others = [plan_along(WAYPOINTS[::-1]), plan_along(WAYPOINTS), plan_along(WAYPOINTS[::-1])]
    n = len(first.path)

    def run():
        sink = SetpointSink(mavlink_config(port, mavlink_mode='setpoints',
                                           mavlink_rate_hz=100.0), ros.node)
        sink.open()
        sink.send(first)                 # returns at once: the stream runs in its own thread
        sink.wait()
        wait_until(lambda: len(ap.setpoints) >= n + 20, 'the held last point')
        held = len(ap.setpoints)
        for plan in others:             # re-plans while the last point is held
            sink.send(plan)
            time.sleep(0.15)
        t0 = time.monotonic()
        sink.close()
        closing = time.monotonic() - t0
        after = len(ap.setpoints)
        time.sleep(0.3)
        return held, closing, after, sink.failed

    held, closing, after, failed = run_with(ap, run)
    sp = geo.ned_to_map(np.array([[m.x, m.y, m.z] for m in ap.setpoints]))
    assert np.allclose(sp[:n], first.path, atol=1e-5)
    assert np.allclose(sp[n:held], first.path[-1], atol=1e-5)            # held
    gaps = np.diff(ap.setpoint_times)
    assert gaps.max() < 0.3, gaps.max()
    starts = [k for k in range(held, len(sp)) if np.allclose(sp[k], others[0].path[0])]
    assert starts and np.allclose(sp[starts[0]:starts[0] + 5], others[0].path[:5], atol=1e-5)
    assert closing < 1.0 and len(ap.setpoints) - after <= 1 and not failed


def test_setpoints_agree_with_missions_about_the_vehicle_s_ekf_origin(ros):
    """A vehicle whose EKF origin lies 4 m south and 3 m west of the arena corner (its
    GPS_GLOBAL_ORIGIN): a setpoint at the map origin is N 4, E 3 of it, where a mission item
    at the map origin (the arena's GeoOrigin) is too; arena_* do not apply then."""
    ekf_lat, ekf_lon, _ = geo.enu_to_geodetic([[-3.0, -4.0, 0.0]], ORIGIN)
    port = free_port()
    ap = Autopilot(f'udpin:127.0.0.1:{port}', deadline_s=DEADLINE,
                   gps_origin=(float(ekf_lat[0]), float(ekf_lon[0]), ORIGIN.alt))

    def run():
        sink = SetpointSink(mavlink_config(port, mavlink_mode='setpoints', arena_north=9.0),
                            ros.node)
        sink.open()
        sink.send(plan_along([[0.0, 0.0, 1.0], [0.0, 0.5, 1.0]]))
        sink.wait()
        sink.close()
        return sink.failed
    assert not run_with(ap, run)
    first = ap.setpoints[0]
    assert np.allclose([first.x, first.y, first.z], [4.0, 3.0, -1.0], atol=0.01)
    assert not ap.origin_sets


def test_a_vehicle_without_an_origin_is_given_the_arena_s(ros):
    """No GPS_GLOBAL_ORIGIN (indoors): SET_GPS_GLOBAL_ORIGIN with the arena's GeoOrigin, and
    the setpoints keep arena_north/east/down."""
    port = free_port()
    ap = Autopilot(f'udpin:127.0.0.1:{port}', deadline_s=DEADLINE, gps_origin=None)

    def run():
        sink = SetpointSink(mavlink_config(port, mavlink_mode='setpoints', arena_north=2.0,
                                           arena_east=-1.0), ros.node)
        sink.open()
        sink.send(plan_along([[0.0, 0.0, 1.0], [0.0, 0.5, 1.0]]))
        sink.wait()
        sink.close()
    run_with(ap, run)
    (got,) = ap.origin_sets
    assert (got.latitude, got.longitude, got.altitude) == (
        round(ORIGIN.lat * 1e7), round(ORIGIN.lon * 1e7), round(ORIGIN.alt * 1e3))
    first = ap.setpoints[0]
    assert np.allclose([first.x, first.y, first.z], [2.0, -1.0, -1.0], atol=1e-5)


class Recorder(PlanSink):
    """A new output target: every plan it is sent, kept in a list (one class, registered)."""

    instances: list[Recorder] = []

    def __init__(self, config, node):
        super().__init__(config, node)
        self.plans: list[Plan] = []
        self.opened = self.closed = False
        Recorder.instances.append(self)

    def open(self):
        self.opened = True

    def send(self, plan):
        self.plans.append(plan)
        if not plan.reached:
            self.fail(RuntimeError('recorder: a plan that does not reach the goal'))

    def close(self):
        self.closed = True


@pytest.fixture(scope='module')
def bag(tmp_path_factory):
    with DroneEnv(SimConfig()) as env:
        ep = demonstrate(env, Layout(goal=(5.0, 10.5), obstacle=(1.0, 4.5)), seed=3)
    return write_episode_bag(tmp_path_factory.mktemp('sinks') / 'demo', ep)


def test_a_registered_sink_gets_every_plan_of_the_node(bag):
    """AdaptNode with SINKS + Recorder: the recorder is opened, sent the plan, closed."""
    from micrl_planner.cli.adapt_node import AdaptNode

    options = vars(parser().parse_args([str(bag), '--once', '--start', '1.5,2.0',
                                        '--budget', '10']))
    rclpy.init(args=['adapt', '--ros-args', '-p', 'tolerance:=0.2'])
    node = None
    reader = Ros('sink_test_reader')
    try:
        got: list[Path] = []
        reader.node.create_subscription(Path, '/planner/path', got.append, LATCHED)
        Recorder.instances.clear()
        node = AdaptNode(options, sink_kinds=(*SINKS, Recorder))
        cfg = node.config  # read once: the option, the parameter, AdaptConfig's default
        assert (cfg.budget, cfg.tolerance, cfg.replan_distance) == (10, 0.2, 0.5)
        assert [type(s) for s in node.sinks] == [PathSink, Recorder]
        (rec,) = Recorder.instances
        node.prepare()
        assert rec.opened
        plan = node.replan(*node.first_start())
        assert rec.plans == [plan] and node.failed == (not plan.reached)
        reader.spin_until(lambda: got, '/planner/path')
        pts = np.array([[p.pose.position.x, p.pose.position.y, p.pose.position.z]
                        for p in got[-1].poses])
        assert np.allclose(pts, plan.waypoints) and np.allclose(pts[0, :2], [1.5, 2.0])
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
        reader.close()
    assert rec.closed


def test_a_plan_through_the_known_obstacle_reaches_no_sink(bag):
    """The bag's layout is known: a plan whose hull would touch its obstacle is refused and
    sent to no sink (here a policy that flies due north from below the obstacle)."""
    import types

    from drone_sim.arena import headings, nearest_heading
    from micrl_planner.cli.adapt_node import AdaptNode

    north = nearest_heading((0.0, 1.0))
    probs = np.eye(len(headings()))[north]
    options = vars(parser().parse_args([str(bag), '--once']))
    rclpy.init(args=['adapt'])
    node = None
    reader = Ros('sink_test_reader')
    try:
        got: list[Path] = []
        reader.node.create_subscription(Path, '/planner/path', got.append, LATCHED)
        Recorder.instances.clear()
        node = AdaptNode(options, sink_kinds=(*SINKS, Recorder))
        (rec,) = Recorder.instances
        node.prepare()
        adapted = node.model
        node.model = types.SimpleNamespace(policy=lambda s: np.tile(probs, (len(s), 1)))
        plan = node.replan(np.array([2.5, 3.0, 1.0]), 'a test start')
        assert plan.contact is not None and not plan.flyable
        assert abs(plan.contact[0] - 2.5) < 1e-9 and 3.9 < plan.contact[1] < 4.5
        assert rec.plans == [] and node.plan is None
        node.model = adapted                      # the adapted model's plan does go out
        good = node.replan(np.array([1.5, 2.0, 1.0]), 'a test start')
        assert good.flyable and rec.plans == [good]
        reader.spin_until(lambda: got, '/planner/path')
        assert len(got) == 1 and np.allclose(
            [[p.pose.position.x, p.pose.position.y] for p in got[0].poses],
            good.waypoints[:, :2])
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
        reader.close()
