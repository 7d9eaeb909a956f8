"""SIGTERM (a cluster preempting a job) handled like Ctrl-C, and saves that signals wait for.

SLURM and most schedulers send SIGTERM, then SIGKILL after a grace period. The command
lines turn SIGTERM into :class:`Terminated`, a ``KeyboardInterrupt``, so every path that
saves on Ctrl-C saves on it too; a save in progress finishes first (:func:`deferred`).
"""

from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Iterator

DEFERRED = (signal.SIGINT, signal.SIGTERM)


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised where Ctrl-C raises KeyboardInterrupt."""


def signal_of(stop: BaseException) -> signal.Signals:
    """The signal behind an interrupt: SIGTERM for :class:`Terminated`, else SIGINT."""
    return signal.SIGTERM if isinstance(stop, Terminated) else signal.SIGINT


def describe(stop: BaseException) -> str:
    """What stopped a run, in words: "SIGTERM", "Ctrl-C", or the interrupt's own text
    (e.g. "train.stop_after_steps")."""
    if isinstance(stop, Terminated):
        return "SIGTERM"
    return str(stop) or "Ctrl-C"


def exit_status(stop: BaseException) -> int:
    """The shell's status for a process stopped by ``stop``'s signal: 128 + its number
    (130 for Ctrl-C, 143 for SIGTERM)."""
    return 128 + signal_of(stop)


def _main_thread() -> bool:
    # Only the main thread may set signal handlers (and only it receives them).
    return threading.current_thread() is threading.main_thread()


def _raise_terminated(signum, frame):
    raise Terminated


@contextlib.contextmanager
def sigterm_as_ctrl_c() -> Iterator[None]:
    """Within the block, SIGTERM raises :class:`Terminated` (in the main thread)."""
    if not _main_thread():
        yield
        return
    previous = signal.signal(signal.SIGTERM, _raise_terminated)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


@contextlib.contextmanager
def deferred() -> Iterator[None]:
    """Hold Ctrl-C and SIGTERM back until the block ends, then deliver them as the
    handlers before the block would have (a KeyboardInterrupt, :class:`Terminated`, or
    the default action): an interrupt inside an orbax save left a training run hung, its
    step directory half-written. Other threads get the block as it is."""
    if not _main_thread():
        yield
        return
    received: list[int] = []
    previous = {s: signal.signal(s, lambda signum, _: received.append(signum))
                for s in DEFERRED}
    try:
        yield
    finally:
        for s, handler in previous.items():
            if handler is not None:  # None: set outside Python, cannot be restored
                signal.signal(s, handler)
        for signum in dict.fromkeys(received):  # each once, in the order received
            handler = previous[signum]
            if callable(handler):
                handler(signum, None)
            elif handler == signal.SIG_DFL:
                signal.raise_signal(signum)
