"""Running the shards: in this process, or on a Dask cluster with a queue of our own that
hands a worker more shards of the programs it has compiled (:class:`ShardQueue`);
:func:`connect` gives the Dask client."""

from __future__ import annotations

import collections
import contextlib
import functools
import logging
import os
import socket
import sys
import time
from collections.abc import Callable, Iterable
from pathlib import Path

from tqdm import tqdm

from wpn_jax.benchmark import Evaluation
from wpn_jax.checks import check_int
from wpn_jax.distributed.caches import missing
from wpn_jax.distributed.gather import gather_rows
from wpn_jax.distributed.shards import compute_shard, plan_shards
from wpn_jax.distributed.specs import DistributedError, RunSpec, ShardSpec
from wpn_jax.distributed.store import ShardStore
from wpn_jax.errors import WpnError

log = logging.getLogger(__name__)


def evaluate(run: RunSpec, *, client=None, store: ShardStore | None = None,
             progress: bool = True, compute: Callable[[ShardSpec], dict] | None = None,
             figures_dir: Path | None = None) -> Evaluation:
    """Every shard of ``run`` (from ``store`` where finished; else computed in this process,
    or on the Dask ``client``'s workers), gathered into one row per (suite, set, planner),
    and a figure per set in ``figures_dir`` when given. ``compute`` computes a shard
    (default :func:`compute_shard`; the tests wrap it to kill a worker mid-shard). Each
    shard's result records where and when it ran (:func:`timed_shard`)."""
    compute = functools.partial(timed_shard, compute_shard if compute is None else compute)
    specs = plan_shards(run)
    results, loaded = {}, []
    if store is not None:
        for spec in specs:
            stored = store.load(spec)
            if stored is not None:
                results[spec.shard_id] = stored
                loaded.append(spec.shard_id)
    todo = [spec for spec in specs if spec.shard_id not in results]

    def finished(spec: ShardSpec, result: dict) -> None:
        if result["shard"] != spec.shard_id:
            raise DistributedError(f"shard {spec.shard_id} came back as {result['shard']}")
        if store is not None:
            store.save(spec, result)
        results[spec.shard_id] = result  # by id: a shard computed twice counts once

    owners = {}
    with tqdm(total=len(specs), initial=len(loaded), desc="shards", unit="shard",
              disable=not progress) as bar:
        if client is None:
            for spec in todo:
                bar.set_postfix_str(f"{spec.suite} {spec.maps} {spec.planner}")
                finished(spec, compute(spec))
                bar.update()
        else:
            owners = _run_on_client(client, todo, compute, finished, bar)
    computed = [spec.shard_id for spec in todo]
    rows, outcomes = gather_rows(run, specs, results, figures_dir, client, owners)
    return Evaluation(rows, computed, loaded, missing(run), outcomes)


def timed_shard(compute: Callable[[ShardSpec], dict], spec: ShardSpec) -> dict:
    """``compute(spec)`` with ``timing``: when it began and ended (Unix s), the CPU
    seconds of the whole process meanwhile (XLA's threads too), the process (host:pid)
    and when it started. Beside the planner's own ``seconds`` (compiling excluded), they
    give a shard's compiling, the workers' start and the gaps between shards
    (benchmarks/eval_workers.py --pinned, benchmarks/cluster_model.py); the rows do not
    read them."""
    import psutil  # a dependency of Dask's

    began, cpu = time.time(), time.process_time()
    result = compute(spec)
    timing = {"began": began, "ended": time.time(), "cpu_s": time.process_time() - cpu,
              "process": f"{socket.gethostname()}:{os.getpid()}",
              "process_began": psutil.Process().create_time()}
    return {**result, "timing": timing}


class ShardQueue:
    """The shards left to hand out, by program: a (suite, set, planner) group shares one
    compiled program, and on a worker the first shard of a group pays for compiling or
    loading it (the waypoint loops, whose A* is a host callback, never reach JAX's disk
    cache: every process compiles them, seconds a shape). So a worker gets more of the
    groups it has started, then the next group nobody has, then half of the group with
    the most shards left: each program is built on as few workers as keep all of them
    busy. A "worker" here is any hashable name: ``_run_on_client`` uses one per worker
    thread, so that two threads of a process do not both compile one program at once."""

    def __init__(self, specs: Iterable[ShardSpec]):
        self.groups: dict[tuple[str, str, str], list[ShardSpec]] = {}
        for spec in specs:
            self.groups.setdefault((spec.suite, spec.maps, spec.planner), []).append(spec)
        self.started: dict[str, list[tuple[str, str, str]]] = {}  # worker -> its groups
        self.owners: dict[tuple[str, str, str], set[str]] = {}

    def __len__(self) -> int:
        return sum(len(g) for g in self.groups.values())

    def next_for(self, worker: str) -> ShardSpec | None:
        """The shard ``worker`` should compute next (None: none left)."""
        left = [key for key, specs in self.groups.items() if specs]
        if not left:
            return None
        mine = [key for key in self.started.get(worker, ()) if self.groups[key]]
        fresh = [key for key in left if key not in self.owners]
        if mine or fresh:
            key, end = (mine[-1] if mine else fresh[0]), 0
        else:  # share the group with the most shards per worker on it, from its end (its
            # first owner goes on from the front)
            key, end = max(left, key=lambda k: len(self.groups[k]) / len(self.owners[k])), -1
        self._own(worker, key)
        return self.groups[key].pop(end)

    def _own(self, worker: str, key) -> None:
        if worker not in self.owners.setdefault(key, set()):
            self.owners[key].add(worker)
            self.started.setdefault(worker, []).append(key)


# Shards handed to a worker ahead of the one it computes: it never waits on the driver.
IN_FLIGHT_PER_THREAD = 2


def _run_on_client(client, todo: list[ShardSpec], compute: Callable, finished: Callable,
                   bar) -> dict:
    """Compute ``todo`` on the client's workers, handing each worker shards from
    :class:`ShardQueue` as it finishes others; the workers each (suite, set, planner) was
    handed to."""
    from distributed import as_completed

    queue = ShardQueue(todo)  # its workers: (worker address, thread number)
    running = as_completed()
    in_flight: dict = {}  # future -> (its shard, the worker thread it was handed to)

    def submit(thread: tuple[str, int]) -> None:
        spec, worker = queue.next_for(thread), thread[0]
        # pure=False: every run computes afresh. retries: a shard that raised (say, a
        # worker out of memory) runs again. allow_other_workers: if that worker dies, Dask
        # reschedules its shards on another.
        future = client.submit(compute, spec, key=f"shard-{spec.shard_id}",
                               pure=False, retries=2, workers=[worker] if worker else None,
                               allow_other_workers=True)
        in_flight[future] = spec, thread
        running.add(future)

    def feed() -> None:
        # nthreads(): every worker's thread count alone, where scheduler_info() carries
        # each worker's metrics too: it is called once per finished shard.
        workers = client.nthreads()
        if not workers:  # none yet (SLURM jobs queued, say): Dask places them as they come
            while len(queue):
                submit(("", 0))
            return
        # A worker runs its tasks in the order they came: hand its threads one shard each
        # in turn, so that its threads start on different programs.
        threads = [(w, t) for w, count in workers.items() for t in range(count)]
        held = collections.Counter(thread for _, thread in in_flight.values())
        for _ in range(IN_FLIGHT_PER_THREAD):
            for thread in threads:
                if held[thread] < IN_FLIGHT_PER_THREAD and len(queue):
                    submit(thread)
                    held[thread] += 1

    feed()
    for future in running:
        spec, _ = in_flight.pop(future)
        try:
            result = future.result()
        except WpnError:
            raise
        except Exception as err:  # noqa: BLE001 (say which shard, keep what finished)
            # KilledWorker (it took down more workers than Dask allows), an unpicklable
            # error...: the shards finished so far are stored; --resume continues.
            raise DistributedError(f"shard {spec.shard_id} failed on the cluster "
                                   f"({type(err).__name__}: {err})") from None
        finished(spec, result)
        bar.set_postfix_str(f"{spec.suite} {spec.maps} {spec.planner}")
        bar.update()
        feed()
    return {key: {worker for worker, _ in threads} for key, threads in queue.owners.items()}


CONNECT_TIMEOUT_S = 5


@contextlib.contextmanager
def connect(scheduler: str | None = None, workers: int | None = None,
            threads_per_worker: int = 1, dashboard: str | None = None,
            scheduler_file: str | None = None, *, pin_cores: bool = False):
    """A Dask client (a context manager): on the scheduler at ``scheduler``
    (``tcp://HOST:PORT``), or the one ``scheduler_file`` names (written by ``dask
    scheduler --scheduler-file``; one that does not answer within CONNECT_TIMEOUT_S is a
    DistributedError naming it), or on a new LocalCluster of ``workers`` processes with
    ``threads_per_worker`` threads each, closed on exit. ``dashboard``: the LocalCluster
    serves Dask's dashboard at that address (``":8787"``; off by default), and its link
    (or the scheduler's) is logged. ``pin_cores``: each LocalCluster worker runs on one
    core of this process's, round-robin (:mod:`.pinning`; Linux)."""
    from distributed import Client, LocalCluster

    if pin_cores and (scheduler is not None or scheduler_file is not None):
        raise DistributedError("--pin-cores is for the LocalCluster of --workers N; a "
                               "scheduler's workers are placed by whoever started them")
    if scheduler_file is not None:
        if not Path(scheduler_file).is_file():
            raise DistributedError(f"--scheduler-file {scheduler_file}: no such file (start "
                                   "`dask scheduler --scheduler-file` first)")
        scheduler = f"the scheduler of {scheduler_file}"
    if scheduler is not None:
        try:
            client = (Client(scheduler_file=str(scheduler_file), timeout=CONNECT_TIMEOUT_S)
                      if scheduler_file is not None
                      else Client(scheduler, timeout=CONNECT_TIMEOUT_S))
        except Exception as err:  # noqa: BLE001 (whatever failed, no scheduler is there)
            # Not only OSError: something else listening on the port makes Dask fail to
            # decode its answer (seen: a 3 EiB allocation), which is no scheduler either.
            detail = f"{type(err).__name__}: {err}"[:200]
            raise DistributedError(f"no Dask scheduler answered at {scheduler!r} within "
                                   f"{CONNECT_TIMEOUT_S} s ({detail})") from None
        with client:
            if dashboard is not None:
                log.info("Dask dashboard: %s", client.dashboard_link)
            if not client.scheduler_info().get("workers"):
                # Not an error: SLURM workers, say, may still be queued. But say so.
                print(f"the Dask scheduler at {scheduler} has no workers yet; the shards "
                      "wait for them", file=sys.stderr)
            yield client
        return
    check_int("workers", workers, 1, DistributedError)
    # Logs at ERROR only: closing under load makes Dask log lost connections at INFO /
    # WARNING with tracebacks that are no failure.
    check_int("threads per worker", threads_per_worker, 1, DistributedError)
    if pin_cores:
        from wpn_jax.distributed import pinning

        cores = pinning.check_pinning_possible()
    with LocalCluster(n_workers=workers, threads_per_worker=threads_per_worker, processes=True,
                      dashboard_address=dashboard, silence_logs=logging.ERROR) as cluster, \
            Client(cluster) as client:
        if pin_cores:
            # Set up on every worker before this returns, and on any that joins later
            # (a restarted one), before it takes a task.
            client.register_plugin(pinning.PinToCore(cores), name=pinning.PLUGIN_NAME)
        if dashboard is not None:
            log.info("Dask dashboard: %s", client.dashboard_link)
        yield client
