"""The view module's 12 inputs for an agent cell and a goal, in pure JAX (vmap it).

Order (the one place it is fixed; :data:`FEATURE_NAMES`):

- 0-7: per action of :mod:`wpn_jax.actions`, in its order, ``min(k * step, ray_cap) /
  ray_cap`` (float32; the division is a product with ``float32(1 / ray_cap)``) where
  ``k`` is the first ray step (k = 1, 2, ...) at which the cell
  ``agent + k * (d_row, d_col)`` is an obstacle, unknown (``known`` False) or off the map,
  and ``step`` is 1 straight or sqrt(2) diagonal;
- 8-9: the unit vector (d_row, d_col) from agent to goal, zeros at the goal;
- 10: ``atan2(d_row, d_col)`` in radians;
- 11: ``min(distance, dist_cap) / dist_cap``, Euclidean distance to the goal.

``ray_cap = 50`` and ``dist_cap = 100`` are the paper's; configs carry them as fields.
"""

from __future__ import annotations

import math

import jax.numpy as jnp
import numpy as np

from wpn_jax.actions import DELTAS, IS_DIAGONAL, NAMES

FEATURE_NAMES = (*(f"ray_{name}" for name in NAMES), "goal_dir_row", "goal_dir_col",
                 "goal_angle", "goal_distance")
NUM_FEATURES = len(FEATURE_NAMES)
RAY_CAP = 50.0
DIST_CAP = 100.0

# Ray step lengths in float32, as the features are computed.
_RAY_STEP = np.where(IS_DIAGONAL, np.float32(math.sqrt(2.0)), np.float32(1.0))


def ray_steps(shape: tuple[int, int], ray_cap: float) -> int:
    """How many cells a ray needs to test: past ``ray_cap`` the feature is 1 anyway, and
    past the map's longer side every ray has left the map."""
    return int(min(max(shape), math.ceil(ray_cap)))


def compute(grid, agent, goal, known=None, *, ray_cap: float = RAY_CAP,
            dist_cap: float = DIST_CAP):
    """The 12 features (float32) of ``agent`` heading for ``goal`` on a bool ``grid``
    (True = obstacle); ``known`` (bool, same shape) marks the cells seen so far.

    ``ray_cap`` must be a Python number (it sets how far rays are traced); ``agent`` and
    ``goal`` are (row, col) integer arrays. Pure JAX: jit and vmap it.
    """
    grid = jnp.asarray(grid, bool)
    blocked = grid if known is None else grid | ~jnp.asarray(known, bool)
    height, width = grid.shape
    agent = jnp.asarray(agent, jnp.int32)
    goal = jnp.asarray(goal, jnp.int32)

    steps = ray_steps((height, width), ray_cap)
    k = jnp.arange(1, steps + 1, dtype=jnp.int32)  # (K,)
    rows = agent[0] + k[None, :] * DELTAS[:, 0, None]  # (8, K)
    cols = agent[1] + k[None, :] * DELTAS[:, 1, None]
    off_map = (rows < 0) | (rows >= height) | (cols < 0) | (cols >= width)
    hit = off_map | blocked[jnp.clip(rows, 0, height - 1), jnp.clip(cols, 0, width - 1)]
    # A ray with no hit within `steps` cells is longer than ray_cap: steps + 1 caps it.
    first = jnp.where(hit.any(axis=1), jnp.argmax(hit, axis=1) + 1, steps + 1)
    # Normalise by multiplying with the float32 reciprocal: XLA turns a division by a
    # constant into exactly that, so writing it out keeps jit and eager bit-identical.
    rays = jnp.minimum(first.astype(jnp.float32) * _RAY_STEP, jnp.float32(ray_cap))
    rays = rays * np.float32(1.0 / ray_cap)

    delta = (goal - agent).astype(jnp.float32)
    distance = jnp.sqrt(jnp.sum(delta * delta))
    direction = jnp.where(distance > 0, delta / jnp.where(distance > 0, distance, 1.0), 0.0)
    angle = jnp.arctan2(delta[0], delta[1])
    closeness = jnp.minimum(distance, jnp.float32(dist_cap)) * np.float32(1.0 / dist_cap)
    return jnp.concatenate([rays, direction, angle[None], closeness[None]])
