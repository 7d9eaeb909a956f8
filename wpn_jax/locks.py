"""One run per folder: a lock file naming its owner, so that two ``train.py`` on one
workdir, or two ``eval.py`` on one ``--out``, never write over each other.

``DIR/.lock`` holds the owner's pid, host, start time and command. It is made with
``O_CREAT | O_EXCL``, which is atomic on local disks and on NFS v3 and later: of two runs
started together exactly one makes it, and the other is refused with a
:class:`LockError` naming the owner. A lock whose owner died (same host, its pid gone or
now another process) is taken over, with a message; a lock from another host cannot be
checked from here, so the message says which file to delete if that run is gone.
"""

from __future__ import annotations

import contextlib
import functools
import json
import os
import socket
import sys
import time
from pathlib import Path

from wpn_jax import interrupts
from wpn_jax.atomic import WriteError, fsync_directory, write_all
from wpn_jax.errors import WpnError

LOCK_FILE = ".lock"
# A lock file still empty or torn this long after it was made lost its owner mid-write
# (writing it takes microseconds); younger, it is being written now.
TORN_AFTER_S = 10.0


class LockError(WpnError, RuntimeError):
    """A folder in use by another run; the message names the owner."""


def _process_start(pid: int) -> tuple[str, int] | None:
    """(state, start time in clock ticks since boot) of process ``pid`` (Linux /proc),
    None where unknown: with the pid, the start time tells a process from a later one
    that got the same pid."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    fields = stat[stat.rindex(")") + 2:].split()  # the name may hold spaces and ')'
    return fields[0], int(fields[19])


def _owner_record(program: str) -> dict:
    started = _process_start(os.getpid())
    return {"pid": os.getpid(), "host": socket.gethostname(), "program": program,
            "since": time.strftime("%Y-%m-%d %H:%M:%S %Z"),
            "command": " ".join([Path(sys.executable).name, *sys.argv]),
            "started": started[1] if started else None}


def _alive(owner: dict) -> bool:
    """Whether the process of a lock made on this host still runs."""
    pid = owner["pid"]
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        pass  # another user's process: it exists
    now = _process_start(pid)
    if now is None:
        return True
    state, started = now
    return state != "Z" and owner.get("started") in (None, started)  # Z: exited, unreaped


def _read(path: Path) -> tuple[bytes, dict | None]:
    """(raw bytes, owner record or None if unreadable) of a lock file."""
    raw = path.read_bytes()
    try:
        owner = json.loads(raw)
    except ValueError:
        return raw, None
    ok = isinstance(owner, dict) and isinstance(owner.get("pid"), int) and isinstance(
        owner.get("host"), str)
    return raw, owner if ok else None


def _describe(owner: dict) -> str:
    return (f"{owner.get('program', 'a run')} (pid {owner['pid']} on host {owner['host']}, "
            f"since {owner.get('since', '?')}: {owner.get('command', '?')})")


def _break(path: Path, seen: bytes) -> None:
    """Delete the lock file ``path`` if it still holds ``seen`` (judged dead). A guard
    file makes the check and the delete one step, so that two runs recovering the same
    dead lock never delete the lock the first of them has taken since."""
    guard = path.with_name(path.name + ".break")
    try:
        fd = os.open(guard, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
    except FileExistsError:
        with contextlib.suppress(OSError):
            if time.time() - guard.stat().st_mtime > TORN_AFTER_S:
                guard.unlink()  # its maker died between two system calls
        time.sleep(0.01)
        return
    try:
        with contextlib.suppress(FileNotFoundError):
            if path.read_bytes() == seen:
                path.unlink()
    finally:
        os.close(fd)
        guard.unlink(missing_ok=True)


def _write_lock(path: Path, fd: int, raw: bytes) -> None:
    """``raw`` into the lock file just made; on any failure (a full disk, Ctrl-C) the
    file is removed again, so that no empty lock is left behind."""
    try:
        try:
            write_all(fd, raw)
            os.fsync(fd)
        finally:
            os.close(fd)
    except BaseException as err:
        path.unlink(missing_ok=True)
        if isinstance(err, OSError):
            raise WriteError(path, err, "the lock file") from err
        raise


def take(directory, program: str) -> FolderLock:
    """Lock ``directory`` (made if absent) for ``program`` (e.g. "train.py"). Raises
    :class:`LockError` naming the owner if another live run holds it."""
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    path = directory / LOCK_FILE
    me = _owner_record(program)
    give_up = time.monotonic() + 2 * TORN_AFTER_S
    while time.monotonic() < give_up:
        try:
            fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
        except FileExistsError:
            try:
                theirs, owner = _read(path)
                age = time.time() - path.stat().st_mtime
            except FileNotFoundError:
                continue  # released or broken meanwhile: try again
            if owner is None:
                if age < TORN_AFTER_S:
                    time.sleep(0.01)  # its owner is writing it
                    continue
                print(f"{program}: {path}: removed an unreadable lock file "
                      f"{age:.0f} s old (a run died taking it)", file=sys.stderr)
                _break(path, theirs)
                continue
            if owner["host"] == me["host"] and not _alive(owner):
                print(f"{program}: {path}: taking over the lock of a run that is no longer "
                      f"running: {_describe(owner)}", file=sys.stderr)
                _break(path, theirs)
                continue
            raise LockError(
                f"{directory} is in use by {_describe(owner)}; wait for it to finish or use "
                f"another folder. If that run is gone (a run on another host cannot be "
                f"checked from here), delete {path}") from None
        raw = (json.dumps(me) + "\n").encode()
        _write_lock(path, fd, raw)
        fsync_directory(directory)
        return FolderLock(path, raw)
    raise LockError(f"{path}: could not take the lock: it kept changing hands")


class FolderLock:
    """A lock taken by :func:`take`; :meth:`release` deletes the file if it is still ours."""

    def __init__(self, path: Path, raw: bytes):
        self.path, self.raw = path, raw

    def release(self) -> None:
        with contextlib.suppress(FileNotFoundError):
            if self.path.read_bytes() == self.raw:
                self.path.unlink()


_HELD: list[FolderLock] = []  # taken by hold() inside a command()


def hold(directory, program: str) -> FolderLock:
    """:func:`take`, released when the enclosing :func:`command` returns."""
    lock = take(directory, program)
    _HELD.append(lock)
    return lock


def command(main):
    """Decorator for a command line's ``main``: within it SIGTERM stops the run like
    Ctrl-C (:mod:`wpn_jax.interrupts`), and the folders it locked with :func:`hold` are
    released when it returns or raises."""

    @functools.wraps(main)
    def run(*args, **kwargs):
        depth = len(_HELD)
        with interrupts.sigterm_as_ctrl_c():
            try:
                return main(*args, **kwargs)
            finally:
                while len(_HELD) > depth:
                    _HELD.pop().release()

    return run
