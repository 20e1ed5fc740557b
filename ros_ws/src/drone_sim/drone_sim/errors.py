"""The one error base class of the stack, and how a command reports one.

Every error that a command turns into its one-line message and exit code derives from
``MicrlError``: bad input (a layout, a bag, a manifest, a dataset, a checkpoint, an option:
exit 2) and a peer that does not answer (a MAVLink autopilot, a plan sink: exit 1). A
command's ``main`` catches ``MicrlError`` and returns ``report(prog, err)``; ``micrl <cmd>``
and ``drone_sim.nodes.run_node`` do so for every command, so none ends in a traceback.
"""

from __future__ import annotations

import sys


class MicrlError(Exception):
    """An error a command reports as one line on stderr and exits with ``exit_code``."""

    exit_code = 2


def report(prog: str, err: BaseException, code: int | None = None) -> int:
    """Print ``prog: message`` (the first line; no second prefix) to stderr; return the exit
    code (``code``, else the error's ``exit_code``, else 2)."""
    text = (str(err).splitlines() or [type(err).__name__])[0]
    print(text if text.startswith(f'{prog}: ') else f'{prog}: {text}', file=sys.stderr)
    return int(code if code is not None else getattr(err, 'exit_code', 2))


class OutputError(MicrlError):
    """An output path a command cannot write; raised before the command's work starts."""


def check_output(path, what: str = '--out', directory: bool = False):
    """``path`` as a pathlib.Path if a command can create or replace it there, else
    OutputError (one line): a directory where a file goes (or a file where a folder goes),
    a parent that is a file, or a folder it may not write in. Creates nothing."""
    import os
    import pathlib

    p = pathlib.Path(path)
    if p.exists() and p.is_dir() != directory:
        raise OutputError(f'{what} {p}: is a {"file" if directory else "directory"}, '
                          f'expected a {"folder" if directory else "file"}')
    if p.exists() and not os.access(p, os.W_OK):
        raise OutputError(f'{what} {p}: not writable')
    parent = p.absolute().parent
    while not parent.exists():
        parent = parent.parent
    if not parent.is_dir():
        raise OutputError(f'{what} {p}: {parent} is a file, not a folder')
    if not p.exists() and not os.access(parent, os.W_OK | os.X_OK):
        raise OutputError(f'{what} {p}: cannot write in {parent}')
    return p


class Terminated(BaseException):
    """SIGTERM, raised in the main thread by the handler ``exit_130_on_interrupt`` and
    ``drone_sim.nodes.run_node`` install."""


def raise_terminated(signum, frame):
    """A SIGTERM handler: raise Terminated."""
    raise Terminated


def exit_130_on_interrupt(run, message: str) -> int:
    """``run()``'s exit status; Ctrl-C (KeyboardInterrupt) instead prints ``message`` (one
    line) on stderr and gives 130, the shell's status for SIGINT; SIGTERM (what ``timeout``,
    systemd and ``docker stop`` send) alike, with 143. ``run`` may install handlers of its
    own for a while (train's loop saves first)."""
    import signal
    import threading

    main = threading.current_thread() is threading.main_thread()
    old = signal.signal(signal.SIGTERM, raise_terminated) if main else None
    try:
        return run()
    except KeyboardInterrupt:
        print(message, file=sys.stderr)
        return 130
    except Terminated:
        print(message, file=sys.stderr)
        return 143
    finally:
        if main:
            signal.signal(signal.SIGTERM, old)


def lock_output(path, prog: str) -> int:
    """An exclusive lock on the output file ``path`` for one run of ``prog`` (held on the
    returned descriptor until it is closed or the process ends), on ``.NAME.lock`` beside it
    (its folder made); OutputError (one line) when another run holds it."""
    import pathlib

    from drone_sim.files import try_lock

    p = pathlib.Path(path)
    lock = p.parent / f'.{p.name}.lock'
    try:
        p.parent.mkdir(parents=True, exist_ok=True)
        fd = try_lock(lock)
    except OSError as err:
        raise OutputError(f'{p}: cannot open the lock {lock} ({err.strerror})') from None
    if fd is None:
        raise OutputError(f'{p}: another {prog} is writing it (lock {lock})')
    return fd

