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
