"""A* on one query (:func:`plan`) or a batch (:func:`plan_batch`): checked inputs, the
numba kernel, the results as NumPy."""

from __future__ import annotations

import dataclasses
import math
from typing import NamedTuple

import numpy as np

from wpn_jax.astar.heuristics import _NO_MAPS, _heuristic_input, _needs_general
from wpn_jax.astar.inputs import _as_cells, _check_diagonal_cost, _read_only, check_grid
from wpn_jax.astar.kernel import (
    _plan_many,
    _plan_many_general,
    _plan_one,
    _plan_one_general,
    _plan_segments,
)
from wpn_jax.astar.options import _options, _workspace
from wpn_jax.checks import check_cell
from wpn_jax.errors import PlanningInputError


@dataclasses.dataclass(frozen=True, eq=False)
class PlanResult:
    """One query's result; masks are None unless ``return_masks`` was set."""

    success: bool
    length: float
    path: np.ndarray  # (N, 2) int32 (row, col), start and goal included; (0, 2) if none
    expanded: int
    generated: int
    expansions: int  # expansions with re-expansions (> expanded: an inconsistent heuristic)
    expanded_mask: np.ndarray | None = None
    generated_mask: np.ndarray | None = None


@dataclasses.dataclass(frozen=True, eq=False)
class BatchPlanResult:
    """Per-query arrays of a batch; path rows past ``path_len`` are -1."""

    success: np.ndarray  # (N,) bool
    length: np.ndarray  # (N,) float64, inf where unreachable or inactive
    expanded: np.ndarray  # (N,) int64
    generated: np.ndarray  # (N,) int64
    expansions: np.ndarray  # (N,) int64, re-expansions included
    expanded_mask: np.ndarray | None  # (N, H, W) bool
    generated_mask: np.ndarray | None  # (N, H, W) bool
    path: np.ndarray  # (N, max_path_len, 2) int32, padded with -1
    path_len: np.ndarray  # (N,) int32 cells on the path (may exceed max_path_len)


class SegmentsResult(NamedTuple):
    """Per segment (B, K) of B maps, K segments a map (:func:`plan_segments`; as JAX
    arrays, ``plan_segments_callback``), and per map the union of the cells its segments
    searched, as bits (``pack_cells``)."""

    success: np.ndarray  # (B, K) bool
    length: np.ndarray  # (B, K) float64 (the callback: float32 unless x64), inf if not found
    expansions: np.ndarray  # (B, K) int32, re-expansions included
    path: np.ndarray  # (B, K, max_path_len, 2) int32, padded with -1
    path_len: np.ndarray  # (B, K) int32 cells on the path (may exceed max_path_len)
    expanded_bits: np.ndarray  # (B, ceil(H*W / 8)) uint8: cells any segment closed
    generated_bits: np.ndarray  # (B, ceil(H*W / 8)) uint8: cells any segment generated
    walk: np.ndarray  # (B, max_walk_len, 2) int32: each map's found paths in segment
    # order, joined (each one's first cell left out), padded with -1


def _inside(cells, h: int, w: int) -> np.ndarray:
    """Which (row, col) cells (N, 2) lie on an h x w map."""
    return (cells >= 0).all(1) & (cells[:, 0] < h) & (cells[:, 1] < w)


def _check_batch_cells(grids3, starts, goals, active) -> None:
    """Vectorised bounds and obstacle checks; the first bad active query raises."""
    h, w = grids3.shape[1:]
    which = np.arange(len(starts)) if grids3.shape[0] > 1 else np.zeros(len(starts), np.int64)
    bad = np.zeros(len(starts), np.bool_)
    for cells in (starts, goals):
        inside = _inside(cells, h, w)
        r, c = np.where(inside, cells[:, 0], 0), np.where(inside, cells[:, 1], 0)
        bad |= ~inside | grids3[which, r, c]
    for i in np.flatnonzero(bad & active)[:1]:
        grid = grids3[which[i]]
        check_cell("start", starts[i], grid, f"query {i}: ")
        check_cell("goal", goals[i], grid, f"query {i}: ")


def plan(grid, start, goal, *, diagonal_cost: float = math.sqrt(2), corner_cutting: bool = False,
         weight: float = 1.0, greedy: bool = False, tie_break: str = "large_g",
         heuristic="octile", return_masks: bool = False) -> PlanResult:
    """Shortest 8-connected path from start to goal on ``grid`` (True = obstacle).

    ``heuristic``: a name of :data:`HEURISTICS` (octile, the default, is exact on an open
    grid under any ``diagonal_cost``; :func:`heuristic_is_admissible` says which others
    are admissible under it) or an (H, W) float array of estimates to ``goal``, in
    [0, 1e12] on free cells (other cells are not read). Under a heuristic not known to be
    consistent (an array, or an inadmissible name) a closed cell whose g drops is opened
    and expanded again (counted in ``expansions``, not twice in ``expanded``), so an
    admissible heuristic still gives optimal lengths (see :func:`is_consistent`).
    ``weight`` scales the heuristic (0 = Dijkstra, > 1 = weighted A*); ``greedy`` ranks by
    the heuristic alone; neither re-opens cells (they do not aim at optimal paths).
    ``tie_break`` orders entries of equal priority: "large_g" (smaller h first),
    "small_g" (the opposite) or "none" (heap order); it changes the cells searched, not
    the length found by exact A*. Raises PlanningInputError for bad input.
    """
    grid = check_grid(grid, 2)
    start, goal = _as_cells("start", start), _as_cells("goal", goal)
    check_cell("start", start, grid)
    check_cell("goal", goal, grid)
    heuristic = _heuristic_input(heuristic, _check_diagonal_cost(diagonal_cost), grid[None],
                                 np.ones(1, np.bool_), batch=False)
    options = _options(grid.shape, diagonal_cost, corner_cutting, weight, greedy, tie_break,
                       heuristic)
    h, w = grid.shape
    shape = (h, w) if return_masks else (0, 0)
    emask, gmask = np.zeros(shape, np.bool_), np.zeros(shape, np.bool_)
    kernel = _plan_one_general if _needs_general(heuristic, options) else _plan_one
    found, length, path, expanded, generated, expansions = kernel(
        *map(_read_only, (grid, start, goal)), options, heuristic.maps[0], _workspace(h, w),
        bool(return_masks), emask, gmask)
    return PlanResult(bool(found), float(length), path, int(expanded), int(generated),
                      int(expansions), emask if return_masks else None,
                      gmask if return_masks else None)


def plan_batch(grids, starts, goals, *, active=None, max_path_len: int | None = None,
               diagonal_cost: float = math.sqrt(2), corner_cutting: bool = False,
               weight: float = 1.0, greedy: bool = False, tie_break: str = "large_g",
               heuristic="octile", return_masks: bool = True) -> BatchPlanResult:
    """``plan`` for N queries in one compiled loop; grids (N, H, W) or one shared (H, W).

    ``heuristic``: a name, or float estimates (N, H, W), one map per query, to its goal
    (or one (H, W) map shared by every query, for queries sharing a goal). Inactive rows
    are skipped (not validated). Paths longer than ``max_path_len`` (default H*W) keep
    their first cells; ``path_len`` still gives the full count.
    """
    grids = check_grid(grids, 2 if np.ndim(grids) == 2 else 3)
    grids3 = grids[None] if grids.ndim == 2 else grids
    h, w = grids3.shape[1:]
    n = len(starts) if np.ndim(starts) == 2 else -1
    starts, goals = _as_cells("starts", starts, n), _as_cells("goals", goals, n)
    if grids3.shape[0] not in (1, n):
        raise PlanningInputError(f"grids hold {grids3.shape[0]} maps for {n} queries")
    active = np.ones(n, np.bool_) if active is None else np.ascontiguousarray(active, np.bool_)
    if active.shape != (n,):
        raise PlanningInputError(f"active must have shape ({n},), got {active.shape}")
    _check_batch_cells(grids3, starts, goals, active)
    heuristic = _heuristic_input(heuristic, _check_diagonal_cost(diagonal_cost), grids3, active)
    options = _options((h, w), diagonal_cost, corner_cutting, weight, greedy, tie_break,
                       heuristic)
    max_path_len = h * w if max_path_len is None else int(max_path_len)
    if max_path_len < 0:
        raise PlanningInputError(f"max_path_len must be >= 0, got {max_path_len}")
    mshape = (n, h, w) if return_masks else (0, h, w)
    out = dict(success=np.zeros(n, np.bool_), length=np.full(n, np.inf),
               expanded=np.zeros(n, np.int64), generated=np.zeros(n, np.int64),
               expansions=np.zeros(n, np.int64),
               expanded_mask=np.zeros(mshape, np.bool_), generated_mask=np.zeros(mshape, np.bool_),
               path=np.full((n, max_path_len, 2), -1, np.int32), path_len=np.zeros(n, np.int32))
    kernel = _plan_many_general if _needs_general(heuristic, options) else _plan_many
    kernel(*map(_read_only, (grids3, starts, goals, active)), options, heuristic.maps,
           _workspace(h, w), bool(return_masks), tuple(out.values()))
    if not return_masks:
        out["expanded_mask"] = out["generated_mask"] = None
    return BatchPlanResult(**out)


def plan_segments(grid_bits, shape, starts, goals, active, *, max_path_len: int,
                  max_walk_len: int = 0) -> SegmentsResult:
    """Exact octile A* (:func:`plan`'s defaults) on the active segments of B maps, K
    segments a map, in one compiled loop: the waypoint loop's local kernel (the host side
    of ``plan_segments_callback``, and ``wpn.plan_batch``'s final A*).

    ``grid_bits``: the maps as ``pack_cells`` packs them, (B, P), or one shared map (P,);
    ``shape``: their (H, W). ``starts`` / ``goals`` (B, K, 2), ``active`` (B, K). Only
    the active segments are planned; the others give no path and no cells. The maps stay
    packed (each is read from its bits once) and the searched cells go straight into
    each map's unions: no mask of H x W cells is made per segment. Paths longer than
    ``max_path_len`` keep their first cells; ``path_len`` still gives the full count.
    ``walk``: each map's found paths joined in segment order, its first ``max_walk_len``
    cells (the waypoint loop's trail grows by it, and needs no path buffer of K x L
    cells a map; a walk is as long as the sum of its segments' ``path_len - 1``).
    """
    h, w = (int(x) for x in shape)
    active = np.asarray(active, np.bool_)
    starts, goals = np.asarray(starts), np.asarray(goals)
    if active.ndim != 2 or starts.shape != (*active.shape, 2) or goals.shape != starts.shape:
        raise PlanningInputError(
            f"plan_segments: active must be (B, K) and starts and goals (B, K, 2); got "
            f"{active.shape}, {starts.shape} and {goals.shape}")
    num_maps, num_segments = active.shape
    bits = -(-h * w // 8)
    grid_bits = np.asarray(grid_bits)
    if grid_bits.dtype != np.uint8 or grid_bits.shape not in ((bits,), (num_maps, bits)):
        raise PlanningInputError(
            f"plan_segments: grid_bits must be uint8 of shape ({bits},) or ({num_maps}, "
            f"{bits}) for {h}x{w} maps, got {grid_bits.dtype} {grid_bits.shape}")
    for name, value in (("max_path_len", max_path_len), ("max_walk_len", max_walk_len)):
        if int(value) < 0:
            raise PlanningInputError(f"{name} must be >= 0, got {value}")
    rows = np.ascontiguousarray(grid_bits.reshape(-1, bits))
    which, seg = np.nonzero(active)
    cells = [np.asarray(c[which, seg], np.int64) for c in (starts, goals)]
    for name, c in zip(("start", "goal"), cells, strict=True):
        inside = _inside(c, h, w)
        flat = np.where(inside, c[:, 0] * w + c[:, 1], 0)
        row = rows[which if len(rows) > 1 else 0, flat >> 3]
        free = inside & ((row >> (7 - (flat & 7))) & 1 == 0)
        for i in np.flatnonzero(~free)[:1]:
            where = "off" if not inside[i] else "blocked on"
            raise PlanningInputError(
                f"plan_segments: segment {seg[i]} of map {which[i]}: the {name} "
                f"{c[i].tolist()} is {where} the {h}x{w} map")
    out = SegmentsResult(
        np.zeros(active.shape, np.bool_), np.full(active.shape, np.inf),
        np.zeros(active.shape, np.int32),
        np.full((num_maps, num_segments, int(max_path_len), 2), -1, np.int32),
        np.zeros(active.shape, np.int32), np.zeros((num_maps, bits), np.uint8),
        np.zeros((num_maps, bits), np.uint8),
        np.full((num_maps, int(max_walk_len), 2), -1, np.int32))
    if len(which):
        _plan_segments(_read_only(rows), h, w, *map(_read_only, (which, seg, *cells)),
                       _options((h, w), math.sqrt(2), False, 1.0, False), _NO_MAPS[0],
                       _workspace(h, w), out)
    return out
