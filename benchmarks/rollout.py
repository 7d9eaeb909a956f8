"""Single-shot kernels on the benchmark's 64x64 test maps: success against A*, throughput.

    python benchmarks/rollout.py [--weights weights/mixed64] [--maps 1500] [--repeats 3]
        [--ray-march] [--wpn weights/mixed64 weights/house64 weights/uniform64 ...]

The maps are the generalized suite's unseen 64x64 set (``benchmark.generalized_sets``:
uniform + house, 1,500, unreachable pairs kept, as the paper counts). Rows:

- ``A*``: the exact search (``planners.get_planner("A*")``), the reference success;
- ``view`` and ``map``: the trained kernels of ``--weights`` (``planners.kernel_planner``:
  one greedy rollout, stuck rule 5 visits, at most 2 (H + W) steps);
- ``towards-goal``: the hand-made ``rollout.towards_goal_step`` (features 8-9 only, so
  XLA drops the ray casts: the rollout's cost without them).

``--wpn W1 W2 ...`` adds WPN-view (the view kernel of ``--weights``, max_it 20) and WPN
(the bag of the ``eval.bag_models`` kernels of W1, W2, ..., the config's loop), as
``eval.py`` runs them. ``--ray-march`` adds each learned planner again as ``<name> (ray
march)``: rollouts as they were before the ray tables (every step marches every ray,
``features.marched_hits`` vmapped), in the same run, and checks that its results (success,
lengths, final cells, expansions) equal the tables'.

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
import contextlib
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from wpn_jax import benchmark, checkpoint, features, metrics, planners, rollout, wpn
from wpn_jax.actions import DELTAS
from wpn_jax.config import load_config, shared_eval_config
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


@struct.dataclass
class _Blocked:
    """The "ray tables" of :class:`_RayMarch`: the blocked maps (B or 1, H, W)."""

    blocked: jax.Array
    ray_cap: float = struct.field(pytree_node=False, default=features.RAY_CAP)

    @property
    def num_maps(self) -> int:
        return self.blocked.shape[0]


class _RayMarch:
    """Stands in for :mod:`wpn_jax.features` in the rollout and the waypoint loop: the
    tables are the blocked maps and each step marches every ray (``features.marched_hits``
    vmapped), as before the tables."""

    RAY_CAP, DIST_CAP = features.RAY_CAP, features.DIST_CAP
    from_first_hits = staticmethod(features.from_first_hits)

    @staticmethod
    def ray_tables(grids, known=None, *, ray_cap=features.RAY_CAP):
        return _Blocked(grids if known is None else grids | ~known, ray_cap)

    host_table_buffer = staticmethod(features.host_table_buffer)

    @staticmethod
    def host_ray_tables(grids, known=None, *, ray_cap=features.RAY_CAP, out=None):
        grids = np.asarray(grids)
        return _Blocked(grids if known is None else grids | ~np.asarray(known), ray_cap)

    @staticmethod
    def first_hits(tables, maps, rows, cols):
        agents = jnp.stack(jnp.broadcast_arrays(rows, cols), axis=-1)
        blocked = jnp.broadcast_to(tables.blocked[maps], (len(agents),
                                                          *tables.blocked.shape[1:]))
        return jax.vmap(lambda g, a: features.marched_hits(g, a, ray_cap=tables.ray_cap))(
            blocked, agents)


@contextlib.contextmanager
def ray_march():
    """Rollouts and waypoint loops with :class:`_RayMarch` inside (compiled afresh, and
    again after)."""
    patched = (rollout, wpn.loop, wpn.plan, wpn.bagging)
    for module in patched:
        module.features = _RayMarch
    jax.clear_caches()
    try:
        yield
    finally:
        for module in patched:
            module.features = features
        jax.clear_caches()


def same_results(a: planners.PlannerOutput, b: planners.PlannerOutput) -> bool:
    return all(np.array_equal(getattr(a, f), getattr(b, f))
               for f in ("success", "length", "final_cell", "expanded", "generated"))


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
    parser.add_argument("--ray-march", action="store_true",
                        help="also time the learned kernels with the rays marched per step")
    parser.add_argument("--wpn", type=Path, nargs="+", default=None, metavar="WEIGHTS",
                        help="also WPN-view (--weights' view kernel) and WPN (the bag of "
                             "these weights' eval.bag_models kernels), the config's loops")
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
    if args.wpn:
        bag = {**kernels, "bag": [checkpoint.load_kernels(d)[0] for d in args.wpn]}
        runs.update({name: planners.get_planner(name, bag, shared_eval_config())
                     for name in ("WPN-view", "WPN")})
    if args.ray_march:
        for name in [n for n in ("view", "map", "WPN-view", "WPN") if n in runs]:
            runs[f"{name} (ray march)"] = runs[name]
    reference, outputs = None, {}
    for name, planner in runs.items():
        marched = name.endswith(" (ray march)")
        with ray_march() if marched else contextlib.nullcontext():
            out = best_of(planner, query_set, args.repeats)
        if marched and not same_results(out, outputs[name.removesuffix(" (ray march)")]):
            raise AssertionError(f"{name}: results differ from the ray tables' rollout")
        outputs[name] = out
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
