"""The learned single-shot planners (view, map) built from trained weights, and eval.py
running them; the models are the smoke run's (tests/conftest.py)."""

import json

import jax
import numpy as np
import pytest
from test_eval import _main as eval_main

from wpn_jax import astar, benchmark, maps, planners
from wpn_jax.checkpoint import load_kernels
from wpn_jax.config import load_config
from wpn_jax.errors import MissingWeightsError, PlanningInputError


@pytest.fixture(scope="module")
def kernels(smoke_run):
    root, _, _ = smoke_run
    return load_kernels(root / "weights")[0]


@pytest.mark.parametrize("name", ["view", "map"])
def test_kernel_planner_outputs_agree_with_astar(kernels, name):
    query_set = next(benchmark.generalized_sets(load_config("smoke").eval, quick=True))
    out = planners.get_planner(name, kernels)(query_set.grids, query_set.starts,
                                              query_set.goals)
    optimal = np.array([astar.plan(g, s, t).length for g, s, t in
                        zip(query_set.grids, query_set.starts, query_set.goals, strict=True)])
    assert out.success.dtype == bool and out.success.shape == (query_set.num_queries,)
    assert out.success.any(), "every rollout failed: the checks below would check nothing"
    # A kernel reaches only reachable goals, never by a path shorter than the optimum.
    assert not np.any(out.success & ~query_set.connected)
    assert np.all(out.length[out.success] >= optimal[out.success] - 1e-9)
    assert np.all(np.isinf(out.length[~out.success]))
    np.testing.assert_array_equal(out.final_cell[out.success], query_set.goals[out.success])
    assert np.all(query_set.grids[np.arange(query_set.num_queries), out.final_cell[:, 0],
                                  out.final_cell[:, 1]] == 0)
    # A rollout runs no graph search: no search counts, only the cells it stepped on.
    assert out.expanded is None and out.generated is None and out.expansions is None
    assert np.all(out.touched >= 1)
    assert out.seconds > 0


@pytest.mark.parametrize("name", ["WPN", "WPN-view", "WPN-map", "bagging"])
def test_registered_wpn_planners_run_from_weights(kernels, name):
    query_set = next(benchmark.generalized_sets(load_config("smoke").eval, quick=True))
    bagged = {**kernels, "bag": [kernels, kernels]}
    out = planners.get_planner(name, bagged)(query_set.grids, query_set.starts,
                                             query_set.goals)
    if name == "bagging":  # single shot: a subset of the reachable goals
        assert not np.any(out.success & ~query_set.connected)
    else:  # the final A* leg makes WPN exactly as complete as A*
        np.testing.assert_array_equal(out.success, query_set.connected)
    assert np.all(np.isfinite(out.length[out.success]))


def test_the_bag_holds_the_bag_models_of_every_weight_set(kernels):
    def names(sets, models):
        return [m.name for m in planners.bag_kernel(sets, models).members]

    two = {**kernels, "bag": [kernels, kernels]}
    assert names(two, load_config("smoke").eval.bag_models) == ["view", "view"]
    assert names(two, ("view", "map")) == ["view", "map", "view", "map"]
    no_map = {"bag": [{"view": kernels["view"]}, kernels]}
    assert names(no_map, ("view", "map")) == ["view", "view", "map"]
    assert names(kernels, ("map",)) == ["map"]  # no "bag": the config's own kernels
    with pytest.raises(ValueError, match="eval.bag_models must be some of"):
        planners.bag_kernel(two, ("cae",))


def test_wpn_by_name_bags_the_configs_weight_sets(kernels):
    options = load_config("mixed64").eval  # bag: the four shipped weight sets
    bag, _ = planners.waypoint_kernel("WPN", kernels, options)
    assert [m.name for m in bag.members] == ["view"] * len(options.bag)
    want = planners.bag_kernel({"bag": planners.load_bag(options.bag)}, options.bag_models)
    for got, shipped in zip(bag.members, want.members, strict=True):
        np.testing.assert_array_equal(jax.tree.leaves(got.params)[0],
                                      jax.tree.leaves(shipped.params)[0])


@pytest.mark.parametrize("name", ["WPN", "bagging"])
def test_wpn_by_name_refuses_a_bag_whose_weights_are_missing(kernels, name):
    options = load_config("smoke").eval
    options.bag = ("mixed64", "no-such-weights")
    with pytest.raises(MissingWeightsError, match="no-such-weights"):
        planners.get_planner(name, kernels, options)


def test_vin_by_name_finds_its_own_weights():
    grids = np.zeros((2, 8, 8), bool)
    out = planners.get_planner("VIN")(grids, np.array([[0, 0], [7, 7]]),
                                      np.array([[0, 5], [7, 2]]))
    np.testing.assert_array_equal(out.success, [True, True])  # a straight open line
    np.testing.assert_allclose(out.length, [5.0, 5.0])


def test_distinct_cells_counts_each_cell_once():
    traces = np.array([[[0, 0], [0, 1], [0, 1], [1, 1], [0, 0]],
                       [[2, 3], [2, 3], [2, 3], [2, 3], [2, 3]]])
    np.testing.assert_array_equal(planners.distinct_cells(traces, width=4), [3, 1])


def test_learned_planners_need_their_models(kernels):
    with pytest.raises(ValueError, match="'view' is learned: it needs trained weights"):
        planners.get_planner("view")
    with pytest.raises(ValueError, match="no map or cae model"):
        planners.get_planner("map", {"view": kernels["view"]})


def test_eval_runs_the_learned_planners_from_weights(smoke_run, tmp_path):
    # eval.py's main in this process: no interpreter start, the kernels compiled above.
    root, _, _ = smoke_run
    assert eval_main("--config", "smoke", "--quick", "--suite", "generalized", "--planner",
                     "A*", "--planner", "view", "--planner", "map", "--weights",
                     str(root / "weights"), "--out", str(tmp_path), "--no-figures") == 0
    rows = json.loads((tmp_path / "results.json").read_text())
    assert {(r["maps"], r["planner"]) for r in rows} == {
        (m, p) for m in ("8x8", "16x16") for p in ("A*", "view", "map")}
    assert str(root / "weights") in (tmp_path / "results.md").read_text()


def test_eval_without_weights_is_a_clear_error(tmp_path, capsys):
    assert eval_main("--config", "smoke", "--quick", "--planner", "view", "--weights",
                     str(tmp_path / "none"), "--out", str(tmp_path)) == 2
    assert f"no trained weights in {tmp_path / 'none'}" in capsys.readouterr().err


@pytest.mark.parametrize("name", ["view", "map", "WPN-view", "bagging"])
def test_float_grids_other_than_0_or_1_are_refused(kernels, name):
    """NaN or 0.5 in a float map must not turn into obstacles silently."""
    planner = planners.get_planner(name, kernels)
    grids = np.zeros((2, 8, 8))
    starts, goals = np.array([[0, 0], [1, 1]]), np.array([[7, 7], [6, 6]])
    for bad in (np.nan, 0.5):
        grids[1, 3, 4] = bad
        with pytest.raises(PlanningInputError, match=r"\(1, 3, 4\)|bool"):
            planner(grids, starts, goals)


@pytest.mark.parametrize("name", ["view", "WPN-view"])
def test_maps_larger_and_longer_than_the_training_maps(kernels, name):
    """The smoke kernels saw 16x16 maps only: on 40x30 maps they still move legally, reach
    only reachable goals and never beat the optimum (WPN: whenever A* does)."""
    batch = maps.generate(jax.random.key(5), "house", 40, 30, num_maps=12)
    out = planners.get_planner(name, kernels)(batch.grid, batch.start, batch.goal)
    optimal = astar.plan_batch(batch.grid, batch.start, batch.goal).length
    assert not np.any(out.success & ~np.isfinite(optimal))
    assert np.all(out.length[out.success] >= optimal[out.success] - 1e-9)
    assert not np.any(np.asarray(batch.grid)[np.arange(12), out.final_cell[:, 0],
                                             out.final_cell[:, 1]])
    if name == "WPN-view":
        np.testing.assert_array_equal(out.success, np.isfinite(optimal))
