"""Single-shot kernels on the benchmark's 64x64 test maps: success against A*, throughput.

    python benchmarks/rollout.py [--weights weights/mixed64] [--maps 1500] [--repeats 3]

The maps are the generalized suite's unseen 64x64 set (``benchmark.generalized_sets``:
uniform + house, 1,500, unreachable pairs kept, as the paper counts). Rows:

- ``A*``: the exact search (``planners.get_planner("A*")``), the reference success;
- ``view`` and ``map``: the trained kernels of ``--weights`` (``planners.kernel_planner``:
  one greedy rollout, stuck rule 5 visits, at most 2 (H + W) steps);
- ``towards-goal``: the hand-made ``rollout.towards_goal_step`` (features 8-9 only, so
  XLA drops the ray casts: the rollout's cost without them).

Success is also given per map kind, and as a fraction of A*'s. Times leave out
compilation (the planners compile ahead of the timed part); the figure is the best of
``--repeats`` calls (other work on the machine only slows a call down).

A second table says how the learned kernels' rollouts fail: stopped by the stuck rule
(and of those, how many were stopped while pushing into a blocked move: an obstacle,
the map edge, or a diagonal refused for cutting a corner although its cell is free) or
by the step bound, and what the same kernels reach when the greedy action is taken
among the moves that would not be refused (``rollout(..., legal_moves_only=True)``: not
the paper's rule, an experiment on that failure).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import jax
import numpy as np

from wpn_jax import benchmark, checkpoint, metrics, planners, rollout
from wpn_jax.actions import DELTAS
from wpn_jax.config import load_config
from wpn_jax.models import kernel_policy


def benchmark_maps(num_maps: int) -> benchmark.QuerySet:
    """The generalized suite's 64x64 set (its first ``num_maps`` maps: half of each kind
    when num_maps is the suite's 1,500)."""
    return benchmark.generalized_set(load_config("mixed64").eval, 64, num_maps)


def towards_goal_planner(grids, starts, goals) -> planners.PlannerOutput:
    _, h, w = grids.shape
    max_steps = 2 * (h + w)
    rollout.precompile(rollout.towards_goal_step, None, None, grids, starts, goals,
                       max_steps=max_steps)
    began = time.perf_counter()
    res = jax.block_until_ready(rollout.rollout(rollout.towards_goal_step, None, None, grids,
                                                starts, goals, max_steps=max_steps))
    return planners.trace_output(res.trace, goals, time.perf_counter() - began)


def failure_modes(model, cae, query_set) -> dict:
    """Shares of the queries by how the kernel's rollout ended (module docstring)."""
    grids, starts, goals = query_set.grids, query_set.starts, query_set.goals
    n, h, w = grids.shape
    step_fn, params, carry = kernel_policy(model, grids, cae=cae)
    res = rollout.rollout(step_fn, params, carry, grids, starts, goals, max_steps=2 * (h + w))
    legal = rollout.rollout(step_fn, params, carry, grids, starts, goals,
                            max_steps=2 * (h + w), legal_moves_only=True)
    stuck, steps = np.asarray(res.stuck), np.asarray(res.steps)
    last = np.asarray(res.actions)[np.arange(n), np.maximum(steps - 1, 0)]
    target = np.asarray(res.final) + DELTAS[last]
    off = (target < 0).any(1) | (target[:, 0] >= h) | (target[:, 1] >= w)
    inside = np.clip(target, 0, [h - 1, w - 1])
    obstacle = ~off & grids[np.arange(n), inside[:, 0], inside[:, 1]]
    refused = stuck & (np.asarray(res.trace)[np.arange(n), steps]
                       == np.asarray(res.trace)[np.arange(n), np.maximum(steps - 1, 0)]).all(1)
    return {"stuck": stuck.mean(), "stuck on a blocked move": refused.mean(),
            "of which obstacle": (refused & obstacle).mean(),
            "of which map edge": (refused & off).mean(),
            "of which corner cut": (refused & ~obstacle & ~off).mean(),
            "step bound": (~stuck & ~np.asarray(res.reached)).mean(),
            "success, refused moves masked": np.asarray(legal.reached).mean()}


def best_of(planner, query_set, repeats: int) -> planners.PlannerOutput:
    outs = [planner(query_set.grids, query_set.starts, query_set.goals)
            for _ in range(repeats)]
    return min(outs, key=lambda o: o.seconds)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--weights", type=Path, default=checkpoint.WEIGHTS_DIR / "mixed64")
    parser.add_argument("--maps", type=int, default=1500)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    query_set = benchmark_maps(args.maps)
    kinds = np.repeat(["uniform", "house"], -(-args.maps // 2))[:args.maps]
    kernels, config = checkpoint.load_kernels(args.weights)
    print(f"{args.maps} unseen 64x64 maps (uniform + house, {query_set.connected.mean():.1%} "
          f"connected), weights {args.weights} (config {config.name}), best of "
          f"{args.repeats}, jax {jax.__version__} on {jax.devices()[0].device_kind}\n")
    print("| planner | success | % of A*'s | uniform | house | path excess % | maps/s "
          "| s per call |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|")
    runs = {"A*": planners.get_planner("A*")}
    runs.update({name: planners.get_planner(name, kernels)
                 for name in ("view", "map") if name in kernels})
    runs["towards-goal"] = towards_goal_planner
    reference = None
    for name, planner in runs.items():
        out = best_of(planner, query_set, args.repeats)
        reference = reference or out
        rate = metrics.success_rate(out.success)
        excess = metrics.path_excess_pct(out.length, reference.length, out.success)
        per_kind = [metrics.success_rate(out.success[kinds == k]) for k in ("uniform", "house")]
        print(f"| {name} | {rate:.2f} | {rate / metrics.success_rate(reference.success):.1%} | "
              f"{per_kind[0]:.2f} | {per_kind[1]:.2f} | {excess:.2f} | "
              f"{args.maps / out.seconds:,.0f} | {out.seconds:.3f} |", flush=True)
    print("\nHow the kernels' rollouts end (shares of all queries):\n")
    modes = {name: failure_modes(kernels[name], kernels["cae"] if name == "map" else None,
                                 query_set) for name in ("view", "map") if name in kernels}
    columns = list(next(iter(modes.values())))
    print("| kernel | " + " | ".join(columns) + " |")
    print("|---|" + "---:|" * len(columns))
    for name, shares in modes.items():
        print(f"| {name} | " + " | ".join(f"{100 * v:.1f}%" for v in shares.values()) + " |")


if __name__ == "__main__":
    main()
