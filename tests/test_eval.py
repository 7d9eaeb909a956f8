"""eval.py end to end on the smoke config, and the suites' rows against known answers."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from wpn_jax import benchmark, planners
from wpn_jax.config import load_config

ROOT = Path(__file__).resolve().parents[1]
SCHEMA = {"suite": str, "maps": str, "planner": str, "queries": int,
          "success_rate": float, "path_excess_pct": (float, type(None)),
          "time_per_query_s": float, "dist_left": float, "search_pct": float,
          "generated_pct": float, "occupancy_pct": float}


def _run_eval(*args):
    return subprocess.run([sys.executable, str(ROOT / "eval.py"), *args], cwd=ROOT,
                          capture_output=True, text=True, timeout=300)


@pytest.fixture(scope="module")
def quick_results(tmp_path_factory):
    out = tmp_path_factory.mktemp("eval")
    done = _run_eval("--config", "smoke", "--quick", "--out", str(out))
    assert done.returncode == 0, done.stderr
    return out


def test_quick_eval_writes_results_with_the_schema(quick_results):
    rows = json.loads((quick_results / "results.json").read_text())
    assert {r["suite"] for r in rows} == set(benchmark.SUITES)
    for row in rows:
        for field, kind in SCHEMA.items():
            assert isinstance(row[field], kind), (field, row)
    csv_lines = (quick_results / "results.csv").read_text().splitlines()
    assert len(csv_lines) == len(rows) + 1
    assert "## generalized" in (quick_results / "results.md").read_text()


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
    for query_set in benchmark.generalized_sets(load_config("smoke").eval, quick=True):
        out = planners.get_planner("A*")(query_set.grids, query_set.starts, query_set.goals)
        # The generator's flood-fill flag is an independent oracle of reachability.
        np.testing.assert_array_equal(out.success, query_set.connected)


@pytest.mark.parametrize("args, fragment", [
    (["--suite", "nowhere"], "invalid choice: 'nowhere'"),
    (["--planner", "B*"], "unknown planner 'B*'"),
    (["--config", "house65"], "unknown config 'house65'"),
    (["--config.eval.sed=1"], "unknown config field 'eval.sed'"),
])
def test_bad_arguments_are_clear_errors(args, fragment):
    done = _run_eval(*args)
    assert done.returncode == 2
    assert fragment in done.stderr
    assert "Traceback" not in done.stderr


def test_quick_eval_draws_a_figure_per_query_set(quick_results):
    rows = json.loads((quick_results / "results.json").read_text())
    expected = {f"{r['suite']}-{r['maps']}.png" for r in rows}
    figures = quick_results / "figures"
    assert {p.name for p in figures.glob("*.png")} == expected
    image = np.asarray(Image.open(figures / "generalized-16x16.png").convert("RGB"), int)
    red = (image[..., 0] > 200) & (image[..., 1] < 60) & (image[..., 2] < 60)
    gray = (np.abs(image - 166).max(axis=-1) < 8)  # expanded cells (#a6a6a6)
    assert red.any() and gray.any()
