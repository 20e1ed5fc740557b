"""The one ``main`` idiom of every node of the stack (sim, record, adapt).

    return run_node('sim', SimNode, ros_args)

``rclpy.init`` with the program name and the ROS arguments; building the node may fail with
one of ``errors`` (bad parameters: one line ``prog: message`` on stderr, exit 2); then spin
until Ctrl-C or an external shutdown, destroy the node, ``try_shutdown``. ``spin`` replaces
``rclpy.spin`` for nodes that decide when they are done (``adapt --once``); it returns the
exit code.
"""

from __future__ import annotations

import sys


def run_node(prog: str, factory, ros_args=None, errors: tuple = (ValueError,),
             spin=None) -> int:
    """Build ``factory()`` under a fresh rclpy context and spin it; returns the exit code."""
    import rclpy
    from rclpy.executors import ExternalShutdownException

    rclpy.init(args=None if ros_args is None else [prog, *ros_args])
    try:
        node = factory()
    except errors as err:
        print(f'{prog}: {err}', file=sys.stderr)
        rclpy.try_shutdown()
        return 2
    code = 0
    try:
        code = spin(node) if spin is not None else rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return int(code or 0)
