"""The one ``main`` idiom of every node of the stack (sim, record, adapt).

    return run_node('sim', SimNode, ros_args)

``rclpy.init`` with the program name and the ROS arguments (arguments rclpy refuses, such as
a missing or malformed ``--params-file``, are one line and exit 2); building the node may fail
with a ``drone_sim.errors.MicrlError`` (its ``exit_code``) or one of ``errors`` (exit 2),
reported as one line ``prog: message`` on stderr (``errors.report``); then spin until Ctrl-C
or an external shutdown, destroy the node, ``try_shutdown``. ``spin`` replaces ``rclpy.spin``
for nodes that decide when they are done (``adapt --once``) and returns the exit code; a node
interrupted while its ``failed`` attribute is true exits 1. A ``MicrlError`` raised while
spinning (a callback's full disk under ``record``) or by ``destroy_node`` is reported the same
way, once, never as a traceback.

Signals: SIGINT or SIGTERM while the node is built (``adapt``'s adaptation, a bag being
opened) stop that work at once: one line, exit 130 or 143. While spinning, both end the spin
as rclpy's shutdown does (the node is destroyed, a recorder closes its bag) unless
``interrupt_callbacks``: then SIGTERM also interrupts a callback still running (``adapt``'s
uploads and streams), exit 143.
"""

from __future__ import annotations

import signal

from drone_sim.errors import MicrlError, Terminated, report

#: The largest --params-file read (bytes); the shipped ones are under 4 kB.
MAX_PARAMS_FILE = 1 << 20


def check_params_files(ros_args) -> None:
    """MicrlError (one line) for a ``--params-file`` that is missing, not a regular file,
    over MAX_PARAMS_FILE, or not a YAML mapping, before rcl reads it (rcl would print its own
    log lines and raise)."""
    import yaml

    from drone_sim.files import InputFileError, read_regular

    args = list(ros_args)
    for flag, path in zip(args, args[1:], strict=False):
        if flag != '--params-file':
            continue
        try:
            text = read_regular(path, MAX_PARAMS_FILE)
        except InputFileError as err:
            raise MicrlError(f'--params-file {path}: {err}') from None
        try:
            doc = yaml.safe_load(text)
        except (yaml.YAMLError, RecursionError) as err:
            first = (str(err).splitlines() or [type(err).__name__])[0]
            raise MicrlError(f'--params-file {path}: not YAML ({first})') from None
        if not isinstance(doc, dict):
            raise MicrlError(f'--params-file {path}: not a YAML mapping of node names to '
                             'ros__parameters')


class _OnTerm:
    """The Python SIGTERM handler: raises Terminated while ``interrupting``; otherwise does
    nothing, rclpy's handler (which runs first) having ended the spin. It is installed once,
    before rclpy.init: replacing it later would replace rclpy's too."""

    interrupting = True

    def __call__(self, signum, frame):
        if self.interrupting:
            raise Terminated


def run_node(prog: str, factory, ros_args=None, errors=(ValueError,), spin=None,
             interrupt_callbacks: bool = False) -> int:
    """Build ``factory()`` under a fresh rclpy context and spin it; returns the exit code."""
    import rclpy
    from rclpy.executors import ExternalShutdownException

    # Installed before rclpy.init, rclpy's own SIGTERM handler (which shuts the context down
    # and wakes the executor) calls this one after it: work in Python is interrupted too.
    try:
        check_params_files(ros_args or ())
    except MicrlError as err:
        return report(prog, err)
    on_term = _OnTerm()
    old = signal.signal(signal.SIGTERM, on_term)
    try:
        try:
            rclpy.init(args=None if ros_args is None else [prog, *ros_args])
        except RuntimeError as err:   # rclpy's RCLError: --ros-args it cannot use
            return report(prog, f'--ros-args: {err}', 2)
        return _build_and_spin(prog, factory, errors, spin, on_term, interrupt_callbacks,
                               ExternalShutdownException)
    finally:
        signal.signal(signal.SIGTERM, old)


def _build_and_spin(prog, factory, errors, spin, on_term, interrupt_callbacks,
                    external) -> int:
    import rclpy

    try:
        node = factory()
    except (MicrlError, *errors) as err:
        rclpy.try_shutdown()
        return report(prog, err)
    except (KeyboardInterrupt, Terminated) as err:
        rclpy.try_shutdown()
        name = 'SIGTERM' if isinstance(err, Terminated) else 'SIGINT'
        return report(prog, f'interrupted by {name} before the node was ready',
                      143 if isinstance(err, Terminated) else 130)
    on_term.interrupting = interrupt_callbacks
    code, reported = 0, False
    try:
        code = spin(node) if spin is not None else rclpy.spin(node)
    except (KeyboardInterrupt, external):
        code = 1 if getattr(node, 'failed', False) else 0
    except Terminated:
        code = 143
    except MicrlError as err:
        code, reported = report(prog, err), True
    except RuntimeError:
        # rcl's "context is not valid" when a signal's shutdown lands inside rcl_wait: the
        # same external shutdown, reached by another path
        if rclpy.ok():
            raise
        code = 1 if getattr(node, 'failed', False) else 0
    finally:
        try:
            node.destroy_node()
        except MicrlError as err:
            if not reported:
                code = report(prog, err)
        rclpy.try_shutdown()
    return int(code or 0)
