"""A global kernel rolled out from start towards goal: one ``lax.scan`` over steps.

``rollout(step_fn, params, carry, grids, starts, goals, known=None, *, max_steps, ...)``
runs a policy on a batch of B maps at once. Per step:

1. the 12 view features of each map's agent cell and goal (the values of
   :func:`wpn_jax.features.compute`; the maps' :func:`~wpn_jax.features.ray_tables` are
   built once per call, so a step's rays are one gather);
2. ``carry, logits = step_fn(params, carry, features)`` on the whole batch: ``features``
   (B, 12) float32 in, ``logits`` (B, 8) in the action table's order out;
3. the greedy action ``argmax(logits)``; the move is checked per map (vmapped): a move
   onto an obstacle, off the map, or a diagonal whose two adjacent straight cells are not
   both free (no corner cutting, DESIGN.md) leaves the agent in place. The step counts.

Why the scan runs over steps with the batch inside (and not ``vmap`` of a per-map scan):
the learned kernels apply BatchNorm, which wants batched tensors, and one batched matmul
per step is cheaper than B tiny ones. Only the features and the movement are vmapped.

Each map stops on the first of: its agent is on the goal (``reached``); its current cell
has now been visited ``stuck_visits`` times (``stuck``; the start counts as the first
visit of its cell and staying in place after a blocked move as another visit); or
``max_steps`` steps. A stopped map is frozen: its cell repeats in the trace, its carry
keeps the value after its last step (every carry leaf must have the batch as leading
axis), its actions are -1. The policy still sees frozen maps' features each step (its
outputs for them are discarded): with BatchNorm in evaluation mode that changes nothing
for the others. The scan always runs ``max_steps`` steps.

Partial maps: with ``known`` (B, H, W) the features see unknown cells as blocked, as
``features.compute`` defines; moves are checked against the true ``grids`` by default
(the robot bumps into real obstacles and can drive into unseen free space). Pass
``block_unknown_moves=True`` to also refuse moves onto unknown cells (a rollout in the
planner's imagination on the known map only).

``legal_moves_only=True`` is not the paper's rule: the greedy action is taken among the
moves that would not be refused (WPN's bag uses it: ``eval.wpn_legal_moves_only``).

``rollout`` validates its inputs in Python (raising :class:`PlanningInputError`) and calls
one jitted function: it compiles once per shape and static argument (``step_fn``,
``max_steps``, ``stuck_visits``, ``ray_cap``, ``dist_cap``, ``block_unknown_moves``).
``step_fn`` is part of the cache key by hash: define it once (a module-level function),
not as a new lambda per call. :func:`rollout_body` is the unchecked pure body for use
inside a caller's own jit.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from wpn_jax import features
from wpn_jax.actions import DELTAS, DIAGONAL_COST, IS_DIAGONAL, NUM_ACTIONS
from wpn_jax.checks import check_cells, check_int
from wpn_jax.errors import PlanningInputError
from wpn_jax.metrics import trace_lengths

StepFn = Callable[[Any, Any, jax.Array], tuple[Any, jax.Array]]


@struct.dataclass
class RolloutResult:
    """One rollout per map of the batch (B maps, T = max_steps)."""

    trace: jax.Array  # (B, T + 1, 2) int32: cell after each step; [:, 0] = start
    steps: jax.Array  # (B,) int32: steps taken until the stop
    reached: jax.Array  # (B,) bool: stopped on the goal
    stuck: jax.Array  # (B,) bool: stopped by the visit rule
    final: jax.Array  # (B, 2) int32: the cell where the map stopped
    actions: jax.Array  # (B, T) int32: greedy action per step, -1 after the stop
    carry: Any  # the policy's carry after each map's last step


@struct.dataclass
class _State:
    cell: jax.Array  # (B, 2) int32
    visited: jax.Array  # (B, T + 1) int32: the flat cell (row * W + col) after each step,
    # -1 after the stop; a cell's visits are counted in it (no (H, W) count map to carry)
    done: jax.Array  # (B,) bool
    reached: jax.Array  # (B,) bool
    stuck: jax.Array  # (B,) bool
    steps: jax.Array  # (B,) int32
    carry: Any


def move(grid, cell, action, blocked_extra=None):
    """The cell after ``action`` from ``cell`` on one bool ``grid``: the target if the
    move is legal (on the map, free, and for a diagonal both adjacent straight cells
    free), else ``cell``. ``blocked_extra`` (bool, like grid) marks further blocked cells."""
    blocked = grid if blocked_extra is None else grid | blocked_extra
    height, width = grid.shape
    delta = jnp.asarray(DELTAS)[action]
    target = cell + delta

    def free(r, c):
        inside = (r >= 0) & (r < height) & (c >= 0) & (c < width)
        return inside & ~blocked[jnp.clip(r, 0, height - 1), jnp.clip(c, 0, width - 1)]

    corners_free = free(target[0], cell[1]) & free(cell[0], target[1])
    legal = free(target[0], target[1]) & (~jnp.asarray(IS_DIAGONAL)[action] | corners_free)
    return jnp.where(legal, target, cell)


# For each action, the actions towards its two straight components (a straight action's
# own twice): a move is legal when the neighbours in all of them are free.
_PARTS = np.array([[next(j for j, e in enumerate(DELTAS) if tuple(e) == (dr, 0)) if dr else i,
                    next(j for j, e in enumerate(DELTAS) if tuple(e) == (0, dc)) if dc else i]
                   for i, (dr, dc) in enumerate(DELTAS)])


def legal_from_first_hits(first):
    """Which of the 8 moves (..., 8) bool are legal from cells whose first ray hits
    (..., 8) are ``first`` (:func:`wpn_jax.features.first_hits`, of the blocked map the
    moves are checked against): a hit at 1 is a blocked or off-map neighbour, so a move
    is legal when its target and, for a diagonal, both straight neighbours it passes
    have hits beyond 1. The same rule as :func:`move`, read from the rays."""
    open_ = first > 1
    return open_ & open_[..., _PARTS[:, 0]] & open_[..., _PARTS[:, 1]]


def _freeze(active, new, old):
    """``new`` where the map is active, else ``old``, for leaves with a leading batch axis."""
    def pick(n, o):
        mask = active.reshape(active.shape + (1,) * (n.ndim - 1))
        return jnp.where(mask, n, o)
    return jax.tree.map(pick, new, old)


def rollout_body(step_fn: StepFn, params, carry, grids, starts, goals, known=None, *,
                 max_steps: int, stuck_visits: int = 5, ray_cap: float = features.RAY_CAP,
                 dist_cap: float = features.DIST_CAP, block_unknown_moves: bool = False,
                 legal_moves_only: bool = False, rays=None, ray_maps=None, num_steps=None,
                 min_confidence: float | None = None) -> RolloutResult:
    """The pure, unchecked body of :func:`rollout` (jit it yourself, or call ``rollout``).
    ``rays``: :func:`wpn_jax.features.ray_tables` of these ``grids`` and ``known`` with
    this ``ray_cap`` (when several rollouts share them), built here when not given.
    ``ray_maps``: (B,) int, the table of ``rays`` each map reads (None: map i the i-th,
    or every map the one table): rollouts of some of the maps read the tables of all of
    them in place instead of copying theirs out.

    ``num_steps``: a traced int in [1, max_steps] (None: max_steps), the steps to run, so
    that one compiled program serves every rollout length up to ``max_steps`` (the
    waypoint loop's ``max_it`` sweep). The buffers keep ``max_steps`` steps: every map
    stops after ``num_steps`` (its cell repeats in the rest of the trace, actions -1), and
    the steps before are those of a rollout with ``max_steps = num_steps``.

    ``min_confidence`` (a Python float in (0, 1], or None; not in the paper): a map whose
    greedy move has a softmax probability below it (of the logits the move is taken
    from, after ``legal_moves_only``'s mask) stops where it is, before that move, as if
    stuck: the kernel hands over where it is unsure (the waypoint loop's
    ``LoopOptions.min_confidence``)."""
    grids = jnp.asarray(grids, bool)
    starts = jnp.asarray(starts, jnp.int32)
    goals = jnp.asarray(goals, jnp.int32)
    num_maps = grids.shape[0]
    known = None if known is None else jnp.asarray(known, bool)
    unknown = ~known if known is not None and block_unknown_moves else None
    if rays is None:
        rays = features.ray_tables(grids, known, ray_cap=ray_cap)
    move_fn = jax.vmap(move) if unknown is None else jax.vmap(
        lambda g, c, a, u: move(g, c, a, u))
    # Where the rays see the map the moves are checked against (the true one, or with
    # unknown cells blocked too), the legal moves of legal_moves_only are the features'
    # own first hits, not 8 moves tried. Not otherwise: a step function that reads no
    # features (VIN's) lets XLA drop the rays, and one move checked costs 3 gathers.
    moves_from_rays = legal_moves_only and (known is None or block_unknown_moves)
    if ray_maps is None:
        ray_maps = jnp.arange(num_maps) if rays.num_maps == num_maps else 0
    deltas = jnp.asarray(DELTAS)
    width = grids.shape[2]

    at_goal = jnp.all(starts == goals, axis=1)
    visited = jnp.full((num_maps, max_steps + 1), -1, jnp.int32).at[:, 0].set(
        starts[:, 0] * width + starts[:, 1])
    init = _State(cell=starts, visited=visited, done=at_goal, reached=at_goal,
                  stuck=jnp.zeros(num_maps, bool), steps=jnp.zeros(num_maps, jnp.int32),
                  carry=carry)

    def step(state: _State, t):
        first = features.first_hits(rays, ray_maps, state.cell[:, 0], state.cell[:, 1])
        feats = features.from_first_hits(first, state.cell, goals, ray_cap=ray_cap,
                                         dist_cap=dist_cap)
        new_carry, logits = step_fn(params, state.carry, feats)
        if logits.shape != (num_maps, NUM_ACTIONS):
            raise PlanningInputError(f"step_fn must return logits of shape ({num_maps}, "
                                     f"{NUM_ACTIONS}), got {logits.shape}")
        extra = () if unknown is None else (unknown,)
        if legal_moves_only:  # greedy among the moves that would not be refused
            if moves_from_rays:
                allowed = legal_from_first_hits(first)  # (B, 8)
            else:
                targets = jax.vmap(lambda a: move_fn(grids, state.cell,
                                                     jnp.full(num_maps, a, jnp.int32), *extra)
                                   )(jnp.arange(NUM_ACTIONS))
                allowed = jnp.any(targets != state.cell[None], axis=-1).T
            logits = jnp.where(allowed, logits, -jnp.inf)
        action = jnp.argmax(logits, axis=-1).astype(jnp.int32)
        if moves_from_rays:
            legal = jnp.take_along_axis(allowed, action[:, None], axis=1)[:, 0]
            moved = jnp.where(legal[:, None], state.cell + deltas[action], state.cell)
        else:
            moved = move_fn(grids, state.cell, action, *extra)
        active, done = ~state.done, state.done
        if min_confidence is not None:  # unsure maps stop before the move (NaN: no legal one)
            unsure = active & ~(jax.nn.softmax(logits, axis=-1).max(axis=-1) >= min_confidence)
            active, done = active & ~unsure, done | unsure
        cell = jnp.where(active[:, None], moved, state.cell)
        flat = cell[:, 0] * width + cell[:, 1]
        visited = state.visited.at[:, t + 1].set(jnp.where(active, flat, -1))
        reached = active & jnp.all(cell == goals, axis=1)
        count = jnp.sum(visited == flat[:, None], axis=1)
        stuck = active & ~reached & (count >= stuck_visits)
        new = _State(cell=cell, visited=visited, done=done | reached | stuck,
                     reached=state.reached | reached, stuck=state.stuck | stuck,
                     steps=state.steps + active.astype(jnp.int32),
                     carry=_freeze(active, new_carry, state.carry))
        return new, jnp.where(active, action, -1)

    def body(state: _State, t):
        # No lax.cond to skip the policy once every map has stopped: measured 4-40x slower on
        # 1500 64x64 maps (the branches seemed to copy the (B, H, W) visit counts each step,
        # which the state held then).
        state, action = step(state, t)
        return state, (state.cell, action)

    if num_steps is None:
        final, (cells, actions) = jax.lax.scan(body, init, jnp.arange(max_steps))
        trace = jnp.concatenate([starts[:, None], jnp.swapaxes(cells, 0, 1)], axis=1)
        actions = actions.T
    else:  # a while loop over num_steps steps, writing into buffers of max_steps
        def write(t, loop):
            state, trace, actions = loop
            state, (cell, action) = body(state, t)
            return state, trace.at[:, t + 1].set(cell), actions.at[:, t].set(action)

        trace = jnp.broadcast_to(starts[:, None], (num_maps, max_steps + 1, 2))
        actions = jnp.full((num_maps, max_steps), -1, jnp.int32)
        final, trace, actions = jax.lax.fori_loop(0, num_steps, write,
                                                  (init, trace, actions))
        after = jnp.arange(max_steps + 1)[None, :, None] > num_steps  # as if frozen
        trace = jnp.where(after, final.cell[:, None], trace)
    return RolloutResult(trace=trace, steps=final.steps, reached=final.reached,
                         stuck=final.stuck, final=final.cell, actions=actions,
                         carry=final.carry)


_STATIC = ("step_fn", "max_steps", "stuck_visits", "ray_cap", "dist_cap",
           "block_unknown_moves", "legal_moves_only")
_rollout_jit = jax.jit(rollout_body, static_argnames=_STATIC)


def _check_inputs(carry, grids, starts, goals, known) -> None:
    grid_arr = np.asarray(grids)
    if grid_arr.ndim != 3 or 0 in grid_arr.shape:
        raise PlanningInputError(f"grids must be a non-empty (B, H, W) array, got shape "
                                 f"{grid_arr.shape}")
    if grid_arr.dtype != np.bool_:
        raise PlanningInputError(f"grids must be bool (True = obstacle), got {grid_arr.dtype}")
    if known is not None and np.shape(known) != grid_arr.shape:
        raise PlanningInputError(f"known must have the grids' shape {grid_arr.shape}, got "
                                 f"{np.shape(known)}")
    check_cells("starts", starts, grid_arr)
    check_cells("goals", goals, grid_arr)
    for path, leaf in jax.tree_util.tree_leaves_with_path(carry):
        if np.ndim(leaf) < 1 or np.shape(leaf)[0] != grid_arr.shape[0]:
            raise PlanningInputError(
                f"carry leaf {jax.tree_util.keystr(path)} must have the batch "
                f"({grid_arr.shape[0]}) as leading axis, got shape {np.shape(leaf)}")


def rollout(step_fn: StepFn, params, carry, grids, starts, goals, known=None, *,
            max_steps: int, stuck_visits: int = 5, ray_cap: float = features.RAY_CAP,
            dist_cap: float = features.DIST_CAP, block_unknown_moves: bool = False,
            legal_moves_only: bool = False) -> RolloutResult:
    """Roll ``step_fn`` out greedily on B maps (module docstring: semantics).

    ``grids`` (B, H, W) bool, True = obstacle; ``starts``, ``goals`` (B, 2) integer
    (row, col) on free cells; ``known`` optional (B, H, W) bool; ``carry`` a pytree
    whose leaves have leading axis B; ``step_fn(params, carry, features (B, 12)) ->
    (carry, logits (B, 8))`` a hashable function (jit static argument).
    ``stuck_visits >= 2``; pass more than ``max_steps + 1`` to switch the rule off.
    Raises PlanningInputError for bad input. Jitted: one compile per shape and statics.
    """
    return _rollout_jit(**_prepared(step_fn, params, carry, grids, starts, goals, known,
                                    max_steps, stuck_visits, ray_cap, dist_cap,
                                    block_unknown_moves, legal_moves_only))


def precompile(step_fn: StepFn, params, carry, grids, starts, goals, known=None, *,
               max_steps: int, stuck_visits: int = 5, ray_cap: float = features.RAY_CAP,
               dist_cap: float = features.DIST_CAP, block_unknown_moves: bool = False,
               legal_moves_only: bool = False) -> None:
    """Compile :func:`rollout` for these arguments without running it, so that a planner
    can time its rollout apart from the compilation (the next ``rollout`` call with the
    same shapes finds the program in jit's cache)."""
    _rollout_jit.lower(**_prepared(step_fn, params, carry, grids, starts, goals, known,
                                   max_steps, stuck_visits, ray_cap, dist_cap,
                                   block_unknown_moves, legal_moves_only)).compile()


def _prepared(step_fn, params, carry, grids, starts, goals, known, max_steps, stuck_visits,
              ray_cap, dist_cap, block_unknown_moves, legal_moves_only) -> dict:
    """The checked arguments of the jitted rollout, every one by keyword and the statics
    normalised: jit keys its cache on how they are passed."""
    max_steps = check_int("max_steps", max_steps, 1)
    stuck_visits = check_int("stuck_visits", stuck_visits, 2)
    _check_inputs(carry, grids, starts, goals, known)
    return dict(params=params, carry=carry, grids=grids, starts=starts, goals=goals,
                known=known, step_fn=step_fn, max_steps=max_steps, stuck_visits=stuck_visits,
                ray_cap=float(ray_cap), dist_cap=float(dist_cap),
                block_unknown_moves=bool(block_unknown_moves),
                legal_moves_only=bool(legal_moves_only))


def cache_size() -> int:
    """Programs the jitted rollout has compiled so far (for compile-once checks)."""
    return _rollout_jit._cache_size()


def path(result: RolloutResult, index: int) -> np.ndarray:
    """The cells map ``index`` visited, (N, 2) int32, start first, with the repeats of
    blocked moves and of the frozen tail removed (consecutive duplicates dropped)."""
    trace = np.asarray(result.trace[index])[: int(result.steps[index]) + 1]
    keep = np.ones(len(trace), bool)
    keep[1:] = np.any(trace[1:] != trace[:-1], axis=1)
    return trace[keep]


def path_lengths(result: RolloutResult, diagonal_cost: float = DIAGONAL_COST) -> np.ndarray:
    """Length of each map's trace, (B,) float64 (``metrics.path_length`` of :func:`path`,
    vectorised)."""
    return trace_lengths(np.asarray(result.trace), diagonal_cost)


# Unit vectors of the 8 actions, for the hand-made kernel below.
_UNIT = (DELTAS / np.where(IS_DIAGONAL, math.sqrt(2.0), 1.0)[:, None]).astype(np.float32)


def towards_goal_step(params, carry, feats):
    """A hand-made kernel (no learning): the action closest in angle to the straight line
    to the goal, from features 8-9. Ignores obstacles, so it stalls behind walls. Use as a
    baseline or test kernel; ``params`` and ``carry`` pass through unchanged."""
    return carry, feats[:, 8:10] @ jnp.asarray(_UNIT).T
