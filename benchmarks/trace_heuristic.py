"""A* pulled towards the view kernel's trace (``A*-trace-h``) against the classic front,
on the dev split, for several pulls.

    python benchmarks/trace_heuristic.py [--config mixed64] [--pulls 0.25 0.5 1 2 4] \
        [--size 64] [--maps N]

The generalized dev set of ``--size`` (its first ``--maps`` maps, default the suite's
count) of the config's eval section, the classic front (A*, WA*-1.25 ... WA*-10, GBFS)
and ``A*-trace-h`` with the config's view kernel at each pull, on the same queries. Each
row: search %, path excess % and success % with 95% bootstrap intervals, time per query
(warm: each planner runs twice, the second timed), and each pull's place against the
front at its path excess (``report.placements``). The pull that ``eval.trace_pull``
ships is chosen here, on dev.
"""

from __future__ import annotations

import argparse
import time

from wpn_jax import benchmark, checkpoint, config, planners, report


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", default="mixed64")
    ap.add_argument("--pulls", type=float, nargs="+", default=[0.25, 0.5, 1.0, 2.0, 4.0])
    ap.add_argument("--size", type=int, default=64)
    ap.add_argument("--maps", type=int, default=None)
    args = ap.parse_args()
    options = config.load_config(args.config).eval
    if benchmark.split_name(options) != "dev":
        raise SystemExit(f"{args.config}'s eval.split is {benchmark.split_label(options)}: "
                         "choose on dev")
    count = args.maps or dict(zip(options.sizes, options.maps_per_size, strict=True))[args.size]
    query_set = benchmark.generalized_set(options, args.size, count)
    queries = (query_set.grids, query_set.starts, query_set.goals)
    kernels, _ = checkpoint.load_kernels(checkpoint.WEIGHTS_DIR / args.config)
    print(f"# {query_set.name}, {query_set.num_queries} queries, "
          f"{benchmark.split_label(options)} split, {args.config}'s view kernel, "
          f"{time.strftime('%Y-%m-%d %H:%M')}", flush=True)
    runs = {name: planners.get_planner(name) for name in planners.FRONT}
    named = {f"A*-trace-h (pull {pull:g})": pull for pull in args.pulls}
    runs.update({name: planners.trace_heuristic_planner(
        kernels["view"], pull=pull, steps_per_side=options.steps_per_side)
        for name, pull in named.items()})
    outputs = {}
    for name, plan in runs.items():
        plan(*queries)  # numba's and XLA's first calls are slow: not timed
        outputs[name] = plan(*queries)
        print(f"  {name}: {outputs[name].seconds:.2f} s", flush=True)
    optimal = outputs["A*"].length
    outcomes = [benchmark.Outcome.of(query_set, name, out, optimal)
                for name, out in outputs.items()]
    print("\n".join(report.placement_table(outcomes, list(named), (
        "search_pct", "path_excess_pct", "success_rate"))), flush=True)


if __name__ == "__main__":
    main()
