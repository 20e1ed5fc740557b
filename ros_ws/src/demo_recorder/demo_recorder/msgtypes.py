"""Message types outside rosbags' Jazzy store (px4_msgs, a lab's own), learnt from the
``.msg`` files their package installed, so the recorder writes them with their schema.

A ROS 2 message package installs ``share/<pkg>/msg/<Name>.msg`` (rosidl does), found through
the ament index (``AMENT_PREFIX_PATH``). ``learn('px4_msgs/msg/VehicleOdometry')`` reads that
file and the files of every type it nests that the store lacks, and registers them in
demo_recorder.bag.typestore(); rosbags then writes the ``ros2msg`` schema and computes the
RIHS01 hash as rosidl does. Nothing is guessed: a type whose file is not installed stays
unknown, and ``learn`` says which file it looked for.
"""

from __future__ import annotations

from pathlib import Path

from rosbags.typesys import TypesysError, get_types_from_msg
from rosbags.typesys.base import Nodetype

from demo_recorder.bag import typestore


def _nested(fields) -> set[str]:
    """The message type names a type's fields refer to (also inside arrays, sequences)."""
    out = set()
    for _, (kind, detail) in fields:
        if kind in (Nodetype.ARRAY, Nodetype.SEQUENCE):
            kind, detail = detail[0]
        if kind == Nodetype.NAME:
            out.add(detail)
    return out


def _msg_file(msgtype: str) -> Path:
    """Where ``pkg/msg/Name`` keeps its definition; LookupError (one line) when nowhere."""
    from ament_index_python.packages import (
        PackageNotFoundError,
        get_package_share_directory,
    )

    pkg, kind, name = msgtype.split('/')
    try:
        path = Path(get_package_share_directory(pkg)) / kind / f'{name}.msg'
    except PackageNotFoundError:
        raise LookupError(f'package {pkg} is not in the ament index (AMENT_PREFIX_PATH)') from None
    if not path.is_file():
        raise LookupError(f'{path} is not installed')
    return path


def learn(msgtype: str) -> str | None:
    """Make ``msgtype`` known to the bag writer (module docstring): None when it is (or
    already was), else one line saying why not."""
    store = typestore()
    if msgtype in store.fielddefs:
        return None
    if msgtype.count('/') != 2 or msgtype.split('/')[1] != 'msg':
        return f'{msgtype} is not a message type (pkg/msg/Name)'
    found, todo = {}, [msgtype]
    while todo:
        name = todo.pop()
        if name in found or name in store.fielddefs:
            continue
        try:
            types = get_types_from_msg(_msg_file(name).read_text(), name)
        except (LookupError, OSError, TypesysError, ValueError) as err:
            return f'{msgtype}: {err}'
        found.update(types)
        todo += [n for _, fields in types.values() for n in _nested(fields)]
    store.register(found)
    return None
