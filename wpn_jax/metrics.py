"""The benchmark's metrics, one definition each (DESIGN.md, "Metrics").

Every function takes per-query NumPy arrays (one entry per query) and returns a float;
every suite, planner and table uses these and nothing else. Rates are in percent.
"""

from __future__ import annotations

import numpy as np

from wpn_jax.actions import DIAGONAL_COST


def _as_bool(x) -> np.ndarray:
    return np.asarray(x, dtype=bool).reshape(-1)


def _as_float(x) -> np.ndarray:
    return np.asarray(x, dtype=np.float64).reshape(-1)


def _mean_or_nan(x: np.ndarray) -> float:
    # An empty selection (no failures, no solved queries) has no mean: NaN, not 0.
    return float(np.mean(x)) if x.size else float("nan")


def path_length(path, diagonal_cost: float = DIAGONAL_COST) -> float:
    """Length of a path of (row, col) cells: 1 per straight step, ``diagonal_cost`` per
    diagonal one. Raises ValueError on a step that is not between 8-adjacent cells."""
    path = np.asarray(path, dtype=np.int64).reshape(-1, 2)
    if len(path) < 2:
        return 0.0
    steps = np.abs(np.diff(path, axis=0))
    if np.any(steps.max(axis=1) != 1):
        bad = int(np.flatnonzero(steps.max(axis=1) != 1)[0])
        raise ValueError(f"path step {bad} -> {bad + 1} ({path[bad].tolist()} -> "
                         f"{path[bad + 1].tolist()}) is not a move to an 8-neighbour")
    diagonal = steps.min(axis=1) == 1
    return float(np.count_nonzero(~diagonal) + diagonal_cost * np.count_nonzero(diagonal))


def success_rate(success) -> float:
    """Percent of queries solved. Unreachable queries stay in the denominator (as in the
    paper), so even an exact planner scores below 100% on maps with unreachable pairs."""
    success = _as_bool(success)
    return 100.0 * _mean_or_nan(success.astype(np.float64))


def path_excess_pct(length, optimal_length, success) -> float:
    """Mean of (length - optimal) / optimal in percent, over queries that the planner
    solved and that are solvable with a positive optimal length."""
    length, optimal, success = _as_float(length), _as_float(optimal_length), _as_bool(success)
    keep = success & np.isfinite(optimal) & (optimal > 0)
    if np.any(length[keep] < optimal[keep] - 1e-6):
        worst = int(np.flatnonzero(keep & (length < optimal - 1e-6))[0])
        raise ValueError(f"query {worst}: length {length[worst]} is shorter than the optimal "
                         f"length {optimal[worst]}; the optimum or the path is wrong")
    excess = (length[keep] - optimal[keep]) / optimal[keep]
    return 100.0 * _mean_or_nan(np.maximum(excess, 0.0))


def distance_left(final_cell, goal, success, *, over: str = "failures") -> float:
    """Euclidean distance from the cell where the planner stopped to the goal.

    ``over="failures"`` averages over failed queries; ``over="all"`` over every query
    (a solved query contributes 0), as the paper reports it.
    """
    final_cell = np.asarray(final_cell, dtype=np.float64).reshape(-1, 2)
    goal = np.asarray(goal, dtype=np.float64).reshape(-1, 2)
    success = _as_bool(success)
    left = np.where(success, 0.0, np.linalg.norm(final_cell - goal, axis=1))
    if over == "failures":
        return _mean_or_nan(left[~success])
    if over == "all":
        return _mean_or_nan(left)
    raise ValueError(f"over must be 'failures' or 'all', got {over!r}")


def search_pct(expanded, map_cells) -> float:
    """Mean percent of the map's cells expanded (closed) by all searches of a query."""
    return 100.0 * _mean_or_nan(_as_float(expanded) / _as_float(map_cells))


def generated_pct(generated, map_cells) -> float:
    """Mean percent of the map's cells generated (expanded or put on the open list)."""
    return search_pct(generated, map_cells)


def occupancy_pct(grids) -> float:
    """Mean percent of obstacle cells per map; ``grids`` is (H, W), (N, H, W) or a list of
    maps of different shapes."""
    if isinstance(grids, (list, tuple)):
        return 100.0 * _mean_or_nan(np.array([np.mean(np.asarray(g, bool)) for g in grids]))
    grids = np.asarray(grids, dtype=bool)
    if grids.ndim == 2:
        grids = grids[None]
    return 100.0 * _mean_or_nan(grids.reshape(len(grids), -1).mean(axis=1))


def time_per_query(total_seconds: float, num_queries: int) -> float:
    """Amortised wall time per query in seconds (a batch's time over its query count)."""
    if num_queries <= 0:
        raise ValueError(f"num_queries must be positive, got {num_queries}")
    return float(total_seconds) / num_queries
