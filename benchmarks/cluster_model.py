"""The wall time of the full RESULTS.md run on P cores, one pinned worker each, predicted
from what was measured here.

    python benchmarks/eval_workers.py --config mixed64 --pinned 1 --save one.json
    python benchmarks/eval_workers.py --config mixed64 --pinned 2 --save two.json
    python benchmarks/cluster_model.py one.json two.json [--cores 1 2 16 64 256]

Inputs (benchmarks/README.md, "Distributed evaluation", has the figures):
- ``one.json`` (one worker on one core, each program cold once): per planner, its cold
  cost, what a process pays the first time it runs a program (compiling or loading it,
  the first run's extra, the sets and weights it had not built), above the shard's warm
  planning; per planner and set, the warm planning time per query on one core.
- ``two.json`` (two workers): a warm shard's cost beyond its planning, the gap between
  a worker's shards, a worker's start (its process started to its first shard), and the
  driver's part before the first shard.
- The report's shards: ``plan_shards`` of every run ``eval.py --report`` makes (main,
  WPN's loop settings, the replicate seeds, the paper-faithful variants; on the dev
  split, whose sets have the test split's shapes and shard counts: built here, under a
  minute), each shard's planning from results/RESULTS.json (that row's time per query,
  one process on this machine, test split; scaled to its set's query count there)
  times its group's ratio of one pinned core's time to RESULTS.json's on the
  generalized sets.
- The driver's serial part after the shards: RESULTS.md's own run (``--resume``, every
  shard reused: gathering, bootstrap intervals, figures with their runs, the latency
  table, the report) took ``--serial-s`` (777.5 s); with workers the figures' runs move
  to them, so it is an upper bound.

Each run is simulated on P workers with the real :class:`~wpn_jax.distributed.ShardQueue`
(a run ends when its last shard does; the next starts then): a free worker takes the
shard the queue gives it, which costs its planning, the warm overhead and gap, and the
planner's cold cost if that worker has not run that program (planner, loop settings,
map shape, batch) before. Not modelled: starting hundreds of workers at once (imports
from a shared file system), a scheduler's latency at that scale, the figures' runs.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

from eval_workers import GROUPS, planner_group

from wpn_jax import benchmark, distributed
from wpn_jax.checkpoint import WEIGHTS_DIR
from wpn_jax.config import load_config

ROOT = Path(__file__).resolve().parent.parent
RUN_KINDS = {"main": "main", "front": "front", "seed": "replicate", "faithful": "faithful"}
QUALIFIERS = {"front": "loop", "replicate": "seed", "faithful": "variant"}


def report_runs(config_name: str) -> dict[str, distributed.RunSpec]:
    """Every run ``eval.py --config C --report`` evaluates, by the label eval.py gives it,
    on the config's split (dev: the report's test split has the same sets and shapes)."""
    config = load_config(config_name)
    names, suites = list(config.eval.planners), list(benchmark.SUITES)
    weights = WEIGHTS_DIR / config.name
    runs = {"main": distributed.RunSpec.make(config, names, suites, weights=weights)}
    kinds = (("front", distributed.front_runs(config, suites, quick=False, weights=weights,
                                              shard_size=None)),
             ("seed", distributed.replicate_runs(config, names, quick=False, weights=weights,
                                                 shard_size=None)),
             ("faithful", distributed.faithful_runs(config, suites, quick=False,
                                                    weights=weights, shard_size=None)))
    for kind, made in kinds:
        runs.update({f"{kind} {label}": run for label, run in made.items()})
    return runs


def per_query_times(rows: list[dict]) -> dict:
    """RESULTS.json's planning s per query by (run kind, qualifier, suite, set, planner)."""
    out = {}
    for r in rows:
        if r.get("time_per_query_s") is None or r["run"] == "latency":
            continue
        qualifier = r.get(QUALIFIERS.get(r["run"], ""), "")
        out[(r["run"], str(qualifier), r["suite"], r["maps"], r["planner"])] = r["time_per_query_s"]
    return out


def report_set_sizes(rows: list[dict]) -> dict:
    """RESULTS.json's queries per (suite, set) of its main run: the report's split, whose
    sets have the dev split's shapes and shard counts but not always its query counts
    (a real map's queries)."""
    return {(r["suite"], r["maps"]): r["queries"] for r in rows if r["run"] == "main"}


def measured_inputs(one: dict, two: dict) -> dict:
    """Cold cost per planner (and group), warm s per query per (set, planner) on one core,
    warm overhead and gap per shard, worker start, the driver's part before the shards."""
    records = one["records"]
    warm_over = statistics.median(r["ended"] - r["began"] - r["seconds"]
                                  for r in records if r["warm"])
    rate = {}  # (set, planner) -> warm planning s per query (all its shards if none warm)
    for key in {(r["maps"], r["planner"]) for r in records}:
        mine = [r for r in records if (r["maps"], r["planner"]) == key]
        warm = [r for r in mine if r["warm"]] or mine
        rate[key] = sum(r["seconds"] for r in warm) / sum(r["stop"] - r["start"] for r in warm)
    cold = {}
    for r in records:
        if not r["warm"]:
            queries = r["stop"] - r["start"]
            cost = (r["ended"] - r["began"]) - rate[(r["maps"], r["planner"])] * queries
            cold.setdefault(r["planner"], []).append(max(cost - warm_over, 0.0))
    by_group = {g: statistics.mean(c for p, cs in cold.items() if planner_group(p) == g
                                   for c in cs) for g in GROUPS}
    t2 = two["times"]
    workers = t2["workers"]
    return {
        "rate": rate, "warm_overhead_s": warm_over,
        "cold_s": {p: statistics.mean(cs) for p, cs in cold.items()}, "cold_group_s": by_group,
        "gap_s": sum(w["gaps_s"] for w in workers) / t2["shards"],
        "worker_start_s": statistics.mean(w["ready_s"] for w in workers),
        "head_s": t2["head_s"]}


def faster(inputs: dict, speedup: float) -> dict:
    """``inputs`` with every time divided by ``speedup``."""
    def scaled(value):
        if isinstance(value, dict):
            return {k: scaled(v) for k, v in value.items()}
        return value / speedup
    return scaled(inputs)


def shard_costs(runs: dict, times: dict, sizes: dict, inputs: dict) -> tuple[dict, dict]:
    """Per run, its shards as (spec, planning s on one core, program), a shard's queries
    scaled to the report's set size (``sizes``); and per group the ratio of one pinned
    core's planning to RESULTS.json's on the generalized sets."""
    ratio = {}
    for g in GROUPS:
        ours = theirs = 0.0
        for (maps, planner), per_query in inputs["rate"].items():
            row = times.get(("main", "", "generalized", maps, planner))
            if planner_group(planner) == g and row:
                ours, theirs = ours + per_query, theirs + row
        ratio[g] = ours / theirs if theirs else 1.0
    out = {}
    for label, run in runs.items():
        kind = RUN_KINDS[label.split(" ")[0]]
        qualifier = label.split(" ", 1)[1] if kind != "main" else ""
        shards = []
        for spec in distributed.plan_shards(run):
            key = (spec.suite, spec.maps, spec.planner)
            per_query = times.get((kind, qualifier, *key), times.get(("main", "", *key), 0.0))
            query_set = distributed.query_set(spec.suite, spec.maps, run.eval_config, False)
            scale = sizes.get(key[:2], query_set.num_queries) / query_set.num_queries
            program = (qualifier if spec.planner in benchmark.WPN_PLANNERS else "",
                       spec.suite == "partial", spec.planner, query_set.grids.shape[-2:],
                       spec.padded)
            shards.append((spec, per_query * spec.padded * scale
                           * ratio[planner_group(spec.planner)], program))
        out[label] = shards
    return out, ratio


def simulate(costs: dict, inputs: dict, cores: int) -> dict:
    """The runs one after another on ``cores`` workers handed shards by ShardQueue: the
    time from the first shard to the last, the cold programs, the longest shard."""
    free = [inputs["worker_start_s"]] * cores
    seen: list[set] = [set() for _ in range(cores)]
    per_shard = inputs["warm_overhead_s"] + inputs["gap_s"]
    now, colds, longest = 0.0, 0, 0.0
    for shards in costs.values():
        planning = {id(spec): (cost, program) for spec, cost, program in shards}
        queue = distributed.ShardQueue(spec for spec, _, _ in shards)
        free = [max(f, now) for f in free]
        while len(queue):
            w = min(range(cores), key=free.__getitem__)
            spec = queue.next_for(str(w))
            cost, program = planning[id(spec)]
            if program not in seen[w]:
                seen[w].add(program)
                colds += 1
                cost += inputs["cold_s"].get(spec.planner,
                                             inputs["cold_group_s"][planner_group(spec.planner)])
            free[w] += cost + per_shard
            longest = max(longest, cost + per_shard)
        now = max(free)
    return {"compute_s": now - inputs["worker_start_s"], "cold": colds, "longest_s": longest}


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("one", type=Path, help="eval_workers.py --pinned 1 --save FILE")
    parser.add_argument("two", type=Path, help="eval_workers.py --pinned 2 --save FILE")
    parser.add_argument("--config", default="mixed64")
    parser.add_argument("--results", type=Path, default=ROOT / "results" / "RESULTS.json")
    parser.add_argument("--serial-s", type=float, default=777.5,
                        help="the driver's part after the shards (RESULTS.md's header)")
    parser.add_argument("--cores", type=int, nargs="+", default=[1, 2, 16, 64, 256])
    parser.add_argument("--speedup", type=float, default=1.0,
                        help="divide every time measured by eval_workers.py by this (cores "
                             "faster than the loaded ones measured); not --serial-s")
    args = parser.parse_args(argv)
    one, two = (next(iter(json.loads(p.read_text())["runs"].values()))
                for p in (args.one, args.two))
    inputs = faster(measured_inputs(one, two), args.speedup)
    runs = report_runs(args.config)
    began = time.perf_counter()
    distributed.suite_sets("generalized", runs["main"].eval_config, False)
    generalized = time.perf_counter() - began  # in two.json's driver part already
    rows = json.loads(args.results.read_text())
    costs, ratio = shard_costs(runs, per_query_times(rows), report_set_sizes(rows), inputs)
    sets_s = time.perf_counter() - began - generalized  # the report's driver builds them too
    shards = [s for run in costs.values() for s in run]
    print(f"{len(shards)} shards in {len(costs)} runs, {len({p for *_, p in shards})} "
          f"programs; the sets beyond generalized's built in {sets_s:.1f} s here")
    print("one pinned core / RESULTS.json planning, generalized: "
          + ", ".join(f"{g} {r:.2f}" for g, r in ratio.items()))
    print("planning s on one core by group: " + ", ".join(
        f"{g} {sum(c for s, c, _ in shards if planner_group(s.planner) == g):.0f}"
        for g in GROUPS))
    print("cold s per program by group: " + ", ".join(
        f"{g} {c:.1f}" for g, c in inputs["cold_group_s"].items()))
    print(f"per shard {inputs['warm_overhead_s']:.3f} s warm overhead + {inputs['gap_s']:.3f} "
          f"s gap; worker start {inputs['worker_start_s']:.1f} s; driver before the shards "
          f"{inputs['head_s']:.1f} s (generalized) + {sets_s:.1f} s; after {args.serial_s} s")
    head = inputs["head_s"] + sets_s
    print("\n| cores | predicted wall s | min | driver before / shards / after s | cold "
          "programs | longest shard s | efficiency |\n|---:|---:|---:|---|---:|---:|---:|")
    base = None
    for cores in args.cores:
        sim = simulate(costs, inputs, cores)
        wall = head + sim["compute_s"] + args.serial_s
        base = base or (wall, cores)
        efficiency = base[0] * base[1] / (wall * cores)
        print(f"| {cores} | {wall:.0f} | {wall / 60:.1f} | {head:.0f} / {sim['compute_s']:.0f} "
              f"/ {args.serial_s:.0f} | {sim['cold']} | {sim['longest_s']:.1f} | "
              f"{efficiency:.2f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
