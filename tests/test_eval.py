"""eval.py end to end on the smoke config, and the suites' rows against known answers."""

import importlib.util
import json
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from wpn_jax import benchmark, distributed, maps, planners
from wpn_jax.config import load_config

ROOT = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("eval_script", ROOT / "eval.py")
eval_script = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(eval_script)
SCHEMA = {"suite": str, "maps": str, "planner": str, "queries": int,
          "success_rate": float, "path_excess_pct": (float, type(None)),
          "time_per_query_s": float, "dist_left": float,
          "search_pct": (float, type(None)), "generated_pct": (float, type(None)),
          "touched_pct": float, "expansions_total": (float, type(None)),
          "kernel_reach_pct": (float, type(None)), "occupancy_pct": float}
for _rate in benchmark.RATES:
    SCHEMA[f"{_rate}_ci95"] = (list, type(None))


# The partial suite on 5 16x16 maps: the robots' scans and searches cost a fraction of
# 64x64's, and the smoke quick set's 5 16x16 house maps compiled the generator already.
SMALL_PARTIAL = ["--config.eval.partial_size=16", "--config.eval.quick_partial_maps=5"]


def _run_eval(*args):
    return subprocess.run([sys.executable, str(ROOT / "eval.py"), *args], cwd=ROOT,
                          capture_output=True, text=True, timeout=300)


@pytest.fixture(scope="module")
def quick_results(tmp_path_factory):
    out = tmp_path_factory.mktemp("eval")
    done = _run_eval("--config", "smoke", "--quick", "--out", str(out), *SMALL_PARTIAL)
    assert done.returncode == 0, done.stderr
    return out


def test_quick_eval_writes_results_with_the_schema(quick_results):
    rows = json.loads((quick_results / "results.json").read_text())
    assert {r["suite"] for r in rows} == set(benchmark.SUITES)
    for row in rows:
        for field, kind in SCHEMA.items():
            assert isinstance(row[field], kind), (field, row)
        for rate in benchmark.RATES:  # an interval exactly where the rate has a value
            interval = row[f"{rate}_ci95"]
            assert (interval is None) == (row[rate] is None), (rate, row)
            if interval is not None:
                assert interval[0] <= row[rate] + 1e-9 and row[rate] <= interval[1] + 1e-9
    csv_lines = (quick_results / "results.csv").read_text().splitlines()
    assert len(csv_lines) == len(rows) + 1
    tables = (quick_results / "results.md").read_text()
    for title in ("## Main table", "## HouseExpo", "## Large maps", "## Partial maps",
                  "## Ablation", "## Occupancy", "## generalized"):
        assert title in tables


def test_planners_without_weights_are_not_trained_in_the_tables(quick_results):
    # The smoke config ships no weights: its partial and ablation suites' learned planners
    # are left out of the rows and named in the tables.
    rows = json.loads((quick_results / "results.json").read_text())
    assert {r["planner"] for r in rows if r["suite"] == "partial"} == {
        "A*", "A*-optimistic", "A*+frontier"}
    assert {r["planner"] for r in rows if r["suite"] == "ablation"} == {"A*"}
    tables = (quick_results / "results.md").read_text()
    assert "| n/a | view | not trained |" in tables
    assert "## Not trained" in tables and "- map: " in tables


def test_partial_rows_against_the_full_map_optimum(quick_results):
    rows = {(r["suite"], r["planner"]): r
            for r in json.loads((quick_results / "results.json").read_text())}
    reference = rows[("partial", "A*")]
    assert reference["path_excess_pct"] == pytest.approx(0.0, abs=1e-9)
    for name in ("A*-optimistic", "A*+frontier"):
        row = rows[("partial", name)]
        # Connected queries only, and both robots are complete on a finite map.
        assert row["success_rate"] == 100.0 == reference["success_rate"]
        # No robot travels less than the full-map optimum.
        assert row["path_excess_pct"] >= 0.0
        assert row["queries"] == reference["queries"]


def test_an_optimistic_robot_on_an_empty_map_travels_the_optimum():
    # Hand-made: nothing to discover, so the first plan is the optimal one.
    config = load_config("smoke").eval
    grids = np.zeros((2, 12, 12), bool)
    starts, goals = np.array([[0, 0], [11, 0]]), np.array([[11, 11], [0, 5]])
    out = benchmark.plan_partial(benchmark.partial_plan_fn("A*-optimistic", None, config),
                                 grids, starts, goals, config)
    assert out.success.all()
    np.testing.assert_allclose(out.length, [11 * np.sqrt(2), 5 * np.sqrt(2) + 6])


def test_the_partial_set_holds_connected_queries_and_the_ablation_the_generalized_maps():
    config = load_config("smoke", [a[len("--config."):] for a in SMALL_PARTIAL]).eval
    robots = benchmark.partial_set(config, quick=True)
    a_star = planners.get_planner("A*")(robots.grids, robots.starts, robots.goals)
    assert a_star.success.all() and robots.num_queries <= config.quick_partial_maps
    ablation = benchmark.ablation_set(config, quick=True)
    generalized = next(benchmark.generalized_sets(config, quick=True))
    assert ablation.suite == "ablation" and ablation.name == generalized.name
    np.testing.assert_array_equal(ablation.grids, generalized.grids)


def test_quick_runs_the_smallest_and_largest_generalized_sizes_or_those_named():
    config = load_config("house64").eval
    assert benchmark.generalized_counts(config) == {8: 3000, 16: 3000, 28: 3000, 64: 1500}
    assert benchmark.generalized_counts(config, quick=True) == {8: 60, 64: 60}
    config.quick_sizes = (16,)
    assert benchmark.generalized_counts(config, quick=True) == {16: 60}
    config.quick_sizes = (12,)
    with pytest.raises(ValueError, match=r"eval.quick_sizes \(12,\) must be some of"):
        benchmark.generalized_counts(config, quick=True)


def test_quick_runs_the_waypoint_planners_on_the_generalized_suite_only():
    config = load_config("house64").eval
    names = ("A*", "view", "WPN", "WPN-view", "bagging", "A*+frontier")
    full = ("A*", "view", "WPN", "WPN-view", "bagging")  # the partial-map planner left out
    assert benchmark.suite_planners("generalized", config, names, quick=True) == full
    for suite in ("houseexpo", "realworld", "large"):
        assert benchmark.suite_planners(suite, config, names) == full
        assert benchmark.suite_planners(suite, config, names, quick=True) == (
            "A*", "view", "bagging")
    config.quick_waypoint_suites = ("large",)
    assert benchmark.suite_planners("large", config, names, quick=True) == full
    assert "WPN" not in benchmark.suite_planners("generalized", config, names, quick=True)
    # The default config, house64, evaluates WPN.
    assert "WPN" in config.planners


def test_paper_comparison_puts_the_paper_beside_ours():
    row = {"suite": "generalized", "maps": "64x64", "planner": "A*", "success_rate": 97.0,
           "path_excess_pct": 0.0, "search_pct": 9.0, "time_per_query_s": 1e-4}
    missing = [{"suite": "generalized", "maps": "64x64", "planner": "VIN64",
                "reason": "no weights/vin64"}]
    table = benchmark.paper_comparison([row], missing)
    assert "| A* | 97.00 (98.13) | 0.00 | 9.00 (10.82) | 0.0001 (0.0327) |" in table
    assert "| VIN64 | not trained | not trained |" in table
    assert "| WPN | not run (98.13) |" in table


def test_quick_eval_rows_make_sense(quick_results):
    rows = json.loads((quick_results / "results.json").read_text())
    by = {(r["suite"], r["maps"], r["planner"]): r for r in rows}
    for (suite, name, planner), row in by.items():
        astar_row = by[(suite, name, "A*")]
        if planner in ("A*", "Dijkstra"):
            assert row["path_excess_pct"] in (None, pytest.approx(0.0, abs=1e-4))
        # Every search planner fails only on unreachable queries.
        assert row["success_rate"] == astar_row["success_rate"]
        if planner == "Dijkstra":
            assert row["search_pct"] >= astar_row["search_pct"]
    # The large suite's optimal lengths come from the .scen files: A* matches them.
    assert by[("large", "random512-10-0", "A*")]["success_rate"] == 100.0


def test_astar_success_is_the_share_of_connected_pairs():
    distributed.enable_compile_cache()  # the generators eval.py compiled above, from disk
    for query_set in benchmark.generalized_sets(load_config("smoke").eval, quick=True):
        out = planners.get_planner("A*")(query_set.grids, query_set.starts, query_set.goals)
        # The generator's flood-fill flag is an independent oracle of reachability.
        np.testing.assert_array_equal(out.success, query_set.connected)


def _main(*args) -> int:
    """eval.py's main in this process (no interpreter start per case); argparse's exits
    come back as their code."""
    try:
        return eval_script.main(list(args))
    except SystemExit as exit_:
        return exit_.code


def test_a_bad_argument_is_a_clear_error_on_the_command_line(capsys):
    # In this process: argparse's exit is the command line's (eval.py's __main__ passes
    # main's status to sys.exit; test_reliability sees a refused eval.py exit 2 for real).
    assert _main("--suite", "nowhere") == 2
    err = capsys.readouterr().err
    assert "invalid choice: 'nowhere'" in err
    assert "Traceback" not in err


@pytest.mark.parametrize("args, fragment", [
    (["--planner", "B*"], "unknown planner 'B*'"),
    (["--config", "house65"], "unknown config 'house65'"),
    (["--config.eval.sed=1"], "unknown config field 'eval.sed'"),
    (["--scheduler", "tcp://127.0.0.1:9"],
     "no Dask scheduler answered at 'tcp://127.0.0.1:9' within 1 s"),
    (["--workers", "0"], "--workers must be at least 1, got 0"),
    (["--threads-per-worker", "2"], "--threads-per-worker is for the processes of --workers"),
    (["--pin-cores"], "--pin-cores is for the processes of --workers N"),
    (["--workers", "1", "--threads-per-worker", "0"],
     "threads per worker must be an integer >= 1, got 0"),
    (["--workers", "2", "--scheduler", "tcp://127.0.0.1:9"], "not allowed with argument"),
    (["--shard-size", "0"], "shard size must be an integer >= 1, got 0"),
    (["--no-figures", "--report", "R.md"], "--no-figures: the --report shows the run's"),
    (["--config.eval.quick_partial_planners=('GBFS',)"],
     "eval.quick_partial_planners: 'GBFS' cannot run there"),
])
def test_bad_arguments_are_clear_errors(args, fragment, capsys, tmp_path, monkeypatch):
    # the default 5 s is idle time
    monkeypatch.setattr(distributed.scheduler, "CONNECT_TIMEOUT_S", 1)
    assert _main("--config", "smoke", "--quick", "--out", str(tmp_path), *args) == 2
    assert fragment in capsys.readouterr().err


def test_quick_eval_draws_a_figure_per_query_set(quick_results):
    rows = json.loads((quick_results / "results.json").read_text())
    # Spaces in set names become underscores ("houseexpo-100x100_zero-pad.png").
    sets = {f"{r['suite']}-{r['maps']}.png".replace(" ", "_") for r in rows}
    expected = sets | {f"pareto-{name}" for name in sets}
    figures = quick_results / "figures"
    assert {p.name for p in figures.glob("*.png")} == expected
    assert {p.stem for p in figures.glob("*.svg")} == {p[:-4] for p in expected}  # vector
    image = np.asarray(Image.open(figures / "generalized-16x16.png").convert("RGB"), int)
    start = (np.abs(image - [0xE6, 0x9F, 0x00]).max(axis=-1) < 12)  # Okabe-Ito orange
    gray = (np.abs(image - 0x96).max(axis=-1) < 8)  # expanded cells (#969696)
    assert start.any() and gray.any()


def test_resume_reuses_every_shard_and_refuses_another_seed(quick_results, tmp_path, capsys):
    out = tmp_path / "out"
    shutil.copytree(quick_results, out)
    assert _main("--config", "smoke", "--quick", "--out", str(out), "--resume",
                 *SMALL_PARTIAL, "--config.eval.seed=1") == 2
    assert "eval_config.seed: None in the shards, 1 now" in capsys.readouterr().err
    # Without figures: the copy has the fixture's, and drawing them again checks nothing.
    assert _main("--config", "smoke", "--quick", "--out", str(out), "--resume",
                 *SMALL_PARTIAL, "--no-figures") == 0
    shards = len(list((out / "shards").glob("*_*.json")))
    assert f"0 shards computed, {shards} reused" in capsys.readouterr().out
    # Stored shards keep their timings too: the very same results.
    assert ((out / "results.json").read_text()
            == (quick_results / "results.json").read_text())


def test_houseexpo_set_is_the_plans_inside_their_outer_wall():
    config = load_config("smoke").eval
    query_set = benchmark.houseexpo_set(config, quick=True)
    grids = query_set.grids
    assert grids.shape == (load_config("house64").eval.quick_houseexpo_maps, 100, 100)
    # The margin outside the outer wall is blocked: nothing free touches the edge.
    assert grids[:, [0, -1], :].all() and grids[:, :, [0, -1]].all()
    rows = np.arange(len(grids))
    for cells in (query_set.starts, query_set.goals):
        assert not grids[rows, cells[:, 0], cells[:, 1]].any()
    a_star = planners.get_planner("A*")(grids, query_set.starts, query_set.goals)
    np.testing.assert_array_equal(a_star.success, query_set.connected)
    again = benchmark.houseexpo_set(config, quick=True)
    np.testing.assert_array_equal(again.starts, query_set.starts)
    config.seed = 2
    assert not np.array_equal(benchmark.houseexpo_set(config, quick=True).starts,
                              query_set.starts)


def test_the_splits_of_the_fixed_map_suites_share_no_plan_or_query():
    config = load_config("smoke").eval
    plans = {}
    for split in benchmark.SPLITS:
        config.split = split
        plans[split] = benchmark.houseexpo_plans(config)
        assert len(plans[split]) == config.houseexpo_maps
        # Quick dev plans come after every test plan too.
        quick = benchmark.houseexpo_plans(config, quick=True)
        assert quick == plans[split][:len(quick)]
    assert not set(plans["dev"]) & set(plans["test"])
    queries = {}
    for split in benchmark.SPLITS:
        config.split = split
        large = next(benchmark.large_sets(config))
        queries[split] = {(tuple(a), tuple(b)) for a, b in zip(large.starts, large.goals,
                                                               strict=True)}
    assert queries["dev"] and not queries["dev"] & queries["test"]


def test_outside_is_the_free_space_joined_to_the_edge():
    grid = np.array([[0, 0, 0, 0, 0],
                     [0, 1, 1, 1, 0],
                     [0, 1, 0, 1, 0],
                     [0, 1, 1, 0, 0],  # a diagonal gap: closed without corner cutting
                     [0, 0, 0, 0, 0]], bool)
    expected = ~grid
    expected[2, 2] = False
    np.testing.assert_array_equal(benchmark.outside(grid), expected)


def test_realworld_sets_use_map10_s_markers_and_reachable_random_pairs():
    config = load_config("smoke").eval
    config.split = "test"
    sets = {s.name: s for s in benchmark.realworld_sets(config)}
    assert set(sets) == {"intel", "aces", "csail", "turtlebot3_world", "map10", "map12",
                         "map14"}
    quick = [s.name for s in benchmark.realworld_sets(config, quick=True)]
    assert quick == ["map10"]
    _, start, goal = maps.load_image_with_endpoints(ROOT / "data/pathbench_real/map10.png")
    assert sets["map10"].starts.tolist() == [list(start)]
    assert sets["map10"].goals.tolist() == [list(goal)]
    for name, query_set in sets.items():
        assert query_set.connected.all(), name
        if name != "map10":
            assert query_set.num_queries == config.realworld_queries_per_map
    # The markers are the test split's query; the dev split draws pairs on map10 too.
    config.split = "dev"
    dev = next(benchmark.realworld_sets(config, only="pathbench_real/map10.png"))
    assert dev.num_queries == config.realworld_queries_per_map and dev.connected.all()
    assert [list(start), list(goal)] not in [[list(a), list(b)] for a, b in
                                             zip(dev.starts, dev.goals, strict=True)]


def test_the_command_line_run_is_reproduced_bit_for_bit_in_another_process(quick_results):
    config = load_config("smoke", [a[len("--config."):] for a in SMALL_PARTIAL])
    run = distributed.RunSpec.make(config, config.eval.planners, benchmark.SUITES, quick=True)
    rows = [eval_script._json_safe(r) for r in distributed.evaluate(run, progress=False).rows]
    saved = json.loads((quick_results / "results.json").read_text())

    def without_times(rows):
        return json.dumps([{k: v for k, v in r.items() if k != "time_per_query_s"}
                           for r in rows])

    assert without_times(rows) == without_times(saved)


def test_a_run_killed_mid_suite_resumes_without_recomputing(tmp_path, capsys):
    out = tmp_path / "out"
    args = ["--config", "smoke", "--quick", "--suite", "generalized", "--shard-size", "1",
            "--out", str(out)]
    run = subprocess.Popen([sys.executable, str(ROOT / "eval.py"), *args], cwd=ROOT,
                           stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    began = time.monotonic()
    while not list((out / "shards").glob("*_*.json")) and time.monotonic() - began < 240:
        time.sleep(0.01)
    run.send_signal(signal.SIGKILL)
    run.wait()
    done = len(list((out / "shards").glob("*_*.json")))
    config = load_config("smoke")
    total = len(distributed.plan_shards(distributed.RunSpec.make(
        config, config.eval.planners, ["generalized"], quick=True, shard_size=1)))
    assert 0 < done < total  # killed in the middle, some shards written whole
    assert _main(*args, "--resume", "--no-figures") == 0
    assert f"{total - done} shards computed, {done} reused" in capsys.readouterr().out
    assert not (out / "figures").exists()
    rows = json.loads((out / "results.json").read_text())
    assert len(rows) == 2 * len(config.eval.planners)
    assert {r["queries"] for r in rows} == {config.eval.quick_maps_per_size}


def _no_times(rows: list[dict]) -> list[dict]:
    return [{k: v for k, v in r.items() if "time" not in k} for r in rows]


def test_a_job_array_merged_gives_one_process_rows_and_a_killed_task_reruns(
        quick_results, tmp_path, capsys, monkeypatch):
    from wpn_jax.distributed import tasks

    out = tmp_path / "array"
    # One suite, to keep it short: its rows are the quick run's of that suite.
    args = ("--config", "smoke", "--quick", "--suite", "generalized", "--out", str(out),
            "--no-figures")
    assert _main(*args, "--task", "2/2") == 2
    assert "--task must be I/N with 0 <= I < N" in capsys.readouterr().err
    # Task 1 of 2 stopped (SIGTERM, Ctrl-C) in its second shard: the first is kept whole.
    real, calls = tasks.compute_shard, []

    def stopped_in_the_second(spec):
        calls.append(spec.shard_id)
        if len(calls) == 2:
            raise KeyboardInterrupt
        return real(spec)

    monkeypatch.setattr(tasks, "compute_shard", stopped_in_the_second)
    assert _main(*args, "--task", "1/2") == 130
    assert "task 1/2 stopped" in capsys.readouterr().err
    assert len(list((out / "shards").glob("*_*.json"))) == 1
    monkeypatch.setattr(tasks, "compute_shard", real)
    assert _main(*args, "--merge") == 2  # task 0 has not run
    assert "--merge:" in capsys.readouterr().err and not (out / "results.json").exists()
    assert _main(*args, "--task", "1/2") == 0
    assert "1 already there" in capsys.readouterr().out
    assert _main(*args, "--task", "0/2") == 0
    assert " 0 already there" in capsys.readouterr().out
    assert _main(*args, "--merge") == 0
    assert "0 shards computed" in capsys.readouterr().out
    merged = json.loads((out / "results.json").read_text())
    alone = json.loads((quick_results / "results.json").read_text())
    assert merged and {r["suite"] for r in merged} == {"generalized"}
    assert _no_times(merged) == _no_times([r for r in alone if r["suite"] == "generalized"])


def test_a_missing_scheduler_file_is_a_clear_error(tmp_path, capsys):
    missing = tmp_path / "scheduler.json"
    assert _main("--config", "smoke", "--quick", "--suite", "generalized", "--out",
                 str(tmp_path / "out"), "--scheduler-file", str(missing)) == 2
    assert f"--scheduler-file {missing}: no such file" in capsys.readouterr().err
