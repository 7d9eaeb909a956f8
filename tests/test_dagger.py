"""DAgger's expert and recovery data: the cost-to-go against scipy's Dijkstra, the expert's
moves on hand-made maps and as optimal paths, recovery sequences against the rollout."""

import jax
import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from wpn_jax import dagger, features, rollout
from wpn_jax.actions import DELTAS, IS_DIAGONAL
from wpn_jax.models import create, kernel_policy
from wpn_jax.models.lstm import LSTMKernel


def scipy_cost_to_go(grid, goal):
    """Independent oracle: scipy's Dijkstra on the octile graph without corner cutting."""
    h, w = grid.shape
    rows, cols, costs = [], [], []
    for r in range(h):
        for c in range(w):
            for (dr, dc), diagonal in zip(DELTAS, IS_DIAGONAL, strict=True):
                rr, cc = r + dr, c + dc
                if grid[r, c] or not (0 <= rr < h and 0 <= cc < w) or grid[rr, cc]:
                    continue
                if diagonal and (grid[r, cc] or grid[rr, c]):
                    continue
                rows.append(r * w + c)
                cols.append(rr * w + cc)
                costs.append(np.sqrt(2) if diagonal else 1.0)
    graph = coo_matrix((costs, (rows, cols)), shape=(h * w, h * w)).tocsr()
    return dijkstra(graph, indices=goal[0] * w + goal[1]).reshape(h, w)


def random_maps(seed, n, h, w, fill=0.3):
    rng = np.random.default_rng(seed)
    grids = rng.random((n, h, w)) < fill
    goals = np.stack([np.argwhere(~g)[rng.integers((~g).sum())] for g in grids])
    return grids, goals


def test_cost_to_go_equals_scipy_dijkstra():
    grids, goals = random_maps(0, 12, 11, 14)
    cost = dagger.cost_to_go(grids, goals)
    for grid, goal, got in zip(grids, goals, cost, strict=True):
        want = scipy_cost_to_go(grid, goal)
        want[grid] = np.inf  # scipy gives obstacle cells no edges: inf already, kept explicit
        np.testing.assert_allclose(got, want)


def test_expert_goes_round_a_wall_and_never_cuts_a_corner():
    # 0 = free. The goal is right of a wall; from (2, 0) the way is over the top of it,
    # and the diagonal from (1, 1) to (0, 2) would cut the wall's corner at (1, 2).
    grid = np.array([[0, 0, 0, 0, 0],
                     [0, 0, 1, 0, 0],
                     [0, 0, 1, 0, 0],
                     [0, 0, 1, 0, 0],
                     [1, 1, 1, 0, 0]], bool)
    goal = np.array([2, 4])
    cost = dagger.cost_to_go(grid[None], goal[None])
    cells = np.array([[[2, 0], [1, 1], [0, 1], [0, 2], [2, 4]]])
    got = dagger.expert_actions(grid[None], cost, cells, goal[None])[0]
    names = ["N", "NE", "E", "SE", "S", "SW", "W", "NW"]
    # (2, 0): N and NE both lie on optimal paths; NE points more nearly at the goal.
    assert [names[a] if a >= 0 else None for a in got] == ["NE", "N", "E", "E", None]


def test_following_the_expert_is_an_optimal_path():
    grids, goals = random_maps(1, 8, 16, 16, fill=0.25)
    cost = dagger.cost_to_go(grids, goals)
    rng = np.random.default_rng(2)
    for grid, goal, dist in zip(grids, goals, cost, strict=True):
        oracle = scipy_cost_to_go(grid, goal)
        reachable = np.argwhere(np.isfinite(dist) & (dist > 0))
        for cell in reachable[rng.choice(len(reachable), 5)]:
            length, here = 0.0, cell
            for _ in range(grid.size):
                action = dagger.expert_actions(grid[None], dist[None], here[None, None],
                                               goal[None])[0, 0]
                if action < 0:
                    break
                length += np.sqrt(2) if IS_DIAGONAL[action] else 1.0
                here = here + DELTAS[action]
                assert not grid[tuple(here)]
            assert tuple(here) == tuple(goal)
            assert abs(length - oracle[tuple(cell)]) < 1e-9


def test_recovery_sequences_follow_the_kernels_own_rollout():
    grids, goals = random_maps(3, 6, 12, 12, fill=0.2)
    rng = np.random.default_rng(4)
    starts = np.stack([np.argwhere(~g)[rng.integers((~g).sum())] for g in grids])
    model = create(LSTMKernel, features.NUM_FEATURES, 8, key=jax.random.key(0))
    steps = 30
    seqs = dagger.recovery_sequences(model, grids, starts, goals, np.arange(6) + 10,
                                     steps=steps)
    step_fn, params, carry = kernel_policy(model, grids)
    result = rollout.rollout(step_fn, params, carry, grids, starts, goals, max_steps=steps)
    trace, taken = np.asarray(result.trace), np.asarray(result.steps)
    cost = dagger.cost_to_go(grids, goals)
    assert seqs.features.shape == (6, steps, 12) and seqs.map_index.tolist() == list(range(10, 16))
    labels = dagger.expert_actions(grids, cost, trace[:, :steps], goals)
    acted = np.arange(steps)[None, :] < taken[:, None]
    np.testing.assert_array_equal(seqs.mask, acted & (labels >= 0))
    np.testing.assert_array_equal(seqs.actions, np.where(seqs.mask, labels, 0))
    every_cell = jax.jit(jax.vmap(jax.vmap(features.compute, in_axes=(None, 0, None))))
    want = np.asarray(every_cell(grids, trace[:, :steps], goals))
    np.testing.assert_allclose(seqs.features, np.where(seqs.mask[..., None], want, 0), rtol=1e-6)
