"""VIN on the benchmark's unseen test maps: success against A*, and throughput.

    python benchmarks/vin.py [--sizes 8 16 28] [--maps 3000] [--repeats 3]

The maps are the generalized suite's unseen sets (``benchmark.generalized_set`` of the
shared eval config: uniform + house, 3,000 per size, unreachable pairs kept, as the paper
counts). Rows per size, all in one run:

- ``A*``: the exact search, the reference success and its time;
- ``VIN (2x optimal)``: the per-size model ``weights/vin<S>`` rolled out greedily with the
  paper's cap: a query succeeds if the agent is on the goal within twice the moves of
  A*'s optimal path (blocked moves stay in place and count; the stuck rule applies);
- ``VIN``: the registry's planner (``planners.get_planner("VIN")``: at most 2 (H + W)
  steps, no oracle), whose time is the throughput figure: value iteration (folded
  reward conv) and the rollout, compilation excluded, best of ``--repeats`` calls;
- ``VIN64``: the same with ``weights/vin64`` on every size, where those weights exist.

Success is given as a fraction of A*'s on the same queries. Targets (issue 6): per-size
VIN >= 98.5% of A*'s on 8x8, >= 95% on 16x16, >= 81% on 28x28; >= 1,000 28x28 maps/s.
"""

from __future__ import annotations

import argparse
import time

import jax
import numpy as np

from wpn_jax import astar, benchmark, metrics, planners, rollout
from wpn_jax.checkpoint import WEIGHTS_DIR
from wpn_jax.config import shared_eval_config
from wpn_jax.models.vin import vin_policy
from wpn_jax.vin_training import load_vin


def capped_rollout(model, query_set, optimal_moves: np.ndarray):
    """(success, length) of the greedy VIN rollout within 2x the optimal moves."""
    grids, starts, goals = query_set.grids, query_set.starts, query_set.goals
    cap = np.where(optimal_moves >= 0, 2 * optimal_moves, 0)
    max_steps = max(1, int(cap.max()))
    step_fn, params, carry = vin_policy(model, grids, starts, goals)
    res = rollout.rollout(step_fn, params, carry, grids, starts, goals, max_steps=max_steps)
    trace = np.asarray(res.trace)
    # A stopped map's cell repeats to the end: on the goal at step cap <=> reached by then.
    at_cap = trace[np.arange(len(cap)), np.minimum(cap, max_steps)]
    success = np.all(at_cap == goals, axis=1) & (optimal_moves >= 0)
    return success, np.where(success, rollout.trace_lengths(trace), np.inf)


def best_of(planner, query_set, repeats: int) -> planners.PlannerOutput:
    """The planner's output with the least ``seconds`` of ``repeats`` calls."""
    outs = [planner(query_set.grids, query_set.starts, query_set.goals)
            for _ in range(repeats)]
    return min(outs, key=lambda o: o.seconds)


def row(name, size, success, length, optimal, ref_success, seconds=None) -> dict:
    n = len(success)
    return {"maps": f"{size}x{size}", "planner": name, "queries": n,
            "success %": metrics.success_rate(success),
            "of A*'s %": 100 * success.sum() / max(ref_success.sum(), 1),
            "path excess %": metrics.path_excess_pct(length, optimal, success),
            "time (s)": seconds, "maps/s": None if seconds is None else n / seconds}


def fmt(v) -> str:
    if v is None or (isinstance(v, float) and not np.isfinite(v)):
        return "-"
    if isinstance(v, float):
        return f"{v:,.2f}" if abs(v) < 1000 else f"{v:,.0f}"
    return str(v)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[8, 16, 28])
    parser.add_argument("--maps", type=int, default=3000)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    config = shared_eval_config()
    rows = []
    for size in args.sizes:
        qs = benchmark.generalized_set(config, size, args.maps)
        astar_planner = planners.get_planner("A*")
        ref = best_of(astar_planner, qs, args.repeats)
        solved = astar.plan_batch(qs.grids, qs.starts, qs.goals, max_path_len=4 * size * size,
                                  return_masks=False)
        optimal_moves = np.where(solved.success, solved.path_len - 1, -1)
        rows.append(row("A*", size, ref.success, ref.length, ref.length, ref.success,
                        ref.seconds))
        names = [(f"vin{size}", f"VIN (vin{size})")] + ([("vin64", "VIN64")] if size != 64
                                                         else [])
        for weights, label in names:
            if not (WEIGHTS_DIR / weights).is_dir():
                print(f"no {WEIGHTS_DIR / weights}: {label} skipped")
                continue
            model = load_vin(WEIGHTS_DIR / weights)[0]
            success, length = capped_rollout(model, qs, optimal_moves)
            rows.append(row(f"{label}, 2x optimal", size, success, length, ref.length,
                            ref.success))
            out = best_of(planners.vin_planner(model, steps_per_side=config.steps_per_side),
                          qs, args.repeats)
            rows.append(row(f"{label}, 2(H+W) steps", size, out.success, out.length,
                            ref.length, ref.success, out.seconds))
    columns = list(rows[0])
    print(f"jax {jax.__version__}, {jax.device_count()} CPU device(s), "
          f"{time.strftime('%Y-%m-%d %H:%M')}")
    print("| " + " | ".join(columns) + " |")
    print("|" + "---|" * len(columns))
    for r in rows:
        print("| " + " | ".join(fmt(r[c]) for c in columns) + " |")


if __name__ == "__main__":
    main()
