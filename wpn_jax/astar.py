"""The A* local kernel: exact A*, weighted A*, Dijkstra and greedy best-first on a grid.

``plan`` (one query), ``plan_batch`` (many, one compiled loop) and ``plan_callback``
(a ``jax.pure_callback`` for jit / vmap / lax loops) share one numba search over a
padded, flat copy of the grid (an obstacle border removes bounds checks). The open list
is a binary heap on preallocated arrays with one int64 key per entry; the expanded cell's
best child takes over the root, open cells are decreased in place when their slot is
still known and pushed again otherwise (stale entries are skipped when popped).
Buffers are cached per thread and grid shape, and a generation stamp tells which cells
the current search has seen, so nothing of size H*W is cleared per query.

Counting (the same for every search-based planner): ``expanded`` = distinct cells
closed, the goal included when it is popped; ``generated`` = distinct cells put on the
open list, the start included; so ``expanded <= generated``.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import threading
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from numba import njit

import wpn_jax
from wpn_jax.actions import DELTAS, IS_DIAGONAL
from wpn_jax.errors import EnvironmentSetupError, PlanningInputError

# A heap key is one int64: f rounded to a multiple of 1/fscale in the high bits, a
# tie-break in the low _TIE_BITS. Rounding makes mathematically equal f-values reached
# through different float sums tie exactly, so the tie rule (smaller h, i.e. larger g)
# decides instead of rounding noise, and one integer compare orders two entries.
# The other tie rules rewrite those low bits: flipped (larger h, smaller g) or cleared
# (no rule: equal keys, so the heap's order decides).
_TIE_BITS = 20
_TIE_MASK = (1 << _TIE_BITS) - 1
_TIE_SCALE = 64.0  # h (or g, for greedy) in 1/64 steps; ties beyond 2**14 go to heap order
_KEY_MAX = np.iinfo(np.int64).max  # sentinel kept at hkey[n]
_POS_MASK = 0xFFFFFFFF
# The action table as compile-time constants of the kernel.
_DR = DELTAS[:, 0].astype(np.int64)
_DC = DELTAS[:, 1].astype(np.int64)
_DIAG = IS_DIAGONAL.copy()
# tie_break names -> (xor, and) masks the kernel applies to every key: keep the tie bits,
# flip them, or clear them. Branch-free: this runs for every generated cell.
TIE_BREAKS = {"large_g": (0, -1), "small_g": (_TIE_MASK, -1), "none": (0, ~_TIE_MASK)}


@dataclasses.dataclass(frozen=True, eq=False)
class PlanResult:
    """One query's result; masks are None unless ``return_masks`` was set."""

    success: bool
    length: float
    path: np.ndarray  # (N, 2) int32 (row, col), start and goal included; (0, 2) if none
    expanded: int
    generated: int
    expanded_mask: np.ndarray | None = None
    generated_mask: np.ndarray | None = None


@dataclasses.dataclass(frozen=True, eq=False)
class BatchPlanResult:
    """Per-query arrays of a batch; path rows past ``path_len`` are -1."""

    success: np.ndarray  # (N,) bool
    length: np.ndarray  # (N,) float64, inf where unreachable or inactive
    expanded: np.ndarray  # (N,) int64
    generated: np.ndarray  # (N,) int64
    expanded_mask: np.ndarray | None  # (N, H, W) bool
    generated_mask: np.ndarray | None  # (N, H, W) bool
    path: np.ndarray  # (N, max_path_len, 2) int32, padded with -1
    path_len: np.ndarray  # (N,) int32 cells on the path (may exceed max_path_len)


# ----------------------------------------------------------------------------- numba core
# Workspace ws = (blocked, g, parent, mark, state, hkey, hidx) over the padded grid,
# flat index (row + 1) * (W + 2) + col + 1. mark[c] = gen << 32 | (heap position + 1)
# while c is open in search number gen (the position is a hint, checked before use),
# exactly gen << 32 once closed, and anything smaller if this search has not seen c.


@njit(cache=True, nogil=True, inline="always")
def _priority(g, h, weight, greedy, fscale):
    if greedy:  # f = h; ties towards larger g
        tie = _TIE_MASK - min(np.int64(g * _TIE_SCALE), _TIE_MASK)
        return (np.int64(h * fscale + 0.5) << _TIE_BITS) | tie
    tie = min(np.int64(h * _TIE_SCALE + 0.5), _TIE_MASK)
    return (np.int64((g + weight * h) * fscale + 0.5) << _TIE_BITS) | tie


@njit(cache=True, nogil=True, inline="always")
def _sift_up(hkey, hidx, i, key, idx):
    """Place an entry at slot i or above it; return its slot."""
    while i > 0:
        up = (i - 1) >> 1
        if key >= hkey[up]:
            break
        hkey[i] = hkey[up]
        hidx[i] = hidx[up]
        i = up
    hkey[i] = key
    hidx[i] = idx
    return i


@njit(cache=True, nogil=True, inline="always")
def _sift_down(hkey, hidx, n, key, idx):
    """Place an entry at the root of a heap of n entries or below it; return its slot."""
    i = 0
    while True:
        child = 2 * i + 1
        if child >= n:
            break
        # Branch-free choice of the smaller child (hkey[n] is the sentinel): the branch
        # would be mispredicted half the time and cost more than the whole comparison.
        child += np.int64(hkey[child + 1] < hkey[child])
        if hkey[child] >= key:
            break
        hkey[i] = hkey[child]
        hidx[i] = hidx[child]
        i = child
    hkey[i] = key
    hidx[i] = idx
    return i


@njit(cache=True, nogil=True, inline="always")
def _pop_root(hkey, hidx, n):
    n -= 1
    key, idx = hkey[n], hidx[n]
    hkey[n] = _KEY_MAX
    if n > 0:
        _sift_down(hkey, hidx, n, key, idx)
    return n


@njit(cache=True, nogil=True)
def _fill_blocked(grid, blocked, wp):
    """Copy the grid into the padded buffer (its border stays blocked)."""
    h, w = grid.shape
    for r in range(h):
        src, dst = grid[r], blocked[(r + 1) * wp + 1:(r + 1) * wp + 1 + w]
        for c in range(w):  # an explicit loop over views: LLVM vectorises it
            dst[c] = src[c]


@njit(cache=True, nogil=True, inline="always")
def _relax_children(p, wp, inv_wp, t_rc, opts, ws, closed, ck, cq, new_at):
    """Update g and parent of p's improvable neighbours and fill their keys into ck, cq;
    new ones go to the generated list ``ws[7]`` from ``new_at`` on.

    Returns (how many, index of the smallest key, how many were new).
    """
    diag, cc, weight, greedy, tie_xor, tie_and, fscale = opts
    blocked, g, parent, mark = ws[0], ws[1], ws[2], ws[3]
    # row, col of p without an integer division (slow on this hot path)
    pr = np.int64(p * inv_wp)
    pr += (pr + 1) * wp <= p
    pr -= pr * wp > p
    pc, gp = p - pr * wp, g[p]
    m = best = new = 0
    for k in range(8):
        dr, dc, isdiag = _DR[k], _DC[k], _DIAG[k]
        q = p + dr * wp + dc
        if blocked[q]:
            continue
        if isdiag and not cc and (blocked[p + dr * wp] or blocked[p + dc]):
            continue  # Moving AI rule: a diagonal needs both straight cells free
        mq = mark[q]
        if mq == closed:
            continue  # never reopened: exact for weight <= 1, w-bounded above
        ng = gp + (diag if isdiag else 1.0)
        if mq > closed:
            if ng >= g[q]:
                continue
        else:
            ws[7][new_at + new] = q  # the cells generated so far, for the masks
            new += 1
        g[q] = ng
        parent[q] = p
        a, b = abs(pr + dr - t_rc[0]), abs(pc + dc - t_rc[1])
        # xor with _TIE_MASK maps tie bits t to _TIE_MASK - t: the opposite preference.
        ck[m] = (_priority(ng, max(a, b) + (diag - 1.0) * min(a, b), weight, greedy, fscale)
                 ^ tie_xor) & tie_and
        cq[m] = q
        if ck[m] < ck[best]:
            best = m
        m += 1
    return m, best, new


@njit(cache=True, nogil=True)
def _search(ws, wp, s, t, opts):
    """A* from s to t (padded flat indices). Returns (found, expanded, generated, closed)."""
    g, mark, state, hkey, hidx = ws[1], ws[3], ws[4], ws[5], ws[6]
    if state[0] >= 2**30:  # generation numbers about to overflow: forget all stamps
        mark[:] = 0
        state[0] = 0
    state[0] += 1
    closed = state[0] << 32
    t_rc, inv_wp = (t // wp, t % wp), 1.0 / wp
    g[s] = 0.0
    mark[s] = closed | 1
    ws[7][0] = s
    hkey[0], hidx[0], hkey[1] = 0, s, _KEY_MAX
    ck, cq = np.empty(8, np.int64), np.empty(8, np.int64)
    n, expanded, generated = 1, 0, 1
    while n > 0:
        p = hidx[0]
        if mark[p] == closed:  # a stale entry of a cell already expanded
            n = _pop_root(hkey, hidx, n)
            continue
        mark[p] = closed
        expanded += 1
        if p == t:
            return True, expanded, generated, closed
        m, best, new = _relax_children(p, wp, inv_wp, t_rc, opts, ws, closed, ck, cq,
                                       generated)
        generated += new
        if m == 0:
            n = _pop_root(hkey, hidx, n)
            continue
        # The best child often belongs at the root: taking the root's place saves the
        # pop's sift-down and the child's sift-up (tie-breaking towards larger g makes
        # this common). This stays inline: as a numba helper it ran 1.5x slower.
        mark[cq[best]] = closed | (_sift_down(hkey, hidx, n, ck[best], cq[best]) + 1)
        for j in range(m):
            q = cq[j]
            if j == best:
                continue
            i = (mark[q] & _POS_MASK) - 1
            if 0 <= i < n and hidx[i] == q:
                # q's entry is still in its slot: decrease it in place. A key that is not
                # smaller (greedy: g is only the tie) means that entry pops first anyway.
                if ck[j] < hkey[i]:
                    mark[q] = closed | (_sift_up(hkey, hidx, i, ck[j], q) + 1)
            else:  # lazy deletion: an old entry, if any, is skipped when popped
                mark[q] = closed | (_sift_up(hkey, hidx, n, ck[j], q) + 1)
                n += 1
                hkey[n] = _KEY_MAX
    return False, expanded, generated, closed


@njit(cache=True, nogil=True)
def _walk_path(parent, s, t, wp, out):
    """Write the path s..t as (row, col) into out (as many cells as fit); return its size."""
    count, p = 1, t
    while p != s:
        p = parent[p]
        count += 1
    p, i = t, count - 1
    while True:
        if i < out.shape[0]:
            out[i, 0], out[i, 1] = p // wp - 1, p % wp - 1
        if p == s:
            break
        p = parent[p]
        i -= 1
    return count


@njit(cache=True, nogil=True)
def _write_masks(ws, generated, closed, wp, emask, gmask):
    """Mark the search's generated cells (the first ``generated`` of ``ws[7]``) and the
    expanded ones among them in the all-False masks: O(generated), not O(H * W), which
    matters for the waypoint loop's many short segments."""
    mark, cells = ws[3], ws[7]
    for j in range(generated):
        p = cells[j]
        r, c = p // wp - 1, p % wp - 1
        gmask[r, c] = True
        emask[r, c] = mark[p] == closed


@njit(cache=True, nogil=True)
def _plan_one(grid, s, t, opts, ws, want_masks, emask, gmask):
    wp = grid.shape[1] + 2
    _fill_blocked(grid, ws[0], wp)
    si, ti = (s[0] + 1) * wp + s[1] + 1, (t[0] + 1) * wp + t[1] + 1
    found, expanded, generated, closed = _search(ws, wp, si, ti, opts)
    if want_masks:
        _write_masks(ws, generated, closed, wp, emask, gmask)
    if not found:
        return False, np.inf, np.empty((0, 2), np.int32), expanded, generated
    path = np.empty((_walk_path(ws[2], si, ti, wp, np.empty((0, 2), np.int32)), 2), np.int32)
    _walk_path(ws[2], si, ti, wp, path)
    return True, ws[1][ti], path, expanded, generated


@njit(cache=True, nogil=True)
def _plan_many(grids, starts, goals, active, opts, ws, want_masks, success, length, expanded,
               generated, emask, gmask, path, path_len):
    wp = grids.shape[2] + 2
    filled = -1
    for i in range(starts.shape[0]):
        if not active[i]:
            continue
        gi = 0 if grids.shape[0] == 1 else i
        if gi != filled:  # a shared grid is copied once for the whole batch
            _fill_blocked(grids[gi], ws[0], wp)
            filled = gi
        si = (starts[i, 0] + 1) * wp + starts[i, 1] + 1
        ti = (goals[i, 0] + 1) * wp + goals[i, 1] + 1
        found, expanded[i], generated[i], closed = _search(ws, wp, si, ti, opts)
        if want_masks:
            _write_masks(ws, generated[i], closed, wp, emask[i], gmask[i])
        if found:
            success[i] = True
            length[i] = ws[1][ti]
            path_len[i] = _walk_path(ws[2], si, ti, wp, path[i])


# ----------------------------------------------------------------------------- host side

_local = threading.local()


def _workspace(h: int, w: int) -> tuple:
    """Per-thread search buffers for an (h, w) grid, reused across queries."""
    cache = getattr(_local, "cache", None)
    if cache is None:
        cache = _local.cache = {}
    ws = cache.get((h, w))
    if ws is None:
        if len(cache) >= 4:  # bound the memory held for grids of many shapes
            cache.clear()
        size = (h + 2) * (w + 2)
        cap = 8 * h * w + 2  # each cell is expanded once and pushes <= 8; + the sentinel
        # np.empty for the large buffers: untouched pages cost nothing until used.
        ws = (np.ones(size, np.bool_), np.empty(size, np.float64), np.empty(size, np.int32),
              np.zeros(size, np.int64), np.zeros(1, np.int64), np.empty(cap, np.int64),
              np.empty(cap, np.int32), np.empty(size, np.int64))
        cache[(h, w)] = ws
    return ws


def check_grid(grid, ndim: int) -> np.ndarray:
    """``grid`` as a contiguous bool array of ``ndim`` dimensions, or PlanningInputError
    (wrong shape, an empty side, a value other than 0 / 1 such as NaN)."""
    arr = np.asarray(grid)
    if arr.ndim != ndim or 0 in arr.shape[-2:]:
        want = "(H, W)" if ndim == 2 else "(N, H, W) or (H, W)"
        raise PlanningInputError(f"grid must be a non-empty {want} array, got shape {arr.shape}")
    if arr.dtype != np.bool_:
        # A float or int grid is an occupancy map only if it holds 0 / 1: NaN or 0.5 would
        # otherwise turn into obstacles silently.
        values = np.asarray(arr, dtype=np.float64)
        bad = ~((values == 0) | (values == 1))
        if bad.any():
            cell = tuple(int(i) for i in np.argwhere(bad)[0])
            raise PlanningInputError(f"grid must be bool or hold only 0 / 1, got "
                                     f"{float(values[cell])} at {cell}")
    return np.ascontiguousarray(arr, dtype=np.bool_)


def _options(shape, diagonal_cost, corner_cutting, weight, greedy,
             tie_break: str = "large_g") -> tuple:
    """Checked options as the kernel takes them: (diag, cc, weight, greedy, tie_xor,
    tie_and, fscale)."""
    diagonal_cost, weight = float(diagonal_cost), float(weight)
    if tie_break not in TIE_BREAKS:
        raise PlanningInputError(f"tie_break must be one of {', '.join(TIE_BREAKS)}, got "
                                 f"{tie_break!r}")
    if not 1.0 <= diagonal_cost <= 2.0:  # the octile heuristic is exact only in [1, 2]
        raise PlanningInputError(f"diagonal_cost must be in [1, 2], got {diagonal_cost}")
    if not (weight >= 0.0 and math.isfinite(weight)):
        raise PlanningInputError(f"weight must be finite and >= 0, got {weight}")
    # Bound every priority (g <= 2 per cell, h <= 2 (H + W)) and give f the finest
    # rounding that keeps the key inside 63 bits.
    h, w = shape
    f_max = 2.0 * (h + w) + (0.0 if greedy else 2.0 * h * w + weight * 2.0 * (h + w))
    fscale = 2.0 ** (62 - _TIE_BITS - math.ceil(math.log2(f_max + 2.0)))
    tie_xor, tie_and = TIE_BREAKS[tie_break]
    return (diagonal_cost, bool(corner_cutting), weight, bool(greedy), np.int64(tie_xor),
            np.int64(tie_and), fscale)


def _read_only(arr: np.ndarray) -> np.ndarray:
    """A read-only view. numba compiles a kernel again for each writability of its
    arguments, and the waypoint loop's callback hands over read-only views of JAX
    buffers: every input array reaches the kernels read-only, so each compiles once."""
    view = arr.view()
    view.flags.writeable = False
    return view


def _as_cells(name: str, cells, n: int | None = None) -> np.ndarray:
    """Integer (row, col) cells: shape (2,), or (n, 2) when n is given (-1: not 2-D)."""
    arr = np.asarray(cells)
    shape = (2,) if n is None else (n, 2)
    integral = np.issubdtype(arr.dtype, np.integer) or (
        np.issubdtype(arr.dtype, np.floating) and bool(np.all(arr == np.round(arr))))
    if arr.shape != shape or not integral:
        want = "an integer (row, col)" if n is None else (
            f"an integer array of shape ({'N' if n < 0 else n}, 2)")
        raise PlanningInputError(f"{name} must be {want}, got {arr.tolist()!r}")
    return arr.astype(np.int64)


def _check_cell(name: str, cell: np.ndarray, grid: np.ndarray, where: str = "") -> None:
    (r, c), (h, w) = (int(v) for v in cell), grid.shape
    if not (0 <= r < h and 0 <= c < w):
        raise PlanningInputError(f"{where}{name} ({r}, {c}) is outside the {h}x{w} grid")
    if grid[r, c]:
        raise PlanningInputError(f"{where}{name} ({r}, {c}) is on an obstacle")


def _check_batch_cells(grids3, starts, goals, active) -> None:
    """Vectorised bounds and obstacle checks; the first bad active query raises."""
    h, w = grids3.shape[1:]
    which = np.arange(len(starts)) if grids3.shape[0] > 1 else np.zeros(len(starts), np.int64)
    bad = np.zeros(len(starts), np.bool_)
    for cells in (starts, goals):
        inside = (cells >= 0).all(1) & (cells[:, 0] < h) & (cells[:, 1] < w)
        r, c = np.where(inside, cells[:, 0], 0), np.where(inside, cells[:, 1], 0)
        bad |= ~inside | grids3[which, r, c]
    for i in np.flatnonzero(bad & active)[:1]:
        grid = grids3[which[i]]
        _check_cell("start", starts[i], grid, f"query {i}: ")
        _check_cell("goal", goals[i], grid, f"query {i}: ")


def plan(grid, start, goal, *, diagonal_cost: float = math.sqrt(2), corner_cutting: bool = False,
         weight: float = 1.0, greedy: bool = False, tie_break: str = "large_g",
         return_masks: bool = False) -> PlanResult:
    """Shortest 8-connected path from start to goal on ``grid`` (True = obstacle).

    ``weight`` scales the heuristic (0 = Dijkstra, > 1 = weighted A*); ``greedy`` ranks
    by the heuristic alone. ``tie_break`` orders entries of equal priority: "large_g"
    (nearer the goal first), "small_g" (the opposite) or "none" (heap order); it changes
    the cells searched, not the length found by exact A*. Raises PlanningInputError for
    bad input.
    """
    grid = check_grid(grid, 2)
    options = _options(grid.shape, diagonal_cost, corner_cutting, weight, greedy, tie_break)
    start, goal = _as_cells("start", start), _as_cells("goal", goal)
    _check_cell("start", start, grid)
    _check_cell("goal", goal, grid)
    h, w = grid.shape
    shape = (h, w) if return_masks else (0, 0)
    emask, gmask = np.zeros(shape, np.bool_), np.zeros(shape, np.bool_)
    found, length, path, expanded, generated = _plan_one(
        *map(_read_only, (grid, start, goal)), options, _workspace(h, w), bool(return_masks),
        emask, gmask)
    return PlanResult(bool(found), float(length), path, int(expanded), int(generated),
                      emask if return_masks else None, gmask if return_masks else None)


def plan_batch(grids, starts, goals, *, active=None, max_path_len: int | None = None,
               diagonal_cost: float = math.sqrt(2), corner_cutting: bool = False,
               weight: float = 1.0, greedy: bool = False, tie_break: str = "large_g",
               return_masks: bool = True) -> BatchPlanResult:
    """``plan`` for N queries in one compiled loop; grids (N, H, W) or one shared (H, W).

    Inactive rows are skipped (not validated). Paths longer than ``max_path_len``
    (default H*W) keep their first cells; ``path_len`` still gives the full count.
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
    options = _options((h, w), diagonal_cost, corner_cutting, weight, greedy, tie_break)
    _check_batch_cells(grids3, starts, goals, active)
    max_path_len = h * w if max_path_len is None else int(max_path_len)
    if max_path_len < 0:
        raise PlanningInputError(f"max_path_len must be >= 0, got {max_path_len}")
    mshape = (n, h, w) if return_masks else (0, h, w)
    out = dict(success=np.zeros(n, np.bool_), length=np.full(n, np.inf),
               expanded=np.zeros(n, np.int64), generated=np.zeros(n, np.int64),
               expanded_mask=np.zeros(mshape, np.bool_), generated_mask=np.zeros(mshape, np.bool_),
               path=np.full((n, max_path_len, 2), -1, np.int32), path_len=np.zeros(n, np.int32))
    _plan_many(*map(_read_only, (grids3, starts, goals, active)), options, _workspace(h, w),
               bool(return_masks), *out.values())
    if not return_masks:
        out["expanded_mask"] = out["generated_mask"] = None
    return BatchPlanResult(**out)


# ----------------------------------------------------------------------------- JAX callback


class CallbackResult(NamedTuple):
    """``plan_callback``'s outputs for one query (a leading batch axis under vmap)."""

    success: jax.Array  # () bool
    length: jax.Array  # () float (float32 unless x64 is enabled), inf when not found
    expanded: jax.Array  # () int32
    generated: jax.Array  # () int32
    expanded_mask: jax.Array  # (H, W) bool
    generated_mask: jax.Array  # (H, W) bool
    path: jax.Array  # (max_path_len, 2) int32, padded with -1
    path_len: jax.Array  # () int32


# Hold this while running (dispatching and waiting for) a program that calls
# plan_callback: such programs run one at a time in a process. Why: XLA's CPU pool runs
# the callback on one of its threads, and the callback's first step, a copy of its
# arguments, is queued on that pool too; as many such programs at once as the pool has
# threads (seen: two threads of a Dask worker on 2 cores) can hold every thread in a
# callback, each waiting for its copy, forever. Compile them outside it.
CALLBACK_PROGRAM_LOCK = threading.Lock()


def plan_callback(grid, start, goal, active=True, *, max_path_len: int,
                  diagonal_cost: float = math.sqrt(2), corner_cutting: bool = False,
                  weight: float = 1.0, greedy: bool = False,
                  tie_break: str = "large_g") -> CallbackResult:
    """``plan`` for one query as a host callback: usable inside jit, vmap and lax loops.

    An inactive query (``active`` False) is skipped. A bad active query raises
    PlanningInputError on the host, which surfaces as a runtime error of the computation.
    Run a program that calls it while holding :data:`CALLBACK_PROGRAM_LOCK` (as
    ``wpn.plan_batch`` does).
    """
    grid = jnp.asarray(grid, jnp.bool_)
    start, goal = jnp.asarray(start, jnp.int32), jnp.asarray(goal, jnp.int32)
    active = jnp.asarray(active, jnp.bool_)
    if grid.ndim != 2 or start.shape != (2,) or goal.shape != (2,) or active.shape != ():
        raise PlanningInputError(
            f"plan_callback takes one query (vmap it for batches): grid (H, W), start and "
            f"goal (2,), active (); got {grid.shape}, {start.shape}, {goal.shape}, "
            f"{active.shape}")
    if wpn_jax.xla_cpu_threads() < 2:  # see wpn_jax/__init__.py: it would hang
        raise EnvironmentSetupError(
            "plan_callback needs XLA's CPU thread pool to have 2 threads or more, and this "
            f"process gives it {wpn_jax.xla_cpu_threads()} (PJRT_NPROC / NPROC, else its "
            "usable cores): set PJRT_NPROC=2 before JAX starts, or import wpn_jax first")
    h, w = grid.shape
    _options((h, w), diagonal_cost, corner_cutting, weight, greedy, tie_break)  # fail now
    options = dict(diagonal_cost=diagonal_cost, corner_cutting=corner_cutting, weight=weight,
                   greedy=greedy, tie_break=tie_break)
    float_dtype = jnp.asarray(0.0).dtype
    scalar = functools.partial(jax.ShapeDtypeStruct, ())
    shapes = CallbackResult(
        scalar(jnp.bool_), scalar(float_dtype), scalar(jnp.int32), scalar(jnp.int32),
        jax.ShapeDtypeStruct((h, w), jnp.bool_), jax.ShapeDtypeStruct((h, w), jnp.bool_),
        jax.ShapeDtypeStruct((max_path_len, 2), jnp.int32), scalar(jnp.int32))
    host = functools.partial(_callback_host, max_path_len=max_path_len, float_dtype=float_dtype,
                             options=options)
    # "expand_dims": under vmap the host gets ONE call with the whole batch (a leading
    # axis; unbatched arguments get a size-1 axis, broadcast on the host), so a waypoint
    # loop costs one call per iteration. "sequential" would make one host call per query,
    # and "broadcast_all" would materialise a copy of a shared grid for every query.
    return jax.pure_callback(host, shapes, grid, start, goal, active,
                             vmap_method="expand_dims")


def _callback_host(grid, start, goal, active, *, max_path_len, float_dtype, options):
    """Host side of plan_callback: any number of leading batch axes, broadcast together."""
    grid, start, goal, active = (np.asarray(a) for a in (grid, start, goal, active))
    hw = grid.shape[-2:]
    lead = np.broadcast_shapes(grid.shape[:-2], start.shape[:-1], goal.shape[:-1],
                               active.shape)
    n = math.prod(lead)

    def flat(a, tail):
        return np.broadcast_to(a, lead + tail).reshape((n, *tail))

    # A grid shared by the batch stays one (H, W) map: plan_batch copies it once.
    grids = grid.reshape(hw) if math.prod(grid.shape[:-2]) == 1 else flat(grid, hw)
    res = plan_batch(grids, flat(start, (2,)), flat(goal, (2,)), active=flat(active, ()),
                     max_path_len=max_path_len, return_masks=True, **options)
    return CallbackResult(
        res.success.reshape(lead), res.length.astype(float_dtype).reshape(lead),
        res.expanded.astype(np.int32).reshape(lead),
        res.generated.astype(np.int32).reshape(lead),
        res.expanded_mask.reshape(lead + hw), res.generated_mask.reshape(lead + hw),
        res.path.reshape((*lead, max_path_len, 2)), res.path_len.reshape(lead))
