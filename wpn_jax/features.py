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

Two ways to the rays, equal bit for bit: :func:`compute` marches each ray cell by cell
(the plain definition, for one agent cell); :func:`ray_tables` gives the first hits of
every cell of a batch of maps at once, a directional distance transform in O(H W) per
map, so that a rollout builds it once and a step's rays are 8 gathers
(:func:`from_ray_tables`). On a partial map a table belongs to one ``known`` mask: build
it again when the mask changes.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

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

    steps = ray_steps((height, width), ray_cap)
    k = jnp.arange(1, steps + 1, dtype=jnp.int32)  # (K,)
    rows = agent[0] + k[None, :] * DELTAS[:, 0, None]  # (8, K)
    cols = agent[1] + k[None, :] * DELTAS[:, 1, None]
    off_map = (rows < 0) | (rows >= height) | (cols < 0) | (cols >= width)
    hit = off_map | blocked[jnp.clip(rows, 0, height - 1), jnp.clip(cols, 0, width - 1)]
    # A ray with no hit within `steps` cells is longer than ray_cap: steps + 1 caps it.
    first = jnp.where(hit.any(axis=1), jnp.argmax(hit, axis=1) + 1, steps + 1)
    return _assemble(first, agent, goal, ray_cap, dist_cap)


@struct.dataclass
class RayTables:
    """The first ray hit of every cell of B maps in every direction (:func:`ray_tables`),
    in the layout its row scans leave (index it with :func:`from_ray_tables` or
    :meth:`take`). Maps are padded to S x S, S = max(H, W), with blocked cells past their
    bottom and right edges (a ray that reaches them has left the map: the same hit).
    ``[t, g, b, q]``: scan row t, group member g, map b, lane q."""

    straight: jax.Array  # (S, 4, B, S): N, S, W, E; lanes are columns for N, S, rows for W, E
    right: jax.Array  # (S, 2, B, S): NE, SE
    left: jax.Array  # (S, 2, B, S): NW, SW

    @property
    def num_maps(self) -> int:
        return self.straight.shape[2]

    def take(self, index) -> RayTables:
        """The tables of maps ``index`` (an integer array), in that order; a table of one
        map is shared by every agent (:func:`from_ray_tables`) and comes back as it is."""
        if self.num_maps == 1:
            return self
        return jax.tree.map(lambda x: x[:, :, index], self)


def ray_tables(grids, known=None, *, ray_cap: float = RAY_CAP) -> RayTables:
    """:func:`compute`'s first ray hits ``k`` (capped at ``ray_steps + 1`` as there) of
    every cell of B maps ``grids`` (B, H, W) (``known`` as there), all directions, in
    O(B H W): one ``lax.scan`` over the rows, uint8 while the cap fits.

    A ray towards row - 1 from (r, c) hits at k = 1 when (r - 1, c + dc) is blocked or off
    the map, else at 1 + the hit of that cell in the same direction: a recurrence from one
    row to the next (dc = +-1 shifts it by a lane). S, SE, SW are the same on the rows in
    reverse order, W and E on the transposed map. Pure JAX.
    """
    grids = jnp.asarray(grids, bool)
    num_maps, height, width = grids.shape
    side = max(height, width)
    cap = ray_steps((height, width), ray_cap) + 1
    dtype = jnp.uint8 if cap < np.iinfo(np.uint8).max else jnp.int32
    free = ~grids if known is None else ~grids & jnp.asarray(known, bool)
    free = jnp.pad(free, ((0, 0), (0, side - height), (0, side - width)))
    rows = jnp.moveaxis(free, 0, 1)  # (S, B, S): [r, b, c]
    cols = jnp.transpose(free, (2, 0, 1))  # [c, b, r]
    sources = jnp.stack([rows, rows[::-1], cols, cols[::-1]], axis=1)  # (S, 4, B, S)
    before = jnp.pad(sources[:-1], ((1, 0), (0, 0), (0, 0), (0, 0)))  # row 0: off the map

    def hit(ahead_free, ahead_hit):
        return jnp.where(ahead_free, jnp.minimum(ahead_hit + 1, cap), 1).astype(dtype)

    def step(hits, free_before):
        straight, right, left = hits
        ahead = free_before[:2]  # rows and reversed rows
        hits = (hit(free_before, straight),
                hit(_lane_shifted(ahead, 1), _lane_shifted(right, 1)),
                hit(_lane_shifted(ahead, -1), _lane_shifted(left, -1)))
        return hits, hits

    init = tuple(jnp.ones((n, num_maps, side), dtype) for n in (4, 2, 2))
    # ys as a tuple: concatenated into one array in the step they ran at half the speed.
    _, (straight, right, left) = jax.lax.scan(step, init, before)
    return RayTables(straight=straight, right=right, left=left)


def _lane_shifted(x, d_col: int):
    """``out[..., c] = x[..., c + d_col]`` for d_col = +-1, zero (False) past the edge."""
    if d_col > 0:
        return jnp.pad(x[..., 1:], [(0, 0)] * (x.ndim - 1) + [(0, 1)])
    return jnp.pad(x[..., :-1], [(0, 0)] * (x.ndim - 1) + [(1, 0)])


def first_hits(tables: RayTables, maps, rows, cols):
    """The first ray hits (..., 8) int32 of cells (rows, cols) of maps ``maps``
    (broadcastable integer arrays), in the action table's order."""
    last = tables.straight.shape[0] - 1
    st, right, left = tables.straight, tables.right, tables.left
    up, down = rows, last - rows
    hits = [st[up, 0, maps, cols], right[up, 0, maps, cols], st[last - cols, 3, maps, rows],
            right[down, 1, maps, cols], st[down, 1, maps, cols], left[down, 1, maps, cols],
            st[cols, 2, maps, rows], left[up, 0, maps, cols]]
    return jnp.stack(hits, axis=-1).astype(jnp.int32)


def from_ray_tables(tables: RayTables, agents, goals, *, ray_cap: float = RAY_CAP,
                    dist_cap: float = DIST_CAP):
    """:func:`compute`'s features (B, 12) of agents and goals (B, 2) on the B maps of
    ``tables`` (:func:`ray_tables` with the same ``ray_cap`` and ``known``), or all on its
    one map: 8 gathers."""
    agents = jnp.asarray(agents, jnp.int32)
    num_agents = agents.shape[0]
    if tables.num_maps not in (num_agents, 1):
        raise ValueError(f"ray tables of {tables.num_maps} maps for {num_agents} agents")
    maps = jnp.arange(num_agents) if tables.num_maps == num_agents else 0
    first = first_hits(tables, maps, agents[:, 0], agents[:, 1])
    return from_first_hits(first, agents, goals, ray_cap=ray_cap, dist_cap=dist_cap)


def from_first_hits(first, agents, goals, *, ray_cap: float = RAY_CAP,
                    dist_cap: float = DIST_CAP):
    """:func:`compute`'s features (B, 12) from the agents' first ray hits (B, 8)
    (:func:`first_hits`) and the agents and goals (B, 2)."""
    return jax.vmap(lambda f, a, g: _assemble(f, a, g, ray_cap, dist_cap))(
        first, jnp.asarray(agents, jnp.int32), jnp.asarray(goals, jnp.int32))


def ray_table(grid, known=None, *, ray_cap: float = RAY_CAP):
    """The first ray hits (H, W, 8) int32 of every cell of one map (:func:`ray_tables`):
    ``[r, c, i]`` is :func:`compute`'s k along action i from (r, c)."""
    grid = jnp.asarray(grid, bool)
    tables = ray_tables(grid[None], None if known is None else jnp.asarray(known)[None],
                        ray_cap=ray_cap)
    rows, cols = jnp.meshgrid(jnp.arange(grid.shape[0]), jnp.arange(grid.shape[1]),
                              indexing="ij")
    return first_hits(tables, 0, rows, cols)


def _assemble(first, agent, goal, ray_cap: float, dist_cap: float):
    """The 12 features from the first ray hits (8,) int32 and the two cells."""
    # Normalise by multiplying with the float32 reciprocal: XLA turns a division by a
    # constant into exactly that, so writing it out keeps jit and eager bit-identical.
    rays = jnp.minimum(first.astype(jnp.float32) * _RAY_STEP, jnp.float32(ray_cap))
    rays = rays * np.float32(1.0 / ray_cap)

    delta = (jnp.asarray(goal, jnp.int32) - agent).astype(jnp.float32)
    distance = jnp.sqrt(jnp.sum(delta * delta))
    direction = jnp.where(distance > 0, delta / jnp.where(distance > 0, distance, 1.0), 0.0)
    angle = jnp.arctan2(delta[0], delta[1])
    closeness = jnp.minimum(distance, jnp.float32(dist_cap)) * np.float32(1.0 / dist_cap)
    return jnp.concatenate([rays, direction, angle[None], closeness[None]])
