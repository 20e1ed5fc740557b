"""The ROS node 'adapt' of the `adapt` command (micrl_planner.cli.adapt: ``main``;
micrl_planner.cli.adapt_config: its parameters).

    node = AdaptNode(options)              # options: vars(adapt_config.parser().parse_args(...))
    node.prepare()                         # load bag + prior, open the sinks, adapt
    plan = node.replan(*node.first_start())
    node.linger()                          # --once: keep the latched plan up, then exit
    rclpy.spin(node)                       # otherwise: re-plan from /drone/pose

The config is read once, at construction (adapt_config.read_config): each AdaptConfig field
is a typed, described ROS parameter (micrl_planner.cli.adapt_params; ranged where
adapt_ranges.RANGES says) whose default is the CLI option's value, else the field's; an
option given on the command line wins over a params file or ``-p``, and the parameter shows
it. All parameters are then read-only but adapt_config.LIVE (the re-planning rule), which a
set changes at once (adapt_config.live_update). Every plan is logged and handed to the plan
sinks (micrl_planner.vehicle.sinks) in order: /planner/path, then MAVLink or PX4 when asked.
``failed`` is true once a sink could not deliver a plan. Besides: the adapted cost and
reward on planner/cost_map and planner/reward_map (latched OccupancyGrids), the status on
/diagnostics once a second (micrl_planner.cli.adapt_diagnostics), the service ~/replan
(std_srvs/Trigger) and the action compute_path_to_pose (nav2_msgs ComputePathToPose:
micrl_planner.cli.adapt_action). With ``lifecycle`` a managed node: nothing is loaded or
sent before configure and activate (micrl_planner.cli.adapt_lifecycle); ``active`` gates
every plan sent.

Anytime: with ``first_budget`` (not with ``once``) the first plan is sent after that many
solver calls and the adaptation then goes on to ``budget`` (``methods.adapt_anytime``), one
step of it per turn of the executor; the refined plan is sent where it differs. A
nav_msgs/Path on planner/demonstration is a new demonstration (poses only, as a bag without
markers: the goal around its last pose, no known obstacle): it replaces the old one, is
adapted the same way and planned from the latest pose (else its own start).

The pose subscription (drone_sim.interfaces.POSE_TOPIC, relative: /uav1/drone/pose under
``-r __ns:=/uav1``; logs name the resolved topic) is best effort (interfaces.sensor_qos), so
it matches a best-effort publisher (MAVROS, the uXRCE-DDS bridge, a mocap driver) as well as
the sim's reliable one. A pose whose header.frame_id is not ``map`` (empty included), or
that is NaN, is ignored with a warning at most once a second: never planned from; but a pose
in ``local_frame`` is the vehicle's local ENU, placed through the arena's placement. With
``px4`` the pose comes from PX4 instead (micrl_planner.vehicle.px4: fmu/out/vehicle_odometry
or vehicle_local_position, through the arena's placement), refused the same way.
"""

from __future__ import annotations

import math
import time

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import OccupancyGrid, Path
from rcl_interfaces.msg import SetParametersResult
from rclpy.lifecycle import LifecycleNodeMixin
from rclpy.node import Node
from std_srvs.srv import Trigger

from drone_sim.arena import ARENA
from drone_sim.interfaces import (
    COST_MAP_TOPIC,
    DEMONSTRATION_TOPIC,
    DIAGNOSTICS_TOPIC,
    FRAME,
    MARKERS_TOPIC,
    POSE_TOPIC,
    REWARD_MAP_TOPIC,
    absolute,
    frame_problem,
    latched_qos,
    sensor_qos,
)
from micrl_planner.cli import adapt_action, adapt_diagnostics
from micrl_planner.cli.adapt_config import live_update, read_config
from micrl_planner.cli.adapt_inputs import demonstration_of_path, load_demo, load_prior
from micrl_planner.cli.adapt_lifecycle import AdaptLifecycle
from micrl_planner.cli.adapt_params import declare
from micrl_planner.planning.plan import (
    AdaptError,
    Plan,
    check_clear_of,
    check_start,
    format_waypoints,
    goal_region,
    make_plan,
    occupancy,
    replan_due,
    reward_grid,
)
from micrl_planner.vehicle.sinks import SINKS, make_sinks


def _same_waypoints(a: Plan, b: Plan) -> bool:
    return (len(a.waypoints) == len(b.waypoints)
            and bool(np.allclose(a.waypoints, b.waypoints, atol=1e-6)))


class AdaptNode(AdaptLifecycle, Node):
    """Node 'adapt' (docs/design.md, "adapt"); ``sink_kinds``: vehicle.sinks.SINKS; a
    lifecycle node (micrl_planner.cli.adapt_lifecycle)."""

    def __init__(self, options: dict, sink_kinds=SINKS):
        Node.__init__(self, 'adapt')

        self.config = read_config(options, lambda name, default: declare(
            self, name, default, from_command_line=name in options))
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.sinks = make_sinks(self.config, self, sink_kinds)
        if self.config.px4:
            from micrl_planner.vehicle.px4 import subscribe_pose

            sub = subscribe_pose(self, self.config.px4_config(), self.take_pose)
        else:
            sub = self.create_subscription(PoseStamped, POSE_TOPIC, self.on_pose, sensor_qos())
        self.pose_topic = sub.topic_name    # resolved: '/drone/pose', '/uav1/drone/pose'
        self.pose: np.ndarray | None = None
        self.plan: Plan | None = None
        self.model = None
        self.goal = None
        self._last_plan_t = -math.inf
        self._pose_t: float | None = None
        self._adapt_s = 0.0
        self._verdict = 'none'
        self._diagnostics = self.create_publisher(DiagnosticArray, DIAGNOSTICS_TOPIC, 10)
        self._cost_map = self.create_publisher(OccupancyGrid, COST_MAP_TOPIC, latched_qos())
        self._reward_map = self.create_publisher(OccupancyGrid, REWARD_MAP_TOPIC, latched_qos())
        self.create_service(Trigger, '~/replan', self.on_replan)
        demo_sub = self.create_subscription(Path, DEMONSTRATION_TOPIC, self.on_demonstration, 1)
        self._demo_topic = demo_sub.topic_name
        self.prior = None
        self._refining = None          # the models still to come of the adaptation, or None
        self._refine_timer = None
        self.create_timer(1.0, self.publish_diagnostics)
        self._plan_server = adapt_action.serve(self)
        self.active = not self.config.lifecycle
        LifecycleNodeMixin.__init__(self)

    def _on_set_parameters(self, params) -> SetParametersResult:
        """A LIVE parameter set on the running node takes effect at the next pose; any other,
        or a value the config refuses, is refused with the reason."""
        config = self.config
        try:
            for p in params:
                config = live_update(config, p.name, p.value)
        except AdaptError as err:
            return SetParametersResult(successful=False, reason=str(err))
        self.config = config
        return SetParametersResult(successful=True)

    def publish_cost_map(self) -> None:
        """The adapted cost and reward over the policy's lattice as latched
        nav_msgs/OccupancyGrids in map (``planning.plan.occupancy``: 100 is the map's largest
        learned cost; ``reward_grid``: 0 … 100 its least … most reward)."""
        lat = self.model.model.lattice
        x0, _, y0, _ = self.model.map_extent()
        for pub, data in ((self._cost_map, occupancy(self.model.cost_map('max'))),
                          (self._reward_map, reward_grid(self.model.reward_map('max')))):
            msg = OccupancyGrid()
            msg.header.frame_id = FRAME
            msg.header.stamp = self.get_clock().now().to_msg()
            msg.info.resolution = float(lat.resolution)
            msg.info.height, msg.info.width = (int(n) for n in lat.shape)
            msg.info.origin.position.x, msg.info.origin.position.y = float(x0), float(y0)
            msg.info.origin.orientation.w = 1.0
            msg.data = data.tolist()
            pub.publish(msg)

    def publish_diagnostics(self) -> None:
        """One DiagnosticArray on /diagnostics (micrl_planner.cli.adapt_diagnostics)."""
        now = self.clock_s()
        ages = [a for a in (s.heartbeat_age() for s in self.sinks) if a is not None]
        level, message, values = adapt_diagnostics.status(adapt_diagnostics.PlannerState(
            method=self.config.method, solver_calls=getattr(self.model, 'solver_calls', 0),
            adapt_s=self._adapt_s, plan=self._verdict,
            pose_age_s=None if self._pose_t is None else now - self._pose_t,
            pose_timeout_s=self.config.pose_timeout_s,
            heartbeat_age_s=max(ages) if ages else None,
            heartbeat_timeout_s=self.config.mavlink_config().heartbeat_timeout_s
            if self.config.mavlink else 0.0,
            sink_failed=self.failed))
        msg = DiagnosticArray()
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.status = [DiagnosticStatus(level=bytes([level]), name=adapt_diagnostics.NAME,
                                       message=message, hardware_id=self.get_name(),
                                       values=[KeyValue(key=k, value=v) for k, v in values])]
        self._diagnostics.publish(msg)

    def clock_s(self) -> float:
        """The node's clock in seconds: ROS time, so /clock under ``use_sim_time`` (the
        re-planning period and the pose age run in the flight's time, not the wall's)."""
        return self.get_clock().now().nanoseconds * 1e-9

    @property
    def failed(self) -> bool:
        return any(sink.failed for sink in self.sinks)

    # -- setup
    def prepare(self) -> None:
        """Load the bag and the prior, open the sinks, adapt; AdaptError on bad input.

        A sink that cannot open (a silent autopilot) raises SinkError before adapting.
        """
        cfg = self.config
        demo = load_demo(cfg)
        if cfg.start is not None:
            check_clear_of(demo.layout, cfg.start, '--start')
        prior = load_prior(cfg)
        for sink in self.sinks:
            sink.open()
        self.adopt(demo, prior)
        where = (f'the layout from {absolute(MARKERS_TOPIC)}' if demo.layout is not None
                 else 'poses only (goal: square around the last pose)')
        self.get_logger().info(
            f'{cfg.method} adapted to {cfg.bag} ({len(demo)} steps, {where}) in '
            f'{self._adapt_s:.2f} s, {self.model.solver_calls} solver calls; plans '
            f'{self.model.margin:g} m clear of its cost and the walls')

    def adopt(self, demo, prior) -> None:
        """Adapt to ``demo``: ``self.model`` at the first budget (``first_budget`` where set
        and not ``once``, else ``budget``), the models at the later budgets left in
        ``_refining``; AdaptError for a prior that does not fit."""
        from micrl_planner.learning.methods import adapt_anytime

        cfg = self.config
        budgets = [cfg.budget or None]
        if cfg.first_budget and not cfg.once:
            budgets.insert(0, cfg.first_budget)
        self.demo, self.goal, self.prior = demo, goal_region(demo), prior
        t0 = time.perf_counter()
        self._refining = adapt_anytime(cfg.method, demo, prior, budgets, seed=cfg.seed)
        self._take_next(t0)

    def _take_next(self, t0: float) -> bool:
        """The next model of ``_refining`` as ``self.model`` (the operator's margin applied,
        the cost map published); False when there is none."""
        cfg = self.config
        try:
            model = next(self._refining, None)
        except ValueError as err:  # a prior that does not fit this method or demo
            self._refining = None
            raise AdaptError(f'adapt: {cfg.prior or cfg.method}: '
                             f'{" ".join(str(err).split())}') from None
        if model is None:
            self._refining = None
            return False
        self.model = model.with_margin(cfg.margin) if cfg.margin >= 0.0 else model
        self._adapt_s = time.perf_counter() - t0
        self.publish_cost_map()
        return True

    def schedule_refinement(self) -> None:
        """Go on adapting on the executor's next turn, where models at later budgets remain."""
        if self._refining is not None and self._refine_timer is None:
            self._refine_timer = self.create_timer(0.0, self._refine)

    def _refine(self) -> None:
        """One later budget of the adaptation; the plan from the latest pose (else the last
        plan's start) is sent again where its waypoints changed."""
        self.destroy_timer(self._refine_timer)
        self._refine_timer = None
        log, t0, before = self.get_logger(), time.perf_counter(), self.plan
        try:
            if self._refining is None or not self._take_next(t0):
                return
            log.info(f'{self.config.method} refined: {self.model.solver_calls} solver calls, '
                     f'{self._adapt_s:.2f} s more')
            self.schedule_refinement()
            start, why = (self._plan_start('refined adaptation') if self.pose is not None
                          else (self._start, 'the last start (refined adaptation)'))
        except AdaptError as err:
            log.error(f'not refined: {err}')
            return
        plan = make_plan(self.model.policy, start, self.goal, self.config.n_headings,
                         self.config.tolerance, self.demo.layout)
        if self.active and (before is None or not _same_waypoints(plan, before)):
            self.replan(start, why, plan)

    def _plan_start(self, what: str) -> tuple[np.ndarray, str]:
        """(start xyz, why) for a plan made off the pose callback: the latest pose, else the
        demonstration start; AdaptError for a pose in the known obstacle."""
        if self.pose is not None:
            xy = check_clear_of(self.demo.layout, check_start(self.pose[:2], self.pose_topic),
                                self.pose_topic)
            return np.array([*xy, ARENA.altitude]), f'{self.pose_topic} ({what})'
        return self.demo.states[0].copy(), f'the demonstration start ({what})'

    def first_start(self) -> tuple[np.ndarray, str]:
        """(start xyz, what it is): --start, a fresh /drone/pose, or the demo start."""
        cfg = self.config
        if cfg.start is not None:
            return np.array([*cfg.start, ARENA.altitude]), '--start'
        deadline = time.monotonic() + cfg.pose_timeout_s
        while self.pose is None and time.monotonic() < deadline:
            rclpy.spin_once(self, timeout_sec=min(0.1, max(deadline - time.monotonic(), 0.0)))
        if self.pose is not None:
            check_clear_of(self.demo.layout, self.pose[:2], self.pose_topic)
            return np.array([*self.pose[:2], ARENA.altitude]), self.pose_topic
        return self.demo.states[0].copy(), 'the demonstration start'

    # -- planning
    def replan(self, start: np.ndarray, why: str, plan: Plan | None = None) -> Plan:
        """The greedy plan from start (3,) (or ``plan``, made from it), logged and sent to
        every sink."""
        cfg = self.config
        if plan is None:
            plan = make_plan(self.model.policy, start, self.goal, cfg.n_headings,
                             cfg.tolerance, self.demo.layout)
        self._last_plan_t, self._start = self.clock_s(), start
        log = self.get_logger()
        text = (f'plan from {why} at ({start[0]:.2f}, {start[1]:.2f}): {len(plan.path) - 1} '
                f'steps, {len(plan.waypoints)} waypoints, '
                f'{"reaches" if plan.reached else "does NOT reach"} the goal: '
                f'{format_waypoints(plan.waypoints)}')
        if plan.reached:    # one call site per severity: rclpy refuses a site that changes it
            log.info(text)
        else:
            log.warning(text)
        self._verdict = ('refused (obstacle contact)' if plan.contact is not None else
                         'reaches the goal' if plan.reached else 'does not reach the goal')
        if plan.contact is not None:
            log.error(f'plan refused, not sent: the hull would touch the known obstacle at '
                      f'({plan.contact[0]:.2f}, {plan.contact[1]:.2f})')
            return plan
        self.plan = plan
        for sink in self.sinks:
            sink.send(plan)
        return plan

    def on_replan(self, request, response):
        """std_srvs/Trigger ~/replan: plan now from the latest pose (else the demonstration
        start) and send it; success when the plan reaches the goal and was sent."""
        if self.model is None or not self.active:
            response.success = False
            response.message = 'not active' if self.model is not None else 'not adapted yet'
            return response
        try:
            start, why = self._plan_start('~/replan')
        except AdaptError as err:
            response.success, response.message = False, str(err)
            return response
        plan = self.replan(start, why)
        response.success = bool(plan.flyable)
        response.message = (f'{len(plan.waypoints)} waypoints, {self._verdict}'
                            + ('' if plan.contact is None else ', not sent'))
        return response

    def on_demonstration(self, msg) -> None:
        """A nav_msgs/Path on planner/demonstration: adapt to it (module docstring) and send
        the first plan; a path that cannot be a demonstration is logged and ignored (the
        old adaptation stays)."""
        t0 = time.perf_counter()
        log = self.get_logger()
        try:
            demo = demonstration_of_path(msg, self.config.n_headings)
            self.adopt(demo, self.prior)
            start, why = self._plan_start(f'new demonstration on {self._demo_topic}')
        except AdaptError as err:
            log.error(f'{self._demo_topic}: ignored, {err}')
            return
        log.info(f'{self.config.method} adapted to a new demonstration on {self._demo_topic} '
                 f'({len(demo)} steps, poses only) in {time.perf_counter() - t0:.2f} s, '
                 f'{self.model.solver_calls} solver calls')
        if self.active:
            self.replan(start, why)
        self.schedule_refinement()

    def on_pose(self, msg) -> None:
        local = bool(self.config.local_frame) and msg.header.frame_id == self.config.local_frame
        wrong_frame = None if local else frame_problem(msg.header.frame_id)
        if wrong_frame is not None:
            self.get_logger().warning(f'ignoring a {self.pose_topic} pose: {wrong_frame}',
                                      throttle_duration_sec=1.0)
            return
        p = msg.pose.position
        pose = np.array([p.x, p.y, p.z], dtype=float)
        if not np.isfinite(pose).all():
            self.get_logger().warning(f'ignoring a NaN {self.pose_topic}',
                                      throttle_duration_sec=1.0)
            return
        self.take_pose(self.config.placement().from_enu(pose)[0] if local else pose)

    def take_pose(self, pose: np.ndarray) -> None:
        """A pose (3,) in map to plan from; re-plans where ``replan_due``."""
        now = self.clock_s()
        self.pose, self._pose_t = pose, now
        cfg = self.config
        if cfg.once or self.model is None or not self.active or self._last_plan_t == -math.inf:
            return              # the first plan is first_start's (a pose waited for)
        if self._last_plan_t == 0.0 < now:  # planned before /clock's first message (sim time)
            self._last_plan_t = now
        off = replan_due(pose, self.plan, self.goal, now - self._last_plan_t,
                         cfg.replan_rule())
        if off is not None:
            try:
                xy = check_clear_of(self.demo.layout, check_start(pose[:2], self.pose_topic),
                                    self.pose_topic)
                start = np.array([*xy, ARENA.altitude])
            except AdaptError as err:
                self.get_logger().warning(f'not re-planning: {err}', throttle_duration_sec=1.0)
                return
            self.replan(start, f'{self.pose_topic} ({off:.2f} m off the plan)' if self.plan
                        else f'{self.pose_topic} (no plan sent yet)')

    def linger(self) -> None:
        """Keep the latched plan up for ``linger_s``, then until every sink delivered it.

        DDS cannot promise delivery to a reader it has not discovered yet, and discovery on
        a loaded machine can take longer than a fast adaptation: the whole ``linger_s``
        window (not a guess at when discovery is over) is the subscriber's chance. Then each
        sink's ``wait``: the matched /planner/path readers' acknowledgements (1 s), the end
        of a setpoint stream.
        """
        deadline = time.monotonic() + self.config.linger_s
        while time.monotonic() < deadline:
            rclpy.spin_once(self, timeout_sec=0.05)
        for sink in self.sinks:
            sink.wait()

    def destroy_node(self):
        for sink in self.sinks:
            sink.close()
        return super().destroy_node()
