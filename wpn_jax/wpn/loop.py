"""The waypoint loop on the device: one jitted ``lax.while_loop`` for the whole batch.

Per iteration every member rolls out ``max_it`` steps from the current waypoint (fresh
carry) and the bag's winner's cells at :func:`waypoint_steps` are the next waypoints; a
map stops when its kernel reached the goal, its new end cell repeats an earlier waypoint
(the start and the current one included) or it holds ``max_waypoints`` waypoints;
otherwise A* plans each segment (``astar.plan_segments_callback``: every segment of an
iteration in one host call for the batch, finished maps skipped). :class:`LoopOptions`
holds the loop's settings, built once (from a config's ``eval`` section:
:meth:`LoopOptions.from_config`).

``max_it`` is a traced value of the compiled loop, not a static one: the rollouts run
``max_it`` steps in buffers of ``max_it_bound`` steps, so a sweep over ``max_it`` with one
``max_it_bound`` (its largest value) compiles the loop once.
"""

from __future__ import annotations

import dataclasses
import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from wpn_jax import astar, features
from wpn_jax.checks import check_bool, check_int
from wpn_jax.errors import PlanningInputError
from wpn_jax.metrics import move_counts
from wpn_jax.wpn.bagging import _member_traces, bag_winner
from wpn_jax.wpn.trail import _extend_trail, _Trail


@dataclasses.dataclass(frozen=True)
class LoopOptions:
    """The waypoint loop's settings (checked here, once).

    ``max_it``: steps of each rollout (the paper: 10 for WPN). ``waypoint_every`` (1 to
    ``max_it``, default ``max_it``): a waypoint every that many steps of the winner's
    trace, its end cell always (the default is the paper's: the end cell alone).
    ``max_it_bound`` (default ``max_it``): the longest rollout the compiled loop holds;
    loops that differ in ``max_it`` alone share a program when they share it (give a
    sweep's largest ``max_it``). Their results are those of their own ``max_it_bound``
    but where bag members reach the goal with traces of equal length: the float32 sums
    of those lengths (over buffers of another size) may then round apart differently
    and pick another winner (one kernel: never; benchmarks/README.md, "WPN's max_it sweep").
    ``legal_moves_only``: the kernels take their greedy move among those that would not be
    refused (``rollout.rollout``). ``max_waypoints`` (default H*W: no extra bound, since
    waypoints never repeat). ``erase_loops=False`` joins the segments as the paper does,
    loops kept. ``min_confidence`` (in (0, 1], default None; not in the paper): a member's
    rollout stops where its greedy move's probability falls below it
    (``rollout.rollout_body``), so the trace's end, a waypoint, is where the kernel is
    unsure: waypoints chosen by confidence, not every fixed number of steps.
    """

    max_it: int
    waypoint_every: int | None = None
    legal_moves_only: bool = False
    max_waypoints: int | None = None
    erase_loops: bool = True
    max_it_bound: int | None = None
    min_confidence: float | None = None

    def __post_init__(self):
        max_it = check_int("max_it", self.max_it, 1)
        bound = max_it if self.max_it_bound is None else check_int(
            "max_it_bound", self.max_it_bound, 1)
        if bound < max_it:
            raise PlanningInputError(f"max_it_bound must be at least max_it ({max_it}), got "
                                     f"{bound}")
        object.__setattr__(self, "max_it_bound", bound)
        every = max_it if self.waypoint_every is None else check_int(
            "waypoint_every", self.waypoint_every, 1)
        if every > max_it:
            raise PlanningInputError(f"waypoint_every must be at most max_it ({max_it}), got "
                                     f"{every}")
        if self.max_waypoints is not None:
            object.__setattr__(self, "max_waypoints",
                               check_int("max_waypoints", self.max_waypoints, 1))
        object.__setattr__(self, "max_it", max_it)
        object.__setattr__(self, "waypoint_every", every)
        object.__setattr__(self, "legal_moves_only",
                           check_bool("legal_moves_only", self.legal_moves_only))
        object.__setattr__(self, "erase_loops", check_bool("erase_loops", self.erase_loops))
        confidence = self.min_confidence
        if confidence is not None and not (isinstance(confidence, (int, float))
                                           and not isinstance(confidence, bool)
                                           and 0 < confidence <= 1):
            raise PlanningInputError(f"min_confidence must be a number in (0, 1] or None, "
                                     f"got {confidence!r}")
        object.__setattr__(self, "min_confidence",
                           None if confidence is None else float(confidence))

    @classmethod
    def from_config(cls, options, planner: str = "WPN") -> LoopOptions:
        """The loop of waypoint planner ``planner`` as a config's ``eval`` section sets it:
        WPN (the bag) ``wpn_max_it``, ``wpn_waypoint_every`` and ``wpn_legal_moves_only``;
        WPN-confident (the bag) the same but the end cell alone as the waypoint, rollouts
        stopping below ``wpn_min_confidence``;
        WPN-view / WPN-map (one kernel; also the partial-map robots) ``wpn_kernel_max_it``
        and the paper's loop otherwise; loops erased unless ``wpn_erase_loops`` is False."""
        if planner == "WPN":
            return cls(max_it=options.wpn_max_it, waypoint_every=options.wpn_waypoint_every,
                       legal_moves_only=options.wpn_legal_moves_only,
                       erase_loops=options.wpn_erase_loops)
        if planner == "WPN-confident":  # the end cell alone, where the kernels are unsure
            return cls(max_it=options.wpn_max_it, legal_moves_only=options.wpn_legal_moves_only,
                       erase_loops=options.wpn_erase_loops,
                       min_confidence=options.wpn_min_confidence)
        return cls(max_it=options.wpn_kernel_max_it, erase_loops=options.wpn_erase_loops)

    def static(self, height: int, width: int) -> dict:
        """The jitted loop's static arguments for H x W maps (``max_waypoints`` resolved;
        ``waypoint_every`` None for the end cell alone, whatever ``max_it``)."""
        every = None if self.waypoint_every == self.max_it else self.waypoint_every
        return dict(max_it_bound=self.max_it_bound, waypoint_every=every,
                    legal_moves_only=self.legal_moves_only, erase_loops=self.erase_loops,
                    min_confidence=self.min_confidence,
                    max_waypoints=(height * width if self.max_waypoints is None
                                   else self.max_waypoints))

    def traced(self) -> dict:
        """The jitted loop's traced arguments: ``max_it`` and its :func:`segment_cells`."""
        return dict(max_it=np.int32(self.max_it),
                    segment_limit=np.int32(segment_cells(self.max_it)))


@struct.dataclass
class _LoopState:
    cur: jax.Array  # (B, 2) current waypoint
    order: jax.Array  # (B, H, W) int32: 0 start, k the k-th waypoint, -1 none
    count: jax.Array  # (B,) waypoints so far
    active: jax.Array  # (B,) bool
    kernel_reached: jax.Array  # (B,) bool
    straight: jax.Array  # (B,) int32 straight moves of the segments so far
    diagonal: jax.Array  # (B,) int32 diagonal moves
    trail: _Trail | None  # the segments joined, loops erased (None: erase_loops=False)
    expanded: jax.Array  # (B, ceil(H*W / 8)) uint8 union, as bits (astar.pack_cells)
    generated: jax.Array  # (B, ceil(H*W / 8)) uint8 union, as bits
    rolled: jax.Array  # (B, H, W) bool: cells on any member's rollout
    expansions: jax.Array  # (B,) int32 expansions summed over the A* calls
    broken: jax.Array  # (B,) bool: a segment's A* failed or outgrew segment_cells, or
    # an iteration's walk outgrew its trace's bound (:func:`_take_segments`)
    it: jax.Array  # () int32


def segment_cells(max_it: int) -> int:
    """Cells of a segment's A* path at most: its cost <= the kernel trace's <= sqrt(2)
    * max_it, and every move costs >= 1."""
    return math.ceil(math.sqrt(2.0) * max_it) + 1


# The smallest batch a level rolls out. Why not 4: levels below 16 saved little run time
# and each level costs seconds of compiling per shape (benchmarks/README.md, "Figures
# from docstrings").
SMALLEST_LEVEL = 16


def batch_levels(num_maps: int) -> tuple[int, ...]:
    """Batch sizes the kernels roll out at: the whole batch, then quarters down to
    SMALLEST_LEVEL.

    Most maps finish in a few iterations while a few need many; rolling out only the
    active maps (gathered into the smallest level that holds them) saves most of the ray
    casts of the long tail. Each level is one more branch to compile.
    """
    sizes = [num_maps]
    while math.ceil(sizes[-1] / 4) >= SMALLEST_LEVEL:
        sizes.append(math.ceil(sizes[-1] / 4))
    return tuple(sizes)


def waypoint_steps(max_it: int, waypoint_every: int) -> tuple[int, ...]:
    """Steps of the bag's trace that become waypoints: every ``waypoint_every``-th, and
    the last (step ``max_it``)."""
    return tuple(range(waypoint_every, max_it, waypoint_every)) + (max_it,)


def _trace_steps(max_it, max_it_bound: int, waypoint_every: int | None):
    """(steps (K,), count): the :func:`waypoint_steps` of a traced ``max_it`` padded to
    the K of ``max_it_bound`` (the padding repeats ``max_it``), and how many are real.
    ``waypoint_every`` None: the end cell alone."""
    if waypoint_every is None:
        return jnp.reshape(max_it, (1,)), 1
    k = len(waypoint_steps(max_it_bound, waypoint_every))
    steps = jnp.minimum(waypoint_every * jnp.arange(1, k + 1, dtype=jnp.int32), max_it)
    return steps, (max_it + waypoint_every - 1) // waypoint_every


def _propose(groups, latents, maps, cur, goals, known, active, rolled, steps, max_it,
             max_it_bound, legal_moves_only, rays, min_confidence):
    """The bag's trace cells at ``steps`` (K,) (:func:`_trace_steps`) from every active
    map's current cell, (B, K, 2) (other maps get cur), and ``rolled`` (B, H, W) with
    every member's trace cells of the active maps added. The members roll out ``max_it``
    steps (traced) in buffers of ``max_it_bound``."""
    stay = jnp.broadcast_to(cur[:, None], (cur.shape[0], len(steps), 2))
    num_maps = cur.shape[0]
    n_active = active.sum()

    def level(size):
        def run():
            if size == num_maps:
                idx, valid = jnp.arange(num_maps), active
            else:
                idx = jnp.nonzero(active, size=size, fill_value=0)[0]
                valid = jnp.arange(size) < n_active
            pick = (lambda x: x[idx]) if size < num_maps else (lambda x: x)
            lats = tuple(None if x is None else x[:, idx] if size < num_maps else x
                         for x in latents)
            # The level's maps read their tables in place: copying them out cost more.
            ray_maps = idx if size < num_maps and rays.num_maps > 1 else None
            traces = _member_traces(groups, lats, pick(maps), pick(cur), pick(goals),
                                    None if known is None else pick(known), max_it_bound,
                                    legal_moves_only, rays, ray_maps, num_steps=max_it,
                                    min_confidence=min_confidence)
            win = bag_winner(traces, pick(goals))
            nxt = traces[win[:, None], jnp.arange(size)[:, None], steps[None]]
            rows = jnp.where(valid, idx, num_maps)  # num_maps: out of bounds, dropped
            on_trace = rolled.at[jnp.broadcast_to(rows[None, :, None], traces.shape[:-1]),
                                 traces[..., 0], traces[..., 1]].set(True, mode="drop")
            if size == num_maps:
                return jnp.where(valid[:, None, None], nxt, stay), on_trace
            return stay.at[rows].set(nxt, mode="drop"), on_trace
        return run

    sizes = batch_levels(num_maps)
    if len(sizes) == 1:
        return level(num_maps)()
    # sizes decrease: the branch is the smallest level that holds every active map
    branch = sum((n_active <= size).astype(jnp.int32) for size in sizes[1:])
    return jax.lax.switch(branch, [level(size) for size in sizes])


class _Segments(NamedTuple):
    """An iteration's segments, K a map (:func:`_chain`)."""

    starts: jax.Array  # (B, K, 2)
    ends: jax.Array  # (B, K, 2): the proposed cells
    planned: jax.Array  # (B, K) bool: A* plans this segment


def _chain(s: _LoopState, proposed, goals, num_steps, max_waypoints):
    """The segments of an iteration and the loop's state after them, before any A*.

    For each proposed cell (B, K, 2) in order: a map that reaches the goal stops; a cell
    that repeats a waypoint is passed over, or stops the map if it is the trace's end; any
    other cell is the next waypoint, A* planned from the current one. Which cells become
    waypoints does not depend on A*'s result, since every segment is found (the trace is
    free and legal: one that is not is a bug, and :func:`_take_segments` stops its map),
    so the whole iteration's A* is one host call. Cells at and past ``num_steps`` (the
    padding of a traced ``max_it``) are skipped.
    """
    batch = jnp.arange(s.cur.shape[0])

    def step(carry, cell_k):
        cur, order, count, active, kernel_reached = carry
        nxt, k = cell_k
        real = k < num_steps
        reached = jnp.all(nxt == goals, axis=1)
        old = order[batch, nxt[:, 0], nxt[:, 1]]
        repeat = old >= 0
        planned = real & active & ~reached & ~repeat
        new_count = count + planned
        order = order.at[batch, nxt[:, 0], nxt[:, 1]].set(jnp.where(planned, new_count, old))
        # A repeated cell inside the trace is passed over; a repeated end stops the map.
        goes_on = planned | (repeat & (k != num_steps - 1))
        still = active & ~reached & goes_on & (new_count < max_waypoints)
        carry = (jnp.where(planned[:, None], nxt, cur), order, new_count,
                 jnp.where(real, still, active), kernel_reached | (real & active & reached))
        return carry, (cur, planned)

    carry = (s.cur, s.order, s.count, s.active, s.kernel_reached)
    ks = jnp.arange(proposed.shape[1], dtype=jnp.int32)
    (cur, order, count, active, kernel_reached), (starts, planned) = jax.lax.scan(
        step, carry, (jnp.swapaxes(proposed, 0, 1), ks))
    segments = _Segments(jnp.swapaxes(starts, 0, 1), proposed, planned.T)
    return segments, s.replace(cur=cur, order=order, count=count, active=active,
                               kernel_reached=kernel_reached)


def _take_segments(s: _LoopState, segments: _Segments, res, segment_limit) -> _LoopState:
    """The state after the planned segments' A* results ``res`` (astar.SegmentsResult):
    moves counted and the trail extended by their walk (``res.walk``: the found paths
    joined in order, each one's first cell left out), searched cells added. A segment
    that A* did not find or found longer than ``segment_limit``, or a walk longer than
    its buffer (the segments' A* costs add up to at most the trace's, sqrt(2) * max_it,
    and every move costs at least 1: :func:`segment_cells` - 1 cells hold it), break the
    map (a bug: plan_batch raises) and stop it."""
    found = segments.planned & res.success
    broken = (segments.planned & ~res.success) | (found & (res.path_len > segment_limit))
    walk_len = jnp.where(found, res.path_len - 1, 0).sum(axis=1)
    broken = broken.any(axis=1) | (walk_len > res.walk.shape[1])
    # The walk's moves start at the iteration's first waypoint: its first segment's start.
    first = segments.starts[jnp.arange(len(walk_len)), jnp.argmax(segments.planned, axis=1)]
    straight, diagonal = move_counts(jnp.concatenate([first[:, None], res.walk], axis=1),
                                     jnp.minimum(walk_len, res.walk.shape[1]) + 1, jnp)
    trail = s.trail
    if trail is not None:
        trail = _extend_trail(trail, res.walk, walk_len)
    return s.replace(
        active=s.active & ~broken, straight=s.straight + straight,
        diagonal=s.diagonal + diagonal, trail=trail, expanded=s.expanded | res.expanded_bits,
        generated=s.generated | res.generated_bits,
        expansions=s.expansions + jnp.where(segments.planned, res.expansions, 0).sum(axis=1),
        broken=s.broken | broken)


def _loop_body(groups, latents, grids, grid_bits, rays, starts, goals, known, max_it,
               segment_limit, *, max_it_bound, max_waypoints, erase_loops, waypoint_every,
               legal_moves_only, min_confidence):
    """The loop (:class:`LoopOptions`: ``static`` by keyword, ``traced`` in place).
    ``grid_bits``: ``grids`` as ``astar.pack_cells`` packs them, the host's copy of the
    maps (packed once by the caller, whose final A* reads them too). ``rays``: the
    ray tables of :func:`ray_table_maps`, built once by the caller: the maps
    and ``known`` stay, and the rollouts gather from them."""
    num_maps = starts.shape[0]
    height, width = grids.shape[-2:]
    shared = grids.ndim == 2
    maps = jnp.broadcast_to(grids, (num_maps, height, width)) if shared else grids
    batch = jnp.arange(num_maps)
    steps, num_steps = _trace_steps(max_it, max_it_bound, waypoint_every)
    # The segments' path buffers hold max_it_bound's segments; max_it's are checked.
    seg_cells = segment_cells(max_it_bound)

    def cond(s: _LoopState):
        return jnp.any(s.active) & (s.it < max_waypoints)

    def body(s: _LoopState):
        proposed, rolled = _propose(groups, latents, maps, s.cur, goals, known, s.active,
                                    s.rolled, steps, max_it, max_it_bound, legal_moves_only,
                                    rays, min_confidence)
        segments, s = _chain(s.replace(rolled=rolled), proposed, goals, num_steps,
                             max_waypoints)
        res = astar.plan_segments_callback(grid_bits, (height, width), segments.starts,
                                           segments.ends, segments.planned, max_path_len=0,
                                           max_walk_len=seg_cells - 1)
        s = _take_segments(s, segments, res, segment_limit)
        return s.replace(it=s.it + 1)

    order = jnp.full((num_maps, height, width), -1, jnp.int32)
    order = order.at[batch, starts[:, 0], starts[:, 1]].set(0)
    no_cells = jnp.zeros((num_maps, grid_bits.shape[-1]), jnp.uint8)
    zeros = jnp.zeros(num_maps, jnp.int32)
    trail = None if not erase_loops else _Trail(  # the start alone, at place 0
        cells=jnp.zeros((num_maps, height * width), jnp.int32).at[:, 0].set(
            starts[:, 0] * width + starts[:, 1]),
        place=order,
        end=jnp.zeros(num_maps, jnp.int32))
    init = _LoopState(cur=starts, order=order, count=zeros,
                      active=jnp.ones(num_maps, bool), kernel_reached=jnp.zeros(num_maps, bool),
                      straight=zeros, diagonal=zeros, trail=trail, expanded=no_cells,
                      generated=no_cells, rolled=jnp.zeros((num_maps, height, width), bool),
                      expansions=zeros, broken=jnp.zeros(num_maps, bool),
                      it=jnp.zeros((), jnp.int32))
    return jax.lax.while_loop(cond, body, init)


def ray_table_maps(grids, known):
    """(maps, known) whose ray tables the loop's rollouts read (NumPy): the one map when
    every query shares one full map, else one map a query."""
    if grids.ndim == 2 and known is None:
        return grids[None], None
    return np.broadcast_to(grids, grids.shape if known is None else known.shape), known


# The last loop's ray tables' memory, written again by the next loop of the same shape: a
# fresh array a batch (49 MB for 1,500 64 x 64 maps) cost tens of ms of page faults. Only
# used while holding astar.CALLBACK_PROGRAM_LOCK, which one loop holds at a time.
_TABLE_BUFFER: list[np.ndarray] = []


def host_loop_rays(grids, known) -> features.RayTables:
    """The tables of :func:`ray_table_maps` (``features.host_ray_tables``) in the buffer
    the last loop's had, when the shape is the same. Call it, and run the loop that reads
    them to its end, holding ``astar.CALLBACK_PROGRAM_LOCK``."""
    maps, known = ray_table_maps(grids, known)
    if not (_TABLE_BUFFER and _TABLE_BUFFER[0].shape[:3] == maps.shape):
        _TABLE_BUFFER[:] = [features.host_table_buffer(maps.shape)]
    return features.host_ray_tables(maps, known, out=_TABLE_BUFFER[0])


_loop = jax.jit(_loop_body, static_argnames=("max_it_bound", "max_waypoints", "erase_loops",
                                             "waypoint_every", "legal_moves_only",
                                             "min_confidence"))


def cache_size() -> int:
    """Programs the jitted waypoint loop has compiled so far (compile-once checks)."""
    return _loop._cache_size()
