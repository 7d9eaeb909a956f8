"""The joined path of the waypoint loop with its loops erased, as it grows (the trail).

The joined path revisits a cell whenever the kernel walked into a dead end and came back;
each revisit's loop is cut out as the path is joined (keep the path up to the cell's
first visit, go on from there). The trail grows on the device inside the loop, cell by
cell (:func:`_extend_trail`, ``jax.numpy``); the final A* path joins it on the host
(:func:`_erased`, NumPy), with the same place lookups (``xp``).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from wpn_jax.actions import DIAGONAL_COST
from wpn_jax.metrics import move_counts


@struct.dataclass
class _Trail:
    """A loop-free path from the start to the current waypoint. Places are its cells'
    positions on it (the start 0); cutting it back only lowers ``end``, so that no step
    rewrites whole maps, and ``place`` may hold stale entries (see :func:`_places`)."""

    cells: jax.Array  # (B, H*W) int32 flat cell (row * W + col) at each place, to end
    place: jax.Array  # (B, H, W) int32 the place a cell was last written at, -1 never
    end: jax.Array  # (B,) int32 the last place: the current waypoint's


def _places(trail: _Trail, rows, cols, xp):
    """Places on the trail of cells (B, L), -1 for cells off it. ``xp``: jnp or np."""
    width = trail.place.shape[2]
    place = trail.place[xp.arange(len(rows))[:, None], rows, cols]
    written = xp.take_along_axis(trail.cells, xp.maximum(place, 0), axis=1)
    on = (place >= 0) & (place <= trail.end[:, None]) & (written == rows * width + cols)
    return xp.where(on, place, -1)


def _first_return(places, valid, no_return):
    """Where segments that start at the trail's end first come back to it (NumPy: the
    final A* path's join, :func:`_erased`).

    ``places`` (B, L): each segment cell's place on the trail (-1 off it). Returns the
    smallest place a valid cell has and that cell's position in the segment, (B,) each.
    Joining cell by cell and cutting the loop at each revisited cell keeps exactly the
    trail up to that place, then the segment after that position. Rows without a valid
    cell give ``no_return`` and position 0.
    """
    key = np.where(valid & (places >= 0), places, no_return)
    pos = np.argmin(key, axis=1).astype(np.int32)
    return np.take_along_axis(key, pos[:, None], axis=1)[:, 0], pos


def _extend_trail(trail: _Trail, walk, walk_len) -> _Trail:
    """The trail after each map's ``walk`` (B, T, 2) of ``walk_len`` cells (B,), which
    goes on from the trail's end, is joined to it cell by cell: a cell already on the
    trail cuts it back to that cell's place (its loop erased), any other is appended.

    Why cell by cell: an iteration's walk (``astar.plan_segments``' ``walk``: its
    segments' paths joined on the host) is a few dozen cells, where its K segment
    buffers would hold K times L. Cutting at each revisited cell in order is the same as
    joining the walk's loop-free segments one by one, each cut at its smallest place.
    """
    num_maps, height, width = trail.place.shape
    batch = jnp.arange(num_maps)
    no_place = jnp.int32(height * width)  # past every place: dropped

    def join(step, t: _Trail) -> _Trail:
        rows, cols = walk[:, step, 0], walk[:, step, 1]
        valid = step < walk_len
        place = _places(t, rows[:, None], cols[:, None], jnp)[:, 0]
        on = valid & (place >= 0)
        end = jnp.where(on, place, t.end + valid)
        write = valid & ~on
        return _Trail(
            cells=t.cells.at[batch, jnp.where(write, end, no_place)].set(rows * width + cols,
                                                                         mode="drop"),
            place=t.place.at[batch, jnp.where(write, rows, height), cols].set(end,
                                                                              mode="drop"),
            end=end)

    return jax.lax.fori_loop(0, jnp.minimum(walk_len.max(), walk.shape[1]), join, trail)


def _erased(trail: _Trail, final):
    """The trail joined with the final A* path, loops erased (NumPy): path (N, L, 2),
    its cell counts (N,) and lengths (N,; inf where the final A* failed: the path then
    ends at the last waypoint)."""
    width = trail.place.shape[2]
    final_path = final.path[:, : max(int(final.path_len.max()), 1)]  # the buffer holds H*W
    steps = np.arange(final_path.shape[1])[None]
    valid = final.success[:, None] & (steps < final.path_len[:, None])
    rows, cols = np.maximum(final_path[..., 0], 0), np.maximum(final_path[..., 1], 0)
    cut, pos = _first_return(_places(trail, rows, cols, np), valid,
                             np.int32(trail.cells.shape[1]))
    cut = np.where(final.success, cut, trail.end)
    path_len = (cut + 1 + np.where(final.success, final.path_len - 1 - pos, 0)).astype(np.int32)
    path = np.full((len(cut), int(path_len.max()), 2), -1, np.int32)
    head = int(cut.max()) + 1
    cells = trail.cells[:, :head]
    on = np.arange(head)[None] <= cut[:, None]
    path[:, :head] = np.where(on[..., None], np.stack([cells // width, cells % width], -1), -1)
    q, j = np.nonzero(valid & (steps > pos[:, None]))
    path[q, cut[q] + j - pos[q]] = final_path[q, j]
    straight, diagonal = move_counts(path, path_len, np)
    return path, path_len, np.where(final.success, straight + DIAGONAL_COST * diagonal, np.inf)
