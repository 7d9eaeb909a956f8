"""Drawing a run's figures on two cores: in this process and in a child Python beside it.

Matplotlib holds the GIL while it draws, so threads gain nothing (benchmarks/README.md,
"Figures"), and a run's figures are independent saving calls (``viz.save_figure`` and
its kin), so a second process can make some of them. The child (``python -m
wpn_jax.drawing``) imports only what the calls it is sent need (matplotlib and numpy
for :mod:`wpn_jax.viz`). A ``multiprocessing`` child would also import the caller's
``__main__`` again: for eval.py that is JAX and the whole package, seconds a process.
"""

from __future__ import annotations

import collections
import os
import pickle
import struct
import subprocess
import sys
import threading
import traceback
from collections.abc import Callable
from pathlib import Path

import wpn_jax

Job = tuple[Callable, tuple, dict]
# Each message, both ways: its length (8 bytes, little-endian), then its pickle. Whole
# messages only: a call the child cannot unpickle must not leave the rest of its bytes
# in the pipe to be read as the next call.
_LENGTH = struct.Struct("<Q")
# A call the child has not answered in this long is taken as hung: the child is killed
# and the call made here (a figure takes a second or two).
ANSWER_TIMEOUT_S = 120.0


def _send(stream, message: bytes) -> None:
    stream.write(_LENGTH.pack(len(message)) + message)
    stream.flush()


def _receive(stream) -> bytes:
    """The next whole message; EOFError if the stream ends before it does."""
    head = stream.read(_LENGTH.size)
    if len(head) < _LENGTH.size:
        raise EOFError
    (size,) = _LENGTH.unpack(head)
    body = stream.read(size)
    if len(body) < size:
        raise EOFError
    return body


def now(fn: Callable, *args, **kwargs) -> None:
    """Make a saving call here and now: what :meth:`Drawer.submit` does, in the caller."""
    fn(*args, **kwargs)


class Drawer:
    """Saving calls made by this process and a child process at once, as a context
    manager: ``submit`` queues a call and returns; the child takes the calls from the
    front of the queue as they come; on leaving the ``with`` block this process takes
    them from the back until none is left, then waits for the child's last one. The
    child starts at the first call, and only where ``processes`` (default: the cores this
    process may use) is 2 or more.

    A call's error is raised on leaving the block, the child's with its traceback noted.
    A call the child cannot load (a lambda, a function of a test module) is made here
    instead; so is one it was making when it died or hung (no answer in
    ANSWER_TIMEOUT_S: it is killed), and every call after that one. Leaving the block on
    an error makes no more calls and stops the child."""

    def __init__(self, processes: int | None = None):
        self._use_child = (wpn_jax.usable_cores() if processes is None else processes) >= 2
        self._jobs: collections.deque[Job] = collections.deque()
        self._here: list[Job] = []  # given back by the child: never sent to it again
        self._cond = threading.Condition()
        self._closed = False
        self._errors: list[BaseException] = []
        self._child: subprocess.Popen | None = None
        self._feeder: threading.Thread | None = None

    def submit(self, fn: Callable, *args, **kwargs) -> None:
        with self._cond:
            self._jobs.append((fn, args, kwargs))
            self._cond.notify()
        if self._use_child and self._feeder is None:
            self._feeder = threading.Thread(target=self._feed, name="drawer", daemon=True)
            self._feeder.start()

    def __enter__(self) -> Drawer:
        return self

    def __exit__(self, kind, error, tb) -> None:
        failed = error is not None
        self._close(drop=failed)
        try:
            if not failed:
                self._make_here()
        except BaseException:
            self._close(drop=True)
            raise
        finally:
            self._end_child()
        if not failed:
            self._make_here()  # what the child gave back: it died in them
            if self._errors:
                raise self._errors[0]

    def _close(self, drop: bool) -> None:
        with self._cond:
            self._closed = True
            if drop:
                self._jobs.clear()
                self._here.clear()
            self._cond.notify_all()

    def _take(self, back: bool) -> Job | None:
        """The next call for this process (``back``: what the child gave back, then the
        back of the queue) or for the child (the front; it waits for one until the block
        is left); None when none is left."""
        with self._cond:
            if back and self._here:
                return self._here.pop()
            while not back and not self._jobs and not self._closed:
                self._cond.wait()
            if not self._jobs:
                return None
            return self._jobs.pop() if back else self._jobs.popleft()

    def _give_back(self, job: Job) -> None:
        with self._cond:
            self._here.append(job)

    def _make_here(self) -> None:
        while (job := self._take(back=True)) is not None:
            fn, args, kwargs = job
            fn(*args, **kwargs)

    def _end_child(self) -> None:
        """Wait for the child's last call, then end the child."""
        if self._feeder is not None:
            self._feeder.join()
        if self._child is not None:
            try:
                self._child.stdin.close()
            except OSError:  # a dead child: what a failed write left unflushed
                pass
            try:
                self._child.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self._child.kill()
                self._child.wait()

    def _start_child(self) -> subprocess.Popen | None:
        # The package's own folder first on the child's path: a checkout run without
        # installing it (python eval.py from the repository) works the same.
        env = dict(os.environ)
        env["PYTHONPATH"] = os.pathsep.join(filter(None, [
            str(Path(__file__).resolve().parent.parent), env.get("PYTHONPATH")]))
        try:
            return subprocess.Popen([sys.executable, "-m", "wpn_jax.drawing"],
                                    stdin=subprocess.PIPE, stdout=subprocess.PIPE, env=env)
        except OSError:  # no child: this process makes every call
            return None

    def _feed(self) -> None:
        """The child's side (a thread here): send it the front call, wait for its answer."""
        self._child = child = self._start_child()
        while child is not None and (job := self._take(back=False)) is not None:
            try:
                message = pickle.dumps(job)
            except Exception:  # noqa: BLE001 (not picklable: a lambda, say)
                self._give_back(job)
                continue
            watchdog = threading.Timer(ANSWER_TIMEOUT_S, child.kill)
            watchdog.start()
            try:
                _send(child.stdin, message)
                status, detail = pickle.loads(_receive(child.stdout))
            except Exception:  # noqa: BLE001 (the child died, or its answer is cut short)
                self._give_back(job)
                return
            finally:
                watchdog.cancel()
            if status == "unloadable":
                self._give_back(job)
            elif status == "error":
                self._errors.append(detail)


def _serve() -> int:
    """The child: make each call read from stdin, answer each on the original stdout
    (what the calls print goes to stderr)."""
    answers = os.fdopen(os.dup(1), "wb")
    os.dup2(2, 1)
    calls = sys.stdin.buffer
    while True:
        try:
            message = _receive(calls)
        except EOFError:
            return 0
        except KeyboardInterrupt:  # Ctrl-C reaches the whole process group
            return 130
        try:
            fn, args, kwargs = pickle.loads(message)
        except KeyboardInterrupt:
            return 130
        except Exception:  # noqa: BLE001 (its module does not import here)
            answer = ("unloadable", None)
        else:
            try:
                fn(*args, **kwargs)
                answer = ("ok", None)
            except KeyboardInterrupt:
                return 130
            except Exception as err:  # noqa: BLE001 (sent back, raised in the caller)
                answer = ("error", _portable(err))
        _send(answers, pickle.dumps(answer))


def _portable(err: Exception) -> Exception:
    """``err`` with its traceback as a note, or a RuntimeError saying it, if it does not
    pickle."""
    where = "in the drawing process:\n" + "".join(traceback.format_exception(err))
    try:
        err.add_note(where)
        pickle.loads(pickle.dumps(err))
        return err
    except Exception:  # noqa: BLE001
        return RuntimeError(f"{type(err).__name__}: {err} {where}")


if __name__ == "__main__":
    sys.exit(_serve())
