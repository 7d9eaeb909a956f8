"""A* pulled towards the view kernel's trace (planner ``A*-trace-h``): the local kernel
informed by the global one (issue 23), without waypoints.

The view kernel rolls out once from the start towards the goal, as the single-shot
``view`` planner does. Each cell's estimate is its octile distance to the goal plus
``pull`` times its octile distance to the nearest cell of that trace
(:func:`trace_distances`, obstacles ignored), and A* (``astar.plan_batch``) searches with
those estimates: where the kernel went, the search goes first. The estimates are not
admissible, so A* trades path length for search, as weighted A* does; it still finds a
path whenever one exists (success equals A*'s). ``pull`` 0 is A*.

Accounting, as every planner's: the cells A* expands are the search; touched adds the
cells the rollout stepped on; the time is the rollout's, the distances' and the
search's, compilation aside.
"""

from __future__ import annotations

import math
import time

import numpy as np
from numba import njit

from wpn_jax import astar
from wpn_jax.errors import PlanningInputError
from wpn_jax.models import kernel_policy
from wpn_jax.outputs import Planner, PlannerOutput
from wpn_jax.planners.kernels import timed_trace
from wpn_jax.planners.search import search_output
from wpn_jax.planners.vin import checked_queries

SQRT2 = math.sqrt(2.0)


@njit(cache=True, nogil=True)
def _chamfer(seeds, out):
    """Two raster passes of the 3 x 3 octile chamfer from ``seeds`` (H, W) float, each
    cell its value (inf: no seed), into ``out`` (H, W): the least seed value plus octile
    distance to it, over the seeds, on an open grid."""
    h, w = seeds.shape
    for r in range(h):
        for c in range(w):
            out[r, c] = seeds[r, c]
    for r in range(h):
        for c in range(w):
            d = out[r, c]
            if c > 0:
                d = min(d, out[r, c - 1] + 1.0)
            if r > 0:
                d = min(d, out[r - 1, c] + 1.0)
                if c > 0:
                    d = min(d, out[r - 1, c - 1] + SQRT2)
                if c < w - 1:
                    d = min(d, out[r - 1, c + 1] + SQRT2)
            out[r, c] = d
    for r in range(h - 1, -1, -1):
        for c in range(w - 1, -1, -1):
            d = out[r, c]
            if c < w - 1:
                d = min(d, out[r, c + 1] + 1.0)
            if r < h - 1:
                d = min(d, out[r + 1, c] + 1.0)
                if c < w - 1:
                    d = min(d, out[r + 1, c + 1] + SQRT2)
                if c > 0:
                    d = min(d, out[r + 1, c - 1] + SQRT2)
            out[r, c] = d


def trace_distances(traces, shape) -> np.ndarray:
    """Each cell's octile distance to the nearest cell of its query's trace, ignoring
    obstacles: traces (N, T + 1, 2) of (row, col) cells, maps of ``shape`` (H, W);
    (N, H, W) float64."""
    traces = np.asarray(traces)
    n = len(traces)
    seeds = np.full((n, *shape), np.inf)
    seeds[np.arange(n)[:, None], traces[..., 0], traces[..., 1]] = 0.0
    out = np.empty((n, *shape))
    for i in range(n):
        _chamfer(seeds[i], out[i])
    return out


def trace_estimates(traces, goals, shape, pull: float) -> np.ndarray:
    """The estimates ``A*-trace-h`` searches with, (N, H, W) float64: the octile distance
    to each query's goal plus ``pull`` times the distance to its trace."""
    out = pull * trace_distances(traces, shape)
    for estimate, goal in zip(out, goals, strict=True):
        estimate += astar.heuristic_map("octile", shape, goal)
    return out


def trace_heuristic_planner(model, *, pull: float, steps_per_side: float = 2.0) -> Planner:
    """A* pulled towards the view kernel ``model``'s single-shot trace by ``pull`` (>= 0;
    module docstring). The rollout stops at the goal, on the stuck rule or after
    ``steps_per_side * (H + W)`` steps, as the ``view`` planner's."""
    if not (isinstance(pull, (int, float)) and math.isfinite(pull) and pull >= 0):
        raise PlanningInputError(f"pull must be a finite number >= 0, got {pull!r}")

    def plan(grids, starts, goals) -> PlannerOutput:
        grids, starts, goals = checked_queries(grids, starts, goals)
        n, h, w = grids.shape
        max_steps = max(1, int(steps_per_side * (h + w)))
        traces, seconds = timed_trace(lambda: kernel_policy(model, grids), grids, starts,
                                      goals, max_steps)
        traces = np.asarray(traces)
        began = time.perf_counter()
        estimates = trace_estimates(traces, goals, (h, w), pull)
        result = astar.plan_batch(grids, starts, goals, heuristic=estimates, max_path_len=0,
                                  return_masks=True)
        seconds += time.perf_counter() - began
        stepped = np.zeros((n, h, w), np.bool_)
        stepped[np.arange(n)[:, None], traces[..., 0], traces[..., 1]] = True
        touched = (stepped | result.expanded_mask).sum(axis=(1, 2))
        return search_output(result, starts, goals, seconds, touched=touched)

    return plan
