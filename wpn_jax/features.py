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

Three ways to the rays, equal bit for bit: :func:`compute` marches each ray cell by
cell (:func:`marched_hits`, the plain definition, for one agent cell); :func:`ray_tables`
gives the first hits of every cell of a batch of maps at once, a directional distance
transform in O(H W) per map, with a cell's 8 hits side by side, so that a rollout builds
them once and a step's rays are one gather (:func:`first_hits`, :func:`from_ray_tables`);
:func:`host_ray_tables` builds the same tables from NumPy maps in a numba loop, for a
caller that holds its maps on the host before its jitted program (XLA's CPU backend runs
the row scan slower: benchmarks/README.md). On a partial map a table belongs to one
``known`` mask: build it again when the mask changes.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct
from numba import njit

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
    agent = jnp.asarray(agent, jnp.int32)
    first = marched_hits(grid, agent, known, ray_cap=ray_cap)
    return _assemble(first, agent, goal, ray_cap, dist_cap)


def marched_hits(grid, agent, known=None, *, ray_cap: float = RAY_CAP):
    """:func:`compute`'s first ray hits (8,) int32 of ``agent``, each ray marched cell by
    cell (capped at ``ray_steps + 1``, as the tables cap them)."""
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
    return jnp.where(hit.any(axis=1), jnp.argmax(hit, axis=1) + 1, steps + 1).astype(jnp.int32)


@struct.dataclass
class RayTables:
    """The first ray hit of every cell of B maps in every direction (:func:`ray_tables`):
    ``hits[b, r, c, i]`` is :func:`compute`'s k from (r, c) of map b along action i
    (capped at ``ray_steps + 1``), uint8 while the cap fits, else int32. A cell's 8 hits
    are adjacent, so a rollout step reads them in one gather."""

    hits: jax.Array  # (B, H, W, 8)

    @property
    def num_maps(self) -> int:
        return self.hits.shape[0]


def ray_tables(grids, known=None, *, ray_cap: float = RAY_CAP) -> RayTables:
    """:func:`compute`'s first ray hits of every cell of B maps ``grids`` (B, H, W)
    (``known`` as there), all directions, in O(B H W): one ``lax.scan`` over the rows.

    A ray towards row - 1 from (r, c) hits at k = 1 when (r - 1, c + dc) is blocked or off
    the map, else at 1 + the hit of that cell in the same direction: a recurrence from one
    row to the next (dc = +-1 shifts it by a lane). S, SE, SW are the same on the rows in
    reverse order, W and E on the transposed map. The maps are padded to S x S, S =
    max(H, W), with blocked cells past their bottom and right edges (a ray that reaches
    them has left the map: the same hit). Pure JAX.
    """
    grids = jnp.asarray(grids, bool)
    num_maps, height, width = grids.shape
    side = max(height, width)
    cap, dtype = _table_dtype((height, width), ray_cap)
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
    # [t, g, b, q]: scan row t, group member g, map b, lane q.
    _, (straight, right, left) = jax.lax.scan(step, init, before)

    def by_row(x):  # [t = r, b, q = c] -> [b, r, c]
        return jnp.transpose(x, (1, 0, 2))

    def by_col(x):  # [t = c, b, q = r] -> [b, r, c]
        return jnp.transpose(x, (1, 2, 0))

    planes = [by_row(straight[:, 0]), by_row(right[:, 0]), by_col(straight[::-1, 3]),
              by_row(right[::-1, 1]), by_row(straight[::-1, 1]), by_row(left[::-1, 1]),
              by_col(straight[:, 2]), by_row(left[:, 0])]  # the action table's order
    return RayTables(jnp.stack(planes, axis=-1)[:, :height, :width])


def _table_dtype(shape: tuple[int, int], ray_cap: float):
    """(cap, dtype) of the tables of H x W maps: the capped hit and the type that holds it."""
    cap = ray_steps(shape, ray_cap) + 1
    return cap, (np.uint8 if cap < np.iinfo(np.uint8).max else np.int32)


def host_ray_tables(grids, known=None, *, ray_cap: float = RAY_CAP,
                    out: np.ndarray | None = None) -> RayTables:
    """:func:`ray_tables` of NumPy maps ``grids`` (B, H, W) bool (``known`` as there), as
    a NumPy array, equal bit for bit: the same recurrences in a numba loop on the host.
    Pass them to a jitted program that would build them. ``out``: an array to write them
    into (:func:`host_table_buffer`), else a new one."""
    grids = np.asarray(grids, bool)
    num_maps, height, width = grids.shape
    cap, dtype = _table_dtype((height, width), ray_cap)
    free = ~grids if known is None else ~grids & np.asarray(known, bool)
    hits = host_table_buffer(grids.shape, ray_cap) if out is None else out
    if hits.shape != (num_maps, height, width, 8) or hits.dtype != dtype:
        raise ValueError(f"out must be {np.dtype(dtype)} of shape "
                         f"{(num_maps, height, width, 8)}, got {hits.dtype} {hits.shape}")
    packed = hits.view(np.uint64).reshape(hits.shape[:3]) if dtype == np.uint8 else None
    _fill_ray_tables(free.view(np.uint8), dtype(cap), hits, packed)
    return RayTables(hits)


def host_table_buffer(shape: tuple[int, int, int], ray_cap: float = RAY_CAP) -> np.ndarray:
    """An uninitialised array for :func:`host_ray_tables` of B x H x W maps, on a 64-byte
    boundary: jit takes such a NumPy argument on the CPU as it is, where it copies one on
    NumPy's 16-byte boundary (tens of MB for a batch's tables)."""
    num_maps, height, width = shape
    dtype = _table_dtype((height, width), ray_cap)[1]
    size = num_maps * height * width * 8 * np.dtype(dtype).itemsize
    raw = np.empty(size + 64, np.uint8)
    start = -raw.ctypes.data % 64
    return raw[start:start + size].view(dtype).reshape(num_maps, height, width, 8)


@njit(cache=True, nogil=True)
def _next_scan_row(out, before, ahead_free, shift, cap, one):
    """One scan row of a direction over a chunk's lanes (flat): ``out[i]`` is 1 where cell
    ``i + shift`` ahead is blocked, else ``before[i + shift] + 1`` capped; the lanes past
    the edge are left to the caller."""
    n = out.shape[0]
    lo, hi = max(0, -shift), n - max(0, shift)
    # Sliced first: indexing the slices with i alone lets LLVM vectorise the loop (about
    # 8x faster than indexing with i + shift).
    out, before, ahead_free = out[lo:hi], before[lo + shift:hi + shift], ahead_free[
        lo + shift:hi + shift]
    for i in range(hi - lo):
        hit = before[i] + one
        hit = hit if hit < cap else cap
        out[i] = hit if ahead_free[i] else one


# Where each of the 6 row-stepping directions goes in the action table's order (N, NE, E,
# SE, S, SW, W, NW), as :func:`_fill_ray_tables` scans them: N, NE, NW down the rows,
# S, SE, SW up them; and W, E along them.
_VERTICAL_SLOTS = (0, 1, 7, 4, 3, 5)
_W_SLOT, _E_SLOT = 6, 2
# The column offset of the cell ahead, in the row scanned before, of N, NE, NW (and of S,
# SE, SW): read from a tuple at a loop index, since literal shifts at three call sites
# made numba compile _next_scan_row three times.
_SHIFTS = (0, 1, -1)


@njit(cache=True, nogil=True)
def _fill_ray_tables(free, cap, hits, packed):
    """:func:`ray_tables`'s recurrences, written into ``hits`` (B, H, W, 8), a chunk of
    maps at a time: N, NE, NW and S, SE, SW as one row scan over the chunk's lanes, then W
    and E along each row. ``packed``: ``hits`` viewed as (B, H, W) uint64 when it is
    uint8 (a cell's 8 hits written as one word), else None."""
    num_maps, height, width = free.shape
    side = max(height, width)
    one = hits.dtype.type(1)
    chunk = max(1, min(num_maps, 4096 // side))  # maps a scan row holds: ~4,096 lanes
    lanes = chunk * side
    rows = np.zeros((side, lanes), np.uint8)  # [r, j * S + c]; padding stays blocked
    vertical = np.empty((side, 6, lanes), hits.dtype)  # [t, direction, j * S + c]
    west = np.empty(width, hits.dtype)  # one row's W and E hits
    east = np.empty(width, hits.dtype)
    # Element loops, not slice assignments: numba took seconds longer to compile those.
    for first in range(0, num_maps, chunk):
        count = min(chunk, num_maps - first)
        for j in range(count):
            for r in range(height):
                for c in range(width):
                    rows[r, j * side + c] = free[first + j, r, c]
        for d in range(6):  # row 0: the ray leaves the map
            for i in range(lanes):
                vertical[0, d, i] = one
        for t in range(1, side):
            down, up = rows[t - 1], rows[side - t]
            for g in range(2):
                ahead = down if g == 0 else up
                for k in range(3):
                    d = 3 * g + k
                    _next_scan_row(vertical[t, d], vertical[t - 1, d], ahead, _SHIFTS[k], cap,
                                   one)
                for j in range(chunk):  # a diagonal from a map's edge lane leaves the map
                    vertical[t, 3 * g + 1, j * side + side - 1] = one
                    vertical[t, 3 * g + 2, j * side] = one
        for j in range(count):
            lane = j * side
            for r in range(height):
                # W and E: k is the distance to the nearest blocked cell (or the edge)
                # on the left, and on the right.
                row, left, right = free[first + j, r], -1, width
                for c in range(width):
                    west[c] = min(c - left, cap)
                    left = left if row[c] else c
                    e = width - 1 - c
                    east[e] = min(right - e, cap)
                    right = right if row[e] else e
                down = vertical[r, :, lane:lane + width]
                up = vertical[side - 1 - r, :, lane:lane + width]  # S, SE, SW: rows reversed
                if packed is not None:
                    _pack_row(packed[first + j, r], down, up, west, east)
                else:
                    out = hits[first + j, r]
                    for c in range(width):
                        for g in range(3):
                            out[c, _VERTICAL_SLOTS[g]] = down[g, c]
                            out[c, _VERTICAL_SLOTS[g + 3]] = up[g + 3, c]
                        out[c, _W_SLOT], out[c, _E_SLOT] = west[c], east[c]


@njit(cache=True, nogil=True)
def _pack_row(out, down, up, west, east):
    """One row's 8 hits a cell (uint8) as the bytes of one little-endian uint64 ``out``
    (W,): byte i is action i's."""
    n, ne, nw, s, se, sw = down[0], down[1], down[2], up[3], up[4], up[5]
    for c in range(out.shape[0]):
        out[c] = (np.uint64(n[c]) | np.uint64(ne[c]) << np.uint64(8)
                  | np.uint64(east[c]) << np.uint64(16) | np.uint64(se[c]) << np.uint64(24)
                  | np.uint64(s[c]) << np.uint64(32) | np.uint64(sw[c]) << np.uint64(40)
                  | np.uint64(west[c]) << np.uint64(48) | np.uint64(nw[c]) << np.uint64(56))


def _lane_shifted(x, d_col: int):
    """``out[..., c] = x[..., c + d_col]`` for d_col = +-1, zero (False) past the edge."""
    if d_col > 0:
        return jnp.pad(x[..., 1:], [(0, 0)] * (x.ndim - 1) + [(0, 1)])
    return jnp.pad(x[..., :-1], [(0, 0)] * (x.ndim - 1) + [(1, 0)])


def first_hits(tables: RayTables, maps, rows, cols):
    """The first ray hits (..., 8) int32 of cells (rows, cols) of maps ``maps``
    (broadcastable integer arrays), in the action table's order."""
    return tables.hits[maps, rows, cols].astype(jnp.int32)


def from_ray_tables(tables: RayTables, agents, goals, *, ray_cap: float = RAY_CAP,
                    dist_cap: float = DIST_CAP):
    """:func:`compute`'s features (B, 12) of agents and goals (B, 2) on the B maps of
    ``tables`` (:func:`ray_tables` with the same ``ray_cap`` and ``known``), or all on its
    one map: one gather."""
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
    return tables.hits[0].astype(jnp.int32)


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
