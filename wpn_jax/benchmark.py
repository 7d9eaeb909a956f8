"""The benchmark suites: query sets, planners run on them, one row of metrics each.

A suite yields :class:`QuerySet` s (maps, starts, goals, optimal lengths); every planner
runs on every set and :func:`summarise` turns its output into a results row with the
metrics of :mod:`wpn_jax.metrics`. Rows are plain dicts (the results.json schema).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterator
from pathlib import Path

import jax
import numpy as np
from tqdm import tqdm

from wpn_jax import astar, maps, metrics, planners, viz

DATA_DIR = Path(__file__).resolve().parent.parent / "data"
SUITES = ("generalized", "large")


@dataclasses.dataclass(frozen=True)
class QuerySet:
    """Queries on maps of one shape. ``grids`` is (N, H, W), or (H, W) shared by all."""

    suite: str
    name: str  # the results' ``maps`` field: "64x64" or a set's name
    grids: np.ndarray
    starts: np.ndarray  # (N, 2)
    goals: np.ndarray  # (N, 2)
    optimal_length: np.ndarray | None  # (N,), inf when unreachable; None: compute with A*
    connected: np.ndarray  # (N,) bool: the goal is reachable from the start

    @property
    def num_queries(self) -> int:
        return len(self.starts)


def generalized_sets(config, quick: bool = False) -> Iterator[QuerySet]:
    """Unseen maps of every test kind, equally many of each, per size."""
    for size, count in zip(config.sizes, config.maps_per_size, strict=True):
        yield generalized_set(config, size, config.quick_maps_per_size if quick else count)


def generalized_set(config, size: int, count: int) -> QuerySet:
    """The generalized suite's ``size`` x ``size`` set, its first ``count`` maps (kinds in
    ``config.test_kinds`` order, ceil(count / kinds) each): the benchmarks' test maps."""
    if size not in config.sizes:
        raise ValueError(f"size {size} is not one of the suite's sizes {tuple(config.sizes)}")
    key, size_index = jax.random.key(config.seed), list(config.sizes).index(size)
    per_kind = -(-count // len(config.test_kinds))
    batches = [maps.generate(jax.random.fold_in(key, 100 * size_index + k), kind, size, size,
                             per_kind) for k, kind in enumerate(config.test_kinds)]
    cat = {f: np.concatenate([np.asarray(getattr(b, f)) for b in batches])[:count]
           for f in ("grid", "start", "goal", "connected")}
    return QuerySet("generalized", f"{size}x{size}", cat["grid"], cat["start"], cat["goal"],
                    None, cat["connected"])


def large_sets(config, quick: bool = False, data_dir: Path = DATA_DIR) -> Iterator[QuerySet]:
    """The Moving AI maps with the longest queries of their .scen files."""
    per_map = config.quick_large_queries_per_map if quick else config.large_queries_per_map
    for name in config.large_maps:
        grid = maps.load(data_dir / "movingai" / f"{name}.map")
        scenarios = maps.load_scen(data_dir / "movingai" / f"{name}.map.scen")
        longest = sorted(scenarios, key=lambda s: -s.optimal_length)[:per_map]
        yield QuerySet("large", Path(name).name, grid,
                       np.array([s.start for s in longest]), np.array([s.goal for s in longest]),
                       np.array([s.optimal_length for s in longest]),
                       np.ones(len(longest), bool))  # every .scen query is solvable


def query_sets(suite: str, config, quick: bool = False) -> Iterator[QuerySet]:
    """The query sets of ``suite``; an unknown suite lists the known ones."""
    if suite == "generalized":
        return generalized_sets(config, quick)
    if suite == "large":
        return large_sets(config, quick)
    raise ValueError(f"unknown suite {suite!r}; known suites: {', '.join(SUITES)}")


def summarise(query_set: QuerySet, planner: str, out: planners.PlannerOutput,
              optimal_length: np.ndarray) -> dict:
    """One results row (DESIGN.md, results.json) for a planner's output on a set."""
    grids = query_set.grids
    cells = np.full(query_set.num_queries, grids.shape[-2] * grids.shape[-1])
    return {
        "suite": query_set.suite,
        "maps": query_set.name,
        "planner": planner,
        "queries": query_set.num_queries,
        "success_rate": metrics.success_rate(out.success),
        "path_excess_pct": metrics.path_excess_pct(out.length, optimal_length, out.success),
        "time_per_query_s": metrics.time_per_query(out.seconds, query_set.num_queries),
        "dist_left": metrics.distance_left(out.final_cell, query_set.goals, out.success,
                                           over="all"),
        "search_pct": metrics.search_pct(out.expanded, cells),
        "generated_pct": metrics.generated_pct(out.generated, cells),
        "occupancy_pct": metrics.occupancy_pct(grids),
    }


def run_suite(suite: str, config, planner_names, quick: bool = False,
              figures_dir: Path | None = None, kernels: dict | None = None) -> list[dict]:
    """Every planner on every query set of ``suite``; a progress bar over the runs; a
    figure per query set in ``figures_dir`` when given. Learned planners are built from
    ``kernels`` (``checkpoint.load_kernels``) with the options in ``config``."""
    built = {name: planners.get_planner(name, kernels, config) for name in planner_names}
    rows = []
    sets = list(query_sets(suite, config, quick))
    with tqdm(total=len(sets) * len(planner_names), desc=suite, unit="run") as bar:
        for query_set in sets:
            outputs = {}
            if query_set.optimal_length is None:
                # The exact A* (checked against Moving AI and scipy oracles) gives the optimum.
                outputs["A*"] = run_planner(planners.get_planner("A*"), query_set)
            optimal = (query_set.optimal_length if query_set.optimal_length is not None
                       else outputs["A*"].length)
            for name in planner_names:
                bar.set_postfix_str(f"{query_set.name} {name}")
                out = outputs.get(name) or run_planner(built[name], query_set)
                rows.append(summarise(query_set, name, out, optimal))
                bar.update()
            if figures_dir is not None:
                figures_dir.mkdir(parents=True, exist_ok=True)
                save_query_figure(query_set, planner_names, optimal,
                                  figures_dir / f"{suite}-{query_set.name}.png")
    return rows


def run_planner(planner: planners.Planner, query_set: QuerySet) -> planners.PlannerOutput:
    """A planner on every query of a set."""
    return planner(query_set.grids, query_set.starts, query_set.goals)


TABLE_COLUMNS = ("maps", "planner", "queries", "success_rate", "path_excess_pct",
                 "search_pct", "generated_pct", "dist_left", "time_per_query_s",
                 "occupancy_pct")


def _cell(column: str, value) -> str:
    if value is None or (isinstance(value, float) and not np.isfinite(value)):
        return "n/a"
    if column == "time_per_query_s":
        return f"{value:.3g}"
    return f"{value:.2f}" if isinstance(value, float) else str(value)


def markdown_tables(rows: list[dict]) -> str:
    """One markdown table per suite, rows in the order given."""
    parts = []
    for suite in dict.fromkeys(r["suite"] for r in rows):
        parts += [f"## {suite}", "", "| " + " | ".join(TABLE_COLUMNS) + " |",
                  "|" + "---|" * len(TABLE_COLUMNS)]
        parts += ["| " + " | ".join(_cell(c, r[c]) for c in TABLE_COLUMNS) + " |"
                  for r in rows if r["suite"] == suite]
        parts.append("")
    return "\n".join(parts)


def save_query_figure(query_set: QuerySet, planner_names, optimal_length: np.ndarray,
                      path: Path) -> None:
    """The set's longest solvable query, each search planner's path and searched cells
    side by side (learned planners join this figure as they land)."""
    solvable = np.flatnonzero(query_set.connected & np.isfinite(optimal_length))
    if not solvable.size:
        return
    i = int(solvable[np.argmax(optimal_length[solvable])])
    grid = query_set.grids if query_set.grids.ndim == 2 else query_set.grids[i]
    start, goal = query_set.starts[i], query_set.goals[i]
    panels = {}
    for name in planner_names:
        if name not in planners.SEARCH_OPTIONS:
            continue
        result = astar.plan(grid, start, goal, return_masks=True,
                            **planners.SEARCH_OPTIONS[name])
        search = 100.0 * result.expanded / grid.size
        panels[f"{name}: length {result.length:.1f}, search {search:.1f}%"] = {
            "path": result.path, "expanded_mask": result.expanded_mask,
            "generated_mask": result.generated_mask}
    viz.save_side_by_side(path, grid, start, goal, panels,
                          suptitle=f"{query_set.suite} {query_set.name}, query {i}")
