"""eval.py in one process against eval.py on a Dask LocalCluster, side by side; or on
workers pinned to cores, with where each shard's time went.

    python benchmarks/eval_workers.py --config mixed64             # full generalized suite
    python benchmarks/eval_workers.py --workers 2 --config.eval.maps_per_size="(300,300,300,150)"
    python benchmarks/eval_workers.py --config mixed64 --pinned 1 2 --save pinned.json
    python benchmarks/eval_workers.py --config mixed64 --pinned 2 8 --save overhead.json

Runs ``python eval.py --config C --suite S`` as a user would, each in a fresh process:
in one process, then with ``--workers N`` (a LocalCluster of N processes,
``--threads-per-worker`` threads each, default 1; its start, the figures and the driver's
own set building included); or, with ``--pinned W1 W2 ...``, with ``--workers W
--pin-cores`` for each W (each worker on one core of this process's, round-robin).
Checks that the results.json are identical but for the timings, and prints each run's
wall time, its CPU time (eval.py and every process it started) and so how many cores were
busy, and the load average, since the machine may be shared: quote the ratio. Both runs
use the JAX compile cache on disk (``distributed.enable_compile_cache``): run the script
twice for warm-cache figures. ``--config.x=y`` overrides go to every run.

With ``--pinned``, each run's shard store (every shard's planning seconds, and when and
in which process it ran: ``distributed.scheduler.timed_shard``) gives, per planner group,
the shards' planning time and their whole time (compiling, set building included), each
worker's start, the gaps between its shards, and the driver's time before the first and
after the last shard; the parallel efficiency of W against the first run,
T(W1) W1 / (W T(W)), overall (wall) and per group (the group's core-seconds); and from
the CPU of W workers against fewer on the same cores, what each more worker costs.
``--save FILE`` keeps it all as JSON (benchmarks/cluster_model.py reads it).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from wpn_jax import benchmark, planners
from wpn_jax.config import split_config_overrides

ROOT = Path(__file__).resolve().parent.parent
GROUPS = ("searches", "single-shot learned", "waypoint planners")


def planner_group(name: str) -> str:
    """searches (A*, its variants), single-shot learned (the kernels, bagging, VIN, MPNet:
    no A* calls) or waypoint planners (WPN*: an LSTM kernel and A* between waypoints)."""
    if name in benchmark.WPN_PLANNERS:
        return GROUPS[2]
    return GROUPS[1] if name in planners.LEARNED else GROUPS[0]


def _children_cpu_seconds() -> float:
    """CPU time (user + system) of this process's finished children and theirs."""
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def _rows_without_times(out: Path) -> str:
    rows = json.loads((out / "results.json").read_text())
    return json.dumps([{k: v for k, v in r.items() if k != "time_per_query_s"} for r in rows])


def _timed_eval(args: list[str], out: Path) -> tuple[float, float, float, float]:
    """(wall s, CPU s, Unix time launched, Unix time finished) of ``python eval.py ARGS
    --out OUT``."""
    launched, began, cpu = time.time(), time.perf_counter(), _children_cpu_seconds()
    done = subprocess.run([sys.executable, str(ROOT / "eval.py"), *args, "--out", str(out)],
                          cwd=ROOT, capture_output=True, text=True)
    wall, cpu = time.perf_counter() - began, _children_cpu_seconds() - cpu
    if done.returncode != 0:
        sys.exit(f"eval.py {' '.join(args)} failed:\n{done.stderr[-3000:]}")
    return wall, cpu, launched, time.time()


def shard_records(store: Path) -> list[dict]:
    """The shards of an eval.py run's store (OUT/shards): spec fields, ``seconds``
    (planning), ``warm`` and ``timing``, and the size of the stored result."""
    records = []
    for path in sorted(store.glob("*_*.json")):
        text = path.read_text()
        stored = json.loads(text)
        result = stored["result"]
        records.append({**stored["spec"], "seconds": result["seconds"],
                        "warm": result.get("warm", False), "bytes": len(text),
                        **result["timing"]})
    return records


def where_time_went(records: list[dict], launched: float, finished: float) -> dict:
    """Per planner group and planner: shards, planning s, whole s (began to ended), CPU s,
    and the first shards of a program in a process (``cold``: compiling or loading it,
    and the sets and weights that process had not built yet) with their extra s over the
    warm shards' median; per process: its start to its first shard, its shards' time and
    the gaps between them; the driver's part before the first and after the last shard."""
    def stats(rs: list[dict]) -> dict:
        whole = [r["ended"] - r["began"] for r in rs]
        over = [w - r["seconds"] for w, r in zip(whole, rs, strict=True)]
        warm = [o for o, r in zip(over, rs, strict=True) if r["warm"]]
        base = statistics.median(warm) if warm else 0.0
        cold = [o - base for o, r in zip(over, rs, strict=True) if not r["warm"]]
        return {"shards": len(rs), "planning_s": sum(r["seconds"] for r in rs),
                "whole_s": sum(whole), "cpu_s": sum(r["cpu_s"] for r in rs),
                "longest_s": max(whole), "warm_overhead_s": base, "cold": len(cold),
                "cold_extra_s": sum(cold)}

    by_planner, processes = {}, {}
    for r in records:
        by_planner.setdefault(r["planner"], []).append(r)
        processes.setdefault(r["process"], []).append(r)
    groups = {g: stats([r for r in records if planner_group(r["planner"]) == g])
              for g in GROUPS if any(planner_group(r["planner"]) == g for r in records)}
    workers = []
    for rs in processes.values():
        rs.sort(key=lambda r: r["began"])
        gaps = [b["began"] - a["ended"] for a, b in zip(rs[:-1], rs[1:], strict=True)]
        workers.append({"shards": len(rs), "ready_s": rs[0]["began"] - rs[0]["process_began"],
                        "busy_s": sum(r["ended"] - r["began"] for r in rs),
                        "gaps_s": sum(gaps), "last_ended": rs[-1]["ended"]})
    first, last = min(r["began"] for r in records), max(r["ended"] for r in records)
    return {"shards": len(records), "head_s": first - launched, "tail_s": finished - last,
            "span_s": last - first, "result_bytes": statistics.mean(r["bytes"] for r in records),
            "all": stats(records), "groups": groups,
            "planners": {p: stats(rs) for p, rs in by_planner.items()}, "workers": workers}


def _print_pinned(runs: dict) -> None:
    """Efficiency against the first run, and what each more worker costs."""
    (w1, first), *others = runs.items()
    print("\n| workers | wall s | CPU s | head s | shards' span s | tail s | gaps s/shard "
          "| worker start s |\n|---:|---:|---:|---:|---:|---:|---:|---:|")
    for w, r in runs.items():
        t = r["times"]
        gaps = sum(x["gaps_s"] for x in t["workers"]) / t["shards"]
        ready = statistics.mean(x["ready_s"] for x in t["workers"])
        print(f"| {w} | {r['wall_s']:.1f} | {r['cpu_s']:.1f} | {t['head_s']:.1f} | "
              f"{t['span_s']:.1f} | {t['tail_s']:.1f} | {gaps:.3f} | {ready:.1f} |")
    print("\n| group | workers | shards | planning s | whole s | CPU s | cold shards | cold "
          "extra s | longest s |\n|---|---:|---:|---:|---:|---:|---:|---:|---:|")
    for g in [*GROUPS, "all"]:
        for w, r in runs.items():
            s = r["times"]["all"] if g == "all" else r["times"]["groups"].get(g)
            if s:
                print(f"| {g} | {w} | {s['shards']} | {s['planning_s']:.1f} | "
                      f"{s['whole_s']:.1f} | {s['cpu_s']:.1f} | {s['cold']} | "
                      f"{s['cold_extra_s']:.1f} | {s['longest_s']:.2f} |")
    for w, r in others:
        print(f"\nefficiency of {w} workers against {w1}: wall "
              f"{first['wall_s'] * w1 / (w * r['wall_s']):.3f}; per group (core-seconds "
              "of its shards, whole / planning only):")
        for g in [*GROUPS, "all"]:
            a = first["times"]["all"] if g == "all" else first["times"]["groups"].get(g)
            b = r["times"]["all"] if g == "all" else r["times"]["groups"].get(g)
            if a and b:
                print(f"  {g}: {a['whole_s'] / b['whole_s']:.3f} / "
                      f"{a['planning_s'] / b['planning_s']:.3f}")
        more = w - w1
        if more > 0:
            extra_in = r["times"]["all"]["cpu_s"] - first["times"]["all"]["cpu_s"]
            extra_cold = r["times"]["all"]["cold"] - first["times"]["all"]["cold"]
            extra_out = r["cpu_s"] - first["cpu_s"] - extra_in
            print(f"  {more} more workers: {extra_out:.1f} CPU s outside the shards "
                  f"({extra_out / more:.1f} s a worker: its start), {extra_in:.1f} CPU s "
                  f"more in the shards over {extra_cold} more cold shards "
                  f"({extra_in / max(extra_cold, 1):.2f} s each: compiling, sets)")


def main(argv: list[str]) -> int:
    overrides, rest = split_config_overrides(argv)
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--config", default="house64")
    parser.add_argument("--suite", default="generalized", choices=benchmark.SUITES)
    parser.add_argument("--planner", action="append", help="default: the config's")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--threads-per-worker", type=int, default=1)
    parser.add_argument("--pinned", type=int, nargs="+", metavar="W",
                        help="instead: --workers W --pin-cores for each W, in this order")
    parser.add_argument("--save", type=Path, help="with --pinned: the measurements as JSON")
    parser.add_argument("--against", type=Path,
                        help="with --pinned: compare with the runs of this --save file too "
                             "(first), e.g. 2 workers measured before 8")
    args = parser.parse_args(rest)
    common = ["--config", args.config, "--suite", args.suite,
              *(f"--config.{o}" for o in overrides),
              *(f"--planner={p}" for p in args.planner or ())]
    if args.pinned:
        runs = {w: [*common, "--workers", str(w), "--pin-cores"] for w in args.pinned}
    else:
        spread = (f"{args.workers} workers" if args.threads_per_worker == 1 else
                  f"{args.workers} workers of {args.threads_per_worker} threads")
        runs = {"one process": common,
                spread: [*common, "--workers", str(args.workers), "--threads-per-worker",
                         str(args.threads_per_worker)]}
    measured = ({int(w): m for w, m in json.loads(args.against.read_text())["runs"].items()}
                if args.against else {})
    with tempfile.TemporaryDirectory(prefix="eval-workers-") as tmp:
        for name, run_args in runs.items():
            out = Path(tmp) / str(name).replace(" ", "-")
            wall, cpu, launched, finished = _timed_eval(run_args, out)
            rows = _rows_without_times(out).encode()
            load = os.getloadavg()
            measured[name] = {"wall_s": wall, "cpu_s": cpu, "load": load,
                              "rows_sha256": hashlib.sha256(rows).hexdigest()}
            if args.pinned:
                records = shard_records(out / "shards")
                measured[name]["times"] = where_time_went(records, launched, finished)
                measured[name]["records"] = records
            print(f"{name}{' pinned workers' if args.pinned else ''}: {wall:.1f} s, CPU "
                  f"{cpu:.1f} s ({cpu / wall:.2f} cores busy); load average "
                  f"{load[0]:.1f} {load[1]:.1f} {load[2]:.1f}", flush=True)
    same = len({m["rows_sha256"] for m in measured.values()}) == 1
    first = next(iter(measured.values()))["wall_s"]
    print(f"\n{args.config} {args.suite}, eval.py {' '.join(common)}; results.json identical "
          f"but for timings: {'yes' if same else 'NO'}")
    print("| run | wall s | CPU s | x first |\n|---|---:|---:|---:|")
    for name, m in measured.items():
        label = f"{name} pinned workers" if args.pinned else name
        print(f"| {label} | {m['wall_s']:.1f} | {m['cpu_s']:.1f} | {m['wall_s'] / first:.2f} |")
    if args.pinned:
        _print_pinned(measured)
        if args.save:
            args.save.write_text(json.dumps({"command": " ".join(common), "identical": same,
                                             "runs": measured}, indent=1) + "\n")
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
