"""A sweep over WPN's ``max_it`` (notebooks/02_heuristics.ipynb): one compiled waypoint
loop for every value (``max_it_bound`` the sweep's largest) against a loop compiled per
value (``max_it_bound = max_it``, as every ``max_it`` was compiled before it was traced).

    python benchmarks/wpn_sweep.py [--own-bounds] [--check] [--kernel view|bag]
                                   [--size 64] [--maps 300] [--max-its 2 5 10 20 40]

Maps: the generalized dev set of ``--size``, its first ``--maps``. Kernel: mixed64's view
kernel (WPN-view) or WPN's bag (the view kernels of the configs in ``eval.bag``), the loop
as the notebook runs it (each rollout's end cell the only waypoint). Prints the programs
compiled, the sweep's wall time with compiling, and each ``max_it``'s planning time warm
(least of 3 runs). Run it once per mode in fresh processes (a program compiled by one
mode would serve the other).
``--check`` then compares each ``max_it``'s results under both bounds, query by query.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from wpn_jax import benchmark, checkpoint, config, planners, wpn

FIELDS = ("success", "length", "waypoints", "num_waypoints", "kernel_reached", "expanded",
          "generated", "expansions", "touched")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--own-bounds", action="store_true")
    ap.add_argument("--check", action="store_true")
    ap.add_argument("--kernel", choices=("view", "bag"), default="view")
    ap.add_argument("--size", type=int, default=64)
    ap.add_argument("--maps", type=int, default=300)
    ap.add_argument("--max-its", type=int, nargs="+", default=[2, 5, 10, 20, 40])
    args = ap.parse_args()
    options = config.load_config("mixed64").eval
    query_set = benchmark.generalized_set(options, args.size, args.maps)
    queries = (query_set.grids, query_set.starts, query_set.goals)
    if args.kernel == "view":
        kernel = wpn.view_kernel(checkpoint.load_kernels(checkpoint.WEIGHTS_DIR / "mixed64")[0]
                                 ["view"])
    else:
        kernel = planners.waypoint_kernel("WPN", {}, options)[0]

    def run(max_it, own):
        return wpn.plan_batch(kernel, *queries, max_it=max_it, return_paths=False,
                              max_it_bound=max_it if own else max(args.max_its))

    print(f"# {query_set.name}, {query_set.num_queries} queries, {benchmark.split_label(options)}"
          f", {args.kernel}, {'a loop per max_it' if args.own_bounds else 'one loop'}, "
          f"{time.strftime('%Y-%m-%d %H:%M')}")
    compiled, began = wpn.cache_size(), time.perf_counter()
    for max_it in args.max_its:
        run(max_it, args.own_bounds)
    print(f"programs compiled: {wpn.cache_size() - compiled}; the sweep with compiling: "
          f"{time.perf_counter() - began:.1f} s")
    warm = {m: min(run(m, args.own_bounds).seconds for _ in range(3)) for m in args.max_its}
    print("warm ms / query: " + ", ".join(f"max_it {m} {1000 * s / query_set.num_queries:.3f}"
                                          for m, s in warm.items()))
    if args.check:
        for max_it in args.max_its:
            shared, own = run(max_it, False), run(max_it, True)
            differ = np.zeros(query_set.num_queries, bool)
            for field in FIELDS:
                a, b = getattr(shared, field), getattr(own, field)
                if a.shape != b.shape:  # waypoints: as many columns as the most of a run
                    width = max(a.shape[1], b.shape[1])
                    a, b = (np.pad(x, ((0, 0), (0, width - x.shape[1]), (0, 0)),
                                   constant_values=-1) for x in (a, b))
                differ |= (a != b).reshape(len(a), -1).any(axis=1)
            print(f"max_it {max_it}: {differ.sum()} of {query_set.num_queries} queries differ "
                  "between the bounds", flush=True)


if __name__ == "__main__":
    main()
