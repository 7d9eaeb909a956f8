"""The A* local kernel against independent oracles: Moving AI optimal lengths, scipy's
Dijkstra on a graph built here, pyastar2d on its own model, and hand-made cases."""

import math
import os
import subprocess
import sys
from pathlib import Path

import hypothesis.extra.numpy as hnp
import jax
import jax.numpy as jnp
import numpy as np
import pyastar2d
import pytest
import scipy.sparse as sp
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.sparse.csgraph import dijkstra

from wpn_jax import astar, maps
from wpn_jax.errors import EnvironmentSetupError, PlanningInputError

MOVINGAI = Path(__file__).resolve().parents[1] / "data" / "movingai"
MAPS = sorted(MOVINGAI.glob("*/*.map"))
SQRT2 = math.sqrt(2)
MODELS = [(SQRT2, False), (SQRT2, True), (1.0, True), (1.0, False), (1.5, False)]
# The 8 moves, written independently of wpn_jax.actions.
MOVES = [(dr, dc) for dr in (-1, 0, 1) for dc in (-1, 0, 1) if (dr, dc) != (0, 0)]


def _load_scen(path):
    """[(bucket, start (row, col), goal (row, col), optimal_length)], file order."""
    return [(s.bucket, s.start, s.goal, s.optimal_length) for s in maps.load_scen(path)]


@pytest.fixture(scope="module", autouse=True)
def _warm():
    """Compile (or load from numba's cache) every kernel once, outside the timed tests."""
    grid = np.zeros((3, 3), bool)
    astar.plan(grid, (0, 0), (2, 2), return_masks=True)
    astar.plan_batch(grid, [(0, 0)], [(2, 2)])


def _graph_distances(grid, sources, diagonal_cost, corner_cutting):
    """scipy Dijkstra on the 8-connected graph of the free cells, built here."""
    h, w = grid.shape
    free = ~grid
    rows, cols, costs = [], [], []
    for dr, dc in MOVES:
        r0, r1 = max(0, -dr), min(h, h - dr)
        c0, c1 = max(0, -dc), min(w, w - dc)
        ok = free[r0:r1, c0:c1] & free[r0 + dr:r1 + dr, c0 + dc:c1 + dc]
        if dr and dc and not corner_cutting:
            ok &= free[r0 + dr:r1 + dr, c0:c1] & free[r0:r1, c0 + dc:c1 + dc]
        rr, cc = np.nonzero(ok)
        rows.append((rr + r0) * w + cc + c0)
        cols.append((rr + r0 + dr) * w + cc + c0 + dc)
        costs.append(np.full(len(rr), diagonal_cost if dr and dc else 1.0))
    graph = sp.csr_matrix((np.concatenate(costs), (np.concatenate(rows), np.concatenate(cols))),
                          shape=(h * w, h * w))
    return dijkstra(graph, indices=[r * w + c for r, c in sources])


def _assert_legal(grid, path, start, goal, length, diagonal_cost=SQRT2, corner_cutting=False):
    path = np.asarray(path)
    assert path.dtype == np.int32 and path.ndim == 2 and path.shape[1] == 2
    assert tuple(path[0]) == tuple(start) and tuple(path[-1]) == tuple(goal)
    h, w = grid.shape
    assert ((path >= 0) & (path < [h, w])).all()
    assert not grid[path[:, 0], path[:, 1]].any()
    steps = np.diff(path, axis=0)
    assert (np.abs(steps).max(axis=1, initial=1) == 1).all()
    diagonal = (steps != 0).all(axis=1)
    if not corner_cutting:
        a, s = path[:-1][diagonal], steps[diagonal]
        assert not grid[a[:, 0] + s[:, 0], a[:, 1]].any()
        assert not grid[a[:, 0], a[:, 1] + s[:, 1]].any()
    assert length == pytest.approx(np.where(diagonal, diagonal_cost, 1.0).sum(), abs=1e-9)


def _random_grid(rng, h, w, fill):
    return rng.random((h, w)) < fill


def _free_pairs(rng, grid, count):
    free = np.argwhere(~grid)
    picks = rng.integers(len(free), size=(count, 2))
    return free[picks[:, 0]], free[picks[:, 1]]


# --------------------------------------------------------------------------- Moving AI


def _scenario_sample(per_map=50, longest=10):
    """Every k-th scenario of each map plus its `longest` last (longest-bucket) ones."""
    for map_path in MAPS:
        scen = _load_scen(map_path.with_suffix(".map.scen"))
        picks = sorted(set(range(0, len(scen), len(scen) // per_map)[:per_map])
                       | set(range(len(scen) - longest, len(scen))))
        yield map_path, [scen[i] for i in picks]


def test_movingai_sample_matches_optimal_lengths():
    count = 0
    for map_path, scen in _scenario_sample():
        grid = maps.load(map_path)
        for _, start, goal, optimal in scen:
            result = astar.plan(grid, start, goal)
            assert result.success, (map_path.name, start, goal)
            assert result.length == pytest.approx(optimal, abs=1e-4), (map_path.name, start, goal)
            _assert_legal(grid, result.path, start, goal, result.length)
            count += 1
    assert count >= 300


@pytest.mark.slow
def test_movingai_all_scenarios():
    total = 0
    for map_path in MAPS:
        grid = maps.load(map_path)
        scen = _load_scen(map_path.with_suffix(".map.scen"))
        starts, goals = np.array([s[1] for s in scen]), np.array([s[2] for s in scen])
        result = astar.plan_batch(grid, starts, goals, max_path_len=0, return_masks=False)
        optimal = np.array([s[3] for s in scen])
        assert result.success.all(), map_path.name
        bad = np.flatnonzero(np.abs(result.length - optimal) > 1e-4)
        assert bad.size == 0, (map_path.name, [scen[i] for i in bad[:5]])
        total += len(scen)
    assert total == 18820


# --------------------------------------------------------------------------- scipy oracle


@pytest.mark.parametrize(("diagonal_cost", "corner_cutting"), MODELS)
def test_lengths_match_scipy_dijkstra(diagonal_cost, corner_cutting):
    rng = np.random.default_rng(0)
    unreachable = 0
    for h, w, fill in [(8, 8, 0.2), (16, 40, 0.3), (33, 17, 0.4), (64, 64, 0.25), (64, 48, 0.1)]:
        grid = _random_grid(rng, h, w, fill)
        starts, goals = _free_pairs(rng, grid, 40)
        dist = _graph_distances(grid, starts, diagonal_cost, corner_cutting)
        for i, (start, goal) in enumerate(zip(starts, goals, strict=True)):
            expected = dist[i, goal[0] * w + goal[1]]
            result = astar.plan(grid, start, goal, diagonal_cost=diagonal_cost,
                                corner_cutting=corner_cutting)
            assert result.length == pytest.approx(expected, abs=1e-9)
            assert result.success == np.isfinite(expected)
            unreachable += not result.success
            if result.success:
                _assert_legal(grid, result.path, start, goal, result.length, diagonal_cost,
                              corner_cutting)
            else:
                assert result.path.shape == (0, 2)
    assert unreachable > 0  # the fill rates must produce some unreachable pairs


def test_dijkstra_weighted_and_greedy_against_optimal():
    rng = np.random.default_rng(1)
    for h, w, fill in [(20, 30, 0.3), (64, 64, 0.2), (45, 64, 0.35)]:
        grid = _random_grid(rng, h, w, fill)
        starts, goals = _free_pairs(rng, grid, 30)
        dist = _graph_distances(grid, starts, SQRT2, False)
        for i, (start, goal) in enumerate(zip(starts, goals, strict=True)):
            optimal = dist[i, goal[0] * w + goal[1]]
            exact = astar.plan(grid, start, goal, weight=0.0)
            assert exact.length == pytest.approx(optimal, abs=1e-9)
            for weight in (1.5, 2.0, 5.0):
                result = astar.plan(grid, start, goal, weight=weight)
                assert result.success == np.isfinite(optimal)
                if result.success:
                    assert optimal - 1e-9 <= result.length <= weight * optimal + 1e-9
                    _assert_legal(grid, result.path, start, goal, result.length)
            greedy = astar.plan(grid, start, goal, greedy=True)
            assert greedy.success == np.isfinite(optimal)
            if greedy.success:
                assert greedy.length >= optimal - 1e-9
                _assert_legal(grid, greedy.path, start, goal, greedy.length)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(grid=hnp.arrays(np.bool_, hnp.array_shapes(min_dims=2, max_dims=2, min_side=1,
                                                   max_side=12)),
       data=st.data(), model=st.sampled_from(MODELS), weight=st.sampled_from([0.0, 1.0, 3.0]))
def test_paths_are_legal_property(grid, data, model, weight):
    free = np.argwhere(~grid)
    if len(free) == 0:
        return
    start = tuple(free[data.draw(st.integers(0, len(free) - 1))])
    goal = tuple(free[data.draw(st.integers(0, len(free) - 1))])
    diagonal_cost, corner_cutting = model
    result = astar.plan(grid, start, goal, diagonal_cost=diagonal_cost,
                        corner_cutting=corner_cutting, weight=weight, return_masks=True)
    optimal = _graph_distances(grid, [start], diagonal_cost, corner_cutting)[
        0, goal[0] * grid.shape[1] + goal[1]]
    assert result.success == np.isfinite(optimal)
    assert 1 <= result.expanded <= result.generated
    assert result.expanded_mask.sum() == result.expanded
    assert result.generated_mask.sum() == result.generated
    assert not (result.expanded_mask & ~result.generated_mask).any()
    if result.success:
        _assert_legal(grid, result.path, start, goal, result.length, diagonal_cost,
                      corner_cutting)
        assert result.length <= max(weight, 1.0) * optimal + 1e-9
    else:
        assert result.length == math.inf and result.path.shape == (0, 2)


# --------------------------------------------------------------------------- hand-made cases


def test_unreachable_goal():
    grid = np.zeros((5, 5), bool)
    grid[:, 2] = True
    result = astar.plan(grid, (0, 0), (4, 4), return_masks=True)
    assert not result.success and result.length == math.inf and result.path.shape == (0, 2)
    assert result.expanded == 10 and result.expanded_mask[:, :2].all()


def test_diagonal_gap_is_blocked_without_corner_cutting():
    grid = np.array([[0, 1], [1, 0]], bool)
    assert not astar.plan(grid, (0, 0), (1, 1)).success
    cut = astar.plan(grid, (0, 0), (1, 1), corner_cutting=True)
    assert cut.success and cut.length == pytest.approx(SQRT2)


def test_start_equals_goal():
    result = astar.plan(np.zeros((4, 6), bool), (2, 3), (2, 3), return_masks=True)
    assert result.success and result.length == 0.0
    assert result.path.tolist() == [[2, 3]] and result.expanded == result.generated == 1


@pytest.mark.parametrize(("start", "goal", "message"), [
    ((5, 70), (0, 0), "start (5, 70) is outside the 8x64 grid"),
    ((0, 0), (-1, 3), "goal (-1, 3) is outside the 8x64 grid"),
    ((3, 3), (0, 0), "start (3, 3) is on an obstacle"),
    ((0, 0), (3, 3), "goal (3, 3) is on an obstacle"),
    ((0.5, 1), (0, 0), "start must be an integer (row, col)"),
])
def test_bad_queries_raise(start, goal, message):
    grid = np.zeros((8, 64), bool)
    grid[3, 3] = True
    with pytest.raises(PlanningInputError, match=message.replace("(", r"\(").replace(")", r"\)")):
        astar.plan(grid, start, goal)


@pytest.mark.parametrize("grid", [np.zeros((0, 5), bool), np.zeros((2, 2, 2), bool),
                                  np.zeros(4, bool)])
def test_bad_grids_raise(grid):
    with pytest.raises(PlanningInputError, match="grid"):
        astar.plan(grid, (0, 0), (0, 0))


def test_bad_options_raise():
    grid = np.zeros((4, 4), bool)
    with pytest.raises(PlanningInputError, match="diagonal_cost"):
        astar.plan(grid, (0, 0), (3, 3), diagonal_cost=0.5)
    with pytest.raises(PlanningInputError, match="weight"):
        astar.plan(grid, (0, 0), (3, 3), weight=-1.0)


@pytest.mark.parametrize(("start", "goal"), [((7, 2), (7, 30)), ((3, 40), (3, 4)),
                                             ((0, 0), (12, 12)), ((20, 5), (2, 23)),
                                             ((1, 2), (6, 40)), ((22, 45), (4, 3))])
@pytest.mark.parametrize(("diagonal_cost", "corner_cutting"), MODELS)
def test_open_grid_expands_only_the_path(start, goal, diagonal_cost, corner_cutting):
    """On an empty grid every cell of some optimal path ties on f; ties go to larger g,
    so only the path's cells are expanded (the goal is counted when popped)."""
    result = astar.plan(np.zeros((24, 48), bool), start, goal, diagonal_cost=diagonal_cost,
                        corner_cutting=corner_cutting, return_masks=True)
    assert result.expanded == len(result.path)
    expected = np.zeros((24, 48), bool)
    expected[result.path[:, 0], result.path[:, 1]] = True
    assert (result.expanded_mask == expected).all()


def test_priority_order_breaks_ties_towards_larger_g():
    scale = astar.options._options((64, 64), SQRT2, False, 1.0, False)[-1]

    def key(g, h, weight=1.0, greedy=False):
        return astar.kernel._priority(g, h, weight, greedy, scale)

    assert key(5.0, 3.0) < key(4.0, 4.0) < key(0.0, 8.5)  # f first, then larger g
    assert key(0.1 + 0.2, 2.0) == key(0.3, 2.0)  # float noise does not split a tie
    assert key(3.0, 2.0, greedy=True) < key(1.0, 2.0, greedy=True) < key(0.0, 2.5, greedy=True)
    assert key(2.0, 9.0, weight=0.0) < key(2.0, 10.0, weight=0.0) < key(2.5, 0.0, weight=0.0)


def test_generation_stamp_wraparound_and_threads():
    """Reused workspaces: stamps that wrap around and per-thread buffers give the same
    answers as a fresh search."""
    from concurrent.futures import ThreadPoolExecutor

    grids, starts, goals = _batch_queries(n=24)
    expected = [astar.plan(g, s, t, return_masks=True) for g, s, t in zip(grids, starts, goals,
                                                                        strict=True)]
    astar.options._workspace(*grids.shape[1:])[4][0] = 2**30 - 2  # two searches before the wrap
    with ThreadPoolExecutor(2) as pool:
        got = list(pool.map(lambda q: astar.plan(*q, return_masks=True),
                            zip(grids, starts, goals, strict=True)))
    got += [astar.plan(g, s, t, return_masks=True) for g, s, t in zip(grids, starts, goals,
                                                                    strict=True)]
    for one, ref in zip(got, expected + expected, strict=True):
        assert one.length == ref.length and one.expanded == ref.expanded
        assert (one.expanded_mask == ref.expanded_mask).all()
        assert (one.generated_mask == ref.generated_mask).all()


# --------------------------------------------------------------------------- batch and callback


def _batch_queries(seed=2, n=40, shape=(24, 31)):
    rng = np.random.default_rng(seed)
    grids = np.stack([_random_grid(rng, *shape, 0.3) for _ in range(n)])
    starts, goals = zip(*(_free_pairs(rng, g, 1) for g in grids), strict=True)
    return grids, np.concatenate(starts), np.concatenate(goals)


@pytest.mark.parametrize("options", [{}, dict(diagonal_cost=1.0, corner_cutting=True),
                                     dict(weight=2.0), dict(greedy=True)])
def test_plan_batch_equals_plan(options):
    grids, starts, goals = _batch_queries()
    batch = astar.plan_batch(grids, starts, goals, **options)
    for i in range(len(grids)):
        one = astar.plan(grids[i], starts[i], goals[i], return_masks=True, **options)
        assert batch.success[i] == one.success and batch.length[i] == one.length
        assert batch.expanded[i] == one.expanded and batch.generated[i] == one.generated
        assert (batch.expanded_mask[i] == one.expanded_mask).all()
        assert (batch.generated_mask[i] == one.generated_mask).all()
        assert batch.path_len[i] == len(one.path)
        assert (batch.path[i, :len(one.path)] == one.path).all()
        assert (batch.path[i, len(one.path):] == -1).all()


def test_plan_batch_shared_grid_active_mask_and_truncation():
    grids, starts, goals = _batch_queries(n=12)
    grid = grids[0]
    starts, goals = _free_pairs(np.random.default_rng(3), grid, 12)
    active = np.arange(12) % 3 != 0
    starts[0] = (-5, -5)  # inactive rows are not validated
    batch = astar.plan_batch(grid, starts, goals, active=active, max_path_len=4)
    assert batch.path.shape == (12, 4, 2)
    for i in range(12):
        if not active[i]:
            assert not batch.success[i] and batch.length[i] == math.inf
            assert batch.expanded[i] == batch.generated[i] == batch.path_len[i] == 0
            assert not batch.expanded_mask[i].any() and not batch.generated_mask[i].any()
            continue
        one = astar.plan(grid, starts[i], goals[i])
        assert batch.length[i] == one.length and batch.path_len[i] == len(one.path)
        keep = min(4, len(one.path))
        assert (batch.path[i, :keep] == one.path[:keep]).all()


def test_plan_batch_names_the_bad_query():
    grids, starts, goals = _batch_queries(n=5)
    goals[3] = (0, 99)
    with pytest.raises(PlanningInputError, match=r"query 3: goal \(0, 99\) is outside"):
        astar.plan_batch(grids, starts, goals)


def _count_host_calls(monkeypatch, name="plan_batch"):
    """The queries of each call the callbacks make to ``name`` (``plan_segments``: its
    active segments)."""
    calls = []
    original = getattr(astar, name)

    def counting(*args, **kwargs):
        calls.append(int(np.count_nonzero(args[4])) if name == "plan_segments"
                     else len(args[1]))
        return original(*args, **kwargs)

    monkeypatch.setattr(astar.callback, name, counting)  # what the callback calls
    return calls


def test_callback_under_vmap_jit_is_one_host_call(monkeypatch):
    grids, starts, goals = _batch_queries(n=16)
    calls = _count_host_calls(monkeypatch)
    solve = jax.jit(lambda g, s, t: astar.plan_callback(g, s, t, max_path_len=64))
    out = jax.vmap(solve)(jnp.asarray(grids), jnp.asarray(starts), jnp.asarray(goals))
    jax.block_until_ready(out)
    assert calls == [16]
    for i in range(16):
        one = astar.plan(grids[i], starts[i], goals[i], return_masks=True)
        assert bool(out.success[i]) == one.success
        assert float(out.length[i]) == pytest.approx(one.length, rel=1e-6)
        assert int(out.expanded[i]) == one.expanded and int(out.generated[i]) == one.generated
        assert (np.asarray(out.expanded_mask[i]) == one.expanded_mask).all()
        assert int(out.path_len[i]) == len(one.path)
        assert (np.asarray(out.path[i, :len(one.path)]) == one.path).all()


def test_callback_in_while_loop_with_shared_grid(monkeypatch):
    """A shared (unbatched) grid under vmap, three loop iterations: three host calls."""
    grids, starts, goals = _batch_queries(n=8)
    starts, goals = _free_pairs(np.random.default_rng(4), grids[0], 8)
    calls = _count_host_calls(monkeypatch)

    def loop(grid, start, goal):
        def body(carry):
            i, total = carry
            res = astar.plan_callback(grid, start, goal, i < 2, max_path_len=8)
            return i + 1, total + res.expanded

        return jax.lax.while_loop(lambda c: c[0] < 3, body, (0, jnp.int32(0)))[1]

    totals = jax.jit(jax.vmap(loop, in_axes=(None, 0, 0)))(grids[0], starts, goals)
    assert calls == [8, 8, 8]
    expected = [2 * astar.plan(grids[0], s, t).expanded for s, t in zip(starts, goals, strict=True)]
    assert np.asarray(totals).tolist() == expected


def test_callback_reports_bad_active_queries_only():
    grid = np.zeros((6, 7), bool)
    grid[2, 2] = True
    solve = jax.jit(lambda s, a: astar.plan_callback(grid, s, jnp.array([5, 6]), a,
                                                     max_path_len=5))
    skipped = solve(jnp.array([2, 2]), False)
    assert not bool(skipped.success) and int(skipped.path_len) == 0
    # Surfaces as a runtime error of the computation (its class varies with JAX's setup).
    runtime_errors = (ValueError, jax.errors.JaxRuntimeError)
    with pytest.raises(runtime_errors, match=r"start \(2, 2\) is on an obstacle"):
        jax.block_until_ready(solve(jnp.array([2, 2]), True))
    with pytest.raises(PlanningInputError, match="one query"):
        astar.plan_callback(grid, jnp.zeros((3, 2), jnp.int32), jnp.zeros(2, jnp.int32),
                            max_path_len=5)


@pytest.mark.parametrize("shared", [False, True])
def test_segments_callback_is_one_host_call_with_unions(monkeypatch, shared):
    """Every active segment of B maps x K in one call: lengths are scipy Dijkstra's,
    paths legal, the searched cells each map's union of its segments' (as bits), and the
    inactive segments give nothing."""
    rng = np.random.default_rng(6)
    grids, _, _ = _batch_queries(n=5, shape=(13, 21))  # 13 * 21 cells: not a multiple of 8
    grids = grids[:1].repeat(5, axis=0) if shared else grids
    pairs = [_free_pairs(rng, g, 3) for g in grids]
    starts = np.stack([p[0] for p in pairs]).astype(np.int32)
    goals = np.stack([p[1] for p in pairs]).astype(np.int32)
    active = np.array([[1, 1, 0], [0, 0, 0], [1, 0, 1], [0, 1, 0], [1, 1, 1]], bool)
    calls = _count_host_calls(monkeypatch, "plan_segments")
    bits = astar.pack_cells(jnp.asarray(grids[0] if shared else grids))
    solve = jax.jit(lambda b, s, t, a: astar.plan_segments_callback(
        b, (13, 21), s, t, a, max_path_len=40, max_walk_len=120))
    with astar.CALLBACK_PROGRAM_LOCK:
        out = jax.tree.map(np.asarray, solve(bits, starts, goals, active))
    assert calls == [int(active.sum())]
    expanded = astar.unpack_cells(out.expanded_bits, (13, 21))
    generated = astar.unpack_cells(out.generated_bits, (13, 21))
    for b in range(5):
        union_e, union_g = np.zeros((13, 21), bool), np.zeros((13, 21), bool)
        walk = []  # the found paths in segment order, each one's first cell left out
        distances = _graph_distances(grids[b], starts[b], SQRT2, False)
        for k in range(3):
            if not active[b, k]:
                assert not out.success[b, k] and out.path_len[b, k] == 0
                assert out.length[b, k] == np.inf
                assert out.expansions[b, k] == 0 and (out.path[b, k] == -1).all()
                continue
            optimal = distances[k, goals[b, k, 0] * 21 + goals[b, k, 1]]
            assert out.success[b, k] == np.isfinite(optimal)
            assert out.length[b, k] == pytest.approx(optimal, rel=1e-6)
            if out.success[b, k]:
                path = out.path[b, k, :out.path_len[b, k]]
                _assert_legal(grids[b], path, starts[b, k], goals[b, k], optimal)
                walk += path[1:].tolist()
            one = astar.plan(grids[b], starts[b, k], goals[b, k], return_masks=True)
            assert out.expansions[b, k] == one.expansions
            union_e |= one.expanded_mask
            union_g |= one.generated_mask
        assert (expanded[b] == union_e).all() and (generated[b] == union_g).all()
        assert out.walk[b, :len(walk)].tolist() == walk
        assert (out.walk[b, len(walk):] == -1).all()


def test_count_cells_counts_the_packed_masks():
    masks = np.random.default_rng(3).random((4, 13, 21)) < 0.3  # 273 cells: a padded byte
    counts = astar.count_cells(astar.pack_cells(masks, np))
    assert counts.tolist() == masks.sum(axis=(1, 2)).tolist()


@pytest.mark.parametrize("cell, what", [((3, 1), "blocked on"), ((4, 0), "off")])
def test_segments_name_a_blocked_or_off_map_cell(cell, what):
    """A segment's start or goal on an obstacle or off the map is refused, naming the
    segment, its map and the cell (the waypoint loop's traces never give one)."""
    grids = np.zeros((2, 4, 4), bool)
    grids[1, 3, 1] = True
    bits = astar.pack_cells(grids, np)
    starts = np.zeros((2, 2, 2), np.int32)
    goals = np.zeros((2, 2, 2), np.int32)
    goals[1, 1] = cell
    active = np.array([[1, 0], [1, 1]], bool)
    with pytest.raises(PlanningInputError, match=rf"segment 1 of map 1: the goal \[{cell[0]}, "
                       rf"{cell[1]}\] is {what} the 4x4 map"):
        astar.plan_segments(bits, (4, 4), starts, goals, active, max_path_len=8)


def test_segments_callback_takes_b_k_cells():
    with pytest.raises(PlanningInputError, match=r"\(B, K, 2\) = \(2, 3, 2\)"):
        astar.plan_segments_callback(jnp.zeros((2, 2), jnp.uint8), (4, 4),
                                     jnp.zeros((2, 2), jnp.int32), jnp.zeros((2, 2), jnp.int32),
                                     jnp.ones((2, 3), bool), max_path_len=8)


# A batch of maps big enough that XLA copies the callback's arguments on its thread pool
# (60 64x64 maps: jax 0.10.2 hung on one core before wpn_jax sized that pool).
_ONE_CORE_BATCH = """
import os
os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})
import jax, numpy as np
from wpn_jax import astar
grids = np.zeros((60, 64, 64), bool)
grids[:, 10:50, 30] = True
starts, goals = np.zeros((60, 2), np.int32), np.full((60, 2), 63, np.int32)
solve = jax.jit(jax.vmap(lambda g, s, t: astar.plan_callback(g, s, t, max_path_len=256).length))
print(float(np.asarray(solve(grids, starts, goals))[0]))
"""


@pytest.mark.skipif(not hasattr(os, "sched_setaffinity"), reason="Linux only")
def test_callback_runs_on_a_single_core():
    env = {k: v for k, v in os.environ.items() if k not in ("PJRT_NPROC", "NPROC")}
    done = subprocess.run([sys.executable, "-c", _ONE_CORE_BATCH], env=env, timeout=180,
                          capture_output=True, text=True)
    assert done.returncode == 0, done.stderr[-2000:]
    grid = np.zeros((64, 64), bool)
    grid[10:50, 30] = True
    expected = astar.plan(grid, (0, 0), (63, 63)).length
    assert float(done.stdout) == pytest.approx(expected)


def test_callback_refuses_a_one_thread_pool(monkeypatch):
    monkeypatch.setenv("PJRT_NPROC", "1")
    with pytest.raises(EnvironmentSetupError, match="PJRT_NPROC=2"):
        jax.jit(lambda s: astar.plan_callback(np.zeros((4, 4), bool), s, jnp.array([3, 3]),
                                              max_path_len=8))(jnp.array([0, 0]))


# --------------------------------------------------------------------------- pyastar2d


def test_agrees_with_pyastar2d_on_its_model():
    rng = np.random.default_rng(5)
    for h, w, fill in [(32, 32, 0.3), (64, 50, 0.2), (17, 64, 0.35)]:
        grid = _random_grid(rng, h, w, fill)
        weights = np.where(grid, np.inf, 1.0).astype(np.float32)
        for start, goal in zip(*_free_pairs(rng, grid, 40), strict=True):
            theirs = pyastar2d.astar_path(weights, tuple(start), tuple(goal),
                                          allow_diagonal=True)
            ours = astar.plan(grid, start, goal, diagonal_cost=1.0, corner_cutting=True)
            assert ours.success == (theirs is not None)
            if theirs is not None:
                assert ours.length == len(theirs) - 1
                _assert_legal(grid, ours.path, start, goal, ours.length, 1.0, True)


@pytest.mark.parametrize("grid, fragment", [
    (np.array([[0.0, np.nan], [0.0, 0.0]]), r"only 0 / 1, got nan at \(0, 1\)"),
    (np.array([[0.0, 0.5], [0.0, 0.0]]), r"got 0.5 at \(0, 1\)"),
    (np.zeros((0, 0)), "non-empty"),
    (np.zeros((2, 2, 2, 2)), "non-empty"),
])
def test_grids_that_are_not_occupancy_maps_are_clear_errors(grid, fragment):
    with pytest.raises(PlanningInputError, match=fragment):
        astar.plan(grid, (0, 0), (1, 0))


def test_one_cell_and_0_1_integer_grids():
    assert astar.plan(np.zeros((1, 1), bool), (0, 0), (0, 0)).length == 0.0
    result = astar.plan(np.array([[0, 1], [0, 0]]), (0, 0), (1, 1))
    assert result.success and result.length == 2.0


def test_kernels_compile_once_for_writable_and_read_only_inputs():
    # A cold numba compile of the batch kernel takes seconds; the waypoint loop's callback
    # passes read-only views of JAX buffers, user code passes writable arrays.
    grid = np.zeros((5, 5), bool)
    starts, goals = np.array([[0, 0], [1, 1]]), np.array([[4, 4], [3, 3]])
    writable = astar.plan_batch(np.stack([grid, grid]), starts, goals)
    astar.plan(grid, starts[0], goals[0])
    compiled = len(astar.kernel._plan_many.signatures), len(astar.kernel._plan_one.signatures)
    read_only = astar.plan_batch(np.broadcast_to(grid, (2, 5, 5)), starts, goals,
                                 active=np.broadcast_to(True, (2,)))
    one = astar.plan(np.broadcast_to(grid, (5, 5)), np.broadcast_to(starts[0], (2,)),
                     goals[0])
    kernel = astar.kernel
    assert (len(kernel._plan_many.signatures), len(kernel._plan_one.signatures)) == compiled
    np.testing.assert_array_equal(read_only.length, writable.length)
    assert one.length == pytest.approx(4 * math.sqrt(2))


def test_the_city_maps_optimal_lengths_from_their_compressed_scen_files():
    # The large suite's 30 cities: the 4 longest queries of each, against Moving AI.
    for map_path in sorted((MOVINGAI / "street").glob("*.map*")):
        if ".scen" in map_path.name:
            continue
        grid = maps.load(map_path)
        scen_path = map_path.with_name(map_path.name.replace(".map", ".map.scen"))
        longest = maps.load_scen(scen_path)[-4:]
        result = astar.plan_batch(grid, np.array([s.start for s in longest]),
                                  np.array([s.goal for s in longest]), max_path_len=0,
                                  return_masks=False)
        np.testing.assert_allclose(result.length, [s.optimal_length for s in longest],
                                   atol=1e-4, err_msg=map_path.name)
