"""A*-trace-h: the distances to a trace against brute force, the planner against hand-made
maps with known answers."""

import math

import numpy as np
import pytest

from wpn_jax import checkpoint, planners
from wpn_jax.errors import MissingWeightsError, PlanningInputError


@pytest.fixture(scope="module")
def view_kernel():
    return checkpoint.load_kernels(checkpoint.WEIGHTS_DIR / "mixed64")[0]["view"]


def octile(a, b):
    dr, dc = abs(a[0] - b[0]), abs(a[1] - b[1])
    return max(dr, dc) + (math.sqrt(2) - 1) * min(dr, dc)


def test_trace_distances_are_the_octile_distance_to_the_nearest_trace_cell():
    rng = np.random.default_rng(3)
    traces = rng.integers(0, [9, 11], size=(4, 6, 2))
    out = planners.trace_distances(traces, (9, 11))
    for i in range(4):
        for r in range(9):
            for c in range(11):
                want = min(octile((r, c), cell) for cell in traces[i])
                assert out[i, r, c] == pytest.approx(want, abs=1e-9)


# A wall down column 4 with one gap at the bottom, (6, 4). From (0, 0) to (0, 8), no
# corner cutting: the diagonals into and out of the gap pass the wall's end (5, 4), so the
# shortest path is (0, 0) -> (6, 3): 3 diagonals + 3 down; (6, 3) -> (6, 4) -> (6, 5): 2;
# (6, 5) -> (0, 8): 3 diagonals + 3 up.
WALL = np.zeros((7, 9), bool)
WALL[:6, 4] = True
WALL_LENGTH = 6 * math.sqrt(2) + 8


@pytest.mark.parametrize("pull", [0.0, 0.25, 2.0])
def test_finds_a_path_whenever_one_exists_and_pull_0_is_optimal(view_kernel, pull):
    plan = planners.trace_heuristic_planner(view_kernel, pull=pull)
    closed = WALL.copy()
    closed[6, 4] = True  # no gap: the goal side is unreachable
    grids = np.stack([WALL, closed])
    out = plan(grids, [[0, 0], [0, 0]], [[0, 8], [0, 8]])
    assert out.success.tolist() == [True, False]
    if pull == 0:
        assert out.length[0] == pytest.approx(WALL_LENGTH)
    else:
        assert out.length[0] >= WALL_LENGTH - 1e-9
    assert np.isinf(out.length[1])
    assert (out.touched >= out.expanded).all() and out.expanded[1] == (~closed[:, :4]).sum()


def test_the_registry_builds_it_from_the_view_kernel_and_the_config(view_kernel):
    options = planners.default_options()
    assert options.trace_pull == 0.25
    plan = planners.get_planner("A*-trace-h", {"view": view_kernel}, options)
    assert plan(WALL, [[0, 0]], [[0, 8]]).success.tolist() == [True]
    with pytest.raises(MissingWeightsError, match="no view model"):
        planners.get_planner("A*-trace-h", {"map": view_kernel}, options)


@pytest.mark.parametrize("pull", [-1.0, math.inf, "1"])
def test_a_bad_pull_is_a_clear_error(view_kernel, pull):
    with pytest.raises(PlanningInputError, match="pull must be a finite number >= 0"):
        planners.trace_heuristic_planner(view_kernel, pull=pull)
