"""Metrics on hand-made queries whose answers are worked out by hand."""

import math

import numpy as np
import pytest

from wpn_jax import metrics


def test_path_length_counts_straight_and_diagonal_steps():
    path = [(0, 0), (0, 1), (1, 2), (2, 3), (3, 3)]
    assert metrics.path_length(path) == pytest.approx(2 + 2 * math.sqrt(2))
    assert metrics.path_length(path, diagonal_cost=1.0) == 4.0
    assert metrics.path_length([(5, 5)]) == 0.0


def test_path_length_rejects_a_jump():
    with pytest.raises(ValueError, match=r"step 1 -> 2"):
        metrics.path_length([(0, 0), (0, 1), (0, 3)])


def test_success_rate_keeps_unreachable_queries_in_the_denominator():
    assert metrics.success_rate([True, True, False, False]) == 50.0
    assert metrics.success_rate([True] * 3) == 100.0


def test_path_excess_only_over_solved_solvable_queries():
    length = [11.0, 20.0, np.inf, 7.0]
    optimal = [10.0, 10.0, 5.0, np.inf]  # last query unsolvable, third unsolved
    success = [True, True, False, True]
    # (10% + 100%) / 2
    assert metrics.path_excess_pct(length, optimal, success) == pytest.approx(55.0)


def test_path_excess_rejects_a_path_shorter_than_the_optimum():
    with pytest.raises(ValueError, match="shorter than the optimal"):
        metrics.path_excess_pct([9.0], [10.0], [True])


def test_path_excess_is_nan_when_nothing_was_solved():
    assert math.isnan(metrics.path_excess_pct([np.inf], [3.0], [False]))


def test_distance_left_over_failures_and_over_all():
    final = [(0, 0), (3, 4), (10, 10)]
    goal = [(0, 0), (0, 0), (10, 16)]
    success = [True, False, False]
    assert metrics.distance_left(final, goal, success) == pytest.approx((5 + 6) / 2)
    assert metrics.distance_left(final, goal, success, over="all") == pytest.approx(11 / 3)
    with pytest.raises(ValueError, match="over"):
        metrics.distance_left(final, goal, success, over="solved")


def test_search_and_generated_pct_per_map_size():
    assert metrics.search_pct([10, 40], [100, 400]) == pytest.approx(10.0)
    assert metrics.generated_pct([50], [200]) == pytest.approx(25.0)


def test_occupancy_of_batches_and_of_maps_of_different_shapes():
    a = np.zeros((4, 4), bool)
    a[0] = True  # 25%
    b = np.ones((2, 3), bool)  # 100%
    assert metrics.occupancy_pct(a) == pytest.approx(25.0)
    assert metrics.occupancy_pct(np.stack([a, ~a])) == pytest.approx(50.0)
    assert metrics.occupancy_pct([a, b]) == pytest.approx(62.5)


def test_time_per_query():
    assert metrics.time_per_query(2.0, 4) == 0.5
    with pytest.raises(ValueError, match="num_queries"):
        metrics.time_per_query(1.0, 0)
