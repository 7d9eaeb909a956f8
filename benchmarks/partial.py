"""Robots on partial 64x64 house maps: optimistic A*, A* + frontier exploration, WPN.

    python benchmarks/partial.py [--maps 100] [--range 10] [--beams 360]
                                 [--weights weights/mixed64] [--greedy-kernel]

The maps are the partial suite's robots on the dev split (``benchmark.partial_set``: N
unseen 64x64 house maps, connected queries only). Every planner drives the same robots
(:func:`wpn_jax.partial.run`: laser sensor of ``--range`` cells and ``--beams`` beams,
a scan after every move, replanning when the next cell is blocked or a plan ends short
of the goal). WPN runs with the trained view and map kernels (bagged, max_it 10) of
``--weights`` (default weights/mixed64); ``--greedy-kernel`` adds WPN with the hand-made
``rollout.towards_goal_step`` as global kernel (no learning: a check of the plumbing).

Columns: success %; travelled length over the full-map optimum (A* on the true map) as
path excess % (successes only); search % = distinct cells expanded by all of a robot's
searches / cells of the map; replans per robot; steps per robot; time per robot (the
batch's wall time / robots, sensing included) and the planner's share. A* on the full
map is the reference row. Writes ``--figure`` (a strip of frames of one frontier run)
and, with ``--json``, the rows.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from wpn_jax import astar, benchmark, config, metrics, partial, sensors, viz

ROOT = Path(__file__).resolve().parents[1]


def house_queries(num_maps: int):
    """The connected queries of the partial suite's N unseen 64x64 house maps, dev split."""
    options = config.shared_eval_config()
    options.partial_maps = num_maps
    robots = benchmark.partial_set(options)
    return robots.grids, robots.starts, robots.goals


def wpn_kernels(weights: Path | None, greedy: bool) -> dict:
    """{name: wpn.GlobalKernel} of the trained kernels found (and the hand-made one)."""
    from wpn_jax import checkpoint, rollout, wpn

    out = {}
    for directory in [weights, checkpoint.WEIGHTS_DIR / "mixed64"]:
        if directory is None or not Path(directory).is_dir():
            continue
        models, _ = checkpoint.load_kernels(directory)
        kernels = []
        if "view" in models:
            kernels.append(wpn.view_kernel(models["view"]))
        if "map" in models and "cae" in models:
            kernels.append(wpn.map_kernel(models["map"], models["cae"]))
        if kernels:
            print(f"# WPN kernels from {directory}: {len(kernels)}")
            out["WPN"] = wpn.bag(kernels) if len(kernels) > 1 else kernels[0]
            break
        print(f"# {directory}: no trained view / map kernel ({sorted(models)})")
    if greedy:
        out["WPN-greedy-kernel"] = wpn.step_kernel(rollout.towards_goal_step)
    return out


def row(name, res: partial.PartialResult, optimal, cells):
    n = len(res.success)
    return {
        "suite": "partial", "maps": "64x64", "planner": name, "queries": n,
        "success_rate": metrics.success_rate(res.success),
        "path_excess_pct": metrics.path_excess_pct(res.length, optimal, res.success),
        "search_pct": metrics.search_pct(res.expanded, cells),
        "generated_pct": metrics.generated_pct(res.generated, cells),
        "replans": float(res.replans.mean()), "steps": float(res.steps.mean()),
        "time_per_query_s": metrics.time_per_query(res.seconds, n),
        "plan_time_per_query_s": metrics.time_per_query(res.plan_seconds, n),
        "stops": {reason: int((res.stop_reason == i).sum())
                  for i, reason in enumerate(partial.STOP_REASONS)},
    }


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--maps", type=int, default=100)
    parser.add_argument("--range", type=float, default=10.0)
    parser.add_argument("--beams", type=int, default=360)
    parser.add_argument("--max-steps", type=int, default=None)
    parser.add_argument("--weights", type=Path, default=None)
    parser.add_argument("--greedy-kernel", action="store_true")
    parser.add_argument("--max-it", type=int, default=10)
    parser.add_argument("--figure", type=Path,
                        default=ROOT / "docs" / "figures" / "partial_map_run.png")
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args()

    grids, starts, goals = house_queries(args.maps)
    cells = grids.shape[1] * grids.shape[2]
    config = partial.PartialConfig(sensors.SensorParams(args.range, args.beams), args.max_steps)
    print(f"# {len(grids)} connected queries of {args.maps} house maps 64x64; sensor range "
          f"{args.range}, {args.beams} beams")
    astar.plan_batch(grids[:1], starts[:1], goals[:1], max_path_len=0)  # numba: compile / load
    began = time.perf_counter()
    full = astar.plan_batch(grids, starts, goals, max_path_len=0, return_masks=False)
    full_seconds = time.perf_counter() - began
    optimal = full.length
    rows = [{"suite": "partial", "maps": "64x64", "planner": "A* (full map)",
             "queries": len(grids), "success_rate": metrics.success_rate(full.success),
             "path_excess_pct": 0.0, "search_pct": metrics.search_pct(full.expanded, cells),
             "generated_pct": metrics.generated_pct(full.generated, cells), "replans": 0.0,
             "steps": float("nan"),
             "time_per_query_s": metrics.time_per_query(full_seconds, len(grids)),
             "plan_time_per_query_s": metrics.time_per_query(full_seconds, len(grids))}]
    plan_fns = dict(partial.PLANNERS)
    for name, kernel in wpn_kernels(args.weights, args.greedy_kernel).items():
        plan_fns[name] = partial.make_wpn_plan_fn(kernel, max_it=args.max_it)
    results = {}
    for name, plan_fn in plan_fns.items():
        # Compile the sensor, numba and the WPN loop (each sub-batch size) before timing.
        partial.warm_up(grids, starts, goals, plan_fn, config)
        results[name] = partial.run(grids, starts, goals, plan_fn, config)
        rows.append(row(name, results[name], optimal, cells))
        print(f"# {name}: {results[name].seconds:.1f} s", flush=True)

    print("| planner | success % | path excess % | search % | generated % | replans | steps "
          "| s / query | plan s / query |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|")
    for r in rows:
        print(f"| {r['planner']} | {r['success_rate']:.1f} | {r['path_excess_pct']:.1f} | "
              f"{r['search_pct']:.2f} | {r['generated_pct']:.2f} | {r['replans']:.2f} | "
              f"{r['steps']:.1f} | {r['time_per_query_s']:.4f} | "
              f"{r['plan_time_per_query_s']:.4f} |")
    for r in rows[1:]:
        print(f"# {r['planner']} stops: {r['stops']}")

    # The figure: the frontier robot with the most replans (an instructive run).
    frontier = results["A*+frontier"]
    i = int(np.argmax(frontier.replans))
    one = partial.run(grids[i:i + 1], starts[i:i + 1], goals[i:i + 1], partial.frontier_astar,
                      config, record=0)
    args.figure.parent.mkdir(parents=True, exist_ok=True)
    viz.save_partial_frames(args.figure, grids[i], starts[i], goals[i], one.frames,
                            num_frames=6, title=f"A*+frontier on a partial 64x64 house map "
                            f"(sensor range {args.range:g}); {one.replans[0]} replans")
    print(f"# figure: {args.figure} (query {i})")
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
