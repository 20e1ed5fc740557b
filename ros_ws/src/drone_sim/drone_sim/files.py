"""Writing an output whole or not at all, without following what someone planted beside it;
reading an input only when it is a regular file of bounded size.

    replace_atomically(path, data)   bytes or str → ``path``, via a new temporary file
    check_regular(path, limit)       InputFileError unless a regular file of ≤ limit bytes
    read_regular(path, limit)        its bytes, after check_regular
    try_lock(path)                   an exclusive lock on ``path``, or None if another holds it

The temporary file gets an unpredictable name in ``path``'s folder and is created with
O_CREAT | O_EXCL | O_NOFOLLOW (``tempfile.mkstemp``), so a file or symbolic link planted at a
predictable name (``path.tmp``) is never opened, followed or overwritten; it is renamed over
``path`` once complete (``os.replace``: atomic on one file system), and removed when writing
fails, leaving the previous ``path`` as it was.

An input that is a FIFO, a device (/dev/zero), a folder, or larger than its bound is refused
before it is opened: opening a FIFO blocks, and reading a device never ends. No ROS, no numpy.
"""

from __future__ import annotations

import os
import pathlib
import tempfile


class InputFileError(ValueError):
    """An input file refused before it is read; str() is one line without the path."""


def check_regular(path, limit: int) -> int:
    """The size of ``path`` (symbolic links followed); InputFileError unless it is a regular
    file of at most ``limit`` bytes."""
    import stat

    try:
        st = os.stat(path)
    except OSError as err:
        raise InputFileError(err.strerror or type(err).__name__) from None
    if not stat.S_ISREG(st.st_mode):
        raise InputFileError('not a regular file')
    if st.st_size > limit:
        raise InputFileError(f'{st.st_size} bytes, more than the {limit} read')
    return st.st_size


def read_regular(path, limit: int) -> bytes:
    """The bytes of ``path`` after :func:`check_regular`; never more than ``limit``."""
    check_regular(path, limit)
    try:
        with open(path, 'rb') as f:
            data = f.read(limit + 1)
    except OSError as err:
        raise InputFileError(err.strerror or type(err).__name__) from None
    if len(data) > limit:
        raise InputFileError(f'more than the {limit} bytes read')
    return data


#: the temporary files' names: ``.<name>.<random>.tmp`` in the destination's folder
TMP_SUFFIX = '.tmp'


def is_temporary(name: str, of: str) -> bool:
    """Whether ``name`` is the name of a temporary file of an output named ``of``."""
    return name.startswith(f'.{of}.') and name.endswith(TMP_SUFFIX)


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def replace_atomically(path, data: bytes | str) -> pathlib.Path:
    """Write ``data`` to ``path`` through a new temporary file (module docstring); OSError as
    the write raised it (the temporary file removed, ``path`` untouched)."""
    path = pathlib.Path(path)
    blob = data.encode() if isinstance(data, str) else bytes(data)
    fd, name = tempfile.mkstemp(prefix=f'.{path.name}.', suffix=TMP_SUFFIX, dir=path.parent)
    try:
        os.fchmod(fd, 0o666 & ~_umask())         # mkstemp's 0600 → what open() would give
        with os.fdopen(fd, 'wb') as f:
            f.write(blob)
            f.flush()
            os.fsync(f.fileno())
        os.replace(name, path)
    except BaseException:
        try:
            os.unlink(name)
        except FileNotFoundError:
            pass
        raise
    return path


def try_lock(path) -> int | None:
    """An open descriptor of ``path`` that holds an exclusive ``flock`` on it (released when
    the descriptor is closed or the process ends), or None, at once, when another open file
    holds the lock. The file is created if absent (O_CREAT | O_NOFOLLOW: a symbolic link
    planted there is never followed) and never removed; OSError when it cannot be opened."""
    import fcntl

    fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW | os.O_CLOEXEC, 0o666)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        os.close(fd)
        return None
    except BaseException:
        os.close(fd)
        raise
    return fd
