"""eval.py in one process against eval.py on a Dask LocalCluster, side by side.

    python benchmarks/eval_workers.py --config mixed64             # full generalized suite
    python benchmarks/eval_workers.py --workers 2 --config.eval.maps_per_size="(300,300,300,150)"

Runs ``python eval.py --config C --suite S`` twice as a user would, each in a fresh
process: in one process, then with ``--workers N`` (a LocalCluster of N processes,
``--threads-per-worker`` threads each, default 1; its start, the figures and the driver's
own set building included). Checks
that the two results.json are identical but for the timings, and prints each run's wall
time, its CPU time (eval.py and every process it started) and so how many cores were busy,
and the load average, since the machine may be shared: quote the ratio. Both runs use the
JAX compile cache on disk (``distributed.enable_compile_cache``): run the script twice
for warm-cache figures. ``--config.x=y`` overrides go to both runs.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from wpn_jax import benchmark
from wpn_jax.config import split_config_overrides

ROOT = Path(__file__).resolve().parent.parent


def _children_cpu_seconds() -> float:
    """CPU time (user + system) of this process's finished children and theirs."""
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def _rows_without_times(out: Path) -> str:
    rows = json.loads((out / "results.json").read_text())
    return json.dumps([{k: v for k, v in r.items() if k != "time_per_query_s"} for r in rows])


def _timed_eval(args: list[str], out: Path) -> tuple[float, float]:
    """(wall s, CPU s) of ``python eval.py ARGS --out OUT``."""
    began, cpu = time.perf_counter(), _children_cpu_seconds()
    done = subprocess.run([sys.executable, str(ROOT / "eval.py"), *args, "--out", str(out)],
                          cwd=ROOT, capture_output=True, text=True)
    wall, cpu = time.perf_counter() - began, _children_cpu_seconds() - cpu
    if done.returncode != 0:
        sys.exit(f"eval.py {' '.join(args)} failed:\n{done.stderr[-3000:]}")
    return wall, cpu


def main(argv: list[str]) -> int:
    overrides, rest = split_config_overrides(argv)
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--config", default="house64")
    parser.add_argument("--suite", default="generalized", choices=benchmark.SUITES)
    parser.add_argument("--planner", action="append", help="default: the config's")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--threads-per-worker", type=int, default=1)
    args = parser.parse_args(rest)
    common = ["--config", args.config, "--suite", args.suite, *overrides,
              *(f"--planner={p}" for p in args.planner or ())]
    spread = (f"{args.workers} workers" if args.threads_per_worker == 1 else
              f"{args.workers} workers of {args.threads_per_worker} threads")
    runs = {"one process": common, spread: [*common, "--workers", str(args.workers),
                                            "--threads-per-worker", str(args.threads_per_worker)]}
    times, rows = {}, {}
    with tempfile.TemporaryDirectory(prefix="eval-workers-") as tmp:
        for name, run_args in runs.items():
            out = Path(tmp) / name.replace(" ", "-")
            wall, cpu = times[name] = _timed_eval(run_args, out)
            rows[name] = _rows_without_times(out)
            print(f"{name}: {wall:.1f} s, CPU {cpu:.1f} s ({cpu / wall:.2f} cores busy); "
                  f"load average {os.getloadavg()[0]:.1f}", flush=True)
    same = len(set(rows.values())) == 1
    first = next(iter(times.values()))[0]
    print(f"\n{args.config} {args.suite}, eval.py {' '.join(common)}; results.json identical "
          f"but for timings: {'yes' if same else 'NO'}")
    print("| run | wall s | CPU s | x one process |\n|---|---:|---:|---:|")
    for name, (wall, cpu) in times.items():
        print(f"| {name} | {wall:.1f} | {cpu:.1f} | {wall / first:.2f} |")
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
