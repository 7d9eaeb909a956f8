"""Recovery data for the kernels: DAgger (Ross, Gordon and Bagnell 2011) on the grid.

A kernel trained only on A*'s demonstrations never sees a state off the optimal path,
so one wrong step leaves it where nothing taught it what to do: on the benchmark's
64x64 maps 69% of the single-shot rollouts of the hidden-size-8 kernels ended pushing
into a refused move until the stuck rule stopped them (benchmarks/README.md). Here the
kernel is rolled out on the training queries exactly as it is evaluated, and every step
it took is labelled with the expert's move from the cell it was in: the first step of an
optimal path from there to the goal, read off the exact cost-to-go (Dijkstra from the
goal; the octile graph without corner cutting is symmetric, so the cost from the goal is
the cost to it). The sequences (the kernel's own features, the expert's actions) are
added to the training set and the kernel is trained on the union;
``train.dagger_rounds`` repeats it.
"""

from __future__ import annotations

import dataclasses
import functools

import jax
import numpy as np
from numba import njit

from wpn_jax import features, rollout
from wpn_jax.actions import DELTAS, DIAGONAL_COST, IS_DIAGONAL, step_costs
from wpn_jax.models import kernel_policy

ROLLOUT_BATCH = 2048  # maps per rollout call: a few hundred MB of features at 64x64


@njit(cache=True, nogil=True)
def _cost_to_go_one(grid, goal_row, goal_col, diagonal_cost, out):
    height, width = grid.shape
    out[:] = np.inf
    # Binary heap of (cost, cell) with lazy deletion: a cell may sit in it several times.
    capacity = 8 * height * width + 1
    keys = np.empty(capacity, np.float64)
    cells = np.empty(capacity, np.int64)
    size = 1
    keys[0], cells[0] = 0.0, goal_row * width + goal_col
    out[goal_row, goal_col] = 0.0
    while size > 0:
        cost, cell = keys[0], cells[0]
        size -= 1
        keys[0], cells[0] = keys[size], cells[size]
        i = 0
        while True:  # sift down
            child = 2 * i + 1
            if child >= size:
                break
            if child + 1 < size and keys[child + 1] < keys[child]:
                child += 1
            if keys[child] >= keys[i]:
                break
            keys[i], keys[child] = keys[child], keys[i]
            cells[i], cells[child] = cells[child], cells[i]
            i = child
        row, col = cell // width, cell % width
        if cost > out[row, col]:
            continue  # a stale entry
        for a in range(8):
            dr, dc = DELTAS[a, 0], DELTAS[a, 1]
            r, c = row + dr, col + dc
            if r < 0 or r >= height or c < 0 or c >= width or grid[r, c]:
                continue
            if dr != 0 and dc != 0 and (grid[row, c] or grid[r, col]):
                continue  # no corner cutting
            new = cost + (diagonal_cost if dr != 0 and dc != 0 else 1.0)
            if new < out[r, c]:
                out[r, c] = new
                j = size  # sift up
                size += 1
                keys[j], cells[j] = new, r * width + c
                while j > 0:
                    parent = (j - 1) // 2
                    if keys[parent] <= keys[j]:
                        break
                    keys[j], keys[parent] = keys[parent], keys[j]
                    cells[j], cells[parent] = cells[parent], cells[j]
                    j = parent


@njit(cache=True, nogil=True)
def _cost_to_go_many(grids, goals, diagonal_cost, out):
    for i in range(grids.shape[0]):
        _cost_to_go_one(grids[i], goals[i, 0], goals[i, 1], diagonal_cost, out[i])


def cost_to_go(grids, goals, diagonal_cost: float = DIAGONAL_COST) -> np.ndarray:
    """(N, H, W) float64: the optimal path cost from every cell to each map's goal
    (8-connected, no corner cutting; inf where the goal cannot be reached)."""
    grids = np.ascontiguousarray(grids, bool)
    goals = np.ascontiguousarray(goals, np.int64)
    out = np.empty(grids.shape, np.float64)
    _cost_to_go_many(grids, goals, float(diagonal_cost), out)
    return out


def expert_actions(grids, cost, cells, goals, diagonal_cost: float = DIAGONAL_COST
                   ) -> np.ndarray:
    """(N, T) int32: the first move of an optimal path from each of ``cells`` (N, T, 2)
    to the goal, given ``cost`` = :func:`cost_to_go`; -1 where none leads closer (at the
    goal, or cut off from it). Ties go to the move pointing most nearly at the goal (the
    features' direction), then to the earlier action."""
    grids = np.asarray(grids, bool)
    n, height, width = grids.shape
    rows, cols = cells[..., 0].astype(np.int64), cells[..., 1].astype(np.int64)
    index = np.arange(n)[:, None]

    def free(r, c):
        inside = (r >= 0) & (r < height) & (c >= 0) & (c < width)
        return inside & ~grids[index, np.clip(r, 0, height - 1), np.clip(c, 0, width - 1)]

    values = np.full((*rows.shape, len(DELTAS)), np.inf)
    for a, (dr, dc) in enumerate(DELTAS):
        r, c = rows + dr, cols + dc
        legal = free(r, c)
        if IS_DIAGONAL[a]:
            legal &= free(r, cols) & free(rows, c)
        ahead = cost[index, np.clip(r, 0, height - 1), np.clip(c, 0, width - 1)]
        values[..., a] = np.where(legal, step_costs(diagonal_cost)[a] + ahead, np.inf)
    here = cost[index, rows, cols]
    best = values.min(axis=-1, keepdims=True)
    optimal = np.isfinite(best) & (values <= best + 1e-9)
    to_goal = (np.asarray(goals)[:, None, :] - cells).astype(np.float64)
    unit = DELTAS / np.linalg.norm(DELTAS, axis=1)[:, None]
    alignment = to_goal @ unit.T  # (N, T, 8): larger = more nearly towards the goal
    choice = np.argmax(np.where(optimal, alignment, -np.inf), axis=-1).astype(np.int32)
    useful = np.isfinite(here) & (here > 0) & np.isfinite(best[..., 0])
    return np.where(useful, choice, -1)


@dataclasses.dataclass(frozen=True)
class Sequences:
    """Training sequences held in memory, padded to T steps (the dataset's layout)."""

    features: np.ndarray  # (n, T, 12) float32, zeros where mask is False
    actions: np.ndarray  # (n, T) int32
    mask: np.ndarray  # (n, T) bool
    map_index: np.ndarray  # (n,) int32: the map (the dataset's global index)

    def __len__(self) -> int:
        return len(self.map_index)

    @staticmethod
    def concat(parts: list[Sequences]) -> Sequences:
        return Sequences(*(np.concatenate([getattr(p, f.name) for p in parts])
                           for f in dataclasses.fields(Sequences)))

    def batches(self, batch_size: int, rng: np.random.Generator):
        """Shuffled full batches of (features, actions, mask, map_index)."""
        order = rng.permutation(len(self))
        for i in range(0, len(self) // batch_size * batch_size, batch_size):
            idx = np.sort(order[i:i + batch_size])
            yield self.features[idx], self.actions[idx], self.mask[idx], self.map_index[idx]


@functools.partial(jax.jit, static_argnames=("ray_cap", "dist_cap"))
def _trace_features(grids, cells, goals, *, ray_cap: float, dist_cap: float):
    """(N, T, 12) features of every cell of (N, T, 2) traces."""
    one = functools.partial(features.compute, ray_cap=ray_cap, dist_cap=dist_cap)
    return jax.vmap(jax.vmap(one, in_axes=(None, 0, None)))(grids, cells, goals)


def recovery_sequences(model, grids, starts, goals, map_index, *, steps: int, cae=None,
                       stuck_visits: int = 5, ray_cap: float = features.RAY_CAP,
                       dist_cap: float = features.DIST_CAP,
                       diagonal_cost: float = DIAGONAL_COST, progress=None) -> Sequences:
    """Roll ``model`` (a view kernel, or a map kernel with its ``cae``) out greedily on
    every query for at most ``steps`` steps, as the planners do, and label each step
    with :func:`expert_actions`. A sequence ends where the rollout stopped (goal, stuck
    rule, step bound); steps with no expert move (on the goal) are masked out."""
    parts = []
    for begin in range(0, len(starts), ROLLOUT_BATCH):
        chunk = slice(begin, begin + ROLLOUT_BATCH)
        g, s, t = grids[chunk], np.asarray(starts[chunk]), np.asarray(goals[chunk])
        step_fn, params, carry = kernel_policy(model, g, cae=cae)
        result = rollout.rollout(step_fn, params, carry, g, s, t, max_steps=steps,
                                 stuck_visits=stuck_visits, ray_cap=ray_cap,
                                 dist_cap=dist_cap)
        cells = np.asarray(result.trace[:, :steps])  # the cell before each step
        acted = np.arange(steps)[None, :] < np.asarray(result.steps)[:, None]
        labels = expert_actions(g, cost_to_go(g, t, diagonal_cost), cells, t, diagonal_cost)
        mask = acted & (labels >= 0)
        feats = np.asarray(_trace_features(g, cells, t, ray_cap=float(ray_cap),
                                           dist_cap=float(dist_cap)))
        parts.append(Sequences(np.where(mask[..., None], feats, np.float32(0)),
                               np.where(mask, labels, 0).astype(np.int32), mask,
                               np.asarray(map_index[chunk], np.int32)))
        if progress is not None:
            progress.update(len(s))
    return Sequences.concat(parts)

