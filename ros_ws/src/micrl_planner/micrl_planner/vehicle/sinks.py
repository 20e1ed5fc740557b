"""Plan sinks: where the `adapt` node sends each plan (/planner/path, a MAVLink autopilot).

    sink = Kind(config, node)   # config: cli.adapt_config.AdaptConfig; node: the rclpy Node
    sink.open()                 # before adapting: fail fast with SinkError (a silent autopilot)
    sink.send(plan)             # every plan, in order; a failure is logged and sets sink.failed
    sink.wait()                 # --once: until the plans sent are delivered (bounded)
    sink.pause()                # the node deactivated: stop commanding until the next send
    sink.close()                # at the node's end

``make_sinks`` builds the kinds in ``SINKS`` whose ``wanted(config)`` is true, in that order
(the /planner/path publisher first). A new output target is one PlanSink subclass here plus
its entry in ``SINKS``, and its option in micrl_planner.cli.adapt_config (AdaptConfig,
parser).

Kinds:
- PathSink: nav_msgs/Path of the waypoints on /planner/path (interfaces.PATH_TOPIC,
  relative: /uav1/planner/path under ``-r __ns:=/uav1``) and of the whole 0.1 m path on
  /planner/dense_path, frame ``map``, latched (TRANSIENT_LOCAL, depth 1); ``wait`` waits 1 s
  for the matched readers' acknowledgements.
- MissionSink (``--mavlink``, mode 'mission'): each plan's waypoints uploaded as a
  global-frame mission from the configured geodetic origin (take-off, speed, the waypoints,
  the end action), after the free arena as an inclusion fence with the known obstacle as an
  exclusion zone, enabled (micrl_planner.vehicle.mission.upload_mission); with
  ``mavlink_start`` the autopilot is armed and flies it; ``open`` waits for the autopilot's
  HEARTBEAT and agrees on the origin (micrl_planner.vehicle.commands.agree_origin).
- SetpointSink (``--mavlink``, mode 'setpoints'): the 0.1 m path streamed as setpoints at
  ``mavlink_rate_hz`` on one link kept open from ``open`` to ``close``
  (micrl_planner.vehicle.stream.SetpointStream): a new plan takes over at the next tick, the
  last point is held after the path ends; ``wait`` lets the current path reach its end.
- Px4Sink (``--px4``): the same path as PX4 offboard setpoints over uXRCE-DDS
  (micrl_planner.vehicle.px4.Px4Stream) on the same schedule.
"""

from __future__ import annotations

from nav_msgs.msg import Path
from rclpy.duration import Duration

from drone_sim.errors import MicrlError
from drone_sim.interfaces import DENSE_PATH_TOPIC, FRAME, PATH_TOPIC, latched_qos
from drone_sim.ros_msgs import pose_msg
from micrl_planner.planning.plan import Plan
from micrl_planner.vehicle import mavlink as mv
from micrl_planner.vehicle import mission as ms
from micrl_planner.vehicle.commands import agree_origin
from micrl_planner.vehicle.stream import SetpointStream

LATCHED = latched_qos()


class SinkError(MicrlError, RuntimeError):
    """A sink that cannot open; str() is one line naming the target and the problem."""

    exit_code = 1


class PlanSink:
    """One output target of the adapt node (module docstring); subclasses override ``send``.

    ``failed``: a plan could not be delivered (the node then exits 1).
    """

    failed = False

    def heartbeat_age(self) -> float | None:
        """Seconds since the target's last sign of life where the sink keeps a link, else
        None."""
        return None

    def __init__(self, config, node):
        self.config = config
        self.log = node.get_logger()

    @classmethod
    def wanted(cls, config) -> bool:
        """Whether ``config`` asks for this sink."""
        return True

    def open(self) -> None:
        """Check the target before adapting; SinkError when it cannot take plans."""

    def send(self, plan: Plan) -> None:
        raise NotImplementedError

    def wait(self) -> None:
        """Return when the plans sent so far are delivered, or after the sink's own deadline."""

    def close(self) -> None:
        """Stop what is still running; the sink takes no plan after this."""

    def pause(self) -> None:
        """Stop commanding the vehicle until the next plan (the node deactivated); a sink
        that sends each plan once has nothing to stop."""

    def fail(self, err: Exception) -> None:
        self.failed = True
        self.log.error(str(err))


class PathSink(PlanSink):
    """The waypoints (K, 3) as nav_msgs/Path on /planner/path, latched (module docstring)."""

    def __init__(self, config, node):
        super().__init__(config, node)
        self.node = node
        self.pub = node.create_publisher(Path, PATH_TOPIC, LATCHED)
        self.dense = node.create_publisher(Path, DENSE_PATH_TOPIC, LATCHED)

    def send(self, plan: Plan) -> None:
        now = self.node.get_clock().now().nanoseconds
        self.pub.publish(path_msg(plan.waypoints, now))
        self.dense.publish(path_msg(plan.path, now))

    def wait(self) -> None:
        if not self.pub.wait_for_all_acked(Duration(seconds=1.0)):
            self.log.warning(f'a {self.pub.topic_name} subscriber did not acknowledge the '
                             'plan within 1 s of the linger')


def path_msg(points, stamp_ns: int) -> Path:
    """A nav_msgs/Path in map of points (K, 3), every pose stamped ``stamp_ns``."""
    msg = Path()
    msg.header.frame_id = FRAME
    msg.header.stamp = pose_msg(0, 0, 0, stamp_ns).header.stamp
    msg.poses = [pose_msg(x, y, z, stamp_ns) for x, y, z in points]
    return msg


class MavlinkSink(PlanSink):
    """Base of the MAVLink sinks (``mode``: their --mavlink-mode); ``open`` probes."""

    mode = ''

    @classmethod
    def wanted(cls, config) -> bool:
        return bool(config.mavlink) and config.mavlink_mode == cls.mode

    def __init__(self, config, node):
        super().__init__(config, node)
        self.mavlink = config.mavlink_config()

    def open(self) -> None:
        """The autopilot's HEARTBEAT, and its origin agreed (vehicle.commands.agree_origin)."""
        try:
            with mv.Link(self.mavlink) as link:
                system, component = link.wait_heartbeat()
                _, origin = agree_origin(link)
        except mv.MavlinkError as err:
            raise SinkError(str(err)) from None
        self.log.info(f'{self.mavlink.url}: autopilot {system}/{component} is up; {origin}')


class MissionSink(MavlinkSink):
    """Each plan's waypoints uploaded as a mission; blocks until the MISSION_ACK."""

    mode = 'mission'

    def send(self, plan: Plan) -> None:
        try:
            res = ms.upload_mission(self.mavlink, plan.waypoints, plan.layout)
        except mv.MavlinkError as err:
            self.fail(err)
            return
        zones = ' with the obstacle excluded' if plan.layout is not None and res.fence else ''
        fence = (f'fence of {len(res.fence)} vertices{zones} ({res.fence_s:.2f} s), enabled, '
                 'and ' if res.fence else '')
        home = ' (home first)' if res.home_first else ''
        self.log.info(f'{self.mavlink.url}: {fence}mission of {len(res.items)} items{home} '
                      f'({res.mission_s:.2f} s, {res.no_space} NO_SPACE waited out) accepted '
                      f'by system {res.target_system}'
                      f'{"; flying it" if self.mavlink.start else ""}')


class StreamSink(PlanSink):
    """Base of the setpoint sinks: each plan's 0.1 m path (T + 1, 3) streamed on one
    vehicle.stream.PathStream kept from ``open`` to ``close``, its last point held until the
    next plan takes over; ``wait`` lets the current path reach its end."""

    _stream = None
    target = ''

    def _make_stream(self):
        """The started stream; SinkError where the vehicle cannot be reached."""
        raise NotImplementedError

    def open(self) -> None:
        self._stream = self._make_stream()

    def send(self, plan: Plan) -> None:
        if self._stream is None:
            self.open()
        self._stream.follow(plan.path)
        if self._stream.error is not None:
            self.fail(self._stream.error)

    def wait(self) -> None:
        """Until the current path has been streamed to its end (then it is held)."""
        if self._stream is None:
            return
        n = self._stream.path_length
        self._stream.wait_path(n * self._stream.period + 5.0)
        if self._stream.error is not None:
            self.fail(self._stream.error)
        else:
            self.log.info(f'{self.target}: streamed the {n} setpoints of the plan; '
                          'holding the last')

    def close(self) -> None:
        if self._stream is not None:
            self._stream.close()
            self._stream = None

    def pause(self) -> None:
        """The stream stops (no setpoint is held: the vehicle's own loss-of-offboard rule
        takes over, PX4's failsafe, ArduPilot's GUIDED hold); the next plan opens it again."""
        self.close()


class SetpointSink(StreamSink, MavlinkSink):
    """MAVLink setpoints on one persistent link (micrl_planner.vehicle.stream)."""

    mode = 'setpoints'

    def _make_stream(self):
        stream = SetpointStream(self.mavlink)
        try:
            stream.start()
        except mv.MavlinkError as err:
            raise SinkError(str(err)) from None
        self.target = self.mavlink.url
        system, component = stream.target
        self.log.info(f'{self.mavlink.url}: autopilot {system}/{component} is up; '
                      f'{stream.origin_note}; streaming setpoints')
        return stream

    def heartbeat_age(self) -> float | None:
        return None if self._stream is None else self._stream.heartbeat_age()


class Px4Sink(StreamSink):
    """PX4 offboard setpoints over uXRCE-DDS (micrl_planner.vehicle.px4), ``--px4``."""

    @classmethod
    def wanted(cls, config) -> bool:
        return bool(config.px4)

    def __init__(self, config, node):
        super().__init__(config, node)
        self.node = node

    def _make_stream(self):
        from micrl_planner.vehicle.px4 import Px4Stream

        stream = Px4Stream(self.node, self.config.px4_config())
        stream.start()
        self.target = stream.setpoint_topic
        px4 = self.config.px4_config()
        self.log.info(f'{self.target}: streaming PX4 setpoints at {px4.rate_hz:g} Hz'
                      + ('; switching to offboard and arming after '
                         f'{px4.offboard_after}' if px4.offboard else ''))
        return stream


#: The sink kinds, in the order each plan reaches them; make_sinks keeps the wanted ones.
SINKS: tuple[type[PlanSink], ...] = (PathSink, MissionSink, SetpointSink, Px4Sink)


def make_sinks(config, node, kinds=SINKS) -> list[PlanSink]:
    """The sinks of ``kinds`` that ``config`` asks for, built for ``node`` (in that order)."""
    return [kind(config, node) for kind in kinds if kind.wanted(config)]
