"""The notebooks run headless at toy sizes and draw their figures; the package functions
they rely on (A* tie-breaking, the figure builders) behave as documented."""

from __future__ import annotations

import asyncio
import math
from pathlib import Path

import nbformat
import numpy as np
import pytest
from matplotlib.figure import Figure
from nbclient import NotebookClient

from wpn_jax import astar, viz
from wpn_jax.errors import PlanningInputError

NOTEBOOKS = Path(__file__).resolve().parent.parent / "notebooks"
# Figures each notebook must show at its small size (image/png outputs).
FIGURES = {"01_quickstart.ipynb": 5, "02_heuristics.ipynb": 7, "03_partial_maps.ipynb": 3}


def _code_cells(nb):
    return [c for c in nb.cells if c.cell_type == "code"]


async def _execute_all(names) -> dict:
    """Every notebook run at its small size, all at once (each in its own kernel: the
    time is mostly single-threaded compilation, so they share two cores well)."""
    async def one(name):
        nb = nbformat.read(NOTEBOOKS / name, as_version=4)
        # Run from notebooks/, as Jupyter would; a failing cell raises CellExecutionError.
        client = NotebookClient(nb, timeout=300, kernel_name="python3",
                                resources={"metadata": {"path": str(NOTEBOOKS)}})
        try:
            await client.async_execute()
        except Exception as err:  # reported per notebook by the test below
            return err
        return nb

    results = await asyncio.gather(*(one(name) for name in names))
    return dict(zip(names, results, strict=True))


@pytest.fixture(scope="module")
def executed(tmp_path_factory):
    with pytest.MonkeyPatch.context() as mp:
        # The kernels inherit this environment: the notebooks' small-size switch, and a
        # matplotlib cache of their own.
        mp.setenv("WPN_NOTEBOOK_SMALL", "1")
        mp.setenv("MPLCONFIGDIR", str(tmp_path_factory.mktemp("mpl")))
        return asyncio.run(_execute_all(sorted(FIGURES)))


def test_every_notebook_is_listed():
    assert sorted(p.name for p in NOTEBOOKS.glob("*.ipynb")) == sorted(FIGURES)


@pytest.mark.parametrize("name", sorted(FIGURES))
def test_notebook_is_stored_without_outputs(name):
    code = _code_cells(nbformat.read(NOTEBOOKS / name, as_version=4))
    assert code and all(not c.outputs and c.execution_count is None for c in code)


@pytest.mark.parametrize("name", sorted(FIGURES))
def test_notebook_runs_and_draws(name, executed):
    nb = executed[name]
    if isinstance(nb, Exception):
        pytest.fail(f"{name} failed: {nb}")
    outputs = [out for cell in _code_cells(nb) for out in cell.outputs]
    assert not [out for out in outputs if out.output_type == "error"]
    assert sum("image/png" in out.get("data", {}) for out in outputs) >= FIGURES[name]


# ----------------------------------------------------------------------------- tie-breaking


def _random_grid(seed, shape=(24, 32), fill=0.25):
    grid = np.random.default_rng(seed).random(shape) < fill
    grid[0, 0] = grid[-1, -1] = False
    return grid


@pytest.mark.parametrize("seed", range(6))
def test_tie_break_keeps_exact_lengths(seed):
    grid = _random_grid(seed)
    lengths = {rule: astar.plan(grid, (0, 0), (23, 31), tie_break=rule).length
               for rule in astar.TIE_BREAKS}
    reference = astar.plan(grid, (0, 0), (23, 31), weight=0.0).length  # Dijkstra
    assert all(math.isclose(v, reference) or v == reference for v in lengths.values())


def test_tie_break_changes_the_search_on_open_ground():
    empty = np.zeros((20, 30), bool)
    found = {rule: astar.plan(empty, (1, 1), (18, 15), tie_break=rule)
             for rule in astar.TIE_BREAKS}
    assert found["large_g"].expanded == len(found["large_g"].path)  # the path only
    assert found["none"].expanded >= found["large_g"].expanded
    assert found["small_g"].expanded > 2 * found["large_g"].expanded


def test_tie_break_is_the_same_in_batch_and_callback():
    grids = np.stack([_random_grid(s, (16, 16), 0.2) for s in range(4)])
    starts, goals = np.zeros((4, 2), int), np.full((4, 2), 15)
    for rule in astar.TIE_BREAKS:
        one = [astar.plan(g, s, t, tie_break=rule) for g, s, t in zip(grids, starts, goals,
                                                                      strict=True)]
        many = astar.plan_batch(grids, starts, goals, tie_break=rule, return_masks=False)
        assert many.expanded.tolist() == [r.expanded for r in one]
        cb = astar.plan_callback(grids[0], starts[0], goals[0], max_path_len=256,
                                 tie_break=rule)
        assert int(cb.expanded) == one[0].expanded


def test_bad_tie_break_raises():
    with pytest.raises(PlanningInputError, match="tie_break"):
        astar.plan(np.zeros((4, 4), bool), (0, 0), (3, 3), tie_break="random")


# ----------------------------------------------------------------------------- figures


def test_figure_builders_return_figures(tmp_path):
    grid = np.zeros((12, 12), bool)
    grid[4:8, 6] = True
    found = astar.plan(grid, (1, 1), (10, 10), return_masks=True)
    fig = viz.side_by_side(grid, (1, 1), (10, 10), {"A*": viz.search_panel(found)})
    assert isinstance(fig, Figure) and len(fig.axes) == 1
    assert isinstance(viz.maps_figure(np.stack([grid] * 5), columns=4), Figure)
    estimates = astar.heuristic_map("octile", grid.shape, (10, 10))
    fig = viz.heuristic_figure(grid, (1, 1), (10, 10), {"octile": estimates},
                               {"A*": viz.search_panel(found)})
    assert len(fig.axes) == 3  # the estimates, their colour bar, the search
    rows = [{"planner": "A*", "search_pct": 9.0, "path_excess_pct": 0.0},
            {"planner": "WPN", "series": "WPN", "max_it": 5, "search_pct": 4.0,
             "path_excess_pct": 12.0},
            {"planner": "WPN", "series": "WPN", "max_it": 10, "search_pct": 3.0,
             "path_excess_pct": 15.0}]
    # One legend entry per series: A*, and the WPN rows joined as one.
    assert viz.tradeoff_figure(rows).axes[0].get_legend_handles_labels()[1] == ["A*", "WPN"]
    assert len(viz.sweep_figure(rows[1:], "max_it").axes) == 2
    viz.save_side_by_side(tmp_path / "q.png", grid, (1, 1), (10, 10),
                          {"A*": viz.search_panel(found)})
    assert (tmp_path / "q.png").stat().st_size > 0
