"""A* as a ``jax.pure_callback`` for jitted code: :func:`plan_callback` for one query
(one host call for a whole vmapped batch), and :func:`plan_segments_callback`, the waypoint
loop's local kernel: every segment of a loop iteration in one host call, with only what
the host needs crossing (maps and searched cells as bits, the planned segments alone)."""

from __future__ import annotations

import functools
import math
import threading
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

import wpn_jax
from wpn_jax.astar.heuristics import _check_heuristic_array, _named_input
from wpn_jax.astar.inputs import _check_diagonal_cost
from wpn_jax.astar.options import _options
from wpn_jax.astar.search import SegmentsResult, plan_batch, plan_segments
from wpn_jax.errors import EnvironmentSetupError, PlanningInputError


class CallbackResult(NamedTuple):
    """``plan_callback``'s outputs for one query (a leading batch axis under vmap)."""

    success: jax.Array  # () bool
    length: jax.Array  # () float (float32 unless x64 is enabled), inf when not found
    expanded: jax.Array  # () int32
    generated: jax.Array  # () int32
    expansions: jax.Array  # () int32, re-expansions included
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
                  weight: float = 1.0, greedy: bool = False, tie_break: str = "large_g",
                  heuristic="octile") -> CallbackResult:
    """``plan`` for one query as a host callback: usable inside jit, vmap and lax loops.

    ``heuristic``: a name (static) or an (H, W) float array of estimates (an operand:
    batched under vmap, one map per query, or shared). An inactive query (``active``
    False) is skipped. A bad active query (or bad estimates) raises PlanningInputError on
    the host, which surfaces as a runtime error of the computation. Run a program that
    calls it while holding :data:`CALLBACK_PROGRAM_LOCK` (as ``wpn.plan_batch`` does).
    """
    grid = jnp.asarray(grid, jnp.bool_)
    start, goal = jnp.asarray(start, jnp.int32), jnp.asarray(goal, jnp.int32)
    active = jnp.asarray(active, jnp.bool_)
    if grid.ndim != 2 or start.shape != (2,) or goal.shape != (2,) or active.shape != ():
        raise PlanningInputError(
            f"plan_callback takes one query (vmap it for batches): grid (H, W), start and "
            f"goal (2,), active (); got {grid.shape}, {start.shape}, {goal.shape}, "
            f"{active.shape}")
    _check_callback_threads("plan_callback")
    h, w = grid.shape
    operands = (grid, start, goal, active)
    if isinstance(heuristic, str):
        named = _named_input(heuristic, _check_diagonal_cost(diagonal_cost), (h, w))
    else:  # the values are checked on the host, where they are known
        heuristic = jnp.asarray(heuristic)
        _check_heuristic_array(heuristic, [(h, w)])
        operands, named = (*operands, heuristic), None
    _options((h, w), diagonal_cost, corner_cutting, weight, greedy, tie_break, named)  # fail now
    options = dict(diagonal_cost=diagonal_cost, corner_cutting=corner_cutting, weight=weight,
                   greedy=greedy, tie_break=tie_break)
    if named is not None:
        options["heuristic"] = heuristic
    float_dtype = jnp.asarray(0.0).dtype
    scalar = functools.partial(jax.ShapeDtypeStruct, ())
    shapes = CallbackResult(
        scalar(jnp.bool_), scalar(float_dtype), scalar(jnp.int32), scalar(jnp.int32),
        scalar(jnp.int32), jax.ShapeDtypeStruct((h, w), jnp.bool_),
        jax.ShapeDtypeStruct((h, w), jnp.bool_),
        jax.ShapeDtypeStruct((max_path_len, 2), jnp.int32), scalar(jnp.int32))
    host = functools.partial(_callback_host, max_path_len=max_path_len, float_dtype=float_dtype,
                             options=options)
    # "expand_dims": under vmap the host gets ONE call with the whole batch (a leading
    # axis; unbatched arguments get a size-1 axis, broadcast on the host), so a waypoint
    # loop costs one call per iteration. "sequential" would make one host call per query,
    # and "broadcast_all" would materialise a copy of a shared grid for every query.
    return jax.pure_callback(host, shapes, *operands, vmap_method="expand_dims")


def _callback_host(grid, start, goal, active, *estimates, max_path_len, float_dtype, options):
    """Host side of plan_callback: any number of leading batch axes, broadcast together;
    ``estimates``: the heuristic array, if one was given."""
    grid, start, goal, active = (np.asarray(a) for a in (grid, start, goal, active))
    estimates = [np.asarray(a) for a in estimates]
    hw = grid.shape[-2:]
    lead = np.broadcast_shapes(grid.shape[:-2], start.shape[:-1], goal.shape[:-1],
                               active.shape, *(a.shape[:-2] for a in estimates))
    n = math.prod(lead)

    def flat(a, tail):
        return np.broadcast_to(a, lead + tail).reshape((n, *tail))

    def per_query_maps(a):  # one shared (H, W) map stays one: plan_batch reads it once
        return a.reshape(hw) if math.prod(a.shape[:-2]) == 1 else flat(a, hw)

    if estimates:
        options = {**options, "heuristic": per_query_maps(estimates[0])}
    res = plan_batch(per_query_maps(grid), flat(start, (2,)), flat(goal, (2,)),
                     active=flat(active, ()), max_path_len=max_path_len, return_masks=True,
                     **options)
    return CallbackResult(
        res.success.reshape(lead), res.length.astype(float_dtype).reshape(lead),
        res.expanded.astype(np.int32).reshape(lead),
        res.generated.astype(np.int32).reshape(lead),
        res.expansions.astype(np.int32).reshape(lead),
        res.expanded_mask.reshape(lead + hw), res.generated_mask.reshape(lead + hw),
        res.path.reshape((*lead, max_path_len, 2)), res.path_len.reshape(lead))


def pack_cells(masks, xp=jnp):
    """(..., H, W) bool masks as (..., ceil(H*W / 8)) uint8 bits (``xp``: jnp or np)."""
    return xp.packbits(masks.reshape(*masks.shape[:-2], -1), axis=-1)


def unpack_cells(bits, shape, xp=np):
    """The inverse of :func:`pack_cells` for masks of ``shape`` (H, W)."""
    cells = xp.unpackbits(bits, axis=-1, count=shape[0] * shape[1])
    return cells.reshape(*bits.shape[:-1], *shape).astype(bool)


_CELLS_IN_BYTE = np.array([bin(byte).count("1") for byte in range(256)], np.uint8)


def count_cells(bits):
    """Cells set in masks packed by :func:`pack_cells`, (...,) int64 (NumPy)."""
    bits = np.asarray(bits, np.uint8)
    # np.bitwise_count (NumPy 2) is a few times faster than the table NumPy 1.26 needs.
    per_byte = (np.bitwise_count(bits) if hasattr(np, "bitwise_count")
                else np.take(_CELLS_IN_BYTE, bits))
    return per_byte.sum(axis=-1, dtype=np.int64)


def plan_segments_callback(grid_bits, shape, starts, goals, active, *, max_path_len: int,
                           max_walk_len: int = 0) -> SegmentsResult:
    """:func:`~wpn_jax.astar.search.plan_segments` (exact octile A* on the active
    segments of B maps, K segments a map) in one host call; usable inside jit and lax
    loops (not under vmap). Its arguments are that function's. Run the
    program holding :data:`CALLBACK_PROGRAM_LOCK`, as for :func:`plan_callback`.
    """
    num_maps, num_segments = active.shape
    if starts.shape != (num_maps, num_segments, 2) or goals.shape != starts.shape:
        raise PlanningInputError(
            f"plan_segments_callback: starts and goals must be (B, K, 2) = "
            f"{(num_maps, num_segments, 2)}, got {starts.shape} and {goals.shape}")
    _check_callback_threads("plan_segments_callback")
    bits = grid_bits.shape[-1]
    scalar = jax.ShapeDtypeStruct((num_maps, num_segments), jnp.int32)
    float_dtype = jnp.asarray(0.0).dtype
    shapes = SegmentsResult(
        jax.ShapeDtypeStruct((num_maps, num_segments), jnp.bool_),
        jax.ShapeDtypeStruct((num_maps, num_segments), float_dtype), scalar,
        jax.ShapeDtypeStruct((num_maps, num_segments, max_path_len, 2), jnp.int32), scalar,
        jax.ShapeDtypeStruct((num_maps, bits), jnp.uint8),
        jax.ShapeDtypeStruct((num_maps, bits), jnp.uint8),
        jax.ShapeDtypeStruct((num_maps, max_walk_len, 2), jnp.int32))
    host = functools.partial(_segments_host, shape=tuple(shape), max_path_len=max_path_len,
                             max_walk_len=max_walk_len, float_dtype=float_dtype)
    return jax.pure_callback(host, shapes, grid_bits, starts, goals, active)


def _segments_host(grid_bits, starts, goals, active, *, shape, max_path_len, max_walk_len,
                   float_dtype):
    """Host side of plan_segments_callback: :func:`~wpn_jax.astar.search.plan_segments`."""
    res = plan_segments(grid_bits, shape, starts, goals, active, max_path_len=max_path_len,
                        max_walk_len=max_walk_len)
    return res._replace(length=res.length.astype(float_dtype))


def _check_callback_threads(name: str) -> None:
    """A host callback hangs with fewer than 2 XLA CPU threads (wpn_jax/__init__.py)."""
    if wpn_jax.xla_cpu_threads() < 2:
        raise EnvironmentSetupError(
            f"{name} needs XLA's CPU thread pool to have 2 threads or more, and this "
            f"process gives it {wpn_jax.xla_cpu_threads()} (PJRT_NPROC / NPROC, else its "
            "usable cores): set PJRT_NPROC=2 before JAX starts, or import wpn_jax first")
