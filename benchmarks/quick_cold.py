"""The README's main command, ``python eval.py --quick``, cold, on revisions side by side.

    python benchmarks/quick_cold.py                          # HEAD~1 and HEAD, twice each
    python benchmarks/quick_cold.py --rev 99e27b9 --rev HEAD --runs 3
    python benchmarks/quick_cold.py --rev 3d63f9a --rev HEAD --runs 1 --second

Each revision is cloned from this repository into a temporary folder; each run starts
as a fresh clone does: no ``__pycache__`` (so numba compiles its searches again), no
results, an empty JAX compile cache. Runs alternate between the revisions (the machine
may be shared: compare within one run of this script) and the table gives each one's
wall and eval times, the load average before each, and the ratio of means to the first
revision. ``--second``: after each cold run, a second with the caches it left.
Targets: under 60 s of wall time (issue 7); at most 40 s of eval time (issue 26).
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
# eval.py's last line: "wrote OUT/results.json, results.csv, results.md (12.3 s; ...)".
EVAL_TIME = re.compile(r"results\.md \(([0-9.]+) s;")


def _clone(rev: str, where: Path) -> str:
    """Clone this repository at ``rev`` into ``where``; its short commit id."""
    subprocess.run(["git", "clone", "-q", str(ROOT), str(where)], check=True)
    subprocess.run(["git", "-C", str(where), "checkout", "-q", rev], check=True)
    return subprocess.run(["git", "-C", str(where), "rev-parse", "--short", "HEAD"],
                          check=True, capture_output=True, text=True).stdout.strip()


def _run_quick(clone: Path, env: dict) -> tuple[float, float]:
    """(wall seconds, eval time) of ``python eval.py --quick`` in ``clone``: the eval time
    is what eval.py reports (its shards and figures: not the interpreter's start, the
    imports, the weights and the query sets before them)."""
    shutil.rmtree(clone / "results", ignore_errors=True)
    began = time.perf_counter()
    done = subprocess.run([sys.executable, "eval.py", "--quick"], cwd=clone, env=env,
                          capture_output=True, text=True)
    seconds = time.perf_counter() - began
    if done.returncode != 0:
        sys.exit(f"eval.py --quick failed in {clone}:\n{done.stderr[-3000:]}")
    return seconds, float(EVAL_TIME.search(done.stdout.splitlines()[-1])[1])


def _cold_quick(clone: Path, second: bool) -> list[tuple[float, float]]:
    """:func:`_run_quick` in ``clone`` started cold, then (``second``) once more with the
    compile caches the first run left."""
    for cache in clone.rglob("__pycache__"):
        shutil.rmtree(cache, ignore_errors=True)
    with tempfile.TemporaryDirectory(prefix="jax-cache-") as jax_cache:
        env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
        # The clone's package, not an installed one (an editable install points elsewhere).
        env.update(JAX_COMPILATION_CACHE_DIR=jax_cache, PYTHONPATH=str(clone))
        return [_run_quick(clone, env) for _ in range(2 if second else 1)]


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rev", action="append", help="revision (repeatable); default: "
                        "HEAD~1 and HEAD")
    parser.add_argument("--runs", type=int, default=2, help="runs per revision")
    parser.add_argument("--second", action="store_true", help="after each cold run, one "
                        "more with the compile caches it left (a user's second run)")
    args = parser.parse_args(argv)
    revs = args.rev or ["HEAD~1", "HEAD"]
    with tempfile.TemporaryDirectory(prefix="quick-cold-") as tmp:
        clones = {rev: Path(tmp) / f"clone{i}" for i, rev in enumerate(revs)}
        names = {rev: _clone(rev, clones[rev]) for rev in revs}
        times = {rev: [] for rev in revs}
        evals = {rev: [] for rev in revs}
        seconds_evals = {rev: [] for rev in revs}
        loads = {rev: [] for rev in revs}
        for run in range(args.runs):
            for rev in revs:
                loads[rev].append(os.getloadavg()[0])
                (wall, eval_time), *again = _cold_quick(clones[rev], args.second)
                times[rev].append(wall)
                evals[rev].append(eval_time)
                seconds_evals[rev] += [e for _, e in again]
                print(f"run {run + 1}, {rev} ({names[rev]}): {wall:.1f} s wall, "
                      f"{eval_time:.1f} s of eval time"
                      + "".join(f"; second run {w:.1f} s wall, {e:.1f} s of eval time"
                                for w, e in again), flush=True)
    first = sum(times[revs[0]]) / len(times[revs[0]])
    first_eval = sum(evals[revs[0]]) / len(evals[revs[0]])
    second = " second run's eval s |" if args.second else ""
    print(f"\n| revision | wall s per run | eval time s per run | load average before | "
          f"mean wall s | x {revs[0]} | mean eval s | x {revs[0]} |{second}")
    print("|---|---|---|---|---:|---:|---:|---:|" + ("---|" if args.second else ""))
    for rev in revs:
        mean = sum(times[rev]) / len(times[rev])
        mean_eval = sum(evals[rev]) / len(evals[rev])
        again = f" {', '.join(f'{e:.1f}' for e in seconds_evals[rev])} |" if args.second else ""
        print(f"| {rev} ({names[rev]}) | {', '.join(f'{t:.1f}' for t in times[rev])} | "
              f"{', '.join(f'{t:.1f}' for t in evals[rev])} | "
              f"{', '.join(f'{x:.1f}' for x in loads[rev])} | {mean:.1f} | "
              f"{mean / first:.2f} | {mean_eval:.1f} | {mean_eval / first_eval:.2f} |{again}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
