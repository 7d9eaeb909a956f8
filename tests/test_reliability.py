"""Planner inputs from anywhere: a legal answer or a PlanningInputError, nothing else;
and the same bits on one Dask worker as in one process."""

import re
import traceback

import hypothesis.extra.numpy as hnp
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from wpn_jax import astar, checkpoint, data, distributed, features, planners, rollout, wpn
from wpn_jax.config import load_config
from wpn_jax.errors import PlanningInputError
from wpn_jax.maps import KINDS

cells = st.tuples(st.integers(-3, 14), st.integers(-3, 14))
grids = hnp.arrays(bool, hnp.array_shapes(min_dims=2, max_dims=2, min_side=1, max_side=12))


def _assert_legal(grid, start, goal, result):
    path = result.path
    if not result.success:
        assert result.length == np.inf and len(path) == 0
        return
    assert tuple(path[0]) == tuple(start) and tuple(path[-1]) == tuple(goal)
    assert not grid[path[:, 0], path[:, 1]].any()
    steps = np.diff(path, axis=0)
    assert (np.abs(steps).max(axis=1) == 1).all() if len(steps) else True
    for (r, c), (dr, dc) in zip(path[:-1], steps, strict=True):
        if dr and dc:  # no corner cutting
            assert not grid[r + dr, c] and not grid[r, c + dc]


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(grid=grids, start=cells, goal=cells, weight=st.sampled_from([0.0, 1.0, 2.0]),
       greedy=st.booleans())
def test_plan_never_crashes_and_never_returns_an_illegal_path(grid, start, goal, weight,
                                                              greedy):
    try:
        result = astar.plan(grid, start, goal, weight=weight, greedy=greedy)
    except PlanningInputError as err:
        h, w = grid.shape
        inside = [0 <= p[0] < h and 0 <= p[1] < w for p in (start, goal)]
        assert not all(inside) or grid[start] or grid[goal], err
        return
    _assert_legal(grid, start, goal, result)


@pytest.mark.parametrize("grid, start, goal, fragment", [
    (np.zeros((4, 4), bool), (4, 0), (0, 0), r"start \(4, 0\) is outside the 4x4 grid"),
    (np.zeros((4, 4), bool), (0, 0), (-1, 2), r"goal \(-1, 2\) is outside"),
    (np.eye(4, dtype=bool), (0, 0), (1, 0), r"start \(0, 0\) is on an obstacle"),
    (np.ones((3, 5), bool), (0, 0), (2, 4), "on an obstacle"),
    (np.zeros((0, 3), bool), (0, 0), (0, 0), "non-empty"),
])
def test_bad_queries_name_the_argument(grid, start, goal, fragment):
    with pytest.raises(PlanningInputError, match=fragment):
        astar.plan(grid, start, goal)


def test_non_square_and_one_cell_maps():
    grid = np.zeros((1, 9), bool)
    assert astar.plan(grid, (0, 0), (0, 8)).length == 8.0
    # East: cells 1..8 free, step 9 leaves the map.
    assert features.compute(grid, (0, 0), (0, 8))[2] == pytest.approx(9 / 50)
    assert astar.plan(np.zeros((1, 1), bool), (0, 0), (0, 0)).success


# --- every registered planner, bad queries ------------------------------------------

# "map" is left out: it compiles its CAE for the batch before it checks the queries
# (planners.kernel_planner), a compile per batch shape that would dominate this test.
PLANNER_NAMES = ["A*", "Dijkstra", "GBFS", "WA*-2", "view", "bagging", "WPN", "WPN-view",
                 "WPN-map"]
BAD_CELL = re.compile(r"(?:query|map) (\d+): (start|goal) \((-?\d+), (-?\d+)\) is "
                      r"(outside the (\d+)x(\d+) grid|on an obstacle)")


@pytest.fixture(scope="module")
def shipped_kernels():
    """Real trained kernels without training: the shipped house64 weights."""
    return checkpoint.load_kernels(checkpoint.WEIGHTS_DIR / "house64")[0]


@st.composite
def bad_batches(draw):
    """(grids (N, H, W) or a shared (H, W), starts, goals) with one query made bad for
    sure (off the map, or on an obstacle put there) and the others random."""
    n, h, w = draw(st.integers(1, 3)), draw(st.integers(1, 6)), draw(st.integers(1, 6))
    shared = draw(st.booleans())
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    grids = rng.random((h, w) if shared else (n, h, w)) < draw(st.sampled_from([0, .3, 1]))
    starts = np.array(draw(st.lists(cells, min_size=n, max_size=n)))
    goals = np.array(draw(st.lists(cells, min_size=n, max_size=n)))
    bad, which = draw(st.integers(0, n - 1)), draw(st.sampled_from(["start", "goal"]))
    cells_of = starts if which == "start" else goals
    if draw(st.booleans()):
        cells_of[bad] = draw(st.sampled_from([(-1, 0), (0, -2), (h, 0), (0, w + 3)]))
    else:
        cells_of[bad] = np.clip(cells_of[bad], 0, (h - 1, w - 1))
        (grids if shared else grids[bad])[tuple(cells_of[bad])] = True
    return grids, starts, goals


@settings(max_examples=60, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow])
@given(name=st.sampled_from(PLANNER_NAMES), batch=bad_batches())
def test_every_planner_names_a_bad_query(shipped_kernels, name, batch):
    """Bad queries among good ones: a PlanningInputError raised before any JAX work,
    naming a query, start or goal and a cell that is truly off its map or blocked."""
    grids, starts, goals = batch
    planner = planners.get_planner(name, shipped_kernels)
    with pytest.raises(PlanningInputError) as info:
        planner(grids, starts, goals)
    assert not any("/jax/" in frame.filename
                   for frame in traceback.extract_tb(info.value.__traceback__))
    found = BAD_CELL.search(str(info.value))
    assert found, str(info.value)
    i, which, r, c = int(found[1]), found[2], int(found[3]), int(found[4])
    assert (r, c) == tuple((starts if which == "start" else goals)[i])
    grid = grids if grids.ndim == 2 else grids[i]
    h, w = grid.shape
    inside = 0 <= r < h and 0 <= c < w
    assert found[5].startswith("outside") == (not inside)
    assert inside or (int(found[6]), int(found[7])) == (h, w)
    assert not inside or grid[r, c]


def test_wpn_on_one_cell_and_one_row_maps():
    """WPN's waypoint loop on the smallest and a non-square map (the step-towards-goal
    kernel: no weights needed)."""
    kernel = wpn.step_kernel(rollout.towards_goal_step)
    row = np.zeros((1, 9), bool)
    row[0, 4] = True  # unreachable: a wall across the only row
    out = wpn.plan_batch(kernel, row, [[0, 0], [0, 5], [0, 0]], [[0, 3], [0, 8], [0, 8]],
                         max_it=3)
    assert out.success.tolist() == [True, True, False]
    assert out.length.tolist() == [3.0, 3.0, np.inf]
    one = wpn.plan_batch(kernel, np.zeros((1, 1), bool), [[0, 0]], [[0, 0]], max_it=3)
    assert one.success[0] and one.length[0] == 0.0


# --- determinism on Dask ----------------------------------------------------------------

def test_one_dask_worker_gives_the_local_maps_datasets_and_rows_bit_for_bit():
    """On one LocalCluster worker, the first dataset shard of every map kind and a sharded
    eval (the quick generalized sets, shards of 2 queries) have the bits of the local run.
    tests/test_distributed.py shows the local rows on 2 workers and for any shard size."""
    from test_distributed import _without_times

    config = load_config("smoke")
    cfg = data.validate_config(config.data)
    plans = [next(p for p in data.plan_shards(cfg) if p.kind == kind) for kind in KINDS]
    run = distributed.RunSpec.make(config, ("A*", "GBFS"), ("generalized",), quick=True,
                                   shard_size=2)
    local_rows = distributed.evaluate(run, progress=False).rows
    local_shards = [data.make_shard(cfg, plan) for plan in plans]
    with distributed.connect(workers=1) as client:
        # The worker reuses what this process compiled (evaluate turned the cache on).
        client.run(distributed.enable_compile_cache)
        remote_shards = client.gather([client.submit(data.make_shard, cfg, plan, pure=False)
                                       for plan in plans])
        remote_rows = distributed.evaluate(run, client=client, progress=False).rows
    assert _without_times(remote_rows) == _without_times(local_rows)
    for plan, (arrays, counts), (remote_arrays, remote_counts) in zip(
            plans, local_shards, remote_shards, strict=True):
        assert remote_counts == counts, plan
        assert sorted(remote_arrays) == sorted(arrays)
        for key, value in arrays.items():
            np.testing.assert_array_equal(remote_arrays[key], value, err_msg=key)
            assert remote_arrays[key].dtype == value.dtype
