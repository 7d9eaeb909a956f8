"""Planner inputs from anywhere: a legal answer or a PlanningInputError, nothing else."""

import hypothesis.extra.numpy as hnp
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from wpn_jax import astar, features
from wpn_jax.errors import PlanningInputError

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
