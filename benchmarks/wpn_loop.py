"""WPN's loop settings on the dev split, against the classic front: how the defaults of
``eval.wpn_max_it``, ``eval.wpn_waypoint_every`` and ``eval.wpn_legal_moves_only`` were
chosen (and re-checked).

    python benchmarks/wpn_loop.py [--size 64] [--maps 1500] [--loops 80/6 10/10p ...]
        [--bag-models view map]

Maps: the generalized suite's ``--size`` set on the dev split (``benchmark.generalized_set``
with the mixed64 config's eval section, whose split is dev), its first ``--maps`` maps.
Planners, side by side on the same queries: the classic front (A*, WA*-1.25 ... WA*-10,
GBFS) and WPN (the config's bag, or the ``--bag-models`` kernels of its bag's
weights) with each ``--loops`` setting ``MAX_IT/EVERY``, a
trailing ``p`` for the kernels' own greedy moves (the paper's; else legal moves only),
``cT`` for waypoints chosen by confidence (``LoopOptions.min_confidence`` T: "80/80c0.7"
is WPN-confident's loop).
Each row: search % and path excess % with 95% bootstrap intervals, time per query, the
kernel's reach, and its place against the front at its path excess (``report.placements``:
the search gap to the front with its paired interval).
"""

from __future__ import annotations

import argparse
import time

from wpn_jax import benchmark, checkpoint, config, planners, report, wpn

DEFAULT_LOOPS = ("10/10p", "10/10", "20/10", "40/10", "40/6", "80/10", "80/6", "80/4",
                 "120/6")


def parse_loop(text: str) -> dict:
    """"80/6" -> max_it 80, a waypoint every 6 steps, legal moves only; "10/10p" the
    kernels' own greedy moves (the paper's); "80/80c0.7" rollouts that stop where the
    greedy move's probability is below 0.7."""
    text, _, confidence = text.partition("c")
    paper = text.endswith("p")
    max_it, every = (int(x) for x in text.rstrip("p").split("/"))
    return dict(max_it=max_it, waypoint_every=every, legal_moves_only=not paper,
                min_confidence=float(confidence) if confidence else None)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", type=int, default=64)
    ap.add_argument("--maps", type=int, default=1500)
    ap.add_argument("--loops", nargs="+", default=list(DEFAULT_LOOPS))
    ap.add_argument("--bag-models", nargs="+", default=None,
                    help="the bag's models (default: the config's eval.bag_models)")
    args = ap.parse_args()
    options = config.load_config("mixed64").eval
    query_set = benchmark.generalized_set(options, args.size, args.maps)
    queries = (query_set.grids, query_set.starts, query_set.goals)
    print(f"# {query_set.name}, {query_set.num_queries} queries, "
          f"{benchmark.split_label(options)} split, {time.strftime('%Y-%m-%d %H:%M')}")
    for name in planners.FRONT:  # numba loads its compiled kernels on the first call
        planners.get_planner(name)(*(x[:2] for x in queries))
    outputs = {name: planners.get_planner(name)(*queries) for name in planners.FRONT}
    optimal = outputs["A*"].length
    kernels = benchmark.load_weights(["WPN"], checkpoint.WEIGHTS_DIR / "mixed64", options.bag)
    bag_models = tuple(args.bag_models or options.bag_models)
    bag = planners.bag_kernel(kernels, bag_models)
    print(f"# WPN's bag: {', '.join(bag_models)} kernels of {', '.join(options.bag)}")
    for text in args.loops:
        loop = parse_loop(text)
        plan = wpn.make_planner(bag, wpn.LoopOptions(erase_loops=options.wpn_erase_loops, **loop))
        plan(*queries)  # XLA's CPU backend runs a program slowly the first time: not timed
        outputs[f"WPN {text}"] = plan(*queries)
    outcomes = [benchmark.Outcome.of(query_set, name, out, optimal)
                for name, out in outputs.items()]
    wpn_names = [o.planner for o in outcomes if o.planner.startswith("WPN")]
    print("\n".join(report.placement_table(outcomes, wpn_names, (
        "search_pct", "path_excess_pct", "kernel_reach_pct"))))


if __name__ == "__main__":
    main()
