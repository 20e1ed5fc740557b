"""`adapt`: one demonstration bag + a prior → adapted reward/cost → waypoints to sim or MAVLink.

    adapt BAG [--prior PATH] [--method micrl|icrl|icrl-pre|meta-irl] [--start X,Y]
              [--mavlink URL] [--mavlink-mode mission|setpoints] [--no-fence]
              [--origin-lat DEG] [--origin-lon DEG] [--origin-alt M] [--origin-yaw DEG]
              [--once] [--seed N] [--budget N] [--margin M]
              [--ros-args --params-file share/micrl_planner/config/adapt.yaml -p NAME:=VALUE]

The node 'adapt' (micrl_planner.adapt_node.AdaptNode) loads the bag (demo_recorder.loader),
adapts the method's prior (the shipped one unless ``--prior``) to that one demonstration
(micrl_planner.methods.adapt), follows the adapted policy's argmax from a start
(micrl_planner.path.greedy_path), logs the thinned waypoints and hands each plan to its plan
sinks (micrl_planner.sinks): always nav_msgs/Path on /planner/path (frame ``map``,
TRANSIENT_LOCAL depth 1, so a late subscriber such as the sim still gets it) and, with
``--mavlink``, an autopilot (micrl_planner.mavlink: UDP, TCP or serial). Topic names are
relative (drone_sim.interfaces): under ``--ros-args -r __ns:=/uav1`` the node reads
/uav1/drone/pose and publishes /uav1/planner/path. /drone/pose is read best effort, and a
pose in another frame than ``map`` is ignored with a warning (micrl_planner.adapt_node).
This module imports without rclpy (``main`` loads it): the config, its parsing, the plan,
the console script.

Start of the plan, first that applies: ``--start X,Y``; the latest /drone/pose if one
arrives within ``pose_timeout_s`` (default 2 s); the demonstration's first state. From
``--start`` or a pose the plan flies at ARENA.altitude (the paper fixes z; a real drone's
pose on the pad has z ≈ 0).

Goal region that stops the greedy path (the rule of micrl_planner.data.goal_box_of): the
layout's goal square when the bag has /arena/markers; for a bag of poses only (a real
flight) the goal-sized square centred one step past the demonstration's last state.

Without ``--once`` the node keeps spinning and re-plans from the drone's pose when a
/drone/pose arrives more than ``replan_distance`` (default 0.5 m) from the planned path,
at most once per ``replan_period_s`` (default 1 s), unless the drone is in the goal.
With ``--once`` it publishes one plan, keeps it latched for ``linger_s`` (subscribers still
being discovered take it then) and until the matched subscribers acknowledged it (and a
setpoint stream ended), and exits.

Parameters: every field of the frozen AdaptConfig is a ROS parameter of the node, read
once at its start (``read_config``), first that applies: the CLI option of the same name
(dashes → underscores; ``start`` is the string 'X,Y'), the parameter (``--ros-args
--params-file FILE`` or ``-p name:=value``), AdaptConfig's default. So the shipped
``share/micrl_planner/config/adapt.yaml`` (every parameter at its default, each explained)
can be copied and edited without cancelling an option typed on the command line. Besides
the options: pose_timeout_s (2.0), replan_distance (0.5 m), replan_period_s (1.0),
linger_s (2.0), tolerance (0.05 m, the waypoint thinning of path.thin), mavlink_timeout_s
(5.0, the HEARTBEAT deadline), mavlink_rate_hz (10.0) and n_headings (8).

Geodetic origin (``--origin-lat/-lon/-alt/-yaw``, micrl_planner.mavlink.GeoOrigin): where
the arena's lower-left floor corner is (WGS-84 degrees, metres AMSL) and the direction of its
x axis (degrees counter-clockwise from east); missions go out in
MAV_FRAME_GLOBAL_RELATIVE_ALT_INT from there, the free arena as an inclusion fence before
them (``--no-fence``: without). Defaults: ArduPilot SITL's home 47.3977, 8.5456, 488 m,
yaw 0 (x east, y north). Setpoints stay in MAV_FRAME_LOCAL_NED (rotated by the yaw).

With ``--mavlink`` the autopilot must answer with a HEARTBEAT before adaptation starts (a
silent one is reported at once); each plan is then uploaded as a mission (or streamed as
setpoints along the 0.1 m path at ``mavlink_rate_hz``, default 10 Hz = 1 m/s,
``--mavlink-mode setpoints``).

When the bag holds the layout (/arena/markers), the start must keep the hull clear of its
obstacle (exit 2 otherwise), and a plan whose hull would touch the obstacle anywhere along
its 0.1 m path is refused: logged as an error and sent to no sink (exit 1 with ``--once``).

Exit status: 0 a plan reaching the goal region was published (and sent over MAVLink when
asked); 1 the plan does not reach the goal region or crosses the known obstacle, or a sink
failed (the MAVLink exchange); 2 bad input (missing, corrupt or pose-less bag, NaN poses, a
start outside the arena or in the known obstacle, a foreign, pickled or damaged checkpoint,
bad options), always as one line on stderr, never a traceback.

(Over ~300 lines, on purpose: the frozen config with every check of its values, the command
line and the plan core that ``evaluate``'s closed loop shares; the node is ``adapt_node``,
the outputs ``sinks``.)
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
import warnings

import numpy as np

from drone_sim.arena import (
    ARENA,
    DEFAULT_N_HEADINGS,
    SUPPORTED_N_HEADINGS,
    headings,
    obstacle_clearance,
)
from drone_sim.cli import split_ros_args
from drone_sim.env import segment_distances
from drone_sim.errors import MicrlError
from drone_sim.interfaces import PATH_TOPIC, POSE_TOPIC, absolute
from micrl_planner import MAX_BUDGET, MAX_MARGIN, methods
from micrl_planner.mavlink import GeoOrigin

MAVLINK_MODES = ('mission', 'setpoints')


class AdaptError(MicrlError):
    """Bad input to `adapt`; str() is one line naming the file or option and the problem."""


# ----------------------------------------------------------------------------- pure core
@dataclasses.dataclass(frozen=True)
class ReplanRule:
    """When the node (and ``evaluate``'s closed loop) plans anew (``replan_due``): off the
    plan by more than ``distance`` (m), at most once per ``period_s``; plans are thinned to
    waypoints within ``tolerance`` (m)."""

    distance: float = 0.5
    period_s: float = 1.0
    tolerance: float = 0.05


@dataclasses.dataclass(frozen=True)
class AdaptConfig:
    """The node's parameters as plain data (see the module docstring); the defaults are here.

    bag: '' is refused; start: (x, y) or None; prior: '' for the method's shipped prior;
    mavlink: '' for none; budget: solver calls allowed for adaptation, 0 for the method's
    default; margin: metres by which the plan grows the learned cost and the walls
    (``prior.plan_margin``), −1 for the method's validated one; mavlink_timeout_s /
    mavlink_rate_hz: 0 for MavlinkConfig's defaults.
    """

    bag: str = ''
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
    mavlink_timeout_s: float = 5.0
    mavlink_rate_hz: float = 10.0
    once: bool = False
    pose_timeout_s: float = 2.0
    replan_distance: float = ReplanRule.distance     # the defaults are ReplanRule's
    replan_period_s: float = ReplanRule.period_s
    linger_s: float = 2.0
    tolerance: float = ReplanRule.tolerance
    seed: int = 0
    budget: int = 0
    margin: float = -1.0
    n_headings: int = DEFAULT_N_HEADINGS

    def __post_init__(self):
        if not self.bag:
            raise AdaptError('adapt: no bag given (usage: adapt BAG [options])')
        try:
            methods.get(self.method)
        except ValueError as err:
            raise AdaptError(f'adapt: {err}') from None
        if self.mavlink_mode not in MAVLINK_MODES:
            raise AdaptError(f'adapt: mavlink_mode must be one of {MAVLINK_MODES}')
        if self.n_headings not in SUPPORTED_N_HEADINGS:
            raise AdaptError(f'adapt: n_headings must be one of {SUPPORTED_N_HEADINGS}')
        for name in ('pose_timeout_s', 'replan_distance', 'replan_period_s', 'linger_s',
                     'tolerance', 'mavlink_timeout_s', 'mavlink_rate_hz'):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v >= 0):
                raise AdaptError(f'adapt: {name} must be a finite number ≥ 0, got {v!r}')
        if not 0 <= self.budget <= MAX_BUDGET:
            raise AdaptError(f'adapt: budget must lie in [0, {MAX_BUDGET}] solver calls, '
                             f'got {self.budget}')
        if not (self.margin == -1.0 or 0.0 <= self.margin <= MAX_MARGIN):   # NaN too
            raise AdaptError(f"adapt: margin must be -1 (the method's) or lie in "
                             f'[0, {MAX_MARGIN:g}] m, got {self.margin!r}')
        if self.start is not None:
            check_start(self.start, '--start')
        from micrl_planner.mavlink import MavlinkError

        try:
            self.origin()
        except MavlinkError as err:
            raise AdaptError(f'adapt: --{err}'.replace('origin: ', 'origin-', 1)) from None
        if self.mavlink:
            try:
                self.mavlink_config()
            except MavlinkError as err:
                raise AdaptError(f'adapt: --mavlink {err}') from None

    def origin(self):
        """The micrl_planner.mavlink.GeoOrigin of the origin_* fields."""
        return GeoOrigin(lat=self.origin_lat, lon=self.origin_lon, alt=self.origin_alt,
                         yaw=self.origin_yaw)

    def replan_rule(self) -> ReplanRule:
        """The ReplanRule of the replan_* fields and ``tolerance``."""
        return ReplanRule(distance=self.replan_distance, period_s=self.replan_period_s,
                          tolerance=self.tolerance)

    def mavlink_config(self):
        """The micrl_planner.mavlink.MavlinkConfig of ``mavlink`` (origin, fence, deadline)."""
        from micrl_planner.mavlink import MavlinkConfig

        return MavlinkConfig(
            url=self.mavlink, origin=self.origin(), fence=self.fence,
            heartbeat_timeout_s=self.mavlink_timeout_s or MavlinkConfig.heartbeat_timeout_s,
            setpoint_rate_hz=self.mavlink_rate_hz or MavlinkConfig.setpoint_rate_hz)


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


def check_start(xy, what: str) -> tuple[float, float]:
    """(x, y) if the hull fits there without touching a wall, else AdaptError."""
    x, y = (float(v) for v in xy)
    x0, x1, y0, y1 = ARENA.free_bounds()
    if not (math.isfinite(x) and math.isfinite(y) and x0 <= x <= x1 and y0 <= y <= y1):
        raise AdaptError(f'adapt: {what} ({x:g}, {y:g}) is outside the free arena '
                         f'x ∈ [{x0:g}, {x1:g}], y ∈ [{y0:g}, {y1:g}]')
    return (x, y)


def check_clear_of(layout, xy, what: str) -> tuple[float, float]:
    """(x, y) if the hull there keeps clear of the layout's obstacle (None: no layout known),
    else AdaptError (one line)."""
    if layout is not None:
        if obstacle_clearance(layout, *xy) <= 0.0:
            x0, x1, y0, y1 = layout.obstacle_box()
            raise AdaptError(f'adapt: {what} ({xy[0]:g}, {xy[1]:g}) puts the hull into the '
                             f"bag's obstacle x ∈ [{x0:g}, {x1:g}], y ∈ [{y0:g}, {y1:g}]")
    return (float(xy[0]), float(xy[1]))


def first_contact(layout, path: np.ndarray, substeps: int = 5):
    """The first point (x, y) along ``path`` (T, ≥2), sampled ``substeps`` times per segment,
    where the hull touches the layout's obstacle; None when it keeps clear (or no layout)."""
    if layout is None or len(path) == 0:
        return None
    pts = np.asarray(path, dtype=float)[:, :2]
    u = np.linspace(0.0, 1.0, substeps, endpoint=False)
    dense = np.vstack([(a + u[:, None] * (b - a)) for a, b in zip(pts[:-1], pts[1:],
                                                                  strict=True)] + [pts[-1:]])
    for x, y in dense:
        if obstacle_clearance(layout, x, y) <= 0.0:
            return (float(x), float(y))
    return None


@dataclasses.dataclass(frozen=True)
class GoalRegion:
    """An axis-aligned goal square (x0, x1, y0, y1); has the ``in_goal`` greedy_path uses."""

    box: tuple[float, float, float, float]

    def goal_box(self) -> tuple[float, float, float, float]:
        return self.box

    def in_goal(self, x: float, y: float) -> bool:
        x0, x1, y0, y1 = self.box
        return x0 <= x <= x1 and y0 <= y <= y1


def goal_region(demo) -> GoalRegion | object:
    """The layout when the demo has one, else the markerless goal rule of data.goal_box_of."""
    if demo.layout is not None:
        return demo.layout
    from micrl_planner.data import goal_box_of

    return GoalRegion(tuple(float(v) for v in goal_box_of(demo)))


def load_demo(cfg: AdaptConfig):
    """The bag's Demonstration; AdaptError (one line) for every problem with the bag."""
    from demo_recorder.loader import BagError, load_demonstration

    try:
        return load_demonstration(cfg.bag, n_headings=cfg.n_headings)
    except BagError as err:
        raise AdaptError(f'adapt: {err}') from None
    except ValueError as err:  # Demonstration's own NaN / shape checks
        raise AdaptError(f'adapt: {cfg.bag}: {" ".join(str(err).split())}') from None


def load_prior(cfg: AdaptConfig):
    """The prior to adapt: ``cfg.prior`` if given, else the method's shipped one (or None).

    AdaptError (one line) for a missing, foreign, pickled or mismatched checkpoint, a prior
    trained by another method, or a prior given to a method that adapts from none ('icrl').
    """
    from micrl_planner.checkpoint import CheckpointError

    uses_prior = methods.get(cfg.method).uses_prior
    try:
        if not cfg.prior:
            return methods.load_default_prior(cfg.method) if uses_prior else None
        if not uses_prior:
            raise AdaptError(f'adapt: {cfg.prior}: method {cfg.method} learns from no prior '
                             f'(methods that adapt one: '
                             f'{", ".join(methods.names(uses_prior=True))})')
        with warnings.catch_warnings():  # torch warns on foreign pickles before refusing
            warnings.simplefilter('ignore')
            prior = methods.Prior.load(cfg.prior, n_headings=cfg.n_headings)
    except CheckpointError as err:
        raise AdaptError(f'adapt: {" ".join(str(err).split())}') from None
    if prior.method != cfg.method:
        raise AdaptError(f'adapt: {cfg.prior}: prior trained for {prior.method}, not {cfg.method} '
                         f'(use --method {prior.method})')
    return prior


@dataclasses.dataclass(frozen=True)
class Plan:
    """One greedy plan: path (T + 1, 3) of 0.1 m steps, waypoints (K, 3), reached: goal
    entered; contact: the first (x, y) where the hull would touch the known obstacle (such a
    plan is never sent), or None."""

    path: np.ndarray
    waypoints: np.ndarray
    reached: bool
    contact: tuple[float, float] | None = None

    @property
    def flyable(self) -> bool:
        return self.reached and self.contact is None


def make_plan(policy, start_xyz, goal, n_headings: int, tolerance: float,
              layout=None) -> Plan:
    """The greedy path of ``policy`` from start_xyz (3,) to the goal region, thinned, checked
    against the obstacle of ``layout`` when one is known."""
    from micrl_planner.path import greedy_path, thin

    g = greedy_path(policy, np.asarray(start_xyz, dtype=float), goal, n_headings)
    path = settle_in_goal(g.path, goal.goal_box(), n_headings) if g.reached else g.path
    return Plan(path=path, waypoints=thin(path, tolerance), reached=bool(g.reached),
                contact=first_contact(layout, path))


def settle_in_goal(path: np.ndarray, box, n_headings: int, inset: float = ARENA.step,
                   max_steps: int = 3) -> np.ndarray:
    """A path (T + 1, 3) that reached the goal square ``box`` (x0, x1, y0, y1), continued in
    0.1 m steps of the heading set (each the one deepest into the square) until its end lies
    ``inset`` m inside. The greedy path stops at its first lattice point in the goal, which
    may lie on the square's edge, where a vehicle that stops within its acceptance radius of
    the last waypoint (a follower's half step, an autopilot's radius, a controller's settling
    error) can come to rest outside it."""
    x0, x1, y0, y1 = box

    def depth(p):
        return min(p[0] - x0, x1 - p[0], p[1] - y0, y1 - p[1])

    moves = ARENA.step * headings(n_headings)
    out = [np.asarray(p, dtype=float) for p in path]
    for _ in range(max_steps):
        if depth(out[-1]) >= inset - 1e-9:
            break
        out.append(out[-1] + max(moves, key=lambda m: depth(out[-1] + m)))
    return np.array(out)


def distance_to_path(xy, path: np.ndarray) -> float:
    """Horizontal distance (m) from point xy (2,) to the polyline path (T, ≥2)."""
    return float(np.min(segment_distances(xy, path)))


def replan_due(pose, plan: Plan | None, goal, since_s: float, rule: ReplanRule) -> float | None:
    """The re-plan rule, the node's and ``evaluate``'s closed-loop flights' alike: how far
    (m) the pose (≥2,) is off the plan when a new plan is due, else None. Due when the drone
    is outside the goal, ``rule.period_s`` has passed since the last plan, and it is more
    than ``rule.distance`` off the plan's path (inf: no plan yet)."""
    if goal.in_goal(pose[0], pose[1]) or since_s < rule.period_s:
        return None
    off = math.inf if plan is None else distance_to_path(pose, plan.path)
    return off if off > rule.distance else None


def format_waypoints(wps: np.ndarray) -> str:
    return ' '.join(f'({w[0]:.2f}, {w[1]:.2f}, {w[2]:.2f})' for w in wps)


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
            raise argparse.ArgumentTypeError(f'{name} must lie in [0, {hi:g}]{unit}, '
                                             f'got {text}')
        return value
    return parse


_margin = _in_range('margin', float, 'metres', MAX_MARGIN, ' m')
_budget = _in_range('budget', int, 'a whole number', MAX_BUDGET, ' solver calls')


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
mavlink_rate_hz ({_C.mavlink_rate_hz:g} Hz)  n_headings ({_C.n_headings})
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
    p.add_argument('bag', help='rosbag2 directory or .mcap file of one demonstration')
    p.add_argument('--prior', metavar='PATH',
                   help="prior checkpoint (default: the method's shipped prior)")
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
    p.add_argument('--once', action='store_true',
                   help='publish one plan, keep it latched linger_s, exit (default: keep '
                        f're-planning from {absolute(POSE_TOPIC)})')
    p.add_argument('--seed', type=int, metavar='N',
                   help=f'seed of the adaptation (default: {c.seed})')
    p.add_argument('--budget', type=_budget, metavar='N',
                   help="adaptation solver calls (default: the method's own; M-ICRL: the "
                        "learned steps of its prior, and more only where the prior stores a "
                        'refinement)')
    p.add_argument('--margin', type=_margin, metavar='M',
                   help='plan this many metres clear of what the learned cost marks and '
                        "of the walls (default: the method's validated margin, "
                        f'{c.method} {methods.get(c.method).margin:g} m; README)')
    return p


def main(argv=None) -> int:
    """Console script; ``argv``: the arguments after the command (``micrl adapt`` passes them).

    The options are parsed (and ``--help`` answered) before rclpy or torch is imported.
    """
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        own, ros_args = split_ros_args(argv)
        options = vars(parser().parse_args(own))
        parse_start(options.get('start', ''))
    except AdaptError as err:
        print(err, file=sys.stderr)
        return 2
    import logging

    import rclpy

    from drone_sim.nodes import run_node
    from micrl_planner.adapt_node import AdaptNode

    logging.basicConfig(level=logging.WARNING)

    def start():
        node = AdaptNode(options)
        try:
            node.prepare()
            node.first_plan = node.replan(*node.first_start())
        except BaseException:
            node.destroy_node()
            raise
        return node

    def spin(node) -> int:
        if node.config.once:
            node.linger()
            return 0 if node.first_plan.flyable and not node.failed else 1
        rclpy.spin(node)
        return 1 if node.failed else 0

    # a bad input (AdaptError): exit 2; a sink that cannot open (a silent autopilot): exit 1
    return run_node('adapt', start, ros_args, errors=(), spin=spin)


if __name__ == '__main__':
    sys.exit(main())
