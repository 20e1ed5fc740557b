"""`sim`'s command line: ``--help`` and ROS arguments, parsed before rclpy is imported.

    sim [--ros-args -p mode:=dynamic -r __ns:=/uav1 ...]

The sim is configured by ROS parameters (``PARAMETERS``: name -> default, meaning), given
after ``--ros-args`` (``-p name:=value``, ``--params-file config/sim.yaml``); each
``--ros-args … [--]`` section goes to rclpy unchanged (``drone_sim.cli.split_ros_args``).
Outside them the sim takes no argument but ``-h``: any other is refused with one line and
exit 2, and never starts the node.
"""

from __future__ import annotations

import sys

from drone_sim import interfaces as it
from drone_sim.arena import DEFAULT_N_HEADINGS
from drone_sim.cli import Parser, split_ros_args

_NAN = float('nan')
#: The node's parameters: name -> (default, meaning). NaN = not given.
PARAMETERS = {
    'goal_x': (_NAN, 'goal centre x (m); with goal_y, obstacle_x, obstacle_y, else sampled'),
    'goal_y': (_NAN, 'goal centre y (m)'),
    'obstacle_x': (_NAN, "obstacle's lower-left corner x (m)"),
    'obstacle_y': (_NAN, "obstacle's lower-left corner y (m)"),
    'layout_seed': (0, 'seed of the sampled layout when the goal is not given'),
    'start_x': (_NAN, 'start x (m); with start_y, else drawn from the start distribution'),
    'start_y': (_NAN, 'start y (m)'),
    'mode': ('kinematic', 'kinematic (exact 0.1 m moves) or dynamic (PyBullet physics)'),
    'rate': (20.0, 'pose timer and path-following steps (Hz, >= 20)'),
    'gust_prob': (0.0, 'chance per step of a lateral gust (0.1-0.3 m push), in [0, 1]'),
    'seed': (0, 'seed of the starts and the gusts (episode k: seeds.node_episode_seed)'),
    'n_headings': (DEFAULT_N_HEADINGS, 'size of the heading set (8 or 16)'),
}


def parser() -> Parser:
    width = max(map(len, PARAMETERS))
    rows = '\n'.join(f'  {name:<{width}}  {meaning} (default: {default})'
                     for name, (default, meaning) in PARAMETERS.items())
    return Parser('sim', 'The M-ICRL arena and the drone as a ROS 2 node: publishes '
                  f'{it.POSE_TOPIC}, {it.ODOM_TOPIC}, {it.TF_TOPIC},\n{it.MARKERS_TOPIC}, '
                  f'{it.EVENT_TOPIC}; follows {it.HEADING_TOPIC} and {it.PATH_TOPIC}.',
                  usage='%(prog)s [-h] [--ros-args ...]',
                  epilog=f'ROS parameters (--ros-args -p NAME:=VALUE):\n{rows}\n\n',
                  example='sim --ros-args -p mode:=dynamic -p gust_prob:=0.2 '
                          '-r __ns:=/uav1')


def main(args=None) -> int:
    """Console script; ``args`` (from ``micrl sim``) are the arguments after the command."""
    own, ros_args = split_ros_args(list(sys.argv[1:] if args is None else args))
    parser().parse_args(own)
    from drone_sim.sim_node import run

    return run(ros_args)


if __name__ == '__main__':
    sys.exit(main())
