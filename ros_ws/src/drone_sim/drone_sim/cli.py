"""The argparse conventions of every command: defaults shown, one example, one-line errors.

    p = Parser('fly', 'The expert flies one layout.', example='fly --seed 3')

``--help`` prints the usage, every option with its help text and default, and the example;
a bad or unknown option is refused with one line ``prog: message`` on stderr and exit 2
(argparse's own usage block is left out). Stdlib only, so ``--help`` stays fast: a command
imports torch, rclpy, pybullet and the like after parsing.
"""

from __future__ import annotations

import argparse
import sys


class HelpFormatter(argparse.ArgumentDefaultsHelpFormatter,
                    argparse.RawDescriptionHelpFormatter):
    """Defaults after each option's help (unless it names its own, or there is none to
    show: None, False); description and epilog kept as written (wrap them by hand)."""

    def _get_help_string(self, action):
        if '(default' in (action.help or '') or action.default is None or action.default is False:
            return action.help
        return super()._get_help_string(action)


class Parser(argparse.ArgumentParser):
    """argparse.ArgumentParser with the stack's conventions (module docstring)."""

    def __init__(self, prog: str, description: str, example: str, **kwargs):
        super().__init__(prog=prog, description=description,
                         epilog=kwargs.pop('epilog', '') + f'example:\n  {example}',
                         formatter_class=HelpFormatter, **kwargs)

    def error(self, message):
        print(f'{self.prog}: {message}', file=sys.stderr)
        sys.exit(2)


def split_ros_args(argv) -> tuple[list[str], list[str]]:
    """(the command's own arguments, the ROS ones): each ``--ros-args … [--]`` section goes
    to the second list (rclpy.utilities.remove_ros_args without importing rclpy), which every
    node's ``main`` hands to ``drone_sim.nodes.run_node``."""
    own, ros, inside = [], [], False
    for arg in argv:
        if arg == '--ros-args':
            inside = True
            ros.append(arg)
        elif inside and arg == '--':
            inside = False
            ros.append(arg)
        elif inside:
            ros.append(arg)
        else:
            own.append(arg)
    return own, ros
