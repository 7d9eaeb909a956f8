"""VIN (Tamar et al. 2016) as a planner: the trained network's value maps
(:mod:`wpn_jax.models.vin`), rolled out greedily once; its weights found in
``weights/`` per map size (``vin8`` ... ``vin64``) or named (``vin64``: VIN64)."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
from flax import nnx

from wpn_jax.checkpoint import WEIGHTS_DIR
from wpn_jax.checks import check_cells
from wpn_jax.errors import MissingWeightsError
from wpn_jax.models.vin import VIN, policy_maps
from wpn_jax.outputs import Planner, PlannerOutput
from wpn_jax.planners.kernels import timed_rollout
from wpn_jax.planners.search import as_query_batch
from wpn_jax.rollout import move
from wpn_jax.vin_weights import load_vin


def vin_step(params, carry, feats):
    """A :mod:`wpn_jax.rollout` step function: ``params = (ValueMaps, grids (B, H, W))``
    from :func:`vin_policy`, ``carry`` = the agent cells (B, 2).

    The rollout hands its step functions features, not cells, so the step tracks the
    cell itself with the rollout's own :func:`~wpn_jax.rollout.move` and the same greedy
    action (the rollout freezes the carry of stopped maps, so the two never disagree).
    Not for ``legal_moves_only`` rollouts, whose masked argmax this step does not see.
    """
    del feats  # VIN reads the map, not the ray casts (XLA drops their computation)
    value_maps, grids = params
    cells = carry
    logits = value_maps.logits(cells)
    action = jnp.argmax(logits, axis=-1).astype(jnp.int32)
    return jax.vmap(move)(grids, cells, action), logits


def vin_policy(model: VIN, grids, starts, goals):
    """(step_fn, params, carry) for ``rollout.rollout`` of ``model`` on B maps."""
    graphdef, state = nnx.split(model)
    grids = jnp.asarray(grids, bool)
    value_maps = policy_maps(graphdef, state, grids, jnp.asarray(goals, jnp.int32))
    return vin_step, (value_maps, grids), jnp.asarray(starts, jnp.int32)


def per_size_vin_weights(h: int, w: int) -> str | None:
    """The per-size VIN's weights for H x W maps: ``weights/vin<S>`` for S x S maps (the
    paper's), none for other maps."""
    return f"vin{h}" if h == w else None


def vin_weights_name(h: int, w: int, weights: str | None = None) -> str:
    """The exported weights (``weights/<it>``) a VIN planner uses on H x W maps:
    ``weights`` when given, else the per-size VIN's; MissingWeightsError when absent."""
    name = weights or per_size_vin_weights(h, w)
    if name is None or not (WEIGHTS_DIR / name).is_dir():
        raise MissingWeightsError(
            f"no VIN weights for {h}x{w} maps ({WEIGHTS_DIR / str(name)}); train them: "
            "python train.py --config vin<S> --export weights/vin<S>")
    return name


def vin_models(model=None, weights: str | None = None):
    """``model_for(h, w) -> VIN``: ``model`` for every map size, else the weights of
    :func:`vin_weights_name`, each loaded once."""
    loaded = {}

    def model_for(h: int, w: int):
        if model is not None:
            return model
        name = vin_weights_name(h, w, weights)
        if name not in loaded:
            loaded[name] = load_vin(WEIGHTS_DIR / name)[0]
        return loaded[name]

    return model_for


def checked_queries(grids, starts, goals):
    """A planner's query batch (:func:`as_query_batch`) with its cells checked."""
    grids, starts, goals = as_query_batch(grids, starts, goals)
    check_cells("starts", starts, grids)
    check_cells("goals", goals, grids)
    return grids, starts, goals


def compile_policy_maps(vin: VIN, num_maps: int, h: int, w: int) -> None:
    """Compile :func:`~wpn_jax.models.vin.policy_maps` for this batch shape, so that a
    planner times the value iteration apart from its compilation."""
    graphdef, state = nnx.split(vin)
    policy_maps.lower(graphdef, state, jax.ShapeDtypeStruct((num_maps, h, w), bool),
                      jax.ShapeDtypeStruct((num_maps, 2), np.int32)).compile()


def vin_planner(model=None, *, weights: str | None = None,
                steps_per_side: float = 2.0) -> Planner:
    """The VIN rolled out greedily once (a blocked move stays; the stuck rule; at most
    ``steps_per_side * (H + W)`` steps). ``model``: one trained VIN for every map size;
    else the exported weights ``weights/<weights>`` (``"vin64"``: the paper's VIN64), or
    by default ``weights/vin<S>`` for S x S maps (the paper's per-size VIN). Timed: the
    value iteration and the rollout, not the compilation or the loading."""
    model_for = vin_models(model, weights)

    def plan(grids, starts, goals) -> PlannerOutput:
        grids, starts, goals = checked_queries(grids, starts, goals)
        n, h, w = grids.shape
        vin = model_for(h, w)
        max_steps = max(1, int(steps_per_side * (h + w)))
        compile_policy_maps(vin, n, h, w)
        out = timed_rollout(lambda: vin_policy(vin, grids, starts, goals), grids, starts,
                            goals, max_steps)
        # Value iteration updates every cell of the map: that is what VIN touches.
        return dataclasses.replace(out, touched=np.full(n, h * w, np.int64))

    return plan
