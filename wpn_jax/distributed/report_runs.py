"""The extra runs of the report (RESULTS.md, :mod:`wpn_jax.report`): WPN over its loop
settings (the classic front), the paper-faithful waypoint planners, the replicate test
seeds, and the latency of one query at a time."""

from __future__ import annotations

import time

import numpy as np

from wpn_jax.config import PAPER_WPN_LOOP
from wpn_jax.distributed.caches import run_planner, suite_sets, untrained
from wpn_jax.distributed.specs import RunSpec
from wpn_jax.report import LATENCY_PLANNERS, LATENCY_SET, with_eval


def loop_label(max_it: int, every: int, legal_moves_only: bool) -> str:
    return (f"max_it {max_it}, every {every}"
            + ("" if legal_moves_only else ", the kernels' own moves"))


# The paper-faithful variants of the waypoint planners (RESULTS.md shows each beside
# ours): {label: (eval fields, planners)}. Our deviations are loop erasure and the loop
# (configs/_common.py), and a bag of view kernels alone.
FAITHFUL = {
    "the paper's loop, loops kept": ({**PAPER_WPN_LOOP, "wpn_erase_loops": False},
                                     ("WPN", "WPN-view", "WPN-map")),
    "a bag of view and map kernels": ({"bag_models": ("view", "map")}, ("WPN",)),
}


def _full_map(suites) -> tuple[str, ...]:
    return tuple(s for s in suites if s not in ("partial", "ablation"))


def front_runs(config, suites, *, quick: bool, weights, shard_size) -> dict:
    """{label: RunSpec}: WPN alone on those of ``suites`` in ``eval.front_suites`` for
    each loop setting of ``eval.front_wpn_loops`` ((max_it, waypoint_every,
    legal_moves_only) each)."""
    full_map = tuple(s for s in _full_map(suites) if s in config.eval.front_suites)
    if not full_map:
        return {}
    runs = {}
    for max_it, every, legal in config.eval.front_wpn_loops:
        variant = with_eval(config, wpn_max_it=int(max_it), wpn_waypoint_every=int(every),
                            wpn_legal_moves_only=bool(legal))
        runs[loop_label(max_it, every, legal)] = RunSpec.make(
            variant, ("WPN",), full_map, quick=quick, weights=weights, shard_size=shard_size)
    return runs


def faithful_runs(config, suites, *, quick: bool, weights, shard_size) -> dict:
    """{label: RunSpec}: the waypoint planners of each :data:`FAITHFUL` variant on the
    full-map ``suites``."""
    full_map = _full_map(suites)
    if not full_map:
        return {}
    return {label: RunSpec.make(with_eval(config, **fields), names, full_map, quick=quick,
                                weights=weights, shard_size=shard_size)
            for label, (fields, names) in FAITHFUL.items()}


def research_runs(config, suites, *, quick: bool, weights, shard_size) -> dict:
    """{"research": RunSpec}: ``eval.research_planners`` on the full-map ``suites`` (none
    when either is empty)."""
    full_map = _full_map(suites)
    names = tuple(config.eval.research_planners)
    if not full_map or not names:
        return {}
    return {"research": RunSpec.make(config, names, full_map, quick=quick, weights=weights,
                                     shard_size=shard_size)}


def replicate_runs(config, names, *, quick: bool, weights, shard_size) -> dict:
    """{seed: RunSpec}: the generalized 64x64 set on each of ``eval.test_replicate_seeds``
    with every planner of the run."""
    runs = {}
    for seed in config.eval.test_replicate_seeds:
        variant = with_eval(config, seed=int(seed), sets=(LATENCY_SET[1],))
        runs[int(seed)] = RunSpec.make(variant, names, ("generalized",),
                                                   quick=quick, weights=weights,
                                                   shard_size=shard_size)
    return runs


def latency(run: RunSpec, names=LATENCY_PLANNERS, queries: int = 30) -> list[dict]:
    """Each planner of ``names`` that the run has, on the first ``queries`` queries of the
    generalized 64x64 set one at a time (batch of 1), after a warm-up call that compiles:
    the median and the 90th percentile of a call's wall time."""
    suite, maps = LATENCY_SET
    if suite not in run.suites:
        return []
    sets = suite_sets(suite, run.eval_config, run.quick)
    if maps not in sets:
        return []
    query_set = sets[maps]
    count = min(queries, query_set.num_queries)
    rows = []
    for name in names:
        if name not in run.suite_planners(suite) or untrained(
                name, run, query_set.grids.shape[-2:]) is not None:
            continue
        plan = run_planner(name, run)

        def one(i, plan=plan):
            began = time.perf_counter()
            plan(query_set.grids[i:i + 1], query_set.starts[i:i + 1], query_set.goals[i:i + 1])
            return time.perf_counter() - began
        one(0)  # compiles for a batch of one
        times = np.array([one(i) for i in range(count)])
        rows.append({"planner": name, "queries": count,
                     "latency_median_s": float(np.median(times)),
                     "latency_p90_s": float(np.percentile(times, 90))})
    return rows
