"""The classic searches as planners (A*, Dijkstra, weighted A*, greedy best-first: one
``astar.plan_batch`` option set each), the classic front, and the query batch every
planner takes."""

from __future__ import annotations

import functools
import time

import numpy as np

from wpn_jax import astar
from wpn_jax.outputs import Planner, PlannerOutput


def search_output(result: astar.BatchPlanResult, starts, goals, seconds: float,
                  touched=None) -> PlannerOutput:
    """The planner output of an ``astar.plan_batch`` result; ``touched`` defaults to the
    cells the search expanded (its path's included)."""
    # A search either reaches the goal or never leaves the start.
    final_cell = np.where(result.success[:, None], goals, starts)
    return PlannerOutput(success=result.success, length=result.length, final_cell=final_cell,
                         expanded=result.expanded, generated=result.generated,
                         touched=result.expanded if touched is None else touched,
                         expansions=result.expansions, kernel_reached=None, seconds=seconds)


def _search_planner(grids, starts, goals, **options) -> PlannerOutput:
    starts, goals = np.asarray(starts), np.asarray(goals)
    began = time.perf_counter()
    # Metrics need lengths and counts only: no path buffers or masks (2 MB a 512x512 query).
    result = astar.plan_batch(grids, starts, goals, max_path_len=0, return_masks=False,
                              **options)
    return search_output(result, starts, goals, time.perf_counter() - began)


def search_planner(**options) -> Planner:
    """A planner running ``astar.plan_batch`` with these options (``weight``,
    ``greedy``, ``tie_break``, ``heuristic``: a name, or estimates (N, H, W), one map per
    query of the batch it will plan): the classic searches, or any other heuristic."""
    return functools.partial(_search_planner, **options)


# The classic searches: options of wpn_jax.astar, one entry per planner name.
SEARCH_OPTIONS: dict[str, dict] = {
    "A*": {"weight": 1.0},
    "Dijkstra": {"weight": 0.0},
    **{f"WA*-{w:g}": {"weight": w} for w in (1.25, 1.5, 2.0, 3.0, 5.0, 10.0)},
    "GBFS": {"greedy": True},
}


# The classic front, in order of falling search: A*, weighted A* by weight, greedy
# best-first (weight -> infinity). Every learned planner is placed against it.
FRONT = ("A*", "WA*-1.25", "WA*-1.5", "WA*-2", "WA*-3", "WA*-5", "WA*-10", "GBFS")
PLANNERS: dict[str, Planner] = {
    name: search_planner(**options) for name, options in SEARCH_OPTIONS.items()}


def as_query_batch(grids, starts, goals) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(N, H, W) bool grids (a shared (H, W) map repeated), (N, 2) starts and goals."""
    starts, goals = np.asarray(starts), np.asarray(goals)
    grids = astar.check_grid(grids, 2 if np.ndim(grids) == 2 else 3)  # no NaN -> True
    if grids.ndim == 2:
        grids = np.broadcast_to(grids, (len(starts), *grids.shape))
    return grids, starts, goals
