"""The `adapt` node's parameters (AdaptConfig), read from its options and ROS parameters,
and its command line (``parser``): one place per parameter, whichever sink reads it.

Every field of the frozen AdaptConfig is a ROS parameter of the node, read once at its start
(``read_config``), first that applies: the CLI option of the same name (dashes →
underscores; ``start`` is the string 'X,Y'), the parameter (``--ros-args --params-file FILE``
or ``-p name:=value``), AdaptConfig's default. Imports neither rclpy nor torch, so that
``adapt --help`` and option errors answer at once. docs/ros-interfaces.md lists the
parameters.
"""

from __future__ import annotations

import argparse
import dataclasses
import math

from drone_sim.arena import DEFAULT_N_HEADINGS, SUPPORTED_N_HEADINGS
from drone_sim.interfaces import PATH_TOPIC, POSE_TOPIC, absolute
from micrl_planner.cli.adapt_ranges import RANGES, range_problem
from micrl_planner.learning import methods
from micrl_planner.learning.settings import MAX_BUDGET, MAX_MARGIN
from micrl_planner.planning.plan import AdaptError, ReplanRule, check_start
from micrl_planner.vehicle.geo import GeoError, GeoOrigin, LocalPlacement
from micrl_planner.vehicle.mavlink import MavlinkConfig, MavlinkError
from micrl_planner.vehicle.px4 import POSE_SOURCES, Px4Config, Px4PoseError

MAVLINK_MODES = ('mission', 'setpoints')


@dataclasses.dataclass(frozen=True)
class AdaptConfig:
    """The node's parameters as plain data (module docstring); the defaults are here.

    bag: '' is refused; bag_topic: the bag's pose topic ('' finds it:
    demo_recorder.loader.pose_topic_of); start: (x, y) or None; prior: '' for the method's
    shipped prior;
    mavlink: '' for none; budget: solver calls allowed for adaptation, 0 for the method's
    default; first_budget: solver calls of a first plan sent before the adaptation goes on
    to ``budget``, 0 for none; margin: metres by which the plan grows the learned cost and
    the walls (``methods.plan_margin``), −1 for the method's validated one; mavlink_timeout_s /
    mavlink_exchange_s / mavlink_rate_hz: 0 for MavlinkConfig's defaults; mavlink_takeoff,
    mavlink_speed, mavlink_end, mavlink_start: MavlinkConfig's takeoff, mission_speed,
    mission_end and start; mavlink_set_origin: MavlinkConfig's set_origin; px4, px4_pose,
    px4_offboard, px4_rate_hz: PX4 over uXRCE-DDS (Px4Config's pose, offboard, rate_hz);
    arena_north / arena_east / arena_down: the arena corner in the vehicle's local NED frame
    about its EKF origin (LocalPlacement, with origin_yaw), for PX4's poses and setpoints and
    for MAVLink's LOCAL_NED setpoints where the vehicle reports no GPS_GLOBAL_ORIGIN;
    local_frame: the frame_id of poses in the vehicle's local ENU about the same origin
    (MAVROS's local position), placed through it; '' for none; lifecycle: a managed node
    (micrl_planner.cli.adapt_lifecycle), not with once.
    """

    bag: str = ''
    bag_topic: str = ''
    prior: str = ''
    method: str = 'micrl'
    start: tuple[float, float] | None = None
    mavlink: str = ''
    mavlink_mode: str = 'mission'
    origin_lat: float = GeoOrigin.lat          # the defaults are GeoOrigin's
    origin_lon: float = GeoOrigin.lon
    origin_alt: float = GeoOrigin.alt
    origin_yaw: float = GeoOrigin.yaw
    fence: bool = True
    mavlink_timeout_s: float = MavlinkConfig.heartbeat_timeout_s    # the defaults are
    mavlink_exchange_s: float = MavlinkConfig.exchange_timeout_s    # MavlinkConfig's
    mavlink_takeoff: bool = MavlinkConfig.takeoff
    mavlink_speed: float = MavlinkConfig.mission_speed
    mavlink_end: str = MavlinkConfig.mission_end
    mavlink_start: bool = MavlinkConfig.start
    mavlink_rate_hz: float = MavlinkConfig.setpoint_rate_hz
    mavlink_set_origin: bool = MavlinkConfig.set_origin
    px4: bool = False
    px4_pose: str = Px4Config.pose                   # the defaults are Px4Config's
    px4_offboard: bool = Px4Config.offboard
    px4_rate_hz: float = Px4Config.rate_hz
    arena_north: float = LocalPlacement.north        # the defaults are LocalPlacement's
    arena_east: float = LocalPlacement.east
    arena_down: float = LocalPlacement.down
    local_frame: str = ''
    once: bool = False
    lifecycle: bool = False
    pose_timeout_s: float = 2.0
    replan_distance: float = ReplanRule.distance     # the defaults are ReplanRule's
    replan_period_s: float = ReplanRule.period_s
    linger_s: float = 2.0
    tolerance: float = ReplanRule.tolerance
    seed: int = 0
    budget: int = 0
    first_budget: int = 0
    margin: float = -1.0
    n_headings: int = DEFAULT_N_HEADINGS

    def __post_init__(self):
        if not self.bag:
            raise AdaptError('adapt: no bag given (usage: adapt BAG [options], or the '
                             'parameter: --ros-args -p bag:=BAG)')
        try:
            methods.get(self.method)
        except ValueError as err:
            raise AdaptError(f'adapt: {err}') from None
        if self.mavlink_mode not in MAVLINK_MODES:
            raise AdaptError(f'adapt: mavlink_mode must be one of {MAVLINK_MODES}')
        if self.n_headings not in SUPPORTED_N_HEADINGS:
            raise AdaptError(f'adapt: n_headings must be one of {SUPPORTED_N_HEADINGS}')
        for name in ('pose_timeout_s', 'replan_distance', 'replan_period_s', 'linger_s',
                     'tolerance', 'mavlink_timeout_s', 'mavlink_exchange_s', 'mavlink_rate_hz'):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v >= 0):
                raise AdaptError(f'adapt: {name} must be a finite number ≥ 0, got {v!r}')
        if not 0 <= self.seed <= MAX_SEED:
            raise AdaptError(f'adapt: seed must lie in [0, {MAX_SEED}], got {self.seed}')
        if not 0 <= self.budget <= MAX_BUDGET:
            raise AdaptError(f'adapt: budget must lie in [0, {MAX_BUDGET}] solver calls, '
                             f'got {self.budget}')
        if not 0 <= self.first_budget <= MAX_BUDGET:
            raise AdaptError(f'adapt: first_budget must lie in [0, {MAX_BUDGET}] solver '
                             f'calls, got {self.first_budget}')
        if self.lifecycle and self.once:
            raise AdaptError('adapt: lifecycle and once exclude each other (a managed node '
                             'plans when activated and runs until shut down)')
        if self.budget and self.first_budget >= self.budget:
            raise AdaptError(f'adapt: first_budget ({self.first_budget}) must be below '
                             f'budget ({self.budget})')
        if not (self.margin == -1.0 or 0.0 <= self.margin <= MAX_MARGIN):   # NaN too
            raise AdaptError(f"adapt: margin must be -1 (the method's) or lie in "
                             f'[0, {MAX_MARGIN:g}] m, got {self.margin!r}')
        for name in RANGES:
            problem = range_problem(name, getattr(self, name))
            if problem is not None:
                raise AdaptError(f'adapt: {problem}')
        if self.start is not None:
            check_start(self.start, '--start')
        try:
            self.origin()
        except GeoError as err:
            raise AdaptError(f'adapt: --{err}'.replace('origin: ', 'origin-', 1)) from None
        if self.mavlink:
            try:
                self.mavlink_config()
            except MavlinkError as err:
                raise AdaptError(f'adapt: --mavlink {err}') from None
        try:
            self.px4_config()
        except (GeoError, Px4PoseError) as err:
            raise AdaptError(f'adapt: {err}') from None

    def placement(self) -> LocalPlacement:
        """The arena's LocalPlacement in the vehicle's local NED frame (arena_*, origin_yaw)."""
        return LocalPlacement(north=self.arena_north, east=self.arena_east,
                              down=self.arena_down, yaw=self.origin_yaw)

    def px4_config(self) -> Px4Config:
        """The micrl_planner.vehicle.px4.Px4Config of the px4_* fields and the placement."""
        return Px4Config(placement=self.placement(), rate_hz=self.px4_rate_hz,
                         pose=self.px4_pose, offboard=self.px4_offboard)

    def origin(self):
        """The micrl_planner.vehicle.geo.GeoOrigin of the origin_* fields."""
        return GeoOrigin(lat=self.origin_lat, lon=self.origin_lon, alt=self.origin_alt,
                         yaw=self.origin_yaw)

    def replan_rule(self) -> ReplanRule:
        """The ReplanRule of the replan_* fields and ``tolerance``."""
        return ReplanRule(distance=self.replan_distance, period_s=self.replan_period_s,
                          tolerance=self.tolerance)

    def mavlink_config(self):
        """The micrl_planner.vehicle.mavlink.MavlinkConfig of ``mavlink`` (origin, fence,
        deadline)."""
        return MavlinkConfig(
            url=self.mavlink, origin=self.origin(), fence=self.fence,
            heartbeat_timeout_s=self.mavlink_timeout_s or MavlinkConfig.heartbeat_timeout_s,
            exchange_timeout_s=self.mavlink_exchange_s or MavlinkConfig.exchange_timeout_s,
            takeoff=self.mavlink_takeoff, mission_speed=self.mavlink_speed,
            mission_end=self.mavlink_end, start=self.mavlink_start,
            setpoint_rate_hz=self.mavlink_rate_hz or MavlinkConfig.setpoint_rate_hz,
            local_offset=(self.arena_north, self.arena_east, self.arena_down),
            set_origin=self.mavlink_set_origin)


#: Parameters a running node applies when they are set (``ros2 param set /adapt NAME V``):
#: the re-planning rule. The others are read once, at the start, and declared read-only.
LIVE = ('replan_distance', 'replan_period_s', 'tolerance')
#: What the parameters without a command-line option mean (the others: their option's help).
TUNABLES = {
    'pose_timeout_s': 'seconds to wait for a pose to plan from before using the demo start',
    'replan_distance': 're-plan when the drone is this far (m) off the plan',
    'replan_period_s': 'at most one re-plan per this many seconds',
    'linger_s': '--once: keep the latched plan up this long (s)',
    'lifecycle': 'a managed node: adapt on configure, plan and send on activate, stop '
                 'commanding on deactivate (a launch system or `ros2 lifecycle set` drives it)',
    'tolerance': 'waypoint thinning of the 0.1 m path (m)',
    'mavlink_timeout_s': "deadline (s) for the autopilot's first HEARTBEAT",
    'mavlink_exchange_s': 'deadline (s) of each whole mission or fence upload and command',
    'mavlink_takeoff': 'mission mode: a take-off to the first waypoint height first',
    'mavlink_speed': 'mission mode: ground speed asked of the autopilot (m/s; 0 = its own)',
    'mavlink_end': 'mission mode: land, rtl, loiter or none after the last waypoint',
    'mavlink_start': 'mission mode: arm and fly the mission once uploaded',
    'mavlink_rate_hz': 'setpoint rate (Hz)',
    'mavlink_set_origin': 'send the arena origin (SET_GPS_GLOBAL_ORIGIN) to an autopilot '
                          'that reports no GPS_GLOBAL_ORIGIN',
    'px4_pose': f'--px4: the pose from {" or ".join(POSE_SOURCES)} (VehicleOdometry or '
                'VehicleLocalPosition)',
    'px4_rate_hz': '--px4: setpoint rate (Hz), over 2',
    'arena_north': "the arena corner's north (m) about the vehicle's EKF origin (PX4 poses and "
                   'setpoints, MAVLink LOCAL_NED setpoints)',
    'arena_east': "the arena corner's east (m) about the vehicle's EKF origin",
    'arena_down': "the arena corner's down (m) about the vehicle's EKF origin",
    'local_frame': "frame_id of poses in the vehicle's local ENU about its EKF origin "
                   "(MAVROS's local_position/pose), placed by arena_* and origin_yaw; '' none",
    'n_headings': 'heading set of the lattice: 8 or 16',
}


def describe(name: str) -> str:
    """One line saying what parameter ``name`` is (its option's help, or TUNABLES')."""
    if name in TUNABLES:
        return TUNABLES[name]
    action = next((a for a in parser()._actions if a.dest == name), None)
    text = (action.help or '') if action is not None else name
    return ' '.join(text.replace('%%', '%').split())


def live_update(config: AdaptConfig, name: str, value) -> AdaptConfig:
    """``config`` with LIVE parameter ``name`` set to ``value``; AdaptError (one line) for a
    parameter that is read once or a value it refuses."""
    if name not in LIVE:
        raise AdaptError(f'adapt: {name} is read once, at the start (read-only)')
    return dataclasses.replace(config, **{name: coerce(name, value, getattr(config, name))})


def read_config(options: dict, param=None) -> AdaptConfig:
    """The AdaptConfig of the CLI ``options`` (``vars`` of parser().parse_args) and parameters.

    Each field is read as ``param(name, default) → value`` (the node declares it as a ROS
    parameter, so a params file or ``-p`` sets it; None: the default itself), coerced to the
    default's type; the default is the option's value where the command line gave one, else
    the field's. An option given on the command line wins over the parameter. ``start`` is
    read as the text 'X,Y' ('' for none). AdaptError (one line) for any bad value.
    """
    values = {}
    for field in dataclasses.fields(AdaptConfig):
        default = options.get(field.name, '' if field.name == 'start' else field.default)
        value = default if param is None else param(field.name, default)
        if field.name in options:   # the command line wins over a params file and -p
            value = default
        values[field.name] = coerce(field.name, value, default)
    values['start'] = parse_start(values['start'])
    return AdaptConfig(**values)


def parse_start(text: str) -> tuple[float, float] | None:
    """'X,Y' → (x, y); '' → None; AdaptError otherwise."""
    if text is None or str(text).strip() == '':
        return None
    parts = str(text).split(',')
    try:
        x, y = (float(v) for v in parts)
    except ValueError:
        raise AdaptError(f'adapt: --start must be X,Y in metres, got {text!r}') from None
    return check_start((x, y), '--start')


def coerce(name: str, value, default):
    """A ROS parameter's value in the type of its default (bool, int, float, str)."""
    kind = type(default)
    try:
        if kind is bool:
            if isinstance(value, str) and value.lower() in ('true', 'false'):
                return value.lower() == 'true'
            if not isinstance(value, bool):
                raise ValueError
            return value
        if kind is int:
            if isinstance(value, bool) or float(value) != int(float(value)):
                raise ValueError
            return int(float(value))
        if kind is float:
            if isinstance(value, bool):
                raise ValueError
            return float(value)
        return str(value)
    except (TypeError, ValueError):
        raise AdaptError(f'adapt: parameter {name} must be {kind.__name__}, '
                         f'got {value!r}') from None


# ----------------------------------------------------------------------------- CLI
class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line on stderr, exit 2 (argparse prints usage too)
        raise AdaptError(f'adapt: {message}')


def _in_range(name: str, cast, noun: str, hi, unit: str):
    """An argparse type: ``cast(text)`` in [0, hi], else one line (checked before ROS sees
    the number)."""
    def parse(text: str):
        try:
            value = cast(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f'{name} must be {noun}, got {text!r}') from None
        if not 0 <= value <= hi:                       # False for NaN too
            top = f'{hi:g}' if cast is float else f'{hi}'
            raise argparse.ArgumentTypeError(f'{name} must lie in [0, {top}]{unit}, '
                                             f'got {text}')
        return value
    return parse


_margin = _in_range('margin', float, 'metres', MAX_MARGIN, ' m')
_budget = _in_range('budget', int, 'a whole number', MAX_BUDGET, ' solver calls')
#: Seeds are 32-bit, as train's and fly's.
MAX_SEED = 2**32 - 1
_seed = _in_range('seed', int, 'a whole number', MAX_SEED, '')


def _origin_value(name: str):
    """An --origin-* option's type: a finite float (the range is GeoOrigin's check)."""
    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            value = math.nan
        if not math.isfinite(value):
            raise argparse.ArgumentTypeError(f'{name} must be a finite number, got {text!r}')
        return value
    return parse


_C = AdaptConfig
EPILOG = f'''\
example:
  adapt demo_bag --once --mavlink tcp:127.0.0.1:5760 --origin-lat 47.3977 \\
      --origin-lon 8.5456 --origin-alt 488 --ros-args \\
      --params-file install/micrl_planner/share/micrl_planner/config/adapt.yaml

ROS parameters: each option above is also a parameter of the node 'adapt' (dashes ->
underscores; --no-fence is fence:=false), and so are the tunables without an option:
  pose_timeout_s ({_C.pose_timeout_s:g} s)  replan_distance ({_C.replan_distance:g} m)  \
replan_period_s ({_C.replan_period_s:g} s)  linger_s ({_C.linger_s:g} s)
  tolerance ({_C.tolerance:g} m)  mavlink_timeout_s ({_C.mavlink_timeout_s:g} s)  \
mavlink_exchange_s ({_C.mavlink_exchange_s:g} s)
  mavlink_takeoff (true)  mavlink_speed ({_C.mavlink_speed:g} m/s)  mavlink_end \
({_C.mavlink_end}: land, rtl, loiter or none)  mavlink_start (false)
  mavlink_rate_hz ({_C.mavlink_rate_hz:g} Hz)  mavlink_set_origin (true)  \
n_headings ({_C.n_headings})
  px4_pose ({_C.px4_pose}: odometry or local_position)  px4_rate_hz ({_C.px4_rate_hz:g} Hz)
  arena_north, arena_east, arena_down (0 m: the EKF origin is the arena corner)
  local_frame ('': none; poses in it are the vehicle's local ENU, placed as above)
  lifecycle (false; true: a managed node, configured and activated by a launch system)
Set them with --ros-args -p NAME:=VALUE or --params-file (the shipped
share/micrl_planner/config/adapt.yaml lists them all); an option given on the command
line wins over the same parameter.

exit status: 0 a plan reaching the goal was published (and sent); 1 it does not reach the
goal or crosses the obstacle, or the autopilot failed; 2 bad input (one line on stderr).
'''


def parser() -> argparse.ArgumentParser:
    """The command line; an option not given is absent (AdaptConfig holds the defaults)."""
    c = AdaptConfig
    p = _Parser(prog='adapt', argument_default=argparse.SUPPRESS, epilog=EPILOG,
                formatter_class=argparse.RawDescriptionHelpFormatter,
                usage='%(prog)s BAG [options] [--ros-args ...]',
                description='Adapt a prior to one demonstration bag and publish the greedy '
                f'plan on\n{absolute(PATH_TOPIC)} (latched); with --mavlink, send it to an '
                'autopilot too.')
    p.add_argument('bag', nargs='?',
                   help='rosbag2 directory or .mcap file of one demonstration (or the '
                        "parameter bag: -p bag:=BAG, a launch file's parameters=)")
    p.add_argument('--prior', metavar='PATH',
                   help="prior checkpoint (default: the method's shipped prior)")
    p.add_argument('--bag-topic', metavar='TOPIC',
                   help="the bag's pose topic (PoseStamped or Odometry) where several qualify "
                        '(default: /drone/pose, else the one that qualifies)')
    p.add_argument('--method', choices=methods.names(),
                   help=f'adaptation method: {methods.describe()} (default: {c.method})')
    p.add_argument('--start', metavar='X,Y',
                   help='plan from here, metres in map (default: the latest '
                        f'{absolute(POSE_TOPIC)}, else the demonstration start)')
    p.add_argument('--mavlink', metavar='URL',
                   help='also send each plan to an autopilot: udpin:HOST:PORT, '
                        'udpout:HOST:PORT, tcp:HOST:PORT, tcpin:HOST:PORT or a serial '
                        'DEVICE[,BAUD] (default: none)')
    p.add_argument('--mavlink-mode', choices=MAVLINK_MODES,
                   help='mission: waypoints as a global-frame mission (with the fence); '
                        'setpoints: the 0.1 m path as SET_POSITION_TARGET_LOCAL_NED at '
                        f'mavlink_rate_hz (default: {c.mavlink_mode})')
    p.add_argument('--no-fence', dest='fence', action='store_false',
                   help='mission mode: do not upload the free arena as an inclusion fence '
                        '(default: upload it)')
    p.add_argument('--origin-lat', type=_origin_value('origin-lat'), metavar='DEG',
                   help="latitude of the arena's lower-left floor corner, WGS-84 "
                        f'(default: {c.origin_lat:g})')
    p.add_argument('--origin-lon', type=_origin_value('origin-lon'), metavar='DEG',
                   help=f'its longitude (default: {c.origin_lon:g})')
    p.add_argument('--origin-alt', type=_origin_value('origin-alt'), metavar='M',
                   help='altitude of the arena floor, metres AMSL = the home altitude '
                        f'(default: {c.origin_alt:g})')
    p.add_argument('--origin-yaw', type=_origin_value('origin-yaw'), metavar='DEG',
                   help="direction of the arena's x axis, degrees counter-clockwise from "
                        f'east (default: {c.origin_yaw:g}: x east, y north)')
    p.add_argument('--px4', action='store_true',
                   help='PX4 over uXRCE-DDS: plan from fmu/out/vehicle_odometry and stream each '
                        'plan as offboard setpoints on fmu/in/trajectory_setpoint (default: '
                        'the pose from drone/pose, no setpoints)')
    p.add_argument('--px4-offboard', action='store_true',
                   help='--px4: switch PX4 to offboard and arm it once the setpoints stream '
                        '(default: leave the mode and arming to the pilot)')
    p.add_argument('--once', action='store_true',
                   help='publish one plan, keep it latched linger_s, exit (default: keep '
                        f're-planning from {absolute(POSE_TOPIC)})')
    p.add_argument('--seed', type=_seed, metavar='N',
                   help=f'seed of the adaptation (default: {c.seed})')
    p.add_argument('--budget', type=_budget, metavar='N',
                   help="adaptation solver calls (default: the method's own; M-ICRL: the "
                        "learned steps of its prior, and more only where the prior stores a "
                        'refinement)')
    p.add_argument('--first-budget', type=_budget, metavar='N',
                   help='send a first plan after N solver calls, then go on adapting to '
                        '--budget and send the plan again where it changed (not with --once; '
                        'default: 0, one plan at --budget)')
    p.add_argument('--margin', type=_margin, metavar='M',
                   help='plan this many metres clear of what the learned cost marks and '
                        "of the walls (default: the method's validated margin, "
                        f'{c.method} {methods.get(c.method).margin:g} m; docs/method.md)')
    return p
