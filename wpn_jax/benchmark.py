"""The benchmark suites: query sets, planners run on them, one row of metrics each.

A suite yields :class:`QuerySet` s (maps, starts, goals, optimal lengths); every planner
runs on every set (in shards, :mod:`wpn_jax.distributed`) and :func:`summarise` turns its
per-query output into a results row with the metrics of :mod:`wpn_jax.metrics`. Rows are
plain dicts (the results.json schema).
"""

from __future__ import annotations

import dataclasses
import zlib
from collections.abc import Iterator
from pathlib import Path

import jax
import numpy as np

from wpn_jax import astar, maps, metrics, planners, viz

DATA_DIR = Path(__file__).resolve().parent.parent / "data"
SUITES = ("generalized", "houseexpo", "realworld", "large")
# realworld: random pairs are redrawn until A* joins them, at most this many draws a query.
MAX_DRAWS_PER_QUERY = 50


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


def large_sets(config, quick: bool = False, data_dir: Path = DATA_DIR,
               only: str | None = None) -> Iterator[QuerySet]:
    """The Moving AI maps with the longest queries of their .scen files (the map ``only``
    of ``config.large_maps`` when given)."""
    per_map = config.quick_large_queries_per_map if quick else config.large_queries_per_map
    for name in config.large_maps if only is None else [only]:
        grid = maps.load(data_dir / "movingai" / f"{name}.map")
        scenarios = maps.load_scen(data_dir / "movingai" / f"{name}.map.scen")
        longest = sorted(scenarios, key=lambda s: -s.optimal_length)[:per_map]
        yield QuerySet("large", Path(name).name, grid,
                       np.array([s.start for s in longest]), np.array([s.goal for s in longest]),
                       np.array([s.optimal_length for s in longest]),
                       np.ones(len(longest), bool))  # every .scen query is solvable


def _rng(config, name: str) -> np.random.Generator:
    # Seeded by the set's name too: adding or reordering maps leaves the others' queries.
    return np.random.default_rng([config.seed, zlib.crc32(name.encode())])


def _solvable(grid: np.ndarray, starts, goals) -> np.ndarray:
    # The exact A* is the reachability oracle (scipy is a test dependency only).
    return astar.plan_batch(grid, np.asarray(starts), np.asarray(goals), max_path_len=0,
                            return_masks=False).success


def houseexpo_set(config, quick: bool = False, data_dir: Path = DATA_DIR) -> QuerySet:
    """HouseExpo floor plans (the first ``houseexpo_maps`` images by name), padded to a
    square with obstacle and shrunk to ``houseexpo_size`` keeping every obstacle; the
    free margin around the outer wall is blocked (it is no part of the plan); one random
    start and goal per map on the free cells left, from the seed. As in the paper,
    unreachable pairs (rooms the shrinking closed off) are kept and count as failures."""
    count = config.quick_houseexpo_maps if quick else config.houseexpo_maps
    size = config.houseexpo_size
    paths = sorted((data_dir / "houseexpo" / "images").glob("*.jpg"))
    if count > len(paths):
        raise ValueError(f"houseexpo_maps {count} > the {len(paths)} plans in "
                         f"{data_dir / 'houseexpo' / 'images'}")
    grids, starts, goals = [], [], []
    rng = _rng(config, "houseexpo")
    for path in paths[:count]:
        grid = maps.resize(maps.pad_to_square(maps.load(path)), (size, size))
        grid = grid | outside(grid)
        free = np.argwhere(~grid)
        if len(free) < 2:
            raise ValueError(f"{path}: fewer than 2 free cells at {size}x{size}")
        start, goal = free[rng.choice(len(free), 2, replace=False)]
        grids.append(grid)
        starts.append(start)
        goals.append(goal)
    grids, starts, goals = np.stack(grids), np.stack(starts), np.stack(goals)
    return QuerySet("houseexpo", f"{size}x{size}", grids, starts, goals, None,
                    _solvable(grids, starts, goals))


def outside(grid: np.ndarray) -> np.ndarray:
    """Free cells joined to the map's edge through free cells (4-neighbours: with no
    corner cutting, exactly what 8-connected moves reach): a floor plan's margin."""
    free = ~np.asarray(grid, bool)
    reach = np.zeros_like(free)
    reach[[0, -1], :], reach[:, [0, -1]] = free[[0, -1], :], free[:, [0, -1]]
    while True:
        grown = reach.copy()
        grown[1:] |= reach[:-1]
        grown[:-1] |= reach[1:]
        grown[:, 1:] |= reach[:, :-1]
        grown[:, :-1] |= reach[:, 1:]
        grown &= free
        if np.array_equal(grown, reach):
            return reach
        reach = grown


def realworld_sets(config, quick: bool = False, data_dir: Path = DATA_DIR,
                   only: str | None = None) -> Iterator[QuerySet]:
    """The real maps (SLAM, ROS, PathBench's; ``realworld_maps``, or
    ``quick_realworld_maps`` for ``quick``; unknown cells blocked), each a set named
    after its file. PathBench's map10 has its own start and goal
    markers: that one query. The others get ``realworld_queries_per_map`` seeded random
    pairs of free cells, redrawn until A* joins them: SLAM maps are littered with small
    free specks, where random pairs would mostly measure the specks."""
    per_map = (config.quick_realworld_queries_per_map if quick
               else config.realworld_queries_per_map)
    every = config.quick_realworld_maps if quick else config.realworld_maps
    for relative in every if only is None else [only]:
        path = data_dir / relative
        name = Path(relative).stem
        grid, start, goal = maps.load_image_with_endpoints(path) if path.suffix == ".png" \
            else (maps.load(path), None, None)
        if start is not None and goal is not None:
            starts, goals = np.array([start]), np.array([goal])
        else:
            starts, goals = _reachable_pairs(grid, per_map, _rng(config, name), path)
        yield QuerySet("realworld", name, grid, starts, goals, None,
                       _solvable(grid, starts, goals))


def _reachable_pairs(grid, count: int, rng, path) -> tuple[np.ndarray, np.ndarray]:
    free = np.argwhere(~grid)
    if len(free) < 2:
        raise ValueError(f"{path}: fewer than 2 free cells")
    starts, goals = [], []
    for _ in range(MAX_DRAWS_PER_QUERY * count):
        # One draw at a time, so the pairs kept do not depend on a batch size.
        start, goal = free[rng.choice(len(free), 2, replace=False)]
        if _solvable(grid, start[None], goal[None])[0]:
            starts.append(start)
            goals.append(goal)
            if len(starts) == count:
                return np.stack(starts), np.stack(goals)
    raise ValueError(f"{path}: found {len(starts)} of {count} reachable random pairs in "
                     f"{MAX_DRAWS_PER_QUERY * count} draws")


def query_set(suite: str, config, name: str, quick: bool = False) -> QuerySet:
    """The set ``name`` of ``suite`` alone (the same as in :func:`query_sets`), built
    without the suite's other sets; an unknown name lists the known ones."""
    if suite == "generalized":
        sizes = {f"{s}x{s}": (s, c) for s, c in zip(config.sizes, config.maps_per_size,
                                                   strict=True)}
        if name in sizes:
            size, count = sizes[name]
            return generalized_set(config, size, config.quick_maps_per_size if quick else count)
        known = list(sizes)
    elif suite == "houseexpo":
        size = config.houseexpo_size
        known = [f"{size}x{size}"]
        if name in known:
            return houseexpo_set(config, quick)
    elif suite == "realworld":
        paths = list(config.quick_realworld_maps if quick else config.realworld_maps)
        known = [Path(p).stem for p in paths]
        if name in known:
            return next(realworld_sets(config, quick, only=paths[known.index(name)]))
    elif suite == "large":
        known = [Path(m).name for m in config.large_maps]
        if name in known:
            large = config.large_maps[known.index(name)]
            return next(large_sets(config, quick, only=large))
    else:
        raise ValueError(f"unknown suite {suite!r}; known suites: {', '.join(SUITES)}")
    raise ValueError(f"suite {suite!r} has no set {name!r}; its sets: {', '.join(known)}")


def query_sets(suite: str, config, quick: bool = False) -> Iterator[QuerySet]:
    """The query sets of ``suite``; an unknown suite lists the known ones."""
    if suite == "generalized":
        return generalized_sets(config, quick)
    if suite == "houseexpo":
        return iter([houseexpo_set(config, quick)])
    if suite == "realworld":
        return realworld_sets(config, quick)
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


def load_weights(planner_names, directory: Path | None, bag: tuple[str, ...]) -> dict | None:
    """The trained models the learned planners among ``planner_names`` need (None if
    none does: classic searches, VIN): ``directory``'s, and for the bags (WPN, bagging)
    ``"bag"``: the shipped weights of each config named in ``bag``."""
    learned = [name for name in planner_names
               if name in planners.LEARNED and name not in planners.OWN_WEIGHTS]
    if not learned:
        return None
    from wpn_jax import checkpoint  # orbax: slow to import, and searches need none of it

    kernels = checkpoint.load_kernels(_existing(directory, learned))[0]
    if {"WPN", "bagging"} & set(learned):
        kernels["bag"] = [checkpoint.load_kernels(_existing(checkpoint.WEIGHTS_DIR / name,
                                                            learned))[0] for name in bag]
    return kernels


def _existing(directory: Path | None, learned) -> Path:
    if directory is None or not Path(directory).exists():
        raise ValueError(f"no trained weights in {directory} (learned planners "
                         f"{', '.join(learned)}); train them with python train.py --config "
                         "NAME --export DIR, or pass --weights DIR")
    return Path(directory)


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
