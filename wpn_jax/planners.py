"""One interface for every planner, and the registry of the names used in results.

A planner takes a batch of maps, starts and goals and returns a :class:`PlannerOutput`.
``grids`` is (N, H, W) or one (H, W) map shared by all N queries; starts and goals are
(N, 2) (row, col). Learned planners register here as they land.
"""

from __future__ import annotations

import dataclasses
import functools
import time
from collections.abc import Callable

import numpy as np

from wpn_jax import astar


@dataclasses.dataclass(frozen=True)
class PlannerOutput:
    """Per-query results of one planner on a batch; ``seconds`` is the batch's wall time."""

    success: np.ndarray  # (N,) bool
    length: np.ndarray  # (N,) float64, inf where not solved
    final_cell: np.ndarray  # (N, 2) int, where the planner stopped (the goal when solved)
    expanded: np.ndarray  # (N,) int, distinct cells closed by all searches of the query
    generated: np.ndarray  # (N,) int, distinct cells expanded or put on the open list
    seconds: float


Planner = Callable[[np.ndarray, np.ndarray, np.ndarray], PlannerOutput]


def _search_planner(grids, starts, goals, **options) -> PlannerOutput:
    starts, goals = np.asarray(starts), np.asarray(goals)
    began = time.perf_counter()
    # Metrics need lengths and counts only: no path buffers or masks (2 MB a 512x512 query).
    result = astar.plan_batch(grids, starts, goals, max_path_len=0, return_masks=False,
                              **options)
    seconds = time.perf_counter() - began
    # A search either reaches the goal or never leaves the start.
    final_cell = np.where(result.success[:, None], goals, starts)
    return PlannerOutput(success=result.success, length=result.length, final_cell=final_cell,
                         expanded=result.expanded, generated=result.generated, seconds=seconds)


# The classic searches: options of wpn_jax.astar, one entry per planner name.
SEARCH_OPTIONS: dict[str, dict] = {
    "A*": {"weight": 1.0},
    "Dijkstra": {"weight": 0.0},
    "WA*-1.5": {"weight": 1.5},
    "WA*-2": {"weight": 2.0},
    "WA*-5": {"weight": 5.0},
    "GBFS": {"greedy": True},
}

PLANNERS: dict[str, Planner] = {
    name: functools.partial(_search_planner, **options)
    for name, options in SEARCH_OPTIONS.items()
}


def get_planner(name: str) -> Planner:
    """The planner registered as ``name``; an unknown name lists the known ones."""
    if name not in PLANNERS:
        raise ValueError(f"unknown planner {name!r}; known planners: {', '.join(PLANNERS)}")
    return PLANNERS[name]
