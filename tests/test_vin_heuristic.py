"""A*-VIN-h, A* with the VIN's calibrated values as heuristic: the calibration against
hand-made relations, the planner with a hand-set VIN (its values are minus scipy's
Dijkstra distances, tests/test_vin.py) against A*, and the shipped calibrations."""

import json

import numpy as np
import pytest
from test_vin import hand_set_vin, octile_distances, random_maps

from wpn_jax import astar, planners
from wpn_jax.errors import MissingWeightsError
from wpn_jax.planners import vin_heuristic

SIZES = (8, 16, 28, 64)


def test_calibration_recovers_a_monotone_relation():
    rng = np.random.default_rng(0)
    values = rng.uniform(-5.0, 20.0, 5000)
    fitted = planners.fit_calibration(values, 50.0 - 2.0 * values, bins=32)
    assert len(fitted.values) == 32 and np.all(np.diff(fitted.distances) <= 0)
    inside = np.linspace(fitted.values[0], fitted.values[-1], 50)
    np.testing.assert_allclose(fitted(inside), 50.0 - 2.0 * inside, atol=1e-9)
    # Flat past the end knots; a relation that turns back up is made non-increasing.
    assert fitted(-100.0) == fitted.distances[0] and fitted(100.0) == fitted.distances[-1]
    bumpy = planners.fit_calibration(values, np.where(values < 0, 0.0, 30.0 - values), bins=8)
    assert np.all(np.diff(bumpy.distances) <= 0) and bumpy.distances[-1] >= 0


@pytest.mark.parametrize("values, distances", [
    ([0.0, 1.0], [1.0, 2.0]), ([1.0, 0.0], [2.0, 1.0]), ([0.0], [1.0]),
    ([0.0, 1.0], [1.0, -1.0]), ([0.0, 1.0], [np.inf, 1.0]),
])
def test_bad_calibrations_are_refused(values, distances):
    with pytest.raises(ValueError, match="calibration"):
        planners.Calibration(values, distances)


def test_fit_refuses_unreachable_cells():
    with pytest.raises(ValueError, match="finite distances"):
        planners.fit_calibration([0.0, 1.0, 2.0], [3.0, np.inf, 1.0])


@pytest.fixture(scope="module")
def hand_set():
    """A hand-set VIN (v = -distance) and its calibration fitted on other maps."""
    model = hand_set_vin(iterations=40)
    grids, _, goals = random_maps(11, 30, 8, fill=0.25)
    values = planners.vin_values(model, grids, goals)
    distances = np.stack([octile_distances(g, t) for g, t in zip(grids, goals, strict=True)])
    cells = np.isfinite(distances)
    return model, planners.fit_calibration(values[cells], distances[cells])


def test_hand_set_values_calibrate_to_the_distances(hand_set):
    model, calibration = hand_set
    np.testing.assert_allclose(calibration(calibration.values), -calibration.values,
                               atol=1e-3)
    grids, _, goals = random_maps(12, 20, 8, fill=0.25)
    est = planners.vin_heuristic_maps(grids, goals, model, calibration)
    for grid, goal, h in zip(grids, goals, est, strict=True):
        dist = octile_distances(grid, goal)
        free = ~grid
        assert h[goal[0], goal[1]] == 0.0
        assert np.all(h[free] >= astar.heuristic_map("octile", grid.shape, goal)[free])
        near = np.isfinite(dist) & (dist <= -calibration.values[0])  # within the knots
        np.testing.assert_allclose(h[near], dist[near], atol=1e-3)


def test_planner_with_exact_estimates_finds_optimal_paths_searching_less(hand_set):
    model, calibration = hand_set
    grids, starts, goals = random_maps(13, 40, 8, fill=0.25)
    out = planners.vin_heuristic_planner(model, calibration)(grids, starts, goals)
    ref = astar.plan_batch(grids, starts, goals, max_path_len=0, return_masks=False)
    assert ref.success.sum() >= 20 and (~ref.success).sum() >= 1
    np.testing.assert_array_equal(out.success, ref.success)
    np.testing.assert_allclose(out.length[ref.success], ref.length[ref.success], atol=1e-9)
    assert np.all(np.isinf(out.length[~ref.success]))
    # Estimates equal to the distances lead A* along a shortest path: far fewer cells.
    solved = ref.success
    assert out.expanded[solved].sum() < 0.8 * ref.expanded[solved].sum()
    assert np.all(out.expanded <= out.generated) and np.all(out.expansions >= out.expanded)
    # The value iteration reads every cell: that is what the planner touches.
    assert np.all(out.touched == 64) and out.kernel_reached is None and out.seconds > 0


def test_shipped_calibrations_were_fitted_on_dev_maps():
    for size in SIZES:
        stored = json.loads(vin_heuristic.calibration_path(f"vin{size}").read_text())
        provenance = stored["provenance"]
        assert provenance["weights"] == f"vin{size}"
        assert provenance["split"].startswith("dev") and "test" not in provenance["maps"]
        assert provenance["command"].startswith("python benchmarks/vin_heuristic.py "
                                                "--calibrate")
        loaded = planners.load_calibration(f"vin{size}")  # checked on loading
        assert loaded.distances[0] > loaded.distances[-1]


def test_registered_planner_runs_the_shipped_vin8():
    grids, starts, goals = random_maps(14, 60, 8, fill=0.2)
    out = planners.get_planner("A*-VIN-h")(grids, starts, goals)
    ref = astar.plan_batch(grids, starts, goals, max_path_len=0, return_masks=False)
    # Inadmissible estimates: legal paths, never shorter than the optimum.
    np.testing.assert_array_equal(out.success, ref.success)
    assert np.all(out.length[ref.success] >= ref.length[ref.success] - 1e-9)
    assert planners.own_weights_name("A*-VIN-h", (8, 8)) == "vin8"


def test_missing_calibration_names_the_command(hand_set, monkeypatch, tmp_path):
    monkeypatch.setattr(vin_heuristic, "WEIGHTS_DIR", tmp_path)
    planner = planners.vin_heuristic_planner(hand_set[0])
    with pytest.raises(MissingWeightsError, match="benchmarks/vin_heuristic.py --calibrate"):
        planner(np.zeros((1, 8, 8), bool), [[0, 0]], [[7, 7]])
    with pytest.raises(MissingWeightsError, match="no VIN weights for 5x7"):
        planners.get_planner("A*-VIN-h")(np.zeros((1, 5, 7), bool), [[0, 0]], [[4, 4]])
