"""The one ``main`` idiom of every node of the stack (sim, record, adapt).

    return run_node('sim', SimNode, ros_args)

``rclpy.init`` with the program name and the ROS arguments; building the node may fail with
one of ``errors`` (a tuple: exit 2; or {exception type: exit code}), reported as one line
``prog: message`` on stderr; then spin until Ctrl-C or an external shutdown, destroy the
node, ``try_shutdown``. ``spin`` replaces ``rclpy.spin`` for nodes that decide when they are
done (``adapt --once``) and returns the exit code; a node interrupted while its ``failed``
attribute is true exits 1.
"""

from __future__ import annotations

import sys


def run_node(prog: str, factory, ros_args=None, errors=(ValueError,), spin=None) -> int:
    """Build ``factory()`` under a fresh rclpy context and spin it; returns the exit code."""
    import rclpy
    from rclpy.executors import ExternalShutdownException

    codes = errors if isinstance(errors, dict) else {e: 2 for e in errors}
    rclpy.init(args=None if ros_args is None else [prog, *ros_args])
    try:
        node = factory()
    except tuple(codes) as err:
        text = str(err)
        print(text if text.startswith(f'{prog}: ') else f'{prog}: {text}', file=sys.stderr)
        rclpy.try_shutdown()
        return next(c for e, c in codes.items() if isinstance(err, e))
    code = 0
    try:
        code = spin(node) if spin is not None else rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        code = 1 if getattr(node, 'failed', False) else 0
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return int(code or 0)
