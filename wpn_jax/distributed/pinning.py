"""Each LocalCluster worker process on a core of its own (``connect(pin_cores=True)``,
``eval.py --workers N --pin-cores``): the worker processes then do not share cores, so
their per-core throughput can be measured and a cluster's predicted
(benchmarks/README.md, "Distributed evaluation"). Imports Dask: import it where a
cluster is started, not at package import."""

from __future__ import annotations

import os

from distributed.diagnostics.plugin import WorkerPlugin

import wpn_jax
from wpn_jax.distributed.specs import DistributedError

PLUGIN_NAME = "wpn-jax-pin-cores"


def pin_process(cores: set[int]) -> None:
    """Run every thread of this process on ``cores`` alone, and keep XLA's CPU pool at 2
    threads (:func:`wpn_jax.ensure_callback_threads`). Every thread, not just the caller:
    on Linux ``sched_setaffinity`` sets one thread's cores, and the worker's task thread
    (which starts JAX, whose pool threads inherit its cores) may exist already."""
    for tid in os.listdir("/proc/self/task"):
        try:
            os.sched_setaffinity(int(tid), cores)
        except ProcessLookupError:  # the thread ended meanwhile
            pass
    # With one core XLA would size its pool to 1 thread and the waypoint loop's host
    # callback would hang (wpn_jax/__init__.py); JAX has not started in a fresh worker.
    wpn_jax.ensure_callback_threads()


def check_pinning_possible() -> tuple[int, ...]:
    """The cores this process may use (the workers' cores, round-robin); a
    DistributedError where the OS cannot pin a process (no ``os.sched_setaffinity``:
    macOS, Windows)."""
    if not hasattr(os, "sched_setaffinity") or not os.path.isdir("/proc/self/task"):
        raise DistributedError("--pin-cores needs os.sched_setaffinity and /proc (Linux); "
                               "leave it out here")
    return tuple(sorted(os.sched_getaffinity(0)))


class PinToCore(WorkerPlugin):
    """Pins worker ``name`` (a LocalCluster numbers its workers 0, 1, ...) to
    ``cores[name % len(cores)]`` as it starts, before it runs a task; a worker the nanny
    restarts keeps its name, and so its core."""

    def __init__(self, cores: tuple[int, ...]):
        self.cores = tuple(cores)

    def setup(self, worker) -> None:
        if not isinstance(worker.name, int):
            raise DistributedError(f"--pin-cores: worker {worker.name!r} is not numbered "
                                   "(only a LocalCluster's workers are)")
        pin_process({self.cores[worker.name % len(self.cores)]})
