"""Saving eval.py's figures: :func:`wpn_jax.viz.save_figure` against two full saves.

    python benchmarks/figures.py [--repeats 5]

The figures of a smoke ``--quick --suite generalized`` run: each set's trade-off figure
of its results.json rows, and a query figure with every search planner on the largest
set's longest query. Each is built and saved as PNG and SVG, in turn: by
``viz.save_figure`` (the layout worked out once, for the PNG) and by the reference, two
``savefig`` calls that each lay the figure out again. Best of ``--repeats``, seconds for
all the figures.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from wpn_jax import astar, benchmark, planners, viz

ROOT = Path(__file__).resolve().parent.parent


def _two_saves(fig, path: Path) -> None:
    """The reference: each save lays the figure out and draws it."""
    fig.savefig(path, dpi=120)
    fig.savefig(path.with_suffix(viz.VECTOR_SUFFIX))


def _figures(rows: list[dict]) -> list:
    """Builders of the figures (each call makes a fresh Figure): the query figure of the
    largest generalized set's longest query with every search planner, and the trade-off
    figure of every set."""
    sets: dict[tuple, list] = {}
    for row in rows:
        sets.setdefault((row["suite"], row["maps"]), []).append(row)
    builders = [lambda rs=rs: viz.tradeoff_figure(rs, title="search against path excess")
                for rs in sets.values()]
    size = max(int(m.split("x")[0]) for s, m in sets if s == "generalized")
    query_set = benchmark.generalized_set(planners.default_options(), size, 10)
    optimal = planners.get_planner("A*")(query_set.grids, query_set.starts,
                                         query_set.goals).length
    i = benchmark.longest_solvable(query_set, optimal)
    grid, start, goal = query_set.grids[i], query_set.starts[i], query_set.goals[i]
    panels = {name: viz.search_panel(astar.plan(grid, start, goal, return_masks=True,
                                                **planners.SEARCH_OPTIONS[name]))
              for name in planners.SEARCH_OPTIONS}
    builders.append(lambda: viz.side_by_side(grid, start, goal, panels, "a query"))
    return builders


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="figures-") as tmp:
        out = Path(tmp)
        subprocess.run([sys.executable, str(ROOT / "eval.py"), "--config", "smoke", "--quick",
                        "--suite", "generalized", "--out", str(out / "run")], check=True,
                       capture_output=True)
        builders = _figures(json.loads((out / "run" / "results.json").read_text()))
        ways = {"viz.save_figure": viz.save_figure, "two full saves": _two_saves}
        best = {name: float("inf") for name in ways}
        for _ in range(args.repeats):
            for name, save in ways.items():
                began = time.perf_counter()
                for k, build in enumerate(builders):
                    save(build(), out / f"{k}.png")
                best[name] = min(best[name], time.perf_counter() - began)
    print(f"{len(builders)} figures, best of {args.repeats}:\n")
    print("| saving | s | x two full saves |\n|---|---:|---:|")
    for name, seconds in best.items():
        print(f"| {name} | {seconds:.3f} | {seconds / best['two full saves']:.2f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
