"""The arguments of launch/adapt.launch.py (the planner on a real vehicle) checked and turned
into what the `adapt` Node action takes.

    adapt_node_args(bag='demo', namespace='uav1', pose_topic='/mocap/uav1/pose',
                    sink='mavlink', mavlink='udpin:0.0.0.0:14550', params_file='adapt.yaml')
    -> AdaptNodeArgs(namespace='uav1', parameters=['adapt.yaml', {'bag': 'demo', ...}],
                     remappings=[('drone/pose', '/mocap/uav1/pose')])

Pure Python (no ROS, no launch), as drone_sim.launch_args: `ros2 launch` hands over
strings, and this is the one place that reads them. ``sink``: 'path' (only /planner/path),
'px4' (PX4 over uXRCE-DDS: the pose from fmu/out, setpoints to fmu/in) or 'mavlink'
(``mavlink`` is the autopilot's URL; ``mavlink_mode`` mission or setpoints). ``pose_topic``
remaps the node's drone/pose (a mocap driver's or MAVROS's pose; not with px4). The
parameters: the params file first, then the ones named here, which win. A bad value raises
drone_sim.launch_args.LaunchArgumentError, one line naming the argument.
"""

from __future__ import annotations

import dataclasses

from drone_sim.interfaces import POSE_TOPIC
from drone_sim.launch_args import LaunchArgumentError
from micrl_planner.cli.adapt_config import MAVLINK_MODES
from micrl_planner.learning import methods

SINK_CHOICES = ('path', 'px4', 'mavlink')


@dataclasses.dataclass(frozen=True)
class AdaptNodeArgs:
    """What launch_ros.actions.Node takes for `adapt`: namespace, parameters, remappings."""

    namespace: str
    parameters: list
    remappings: list[tuple[str, str]]


def _flag(name: str, text: str) -> bool:
    value = str(text).strip().lower()
    if value not in ('true', 'false'):
        raise LaunchArgumentError(f'{name}:={text!r}: expected true or false')
    return value == 'true'


def adapt_node_args(bag: str, namespace: str = '', pose_topic: str = '', sink: str = 'path',
                    mavlink: str = '', mavlink_mode: str = 'mission', params_file: str = '',
                    use_sim_time: str = 'false', method: str = 'micrl',
                    prior: str = '') -> AdaptNodeArgs:
    """The `adapt` Node's arguments for these launch arguments (module docstring)."""
    if not bag:
        raise LaunchArgumentError('bag:= is required (the demonstration bag)')
    if sink not in SINK_CHOICES:
        raise LaunchArgumentError(f'sink:={sink!r}: expected one of {", ".join(SINK_CHOICES)}')
    if method not in methods.names():
        raise LaunchArgumentError(f'method:={method!r}: expected one of '
                                  f'{", ".join(methods.names())}')
    if sink == 'mavlink' and not mavlink:
        raise LaunchArgumentError('sink:=mavlink needs mavlink:=URL (e.g. '
                                  'udpin:0.0.0.0:14550, tcp:127.0.0.1:5760)')
    if mavlink and sink != 'mavlink':
        raise LaunchArgumentError(f'mavlink:={mavlink!r} is only for sink:=mavlink')
    if mavlink_mode not in MAVLINK_MODES:
        raise LaunchArgumentError(f'mavlink_mode:={mavlink_mode!r}: expected one of '
                                  f'{", ".join(MAVLINK_MODES)}')
    if pose_topic and sink == 'px4':
        raise LaunchArgumentError("pose_topic:= is not for sink:=px4 (the pose is PX4's "
                                  'fmu/out/vehicle_odometry)')
    if namespace and not all(part.isidentifier() for part in namespace.strip('/').split('/')):
        raise LaunchArgumentError(f'namespace:={namespace!r}: expected a ROS name such as uav1')
    given = {'bag': bag, 'method': method, 'use_sim_time': _flag('use_sim_time', use_sim_time),
             'px4': sink == 'px4'}
    if prior:
        given['prior'] = prior
    if sink == 'mavlink':
        given.update(mavlink=mavlink, mavlink_mode=mavlink_mode)
    remappings = [(POSE_TOPIC, pose_topic)] if pose_topic else []
    return AdaptNodeArgs(namespace=namespace.strip('/'),
                         parameters=[*([params_file] if params_file else []), given],
                         remappings=remappings)


def ros_args(args: AdaptNodeArgs) -> list[str]:
    """The same as an `adapt` command line's ``--ros-args`` (what launch_ros passes), for
    running the executable without a launch install; the dict parameters as ``-p``."""
    out = ['--ros-args']
    if args.namespace:
        out += ['-r', f'__ns:=/{args.namespace}']
    for src, dst in args.remappings:
        out += ['-r', f'{src}:={dst}']
    for p in args.parameters:
        if isinstance(p, str):
            out += ['--params-file', p]
        else:
            out += [a for k, v in p.items()
                    for a in ('-p', f'{k}:={str(v).lower() if isinstance(v, bool) else v}')]
    return out
