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


# ----------------------------------------------------------------------------- intervals


def test_the_bootstrap_interval_covers_a_known_rate_95_percent_of_the_time():
    # 400 simulated benchmarks of 200 queries solved with a known probability: the 95%
    # interval should hold the true rate in about 95% of them (binomial sd 1.1 points).
    rate, n, trials, covered = 0.3, 200, 400, 0
    for trial in range(trials):
        solved = np.random.default_rng(trial).random(n) < rate
        low, high = metrics.interval(metrics.success_terms(solved),
                                     metrics.bootstrap_indices(n, f"sim {trial}", 1000))
        covered += low <= 100 * rate <= high
    assert 0.92 <= covered / trials <= 0.98


def test_the_interval_brackets_the_value_and_collapses_on_constant_queries():
    success = np.array([True] * 30 + [False] * 10)
    terms = metrics.success_terms(success)
    low, high = metrics.interval(terms, metrics.bootstrap_indices(40, "set"))
    assert low < metrics.value(terms) == 75.0 < high
    assert metrics.interval(metrics.success_terms(np.ones(40, bool)),
                            metrics.bootstrap_indices(40, "set")) == [100.0, 100.0]


def test_resamples_are_the_same_for_every_planner_of_a_set_and_differ_between_sets():
    a, b = metrics.bootstrap_indices(50, "generalized/64x64"), metrics.bootstrap_indices(
        50, "generalized/64x64")
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, metrics.bootstrap_indices(50, "generalized/8x8"))


def test_a_paired_difference_is_tight_where_the_planners_move_together():
    # Planner b's excess is planner a's plus 1 point on every query: the per-query spread
    # is large, the difference exact; only pairing sees that.
    rng = np.random.default_rng(0)
    optimal = rng.uniform(10, 50, 300)
    length_a = optimal * (1 + rng.uniform(0, 0.4, 300))
    length_b = length_a + optimal * 0.01
    solved = np.ones(300, bool)
    ta = metrics.path_excess_terms(length_a, optimal, solved)
    tb = metrics.path_excess_terms(length_b, optimal, solved)
    indices = metrics.bootstrap_indices(300, "pair")
    diff, (low, high) = metrics.paired_difference(tb, ta, indices)
    assert diff == pytest.approx(1.0) and low == pytest.approx(1.0) and high == pytest.approx(1.0)
    wide = metrics.interval(ta, indices)
    assert wide[1] - wide[0] > 1.0


def test_path_excess_terms_give_the_mean_over_solved_solvable_queries():
    terms = metrics.path_excess_terms([11.0, 20.0, np.inf, 7.0], [10.0, 10.0, 5.0, np.inf],
                                      [True, True, False, True])
    assert metrics.value(terms) == pytest.approx(55.0)
    np.testing.assert_array_equal(terms.den, [1, 1, 0, 0])


def test_kernel_reach_counts_solvable_queries_only():
    assert metrics.kernel_reach_pct([True, False, True, True], [True, True, False, True]) \
        == pytest.approx(100 * 2 / 3)
