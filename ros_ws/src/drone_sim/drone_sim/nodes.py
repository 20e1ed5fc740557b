"""The one ``main`` idiom of every node of the stack (sim, record, adapt).

    return run_node('sim', SimNode, ros_args)

``rclpy.init`` with the program name and the ROS arguments; building the node may fail with
a ``drone_sim.errors.MicrlError`` (its ``exit_code``) or one of ``errors`` (exit 2), reported
as one line ``prog: message`` on stderr (``errors.report``); then spin until Ctrl-C or an
external shutdown, destroy the node, ``try_shutdown``. ``spin`` replaces ``rclpy.spin`` for
nodes that decide when they are done (``adapt --once``) and returns the exit code; a node
interrupted while its ``failed`` attribute is true exits 1. A ``MicrlError`` raised while
spinning (a callback's full disk under ``record``) or by ``destroy_node`` is reported the same
way, once, never as a traceback.
"""

from __future__ import annotations

from drone_sim.errors import MicrlError, report


def run_node(prog: str, factory, ros_args=None, errors=(ValueError,), spin=None) -> int:
    """Build ``factory()`` under a fresh rclpy context and spin it; returns the exit code."""
    import rclpy
    from rclpy.executors import ExternalShutdownException

    rclpy.init(args=None if ros_args is None else [prog, *ros_args])
    try:
        node = factory()
    except (MicrlError, *errors) as err:
        rclpy.try_shutdown()
        return report(prog, err)
    code, reported = 0, False
    try:
        code = spin(node) if spin is not None else rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        code = 1 if getattr(node, 'failed', False) else 0
    except MicrlError as err:
        code, reported = report(prog, err), True
    finally:
        try:
            node.destroy_node()
        except MicrlError as err:
            if not reported:
                code = report(prog, err)
        rclpy.try_shutdown()
    return int(code or 0)
