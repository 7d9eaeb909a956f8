"""A* with the VIN's calibrated values as its heuristic (``A*-VIN-h``): fit the
calibrations on dev maps, and place the planner against the classic front on the dev split.

    python benchmarks/vin_heuristic.py --calibrate [--sizes 8 16 28 64] [--calibration-maps 500]
    python benchmarks/vin_heuristic.py [--sizes 28 64] [--maps N]

``--calibrate``: for each size, the per-size VIN (``weights/vin<S>``) on ``--calibration-maps``
dev maps of the generalized suite that the benchmarks never evaluate (of each test kind,
the maps after the suite's own ``eval.maps_per_size``: the dev split's set is a prefix of
a longer one), its value maps against the exact distances to the goal
(``dagger.cost_to_go``) over every free cell that reaches the goal, fitted by
``planners.fit_calibration`` and written to ``weights/vin<S>/heuristic.json`` with this
command, the maps and the date.

Without it: the generalized dev set of each size (its first ``--maps`` maps, default the
suite's count), the classic front (A*, WA*-1.25 ... WA*-10, GBFS) and A*-VIN-h on the same
queries. Each row: search %, path excess % and success % with 95% bootstrap intervals,
time per query (warm: each planner runs twice, the second timed), and A*-VIN-h's place
against the front at its path excess (``report.placements``).
"""

from __future__ import annotations

import argparse
import shlex
import sys
import time

import numpy as np

from wpn_jax import benchmark, config, dagger, planners, report
from wpn_jax.vin_weights import load_vin

NAME = "A*-VIN-h"


def calibration_set(options, size: int, count: int) -> benchmark.QuerySet:
    """``count`` dev maps of ``size`` after the suite's own (``eval.maps_per_size``), as
    many of each test kind: disjoint from every set the benchmarks evaluate."""
    kinds = len(options.test_kinds)
    skip = -(-dict(zip(options.sizes, options.maps_per_size, strict=True))[size] // kinds)
    per_kind = -(-count // kinds)
    longer = benchmark.generalized_set(options, size, kinds * (skip + per_kind))
    take = np.concatenate([k * (skip + per_kind) + skip + np.arange(per_kind)
                           for k in range(kinds)])
    return benchmark.QuerySet("calibration", f"{size}x{size}", longer.grids[take],
                              longer.starts[take], longer.goals[take], None,
                              longer.connected[take])


def calibrate(options, size: int, count: int) -> None:
    weights = planners.per_size_vin_weights(size, size)
    maps = calibration_set(options, size, count)
    values = planners.vin_values(load_vin(weights)[0], maps.grids, maps.goals)
    distances = dagger.cost_to_go(maps.grids, maps.goals)
    cells = ~maps.grids & np.isfinite(distances)
    provenance = {
        "weights": weights, "split": benchmark.split_label(options),
        "maps": f"generalized {maps.name}, {maps.num_queries} dev maps after the suite's "
                f"first {dict(zip(options.sizes, options.maps_per_size, strict=True))[size]}"
                f" ({', '.join(options.test_kinds)}, equally many)",
        "cells": int(cells.sum()),
        "command": "python benchmarks/vin_heuristic.py " + shlex.join(sys.argv[1:]),
        "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
    }
    fitted = planners.fit_calibration(values[cells], distances[cells], provenance=provenance)
    path = planners.save_calibration(fitted, weights)
    error = fitted(values[cells]) - distances[cells]
    print(f"{path}: {len(fitted.values)} knots on {cells.sum()} cells of "
          f"{maps.num_queries} maps; estimate - distance: median {np.median(error):+.2f}, "
          f"overestimates {100 * np.mean(error > 1e-9):.1f}% of cells", flush=True)


def front(options, size: int, count: int | None) -> None:
    query_set = benchmark.generalized_set(
        options, size, count or dict(zip(options.sizes, options.maps_per_size,
                                          strict=True))[size])
    queries = (query_set.grids, query_set.starts, query_set.goals)
    print(f"\n# {query_set.name}, {query_set.num_queries} queries, "
          f"{benchmark.split_label(options)} split, {time.strftime('%Y-%m-%d %H:%M')}")
    outputs = {}
    for name in (*planners.FRONT, NAME):
        plan = planners.get_planner(name)
        plan(*queries)  # numba's and XLA's first calls are slow: not timed
        outputs[name] = plan(*queries)
    optimal = outputs["A*"].length
    outcomes = [benchmark.Outcome.of(query_set, name, out, optimal)
                for name, out in outputs.items()]
    print("\n".join(report.placement_table(outcomes, [NAME], (
        "search_pct", "path_excess_pct", "success_rate"))), flush=True)

def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--calibrate", action="store_true")
    ap.add_argument("--sizes", type=int, nargs="+", default=None)
    ap.add_argument("--calibration-maps", type=int, default=500)
    ap.add_argument("--maps", type=int, default=None)
    args = ap.parse_args()
    options = config.shared_eval_config()
    if args.calibrate:
        for size in args.sizes or options.sizes:
            calibrate(options, size, args.calibration_maps)
    else:
        for size in args.sizes or (28, 64):
            front(options, size, args.maps)


if __name__ == "__main__":
    main()
