"""PX4 over its uXRCE-DDS bridge, both ways: the planner's pose from PX4's estimate (px4_msgs
VehicleOdometry or VehicleLocalPosition on fmu/out/...) and each plan as offboard setpoints
(OffboardControlMode + TrajectorySetpoint on fmu/in/..., and with ``offboard`` the
VehicleCommands that switch PX4 to offboard and arm it).

    config = Px4Config(placement=LocalPlacement(north=2.0, east=-1.0, yaw=30.0))
    xyz = pose_of_odometry(msg, config.placement)       # map (3,); Px4PoseError where unusable
    sub = subscribe_pose(node, config, on_pose)         # on_pose(xyz) for each usable pose
    stream = Px4Stream(node, config)    # publishers on the node's fmu/in topics
    stream.start()
    stream.follow(path)                 # (N, 3) in map, vehicle.stream.PathStream's schedule
    stream.close()

PX4's conventions are converted here, once: its local frame is NED about the EKF origin,
where micrl_planner.vehicle.geo.LocalPlacement puts the arena (eq. M3); its stamps are
microseconds (the node's clock: the bridge's time sync maps them); its topics are
drone_sim.interfaces' PX4_* names and QoS. A VehicleOdometry pose is used in either of PX4's
pose frames: NED, or FRD (a constant heading offset from north, as indoors without a compass,
which the placement's yaw then absorbs); one in an unknown frame, a NaN position or a local
position PX4 marks invalid is refused (Px4PoseError).

Setpoints: position (NED) and the yaw of the path's direction (vehicle.stream.path_yaws);
velocity, acceleration and jerk NaN (not controlled). OffboardControlMode (position) goes
with every setpoint, so the stream is also offboard mode's proof of life, at ``rate_hz``
(PX4 needs over 2 Hz, COM_OF_LOSS_T). With ``offboard``, once ``offboard_after`` setpoints
have been sent (PX4 refuses offboard before a stream), VEHICLE_CMD_DO_SET_MODE (custom main
mode 6, offboard) and VEHICLE_CMD_COMPONENT_ARM_DISARM (arm) are sent once to
``target_system``.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from drone_sim.errors import MicrlError
from micrl_planner.vehicle.geo import LocalPlacement
from micrl_planner.vehicle.stream import PathStream

#: where the pose comes from: VehicleOdometry or VehicleLocalPosition
POSE_SOURCES = ('odometry', 'local_position')
#: PX4's custom main mode of offboard (px4_custom_mode.h, PX4_CUSTOM_MAIN_MODE_OFFBOARD)
OFFBOARD_MAIN_MODE = 6.0
#: VehicleOdometry.pose_frame values that are a local frame the placement maps
NED_POSE_FRAMES = (1, 2)    # POSE_FRAME_NED, POSE_FRAME_FRD


class Px4PoseError(MicrlError, ValueError):
    """A PX4 pose that cannot be planned from; str() is one line saying why."""


@dataclasses.dataclass(frozen=True)
class Px4Config:
    """How the planner talks to PX4 (module docstring): placement of the arena in PX4's local
    frame; rate_hz: setpoint rate; pose: one of POSE_SOURCES; offboard: switch to offboard and
    arm; offboard_after: setpoints streamed first; target_system / target_component: the
    vehicle's MAVLink ids (1 / 1, PX4's defaults); source_system / source_component: ours."""

    placement: LocalPlacement = LocalPlacement()
    rate_hz: float = 10.0
    pose: str = 'odometry'
    offboard: bool = False
    offboard_after: int = 10
    target_system: int = 1
    target_component: int = 1
    source_system: int = 1
    source_component: int = 1

    def __post_init__(self):
        if self.pose not in POSE_SOURCES:
            raise Px4PoseError(f'px4: pose must be one of {POSE_SOURCES}, got {self.pose!r}')
        if not (isinstance(self.rate_hz, int | float) and 2.0 < self.rate_hz <= 100.0):
            raise Px4PoseError(f'px4: rate_hz must lie in (2, 100] Hz (PX4 leaves offboard '
                               f'below 2 Hz), got {self.rate_hz!r}')


def pose_of_odometry(msg, placement: LocalPlacement) -> np.ndarray:
    """A px4_msgs/VehicleOdometry's position in map (3,); Px4PoseError (module docstring)."""
    if msg.pose_frame not in NED_POSE_FRAMES:
        raise Px4PoseError(f'pose_frame {msg.pose_frame} is neither NED (1) nor FRD (2)')
    ned = np.asarray(msg.position, dtype=float)
    if not np.isfinite(ned).all():
        raise Px4PoseError('position is NaN (PX4: invalid)')
    return placement.from_ned(ned)[0]


def pose_of_local_position(msg, placement: LocalPlacement) -> np.ndarray:
    """A px4_msgs/VehicleLocalPosition's position in map (3,); Px4PoseError where PX4 marks
    x/y or z invalid, or it is NaN."""
    if not (msg.xy_valid and msg.z_valid):
        raise Px4PoseError('position marked invalid (xy_valid / z_valid false)')
    ned = np.array([msg.x, msg.y, msg.z], dtype=float)
    if not np.isfinite(ned).all():
        raise Px4PoseError('position is NaN')
    return placement.from_ned(ned)[0]


def pose_reader(config: Px4Config):
    """(message type, topic, converter) of the configured pose source."""
    from px4_msgs.msg import VehicleLocalPosition, VehicleOdometry

    from drone_sim.interfaces import PX4_LOCAL_POSITION_TOPIC, PX4_ODOMETRY_TOPIC

    if config.pose == 'odometry':
        return VehicleOdometry, PX4_ODOMETRY_TOPIC, pose_of_odometry
    return VehicleLocalPosition, PX4_LOCAL_POSITION_TOPIC, pose_of_local_position


def subscribe_pose(node, config: Px4Config, on_pose):
    """Subscribe ``node`` to the configured PX4 pose (best effort); ``on_pose(xyz)`` gets each
    usable one in map, the others are logged (at most once a second) and dropped."""
    from drone_sim.interfaces import sensor_qos

    msg_type, topic, convert = pose_reader(config)
    sub = None

    def on_msg(msg):
        try:
            pose = convert(msg, config.placement)
        except Px4PoseError as err:
            node.get_logger().warning(f'ignoring a {sub.topic_name} pose: {err}',
                                      throttle_duration_sec=1.0)
            return
        on_pose(pose)
    sub = node.create_subscription(msg_type, topic, on_msg, sensor_qos())
    return sub


class Px4Stream(PathStream):
    """PX4 offboard setpoints on the node's fmu/in topics (module docstring)."""

    lost_errors = (RuntimeError,)    # rclpy's, once its context is shut down

    def __init__(self, node, config: Px4Config):
        from px4_msgs.msg import OffboardControlMode, TrajectorySetpoint, VehicleCommand

        from drone_sim.interfaces import (
            PX4_COMMAND_TOPIC,
            PX4_OFFBOARD_MODE_TOPIC,
            PX4_SETPOINT_TOPIC,
            stream_qos,
        )

        super().__init__(config.rate_hz, config.placement, 'px4-setpoints')
        self.config, self.node = config, node
        self._types = OffboardControlMode, TrajectorySetpoint, VehicleCommand
        self._mode = node.create_publisher(OffboardControlMode, PX4_OFFBOARD_MODE_TOPIC,
                                           stream_qos())
        self._setpoint = node.create_publisher(TrajectorySetpoint, PX4_SETPOINT_TOPIC,
                                               stream_qos())
        self._command = node.create_publisher(VehicleCommand, PX4_COMMAND_TOPIC, stream_qos())
        self.commanded = False

    @property
    def setpoint_topic(self) -> str:
        return self._setpoint.topic_name

    def start(self) -> None:
        self.start_thread()

    def _micros(self) -> int:
        return self.node.get_clock().now().nanoseconds // 1000

    def tick(self, time_ms: int, ned, yaw: float) -> None:
        if ned is None:
            return
        mode_t, setpoint_t, _ = self._types
        now = self._micros()
        self._mode.publish(mode_t(timestamp=now, position=True))
        nan3 = [math.nan] * 3
        self._setpoint.publish(setpoint_t(
            timestamp=now, position=[float(v) for v in ned], velocity=nan3,
            acceleration=nan3, jerk=nan3, yaw=float(yaw), yawspeed=math.nan))
        if self.config.offboard and not self.commanded \
                and self.sent + 1 >= self.config.offboard_after:
            command_t = self._types[2]
            self.command(command_t.VEHICLE_CMD_DO_SET_MODE, 1.0, OFFBOARD_MAIN_MODE)
            self.command(command_t.VEHICLE_CMD_COMPONENT_ARM_DISARM, 1.0)
            self.commanded = True

    def command(self, command: int, param1: float = 0.0, param2: float = 0.0) -> None:
        """One px4_msgs/VehicleCommand to the vehicle."""
        c = self.config
        self._command.publish(self._types[2](
            timestamp=self._micros(), command=int(command), param1=float(param1),
            param2=float(param2), target_system=c.target_system,
            target_component=c.target_component, source_system=c.source_system,
            source_component=c.source_component, from_external=True))
