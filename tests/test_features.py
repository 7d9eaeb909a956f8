"""Ray-cast features against a plain NumPy loop written from the definition; the ray
tables (the rollouts' fast path) against it and against ``features.compute``."""

import functools
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from wpn_jax import features, maps

# The 8 directions written out again here (clockwise from north), not imported.
DIRECTIONS = [(-1, 0), (-1, 1), (0, 1), (1, 1), (1, 0), (1, -1), (0, -1), (-1, -1)]


def numpy_features(grid, agent, goal, known=None, ray_cap=50.0, dist_cap=100.0):
    """The definition of DESIGN.md, one cell at a time, in float32 like the features
    (normalising as a product with the float32 reciprocal, as the module documents)."""
    h, w = grid.shape
    out = np.zeros(12, np.float32)
    for i, (dr, dc) in enumerate(DIRECTIONS):
        step = np.float32(math.sqrt(2.0)) if dr and dc else np.float32(1.0)
        k = 1
        while True:
            r, c = agent[0] + k * dr, agent[1] + k * dc
            if not (0 <= r < h and 0 <= c < w) or grid[r, c] or (
                    known is not None and not known[r, c]):
                break
            k += 1
        out[i] = np.minimum(np.float32(k) * step, np.float32(ray_cap)) * np.float32(1 / ray_cap)
    d = np.array([goal[0] - agent[0], goal[1] - agent[1]], np.float32)
    dist = np.sqrt(d[0] * d[0] + d[1] * d[1])
    out[8:10] = d / dist if dist > 0 else 0.0
    out[10] = np.arctan2(d[0], d[1])
    out[11] = np.minimum(dist, np.float32(dist_cap)) * np.float32(1 / dist_cap)
    return out


def _cells(grid, rng, n):
    free = np.argwhere(~grid)
    return free[rng.integers(len(free), size=n)]


def _assert_matches(got, want):
    got, want = np.asarray(got), np.asarray(want)
    # Rays and distance: bit-exact. Direction and angle: XLA's vectorised float32 division
    # and its atan2 are a few ulp from NumPy's correctly rounded results, not equal.
    exact = [*range(8), 11]
    np.testing.assert_array_equal(got[..., exact], want[..., exact])
    np.testing.assert_allclose(got[..., 8:11], want[..., 8:11], rtol=4e-7, atol=1e-7)


batched = jax.jit(jax.vmap(features.compute))


@functools.partial(jax.jit, static_argnames="ray_cap")
def plain_and_fast(grids, agents, goals, known=None, ray_cap=50.0):
    """One compile per shape: ``compute``'s features (B, 12) of the agents, and the fast
    path's: the first hits of every cell (B, H, W, 8) and the agents' features."""
    plain = jax.vmap(functools.partial(features.compute, ray_cap=ray_cap))(
        grids, agents, goals, known)
    tables = features.ray_tables(grids, known, ray_cap=ray_cap)
    rows, cols = jnp.meshgrid(jnp.arange(grids.shape[1]), jnp.arange(grids.shape[2]),
                              indexing="ij")
    every = features.first_hits(tables, jnp.arange(len(grids))[:, None, None], rows, cols)
    return plain, every, features.from_ray_tables(tables, agents, goals, ray_cap=ray_cap)


def ray_hit(grid, agent, direction, known=None):
    """The definition's k: the first ray step onto an obstacle, unknown cell or off the map."""
    (h, w), (dr, dc), k = grid.shape, direction, 1
    while True:
        r, c = agent[0] + k * dr, agent[1] + k * dc
        if not (0 <= r < h and 0 <= c < w) or grid[r, c] or (known is not None
                                                               and not known[r, c]):
            return k
        k += 1


def table_cap(shape, ray_cap=50.0):
    """Where the tables cap k (past it the feature is 1 anyway): ray_cap or the longer
    side of the map in cells, + 1."""
    return min(max(shape), math.ceil(ray_cap)) + 1


# Every kind and every size, each compiled once (compiling is what these tests spend,
# 5-13 s a shape). The fast suite keeps one shape per kind, together a map smaller than
# the ray cap, a non-square one and one past the cap (64 > 50 cells); the other sizes
# run with -m slow.
_SLOW = pytest.mark.slow


@pytest.mark.parametrize("kind, shape", [
    ("uniform", (8, 8)), ("block", (20, 48)), ("house", (64, 64)),
    pytest.param("house", (8, 8), marks=_SLOW), pytest.param("block", (16, 16), marks=_SLOW),
    pytest.param("house", (28, 28), marks=_SLOW), pytest.param("uniform", (64, 64), marks=_SLOW),
    pytest.param("block", (64, 64), marks=_SLOW), pytest.param("house", (100, 90), marks=_SLOW),
])
def test_equal_to_the_numpy_loop_on_generated_maps(kind, shape):
    batch = maps.generate(jax.random.key(shape[0] + shape[1]), kind, *shape, 6)
    rng = np.random.default_rng(0)
    grids = np.asarray(batch.grid)
    agents = np.stack([_cells(g, rng, 1)[0] for g in grids])
    goals = np.stack([_cells(g, rng, 1)[0] for g in grids])
    got, every, fast = plain_and_fast(grids, agents, goals)
    want = np.stack([numpy_features(g, a, b) for g, a, b in zip(grids, agents, goals, strict=True)])
    _assert_matches(got, want)
    # The ray tables give compute's features bit for bit, and the loop's rays everywhere.
    np.testing.assert_array_equal(fast, got)
    every = np.asarray(every)
    for i, (r, c) in enumerate(_cells(np.zeros(shape, bool), rng, 40)):
        m = i % len(grids)
        want_k = [ray_hit(grids[m], (r, c), d) for d in DIRECTIONS]
        np.testing.assert_array_equal(every[m, r, c], np.minimum(want_k, table_cap(shape)))


def test_rays_stop_at_unknown_cells_on_partial_maps():
    rng = np.random.default_rng(1)
    grids = rng.random((8, 32, 32)) < 0.15
    known = rng.random((8, 32, 32)) < 0.7
    agents = np.stack([_cells(g, rng, 1)[0] for g in grids])
    goals = np.stack([_cells(g, rng, 1)[0] for g in grids])
    got = jax.vmap(features.compute)(grids, agents, goals, known)
    want = np.stack([numpy_features(g, a, b, k)
                     for g, a, b, k in zip(grids, agents, goals, known, strict=True)])
    _assert_matches(got, want)


# Small maps, every cell: non-square, one column, one cell, caps below and above the map's
# size (300 > 255 - 1: the int32 tables), ray_cap not an integer.
@pytest.mark.parametrize("shape, ray_cap", [
    ((6, 13), 2.5), ((13, 6), 7.0), ((11, 1), 1.0), ((1, 1), 50.0), ((4, 270), 300.0),
])
def test_ray_tables_equal_the_numpy_loop_at_every_cell(shape, ray_cap):
    rng = np.random.default_rng(shape[0] * 100 + shape[1])
    grids = rng.random((4, *shape)) < 0.2
    known = rng.random((4, *shape)) < 0.8
    known[:2] = True  # two full maps, two partial ones
    cells = np.argwhere(np.ones(shape, bool))
    agents = cells[rng.integers(len(cells), size=4)]
    goals = cells[rng.integers(len(cells), size=4)]
    plain, every, fast = plain_and_fast(grids, agents, goals, known, ray_cap=ray_cap)
    cap = table_cap(shape, ray_cap)
    want = [[[[min(ray_hit(g, (r, c), d, k), cap) for d in DIRECTIONS] for c in range(shape[1])]
             for r in range(shape[0])] for g, k in zip(grids, known, strict=True)]
    np.testing.assert_array_equal(every, want)
    # The host's numba build of the tables: the same first hits at every cell.
    host = features.host_ray_tables(grids, known, ray_cap=ray_cap).hits
    assert host.dtype == (np.uint8 if cap < 255 else np.int32)
    np.testing.assert_array_equal(host, every)
    # The features bit for bit as compute gives them, and rays as the NumPy loop's.
    np.testing.assert_array_equal(fast, plain)
    _assert_matches(fast, [numpy_features(g, a, b, k, ray_cap=ray_cap)
                           for g, a, b, k in zip(grids, agents, goals, known, strict=True)])


def test_tables_of_one_map_serve_every_agent_and_agents_read_the_tables_they_name():
    rng = np.random.default_rng(4)
    grids = rng.random((3, 10, 12)) < 0.25
    agents = np.stack([_cells(g, rng, 1)[0] for g in grids])
    goals = agents[::-1].copy()
    order = np.array([2, 0])  # agents of maps 2 and 0, reading the tables of all three

    @jax.jit
    def check(grids):
        tables, shared = features.ray_tables(grids), features.ray_tables(grids[:1])
        with pytest.raises(ValueError, match="ray tables of 3 maps for 2 agents"):
            features.from_ray_tables(tables, agents[:2], goals[:2])
        plain = jax.vmap(features.compute)
        picked = features.first_hits(tables, order, agents[order, 0], agents[order, 1])
        return (features.from_first_hits(picked, agents[order], goals[order]),
                plain(grids[order], agents[order], goals[order]),
                features.from_ray_tables(shared, agents, goals),
                plain(jnp.repeat(grids[:1], 3, 0), agents, goals))

    picked, picked_plain, one_map, one_map_plain = check(grids)
    np.testing.assert_array_equal(picked, picked_plain)
    np.testing.assert_array_equal(one_map, one_map_plain)


def test_host_tables_refuse_a_buffer_of_another_shape_or_type():
    grids = np.zeros((2, 5, 6), bool)
    features.host_ray_tables(grids, out=features.host_table_buffer((2, 5, 6)))
    for bad in (np.empty((2, 6, 5, 8), np.uint8), np.empty((2, 5, 6, 8), np.int32)):
        with pytest.raises(ValueError, match=r"out must be uint8 of shape \(2, 5, 6, 8\)"):
            features.host_ray_tables(grids, out=bad)


def test_hand_made_corridor():
    grid = np.ones((5, 7), bool)
    grid[2, 1:6] = False  # a corridor of 5 free cells in row 2
    f = np.asarray(features.compute(grid, (2, 1), (2, 5), ray_cap=10.0, dist_cap=8.0))
    # E: cells (2,2)..(2,5) free, (2,6) blocked: k = 5. W: (2,0) blocked: k = 1.
    np.testing.assert_allclose(f[:8], [0.1, math.sqrt(2) / 10, 0.5, math.sqrt(2) / 10, 0.1,
                                       math.sqrt(2) / 10, 0.1, math.sqrt(2) / 10], rtol=1e-6)
    np.testing.assert_allclose(f[8:], [0.0, 1.0, 0.0, 0.5], atol=1e-7)
    # Unknown cell (2, 3) cuts the east ray to k = 2.
    known = np.ones_like(grid)
    known[2, 3] = False
    assert features.compute(grid, (2, 1), (2, 5), known, ray_cap=10.0)[2] == pytest.approx(0.2)


def test_long_rays_cap_at_one_and_zero_direction_at_the_goal():
    grid = np.zeros((200, 200), bool)
    f = np.asarray(features.compute(grid, (100, 100), (100, 100)))
    np.testing.assert_array_equal(f[:8], np.ones(8, np.float32))
    np.testing.assert_array_equal(f[8:], np.zeros(4, np.float32))
    far = np.asarray(features.compute(grid, (0, 0), (199, 199)))
    assert far[11] == 1.0 and far[10] == pytest.approx(math.pi / 4)


def test_feature_names_follow_the_action_table():
    assert features.FEATURE_NAMES[:3] == ("ray_N", "ray_NE", "ray_E")
    assert len(features.FEATURE_NAMES) == features.NUM_FEATURES == 12


def test_compiles_once_per_shape():
    traces = []

    def counted(grid, agent, goal):  # runs once per trace, never per call
        traces.append(grid.shape)
        return features.compute(grid, agent, goal)

    fn = jax.jit(jax.vmap(counted))
    for shape in ((16, 16), (12, 20)):
        for offset in range(3):  # new values, same shape: no new trace
            grids = jnp.zeros((3, *shape), bool).at[:, offset, 5].set(True)
            cells = jnp.full((3, 2), offset, jnp.int32)
            assert fn(grids, cells, cells + 3).shape == (3, features.NUM_FEATURES)
    assert traces == [(16, 16), (12, 20)]
