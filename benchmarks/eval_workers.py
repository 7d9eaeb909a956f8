"""eval.py's sharded run in one process against a Dask LocalCluster, in one run.

    python benchmarks/eval_workers.py                      # house64, full generalized suite
    python benchmarks/eval_workers.py --workers 2 --config.eval.maps_per_size="(300,300,300,150)"

Times ``wpn_jax.distributed.evaluate`` on one suite twice: every shard in this process,
then on a LocalCluster of ``--workers`` processes (one thread each; the cluster's start
is timed apart and included in the total), and checks that the rows are identical but
for the timings. Both runs start without this process's caches of query sets and
planners; JAX's compile cache on disk (``distributed.enable_compile_cache``) is shared,
so run the script twice for warm-cache figures. Prints the CPU time of each run (the
workers' and this process's for the cluster), i.e. how many cores were busy, and the load
average, since the machine may be shared: quote the ratio.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import sys
import time

from wpn_jax import benchmark, checkpoint, distributed
from wpn_jax.config import load_config, split_config_overrides


def _without_times(rows):
    return json.dumps([{k: v for k, v in r.items() if k != "time_per_query_s"} for r in rows])


def _cpu_seconds() -> float:
    """CPU time (user + system) this process has used so far."""
    usage = resource.getrusage(resource.RUSAGE_SELF)
    return usage.ru_utime + usage.ru_stime


def main(argv: list[str]) -> int:
    overrides, rest = split_config_overrides(argv)
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--config", default="house64")
    parser.add_argument("--suite", default="generalized", choices=benchmark.SUITES)
    parser.add_argument("--planner", action="append", help="default: the config's")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--shard-size", type=int, default=None)
    args = parser.parse_args(rest)
    config = load_config(args.config, overrides)
    names = args.planner or list(config.eval.planners)
    run = distributed.RunSpec.make(config, names, [args.suite],
                                   weights=checkpoint.WEIGHTS_DIR / config.name,
                                   shard_size=args.shard_size)
    shards = len(distributed.plan_shards(run))
    distributed.clear_caches()
    print(f"{args.config} {args.suite}: {shards} shards of <= {run.shard_size} queries, "
          f"planners {', '.join(names)}; load average {os.getloadavg()[0]:.1f}")

    began, cpu = time.perf_counter(), _cpu_seconds()
    local = distributed.evaluate(run).rows
    local_s, local_cpu = time.perf_counter() - began, _cpu_seconds() - cpu
    print(f"one process: {local_s:.1f} s, CPU {local_cpu:.1f} s ({local_cpu / local_s:.2f} "
          f"cores busy); load average {os.getloadavg()[0]:.1f}")

    distributed.clear_caches()
    began = time.perf_counter()
    with distributed.connect(workers=args.workers) as client:
        started_s = time.perf_counter() - began
        cpu = _cpu_seconds()
        spread = distributed.evaluate(run, client=client).rows
        workers_s = time.perf_counter() - began
        # Workers start idle: their CPU time is this run's, plus the driver's.
        workers_cpu = sum(client.run(_cpu_seconds).values()) + _cpu_seconds() - cpu
    print(f"{args.workers} workers: {workers_s:.1f} s (cluster start {started_s:.1f} s), CPU "
          f"{workers_cpu:.1f} s in the workers and this process ({workers_cpu / workers_s:.2f} "
          f"cores busy); load average {os.getloadavg()[0]:.1f}")

    same = _without_times(local) == _without_times(spread)
    print(f"\nqueries: {sum(r['queries'] for r in local if r['planner'] == names[0])}, "
          f"rows: {len(local)}, identical but for timings: {'yes' if same else 'NO'}")
    print("| run | wall s | x one process |\n|---|---:|---:|")
    print(f"| one process | {local_s:.1f} | 1.00 |")
    print(f"| {args.workers} workers | {workers_s:.1f} | {workers_s / local_s:.2f} |")
    return 0 if same else 1


if __name__ == "__main__":  # Dask's worker processes import this file again: guard main
    sys.exit(main(sys.argv[1:]))
