"""Bagging: every member of a global kernel rolls out, the best trace wins.

The member whose trace reached the goal with the shortest length wins; if none reached,
the member whose final cell is nearest the goal (Euclidean); ties go to the earliest
member. Single-shot bagging (the paper's "Bagging Mod.") is that rollout's winner as the
path.
"""

from __future__ import annotations

import time

import jax
import jax.numpy as jnp
import numpy as np

from wpn_jax import features, rollout
from wpn_jax.checks import check_int
from wpn_jax.errors import PlanningInputError
from wpn_jax.metrics import trace_lengths
from wpn_jax.outputs import PlannerOutput, distinct_cells, trace_output
from wpn_jax.wpn.kernels import GlobalKernel, _abstract_latents, _check_inputs, _latents


@jax.jit
def bag_winner(traces, goals) -> jax.Array:
    """The bagging rule on member traces (M, B, T + 1, 2) and goals (B, 2): (B,) int32.

    A trace reached when its last cell is the goal (rollouts freeze there). Reached
    members compete on length; when none reached, final cells on distance to the goal;
    ``argmin`` takes the earliest of equals.
    """
    traces = jnp.asarray(traces, jnp.int32)
    goals = jnp.asarray(goals, jnp.int32)
    final = traces[:, :, -1]
    reached = jnp.all(final == goals[None], axis=-1)
    distance = jnp.linalg.norm((final - goals[None]).astype(jnp.float32), axis=-1)
    key = jnp.where(reached.any(axis=0)[None],
                    jnp.where(reached, trace_lengths(traces, xp=jnp), jnp.inf), distance)
    return jnp.argmin(key, axis=0).astype(jnp.int32)


def _member_traces(groups, latents, grids, starts, goals, known, max_steps,
                   legal_moves_only=False, rays=None, ray_maps=None, num_steps=None,
                   min_confidence=None):
    """Every member's rollout trace from ``starts``: (M, B, max_steps + 1, 2). ``rays``:
    the maps' ``features.ray_tables`` (built here when not given), ``ray_maps`` which of
    them each map reads (``rollout.rollout_body``); ``num_steps``: a
    traced step count up to ``max_steps``; ``min_confidence``: where a member stops
    unsure (``rollout.rollout_body``)."""
    num_maps = starts.shape[0]
    rays = features.ray_tables(grids, known) if rays is None else rays
    traces, indices = [], []
    for group, latent in zip(groups, latents, strict=True):
        def one(params, latent, group=group):
            carry = jax.tree.map(lambda x: jnp.broadcast_to(x, (num_maps, *x.shape)),
                                 group.carry0)
            carry = (carry, latent) if group.with_latent else carry
            return rollout.rollout_body(group.step_fn, params, carry, grids, starts, goals,
                                        known, max_steps=max_steps,
                                        block_unknown_moves=known is not None,
                                        legal_moves_only=legal_moves_only, rays=rays,
                                        ray_maps=ray_maps, num_steps=num_steps,
                                        min_confidence=min_confidence).trace
        size = len(group.indices)
        if group.with_latent:
            traces.append(jax.vmap(one)(group.params, latent))
        elif jax.tree.leaves(group.params):
            traces.append(jax.vmap(lambda p, one=one: one(p, None))(group.params))
        else:  # no parameters (a hand-made kernel): the members are identical
            trace = one(group.params, None)
            traces.append(jnp.broadcast_to(trace, (size, *trace.shape)))
        indices.extend(group.indices)
    stacked = jnp.concatenate(traces, axis=0)
    return stacked[np.argsort(indices)]  # back to bagging order


_traces = jax.jit(_member_traces, static_argnames=("max_steps", "legal_moves_only"))


def bag_rollout(kernel: GlobalKernel, grids, starts, goals, known=None, *, max_steps: int):
    """Single-shot bagging: (winner (N,), winner traces (N, max_steps + 1, 2), the
    distinct cells of all members' traces (N,), NumPy, and the seconds the rollouts took;
    compiling for new shapes comes first, untimed)."""
    max_steps = check_int("max_steps", max_steps, 1)
    grids, starts, goals, known = _check_inputs(kernel, grids, starts, goals, known)
    n = len(starts)
    maps = np.broadcast_to(grids, (n, *grids.shape[-2:]))
    _traces.lower(kernel.groups, _abstract_latents(kernel, grids, known, n), maps, starts,
                  goals, known, max_steps=max_steps).compile()
    began = time.perf_counter()
    latents = _latents(kernel, grids, known, n)
    traces = _traces(kernel.groups, latents, maps, starts, goals, known, max_steps=max_steps)
    win = np.asarray(bag_winner(traces, goals))
    seconds = time.perf_counter() - began
    traces = np.asarray(traces)
    every = traces.transpose(1, 0, 2, 3).reshape(n, -1, 2)  # (N, M * (T + 1), 2)
    touched = distinct_cells(every, grids.shape[-1])
    return win, traces[win, np.arange(n)], touched, seconds


def make_bagging_planner(kernel: GlobalKernel, steps_per_side: float = 2.0):
    """A planners.Planner for single-shot bagging (the paper's "Bagging Mod."): each
    member rolls out at most ``steps_per_side * (H + W)`` steps, the winner's trace is the
    path. It runs no graph search; it touches the cells of every member's trace.
    Compilation is not timed."""
    if not isinstance(kernel, GlobalKernel):
        raise PlanningInputError(f"kernel must be a wpn.GlobalKernel, got {type(kernel).__name__}")

    def planner(grids, starts, goals) -> PlannerOutput:
        h, w = np.shape(grids)[-2:]
        max_steps = max(1, int(steps_per_side * (h + w)))
        _, trace, touched, seconds = bag_rollout(kernel, grids, starts, goals,
                                                 max_steps=max_steps)
        return trace_output(trace, goals, seconds, touched=touched)
    return planner
