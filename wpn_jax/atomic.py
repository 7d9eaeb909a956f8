"""Writing files so that an interrupted run, a second writer or a full disk never leaves
half of one where a reader looks.

Every write goes to a temporary file of its own beside the target (``.<name>.<pid>.<random>
.tmp``: two writers never share one), is fsynced, and is renamed over the target
(``os.replace``, atomic on POSIX); the directory is fsynced after, so the rename survives
a power cut. A write that fails (``ENOSPC``, ``EDQUOT``, ...) removes its temporary file,
leaves the target as it was and raises :class:`WriteError` naming the target.
"""

from __future__ import annotations

import contextlib
import os
import secrets
from collections.abc import Iterator
from pathlib import Path
from typing import BinaryIO

from wpn_jax.errors import WpnError

# What every temporary file of this module matches (Path.glob matches dot files).
TEMP_GLOB = ".*.tmp"


class WriteError(WpnError, OSError):
    """A file that could not be written (a full disk, a quota, ...): names the file and
    the reason; the previous version of the file is intact."""

    def __init__(self, path, err: BaseException, what: str = ""):
        self.path = os.fspath(path)
        reason = getattr(err, "strerror", None) or str(err)[:300]
        super().__init__(f"{self.path}: cannot write {what or 'it'} ({reason}); "
                         f"what was there before is left as it was")
        self.errno = getattr(err, "errno", None)


def temp_path(path: Path) -> Path:
    """A temporary name beside ``path`` that no other writer (process or thread) uses."""
    path = Path(path)
    return path.with_name(f".{path.name}.{os.getpid()}.{secrets.token_hex(4)}.tmp")


def fsync_directory(directory: Path) -> None:
    """Make the renames in ``directory`` durable. Best effort: some file systems refuse
    to fsync a directory, and the rename itself has happened."""
    with contextlib.suppress(OSError):
        fd = os.open(directory, os.O_RDONLY | os.O_DIRECTORY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


@contextlib.contextmanager
def atomic_write(path) -> Iterator[BinaryIO]:
    """A binary file to write ``path``'s new content to: it replaces ``path`` when the
    block ends, fsynced; if the block or the write fails, ``path`` is untouched and no
    temporary file is left (an ``OSError`` becomes :class:`WriteError`)."""
    path = Path(path)
    tmp = temp_path(path)
    try:
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)  # umask applies
        with open(fd, "wb") as f:
            yield f
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException as err:
        with contextlib.suppress(OSError):
            tmp.unlink(missing_ok=True)
        if isinstance(err, OSError) and not isinstance(err, WpnError):
            raise WriteError(path, err) from err
        raise
    fsync_directory(path.parent)


def write_bytes_atomic(path, data: bytes) -> None:
    """``data`` to ``path``: readers see the old file or the new one, never a part."""
    with atomic_write(path) as f:
        f.write(data)


def write_text_atomic(path, text: str) -> None:
    """``text`` (UTF-8) to ``path``: readers see the old file or the new one, never a part."""
    write_bytes_atomic(path, text.encode())


def write_all(fd: int, data: bytes) -> None:
    """All of ``data`` to file descriptor ``fd`` (``os.write`` may write less)."""
    view = memoryview(data)
    while view:
        view = view[os.write(fd, view):]


def append_line(path, line: str) -> None:
    """``line`` and a newline at the end of ``path`` (made if absent), fsynced. If the
    write fails the file is cut back to what it held, so no half line stays behind (a
    kill mid-write can still leave one: readers drop a torn last line)."""
    data = (line + "\n").encode()
    try:
        fd = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o666)
    except OSError as err:
        raise WriteError(path, err, "a line") from err
    try:
        size = os.fstat(fd).st_size
        try:
            write_all(fd, data)
            os.fsync(fd)
        except OSError as err:
            with contextlib.suppress(OSError):
                os.ftruncate(fd, size)
            raise WriteError(path, err, "a line") from err
    finally:
        os.close(fd)


def fsync_tree(directory: Path) -> None:
    """fsync every file and folder under ``directory`` (before renaming it into place)."""
    directory = Path(directory)
    for path in sorted(directory.rglob("*")):
        if path.is_file():
            fd = os.open(path, os.O_RDONLY)
            try:
                os.fsync(fd)
            finally:
                os.close(fd)
        elif path.is_dir():
            fsync_directory(path)
    fsync_directory(directory)
