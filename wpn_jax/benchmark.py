"""The benchmark suites: query sets, planners run on them, one row of metrics each.

A suite yields :class:`QuerySet` s (maps, starts, goals, optimal lengths); every planner
of the suite (:func:`suite_planners`) runs on every set (in shards,
:mod:`wpn_jax.distributed`) and :func:`summarise` turns its per-query output into a
results row with the metrics of :mod:`wpn_jax.metrics` and their 95% bootstrap
intervals. Rows are plain dicts (the results.json schema). The ``partial`` suite drives
robots on partial maps (:func:`plan_partial`); ``ablation`` runs WPN and its modules on
one generalized set.

Every suite has two splits (``eval.split``, :func:`split_seed`): ``dev`` for everything
that chooses (the scripts in benchmarks/, the notebooks, tuning) and ``test`` for the
report that writes RESULTS.md. Generated maps come from the split's seed; the suites of
fixed maps give each split other queries (and HouseExpo other plans).
"""

from __future__ import annotations

import dataclasses
import zlib
from collections.abc import Iterator
from pathlib import Path

import jax
import numpy as np

from wpn_jax import astar, maps, metrics, partial, planners, sensors, viz
from wpn_jax.errors import WpnError

DATA_DIR = Path(__file__).resolve().parent.parent / "data"
SUITES = ("generalized", "houseexpo", "realworld", "large", "partial", "ablation")
# The waypoint planners: they also plan on partial maps (on the belief, wpn_jax.partial).
WPN_PLANNERS = ("WPN", "WPN-view", "WPN-map")
# The partial suite's maps: a key stream of their own (fold_in of the seed), apart from
# the generalized sets' (100 * size index + kind).
PARTIAL_STREAM = 7001
# realworld: random pairs are redrawn until A* joins them, at most this many draws a query.
MAX_DRAWS_PER_QUERY = 50
SPLITS = ("dev", "test")
# Suites whose sets are also summarised together: a row per planner and group of sets,
# its ``maps`` "<group> (all)".
POOLED_SUITES = ("large",)


def pooled_name(group: str) -> str:
    """The ``maps`` of a group's pooled rows: "city (all)"."""
    return f"{group} (all)"


def is_pooled(maps_name: str) -> bool:
    return maps_name.endswith(" (all)")


def split_name(config) -> str:
    """The split the eval config runs: "dev" or "test" (a ValueError names the field)."""
    split = config.split
    if split not in SPLITS:
        raise ValueError(f"eval.split must be one of {', '.join(SPLITS)}, got {split!r}")
    return split


def split_seed(config) -> int:
    """The seed of the generated maps and the random queries: ``eval.seed`` when set
    (say, the test replicates), else the split's (``eval.split_seeds``: dev 1, test 0)."""
    seed = config.seed if config.seed is not None else config.split_seeds[split_name(config)]
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ValueError(f"eval.seed must be a non-negative integer, got {seed!r}")
    return seed


def split_label(config) -> str:
    """The split in words, for tables: "test (seed 0)", "dev (seed 1)"."""
    return f"{split_name(config)} (seed {split_seed(config)})"


def _split_part(items: list, count: int, test_count: int, config, what: str) -> list:
    """``count`` of ``items`` for the split: the test split's from the front, the dev
    split's after the full test split's ``test_count`` (so that a quick dev run never
    takes test items either). The suites of fixed maps thus give the two splits disjoint
    plans or queries."""
    first = test_count if split_name(config) == "dev" else 0
    if first + count > len(items):
        raise ValueError(f"{what}: the {split_name(config)} split needs items {first} to "
                         f"{first + count - 1}, there are {len(items)}")
    return items[first:first + count]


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
    group: str = ""  # sets of a suite summarised together (POOLED_SUITES): "city", ...

    @property
    def num_queries(self) -> int:
        return len(self.starts)


def generalized_counts(config, quick: bool = False) -> dict[int, int]:
    """{size: maps} of the generalized suite; ``quick``: ``quick_maps_per_size`` maps of
    each of the ``quick_sizes`` (None: the smallest and the largest size)."""
    if not quick:
        return dict(zip(config.sizes, config.maps_per_size, strict=True))
    sizes = config.quick_sizes or sorted({min(config.sizes), max(config.sizes)})
    if not set(sizes) <= set(config.sizes):
        raise ValueError(f"eval.quick_sizes {tuple(sizes)} must be some of eval.sizes "
                         f"{tuple(config.sizes)}")
    return {s: config.quick_maps_per_size for s in sizes}


def generalized_sets(config, quick: bool = False) -> Iterator[QuerySet]:
    """Unseen maps of every test kind, equally many of each, per size."""
    for size, count in generalized_counts(config, quick).items():
        yield generalized_set(config, size, count)


def generalized_set(config, size: int, count: int) -> QuerySet:
    """The generalized suite's ``size`` x ``size`` set, its first ``count`` maps (kinds in
    ``config.test_kinds`` order, ceil(count / kinds) each): the benchmarks' test maps."""
    if size not in config.sizes:
        raise ValueError(f"size {size} is not one of the suite's sizes {tuple(config.sizes)}")
    key, size_index = jax.random.key(split_seed(config)), list(config.sizes).index(size)
    per_kind = -(-count // len(config.test_kinds))
    batches = [maps.generate(jax.random.fold_in(key, 100 * size_index + k), kind, size, size,
                             per_kind) for k, kind in enumerate(config.test_kinds)]
    cat = {f: np.concatenate([np.asarray(getattr(b, f)) for b in batches])[:count]
           for f in ("grid", "start", "goal", "connected")}
    return QuerySet("generalized", f"{size}x{size}", cat["grid"], cat["start"], cat["goal"],
                    None, cat["connected"])


def movingai_path(name: str, suffix: str, data_dir: Path = DATA_DIR) -> Path:
    """``data/movingai/<name><suffix>``, or its gzipped copy where only that is shipped."""
    plain = data_dir / "movingai" / f"{name}{suffix}"
    packed = plain.with_name(plain.name + ".gz")
    return packed if packed.exists() and not plain.exists() else plain


def large_maps(config, quick: bool = False) -> dict[str, str]:
    """{map (``large_city_maps`` then ``large_maps``, relative to data/movingai): its
    group}; ``quick``: the first ``quick_large_city_maps`` city maps."""
    city = config.large_city_maps[:config.quick_large_city_maps] if quick \
        else config.large_city_maps
    return {**{m: "city" for m in city}, **{m: "mixed" for m in config.large_maps}}


def large_sets(config, quick: bool = False, data_dir: Path = DATA_DIR,
               only: str | None = None) -> Iterator[QuerySet]:
    """Moving AI maps with queries of their .scen files (the map ``only`` when given),
    in two groups, each a set per map:

    - "city" (``large_city_maps``, the paper's large-map experiment, which gives no rule
      for its 2 queries a map): ``large_city_queries_per_map`` of the .scen's longest
      bucket, in an order shuffled by a seed of the map's name alone; the test split the
      first of them, the dev split the next;
    - "mixed" (``large_maps``): the ``large_queries_per_map`` longest queries for the test
      split, the next longest for dev.

    Fewer under ``quick`` (``quick_large_queries_per_map``)."""
    groups = large_maps(config, quick)
    for name in groups if only is None else [only]:
        group = groups.get(name, "mixed")
        grid = maps.load(movingai_path(name, ".map", data_dir))
        scenarios = maps.load_scen(movingai_path(name, ".map.scen", data_dir))
        full = (config.large_city_queries_per_map if group == "city"
                else config.large_queries_per_map)
        per_map = config.quick_large_queries_per_map if quick else full
        if group == "city":
            last = max(s.bucket for s in scenarios)
            pool = [s for s in scenarios if s.bucket == last]
            order = np.random.default_rng(zlib.crc32(name.encode())).permutation(len(pool))
            pool = [pool[i] for i in order]
        else:  # stable: equal lengths keep the file's order
            pool = sorted(scenarios, key=lambda s: -s.optimal_length)
        chosen = _split_part(pool, per_map, full, config, f"{name}.map.scen queries")
        yield QuerySet("large", Path(name).name, grid,
                       np.array([s.start for s in chosen]), np.array([s.goal for s in chosen]),
                       np.array([s.optimal_length for s in chosen]),
                       np.ones(len(chosen), bool),  # every .scen query is solvable
                       group=group)


def _rng(config, name: str) -> np.random.Generator:
    # Seeded by the set's name too: adding or reordering maps leaves the others' queries.
    return np.random.default_rng([split_seed(config), zlib.crc32(name.encode())])


def _solvable(grid: np.ndarray, starts, goals) -> np.ndarray:
    # The exact A* is the reachability oracle (scipy is a test dependency only).
    return astar.plan_batch(grid, np.asarray(starts), np.asarray(goals), max_path_len=0,
                            return_masks=False).success


def houseexpo_set(config, quick: bool = False, data_dir: Path = DATA_DIR) -> QuerySet:
    """HouseExpo floor plans (by name, the first ``houseexpo_maps`` images for the test
    split, the next as many for dev; fewer under ``quick``), padded to a
    square with obstacle and shrunk to ``houseexpo_size`` keeping every obstacle; the
    free margin around the outer wall is blocked (it is no part of the plan); one random
    start and goal per map on the free cells left, from the seed. As in the paper,
    unreachable pairs (rooms the shrinking closed off) are kept and count as failures."""
    size = config.houseexpo_size
    grids, starts, goals = [], [], []
    rng = _rng(config, "houseexpo")
    for path in houseexpo_plans(config, quick, data_dir):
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


def houseexpo_plans(config, quick: bool = False, data_dir: Path = DATA_DIR) -> list[Path]:
    """The HouseExpo plan files of the split (:func:`houseexpo_set`)."""
    count = config.quick_houseexpo_maps if quick else config.houseexpo_maps
    return _split_part(sorted((data_dir / "houseexpo" / "images").glob("*.jpg")), count,
                       config.houseexpo_maps, config,
                       f"houseexpo_maps, the plans in {data_dir / 'houseexpo' / 'images'}")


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
    markers: that one query, in the test split. The others (and map10 in the dev split)
    get ``realworld_queries_per_map`` seeded random pairs of free cells, redrawn until A*
    joins them: SLAM maps are littered with small free specks, where random pairs would
    mostly measure the specks."""
    per_map = (config.quick_realworld_queries_per_map if quick
               else config.realworld_queries_per_map)
    every = config.quick_realworld_maps if quick else config.realworld_maps
    for relative in every if only is None else [only]:
        path = data_dir / relative
        name = Path(relative).stem
        grid, start, goal = maps.load_image_with_endpoints(path) if path.suffix == ".png" \
            else (maps.load(path), None, None)
        if start is not None and goal is not None and split_name(config) == "test":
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


def partial_set(config, quick: bool = False) -> QuerySet:
    """The partial suite's robots: the connected queries (a robot cannot reach the others,
    whatever it plans) of ``partial_maps`` unseen ``partial_kind`` maps of
    ``partial_size``, from the seed."""
    count = config.quick_partial_maps if quick else config.partial_maps
    size = config.partial_size
    key = jax.random.fold_in(jax.random.key(split_seed(config)), PARTIAL_STREAM)
    batch = maps.generate(key, config.partial_kind, size, size, count)
    keep = np.asarray(batch.connected)
    if not keep.any():
        raise ValueError(f"partial_maps {count}: none of the {config.partial_kind} maps has "
                         "a connected query")
    grids, starts, goals = (np.asarray(x)[keep] for x in (batch.grid, batch.start, batch.goal))
    return QuerySet("partial", f"{size}x{size}", grids, starts, goals, None,
                    np.ones(len(grids), bool))


def ablation_set(config, quick: bool = False) -> QuerySet:
    """The ablation suite's queries: the first ``ablation_maps`` maps of the generalized
    set of ``ablation_size`` (None: the largest size), the same maps as there; ``quick``:
    ``quick_ablation_maps`` (None: the quick set's) of ``quick_ablation_size`` (None: the
    smallest)."""
    if quick:
        size = config.quick_ablation_size or min(generalized_counts(config, quick))
        count = config.quick_ablation_maps or config.quick_maps_per_size
    else:
        size, count = config.ablation_size or max(config.sizes), config.ablation_maps
    return dataclasses.replace(generalized_set(config, size, count), suite="ablation")


def suite_planners(suite: str, config, names, quick: bool = False) -> tuple[str, ...]:
    """The planners of ``suite``: ``names`` (the run's, but the partial-map ones) on the
    full-map suites (for ``quick``, the waypoint planners only on ``quick_waypoint_suites``);
    A* (on the full map: the optimum) and ``partial_planners`` on partial maps; A* and
    ``ablation_planners`` in the ablation (``quick_*`` for ``quick``). Unknown names are a
    ValueError naming the field."""
    if suite not in ("partial", "ablation"):
        left_out = set(partial.PLANNERS)
        if quick and suite not in config.quick_waypoint_suites:
            left_out |= set(WPN_PLANNERS)
        return tuple(n for n in names if n not in left_out)
    field = ("quick_" if quick else "") + f"{suite}_planners"
    chosen = config[field]
    allowed = ((*partial.PLANNERS, *WPN_PLANNERS) if suite == "partial"
               else (*planners.PLANNERS, *planners.LEARNED))
    wrong = [n for n in chosen if n not in allowed]
    if wrong:
        raise ValueError(f"eval.{field}: {', '.join(map(repr, wrong))} cannot run there; "
                         f"known: {', '.join(allowed)}")
    return tuple(dict.fromkeys(("A*", *chosen)))


def partial_plan_fn(name: str, kernels: dict | None, options):
    """The ``wpn_jax.partial`` plan_fn of partial-map planner ``name``."""
    if name in partial.PLANNERS:
        return partial.PLANNERS[name]
    kernel, loop = planners.waypoint_kernel(name, kernels or {}, options)
    return partial.make_wpn_plan_fn(kernel, **loop)


def partial_config(options) -> partial.PartialConfig:
    """The robots' sensor (``partial_sensor_range`` cells, ``partial_sensor_beams``)."""
    return partial.PartialConfig(sensors.SensorParams(float(options.partial_sensor_range),
                                                      int(options.partial_sensor_beams)))


def plan_partial(plan_fn, grids, starts, goals, options) -> planners.PlannerOutput:
    """Robots driven by ``plan_fn`` on partial maps (``partial.run``) as a planner's output:
    the travelled length (inf when the goal was not reached), the cells expanded by all of
    a robot's plans, the cells its plans touched and it travelled, the wall time with
    sensing and replanning, compilation left out. The expansions of a robot's many plans
    are not summed (None)."""
    config = partial_config(options)
    partial.warm_up(grids, starts, goals, plan_fn, config)
    res = partial.run(grids, starts, goals, plan_fn, config)
    return planners.PlannerOutput(success=res.success,
                                  length=np.where(res.success, res.length, np.inf),
                                  final_cell=res.final_cell, expanded=res.expanded,
                                  generated=res.generated, touched=res.touched,
                                  expansions=None, kernel_reached=None, seconds=res.seconds)


def untrained(name: str, kernels: dict | None, options, shape) -> str | None:
    """Why planner ``name`` cannot run on maps of ``shape`` for want of trained weights
    (None: it can; classic searches always can). The tables show it "not trained"."""
    if name in planners.PLANNERS or name in partial.PLANNERS:
        return None
    from wpn_jax.checkpoint import WEIGHTS_DIR

    kernels = kernels or {}
    if name in planners.OWN_WEIGHTS and not (name == "VIN" and "vin" in kernels):
        # They look for their weights when they first plan.
        own = planners.own_weights_name(name, shape)
        if own is None:
            return f"no weights for {shape[0]}x{shape[1]} maps"
        return None if (WEIGHTS_DIR / own).is_dir() else f"no {WEIGHTS_DIR / own}"
    if name in ("WPN", "bagging"):
        missing = [str(WEIGHTS_DIR / b) for b in options.bag if not (WEIGHTS_DIR / b).is_dir()]
        if missing:
            return f"its bag needs {', '.join(missing)}"
    try:
        planners.get_planner(name, kernels, options)
    except (ValueError, WpnError) as err:
        return str(err)
    return None


def query_set(suite: str, config, name: str, quick: bool = False) -> QuerySet:
    """The set ``name`` of ``suite`` alone (the same as in :func:`query_sets`), built
    without the suite's other sets; an unknown name lists the known ones."""
    if suite == "generalized":
        sizes = {f"{s}x{s}": (s, c) for s, c in generalized_counts(config, quick).items()}
        if name in sizes:
            return generalized_set(config, *sizes[name])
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
        every = list(large_maps(config, quick))
        known = [Path(m).name for m in every]
        if name in known:
            return next(large_sets(config, quick, only=every[known.index(name)]))
    elif suite in ("partial", "ablation"):
        only = (partial_set if suite == "partial" else ablation_set)(config, quick)
        known = [only.name]
        if name in known:
            return only
    else:
        raise ValueError(f"unknown suite {suite!r}; known suites: {', '.join(SUITES)}")
    raise ValueError(f"suite {suite!r} has no set {name!r}; its sets: {', '.join(known)}")


def query_sets(suite: str, config, quick: bool = False) -> Iterator[QuerySet]:
    """The query sets of ``suite`` (those named in ``eval.sets`` when it is set); an
    unknown suite lists the known ones."""
    wanted = None if config.get("sets") is None else set(config.sets)
    if suite == "generalized" and wanted is not None:  # only those sizes are generated
        counts = generalized_counts(config, quick)
        return (generalized_set(config, size, count) for size, count in counts.items()
                if f"{size}x{size}" in wanted)
    every = _all_query_sets(suite, config, quick)
    return every if wanted is None else (s for s in every if s.name in wanted)


def _all_query_sets(suite: str, config, quick: bool) -> Iterator[QuerySet]:
    if suite == "generalized":
        return generalized_sets(config, quick)
    if suite == "houseexpo":
        return iter([houseexpo_set(config, quick)])
    if suite == "realworld":
        return realworld_sets(config, quick)
    if suite == "large":
        return large_sets(config, quick)
    if suite == "partial":
        return iter([partial_set(config, quick)])
    if suite == "ablation":
        return iter([ablation_set(config, quick)])
    raise ValueError(f"unknown suite {suite!r}; known suites: {', '.join(SUITES)}")


# The rates of a row, each with its 95% bootstrap interval ``<rate>_ci95``.
RATES = ("success_rate", "path_excess_pct", "search_pct", "generated_pct", "touched_pct",
         "kernel_reach_pct")


@dataclasses.dataclass(frozen=True)
class Outcome:
    """A planner's per-query output on a set with what its metrics need: the optimal
    lengths (inf: unsolvable), the goals and the map cells of each query."""

    suite: str
    maps: str
    planner: str
    out: planners.PlannerOutput
    optimal: np.ndarray  # (N,) float64
    goals: np.ndarray  # (N, 2)
    cells: np.ndarray  # (N,) cells of each query's map
    occupancy_pct: float
    group: str = ""

    @classmethod
    def of(cls, query_set: QuerySet, planner: str, out: planners.PlannerOutput,
           optimal_length) -> Outcome:
        grids = query_set.grids
        return cls(query_set.suite, query_set.name, planner, out,
                   np.asarray(optimal_length, np.float64), np.asarray(query_set.goals),
                   np.full(query_set.num_queries, grids.shape[-2] * grids.shape[-1]),
                   metrics.occupancy_pct(grids), query_set.group)

    @property
    def queries(self) -> int:
        return len(self.optimal)

    def bootstrap_indices(self) -> np.ndarray:
        """The set's resamples: the same for every planner of the set (paired)."""
        return metrics.bootstrap_indices(self.queries, f"{self.suite}/{self.maps}")


def rate_terms(outcome: Outcome) -> dict[str, metrics.Terms | None]:
    """Each rate of ``RATES`` as per-query terms (None where it does not apply: the search
    rates of a planner with no graph search, the kernel's reach of a planner that is not
    a waypoint loop)."""
    out = outcome.out
    return {
        "success_rate": metrics.success_terms(out.success),
        "path_excess_pct": metrics.path_excess_terms(out.length, outcome.optimal,
                                                     out.success),
        "search_pct": (None if out.expanded is None
                       else metrics.cells_terms(out.expanded, outcome.cells)),
        "generated_pct": (None if out.generated is None
                          else metrics.cells_terms(out.generated, outcome.cells)),
        "touched_pct": metrics.cells_terms(out.touched, outcome.cells),
        "kernel_reach_pct": (None if out.kernel_reached is None else
                             metrics.kernel_reach_terms(out.kernel_reached,
                                                        np.isfinite(outcome.optimal))),
    }


def outcome_row(outcome: Outcome) -> dict:
    """One results row (DESIGN.md, results.json): the rates with their intervals, the
    time per query, the distance left, the expansions per query and the occupancy."""
    out, n = outcome.out, outcome.queries
    row = {"suite": outcome.suite, "maps": outcome.maps, "planner": outcome.planner,
           "queries": n}
    terms = rate_terms(outcome)
    indices = outcome.bootstrap_indices()
    for rate in RATES:
        row[rate] = None if terms[rate] is None else metrics.value(terms[rate])
    row.update({
        "time_per_query_s": metrics.time_per_query(out.seconds, n),
        "dist_left": metrics.distance_left(out.final_cell, outcome.goals, out.success,
                                           over="all"),
        "expansions_total": (None if out.expansions is None
                             else float(np.mean(out.expansions))),
        "occupancy_pct": outcome.occupancy_pct,
    })
    for rate in RATES:
        row[f"{rate}_ci95"] = None if terms[rate] is None else metrics.interval(terms[rate],
                                                                                indices)
    return row


def summarise(query_set: QuerySet, planner: str, out: planners.PlannerOutput,
              optimal_length: np.ndarray) -> dict:
    """One results row (:func:`outcome_row`) for a planner's output on a set."""
    return outcome_row(Outcome.of(query_set, planner, out, optimal_length))


def pooled(outcomes: list[Outcome]) -> Outcome:
    """One planner's outcomes on the sets of a group as one, maps "<group> (all)": its
    rows weigh every query alike, and its occupancy is the queries' maps' mean."""
    first = outcomes[0]
    weights = np.array([o.queries for o in outcomes], float)
    return Outcome(first.suite, pooled_name(first.group), first.planner,
                   planners.concatenate_outputs([o.out for o in outcomes]),
                   *(np.concatenate([getattr(o, f) for o in outcomes])
                     for f in ("optimal", "goals", "cells")),
                   float(np.average([o.occupancy_pct for o in outcomes], weights=weights)),
                   first.group)


def pooled_outcomes(outcomes: list[Outcome]) -> list[Outcome]:
    """One pooled outcome per (planner, group) of ``outcomes`` with two sets or more."""
    parts: dict[tuple[str, str], list[Outcome]] = {}
    for o in outcomes:
        parts.setdefault((o.planner, o.group), []).append(o)
    return [pooled(p) for p in parts.values() if len(p) > 1]


def load_weights(planner_names, directory: Path | None, bag: tuple[str, ...],
                 required: bool = False, load: bool = True) -> dict | None:
    """The trained models the learned planners among ``planner_names`` need (None if
    none does: classic searches, VIN): ``directory``'s, and for the bags (WPN, bagging)
    ``"bag"``: the shipped weights of each config named in ``bag``, when all exist. A
    missing ``directory`` gives no models (its planners are "not trained", see
    :func:`untrained`), or a ValueError when ``required`` (weights the user named);
    ``load=False`` checks that only."""
    learned = [name for name in planner_names
               if name in planners.LEARNED and name not in planners.OWN_WEIGHTS]
    if not learned:
        return None
    present = directory is not None and Path(directory).exists()
    if required and not present:
        raise ValueError(f"no trained weights in {directory} (learned planners "
                         f"{', '.join(learned)}); train them with python train.py --config "
                         "NAME --export DIR, or pass --weights DIR")
    if not load:
        return None
    from wpn_jax import checkpoint  # orbax: slow to import, and searches need none of it

    kernels = checkpoint.load_kernels(Path(directory))[0] if present else {}
    bag_dirs = [checkpoint.WEIGHTS_DIR / name for name in bag]
    if {"WPN", "bagging"} & set(learned) and all(d.is_dir() for d in bag_dirs):
        kernels["bag"] = [checkpoint.load_kernels(d)[0] for d in bag_dirs]
    return kernels


TABLE_COLUMNS = ("maps", "planner", "queries", "success_rate", "path_excess_pct",
                 "search_pct", "generated_pct", "touched_pct", "kernel_reach_pct",
                 "expansions_total", "dist_left", "time_per_query_s", "occupancy_pct")


def _cell(column: str, value) -> str:
    if value is None or (isinstance(value, float) and not np.isfinite(value)):
        return "n/a"
    if column == "time_per_query_s":
        return f"{value:.3g}"
    return f"{value:.2f}" if isinstance(value, float) else str(value)


def row_cell(column: str, row: dict) -> str:
    """A row's ``column`` for a table: the value, and its 95% interval where it has one
    ("n/a": the metric does not apply, as for the search % of a planner with no graph
    search)."""
    text = _cell(column, row.get(column))
    interval = row.get(f"{column}_ci95")
    if interval is not None and text != "n/a":
        text += f" [{interval[0]:.2f}, {interval[1]:.2f}]"
    return text


def _table(rows: list[dict], columns=TABLE_COLUMNS) -> list[str]:
    return (["| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]
            + ["| " + " | ".join(row_cell(c, r) for c in columns) + " |" for r in rows])


def markdown_tables(rows: list[dict]) -> str:
    """One markdown table per suite, rows in the order given, rates with their 95%
    intervals in brackets."""
    parts = []
    for suite in dict.fromkeys(r["suite"] for r in rows):
        parts += [f"## {suite}", "", *_table([r for r in rows if r["suite"] == suite]), ""]
    return "\n".join(parts)


# The paper's main table: these metrics per map size, one table each.
MAIN_METRICS = ("success_rate", "path_excess_pct", "search_pct", "touched_pct",
                "time_per_query_s")
METRIC_TITLES = {"success_rate": "Success %", "path_excess_pct": "Path excess %",
                 "search_pct": "Search % (cells expanded by graph searches)",
                 "touched_pct": "Touched % (cells stepped on or expanded)",
                 "kernel_reach_pct": "Kernel reach % (of the solvable queries)",
                 "time_per_query_s": "Seconds per query"}
# The suites' tables, titled as in the paper (results.md).
TITLES = {"generalized": "Main table: unseen uniform + house maps (the paper's main table)",
          "houseexpo": "HouseExpo floor plans", "realworld": "Real-world maps",
          "large": "Large maps (Moving AI 512x512), all maps together",
          "partial": "Partial maps (laser sensor; A* on the full map as reference)",
          "ablation": "Ablation: WPN against its modules"}
NOT_TRAINED = "not trained"


# The paper's numbers on unseen 64x64 maps (uniform + house), as DESIGN.md quotes them
# from its main table: success %, path excess %, search %, s per query (Python, one map at
# a time). Absent: not quoted there.
PAPER_64 = {
    "A*": {"success_rate": 98.13, "search_pct": 10.82, "time_per_query_s": 0.0327},
    "WPN": {"success_rate": 98.13, "path_excess_pct": 23.6, "search_pct": 2.03,
            "time_per_query_s": 1.667},
    "WPN-map": {"path_excess_pct": 14.6, "search_pct": 2.53},
    "view": {"success_rate": 57.33},
    "map": {"success_rate": 46.13},
    "VIN": {"success_rate": 26.2},
    "MPNet": {"success_rate": 16.27},
}
PAPER_METRICS = ("success_rate", "path_excess_pct", "search_pct", "time_per_query_s")
# The planners of the paper's main table, in its order, and the searches added here.
PAPER_PLANNERS = ("WPN", "WPN-view", "WPN-map", "A*", "VIN", "VIN64", "bagging", "view",
                  "map", "MPNet", *planners.FRONT[1:], "Dijkstra")


def paper_comparison(rows: list[dict], missing: list[dict] = (), maps: str = "64x64") -> str:
    """A markdown table of the generalized ``maps`` rows beside the paper's numbers
    (``PAPER_64``): per metric "ours [95% interval] (paper)"; planners with no row are
    "not trained" (their weights are missing) or "not run"."""
    by = {r["planner"]: r for r in rows if (r["suite"], r["maps"]) == ("generalized", maps)}
    absent = {m["planner"] for m in missing if (m["suite"], m["maps"]) == ("generalized", maps)}
    lines = ["| planner | " + " | ".join(PAPER_METRICS) + " |",
             "|---|" + "---|" * len(PAPER_METRICS)]
    for name in PAPER_PLANNERS:
        paper = PAPER_64.get(name, {})
        if name not in by:
            if name in PAPER_64 or name in absent:
                state = NOT_TRAINED if name in absent else "not run"
                lines.append(f"| {name} | " + " | ".join(
                    f"{state} ({_cell(m, paper[m])})" if m in paper else state
                    for m in PAPER_METRICS) + " |")
            continue
        lines.append(f"| {name} | " + " | ".join(
            row_cell(m, by[name]) + (f" ({_cell(m, paper[m])})" if m in paper else "")
            for m in PAPER_METRICS) + " |")
    return "\n".join(lines) + "\n"


def _per_set_tables(rows: list[dict], names: list[str], sets: list[str]) -> list[str]:
    """One table per metric of MAIN_METRICS: planners x sets, "not trained" where a
    planner has no row on a set."""
    by = {(r["planner"], r["maps"]): r for r in rows}
    out = []
    for metric in MAIN_METRICS:
        out += [f"{METRIC_TITLES[metric]}:", "", "| planner | " + " | ".join(sets) + " |",
                "|---|" + "---|" * len(sets)]
        out += [f"| {n} | " + " | ".join(
            row_cell(metric, by[(n, m)]) if (n, m) in by else NOT_TRAINED for m in sets)
            + " |" for n in names]
        out.append("")
    return out


def paper_tables(rows: list[dict], missing: list[dict] = ()) -> str:
    """The paper's tables from results rows, rates with their 95% intervals: the main
    table (planners x map sizes, a table per metric), HouseExpo, large maps (all maps
    together), partial maps, the ablation, and the maps' occupancy; ``missing`` (dicts of
    ``suite``, ``maps``, ``planner``, ``reason``) appear as "not trained"."""
    parts = []
    suites = list(dict.fromkeys([*(r["suite"] for r in rows), *(m["suite"] for m in missing)]))
    for suite in suites:
        mine = [r for r in rows if r["suite"] == suite]
        absent = [m for m in missing if m["suite"] == suite]
        names = list(dict.fromkeys([*(r["planner"] for r in mine),
                                    *(m["planner"] for m in absent)]))
        parts += [f"## {TITLES[suite]}", ""]
        if suite in ("generalized", "realworld"):
            sets = list(dict.fromkeys([*(r["maps"] for r in mine),
                                       *(m["maps"] for m in absent)]))
            parts += _per_set_tables(mine, names, sets)
            continue
        pooled_rows = [r for r in mine if is_pooled(r["maps"])]
        if suite in POOLED_SUITES and pooled_rows:
            # A table per group of sets, every set's own row in "All rows".
            for group in dict.fromkeys(r["maps"] for r in pooled_rows):
                of = [r for r in pooled_rows if r["maps"] == group]
                parts += [f"{group}:", "", *_table(of), ""]
            continue
        shown = {r["planner"] for r in mine}
        parts += _table(mine)
        parts += [f"| n/a | {n} | {NOT_TRAINED} |" for n in names if n not in shown]
        parts.append("")
    parts += ["## Occupancy of the maps", "", "| suite | maps | queries | occupancy % |",
              "|---|---|---|---|"]
    occupancy = {(r["suite"], r["maps"]): r for r in rows if not is_pooled(r["maps"])}
    parts += [f"| {s} | {m} | {r['queries']} | {r['occupancy_pct']:.2f} |"
              for (s, m), r in occupancy.items()]
    if missing:
        parts += ["", "## Not trained", ""]
        reasons = {(m["planner"], m["reason"]): None for m in missing}
        parts += [f"- {planner}: {reason}" for planner, reason in reasons]
    return "\n".join(parts) + "\n"


def longest_solvable(query_set: QuerySet, optimal_length: np.ndarray) -> int | None:
    """The query a set's figure draws: its longest solvable one (None: none is)."""
    solvable = np.flatnonzero(query_set.connected & np.isfinite(optimal_length))
    if not solvable.size:
        return None
    return int(solvable[np.argmax(optimal_length[solvable])])


def _repeated(query_set: QuerySet, i: int, batch: int):
    """Query ``i`` repeated ``batch`` times, a shared map kept shared: the batch shape the
    set's shards had, so that a JAX planner reuses the program compiled for them (a
    waypoint loop takes seconds to compile)."""
    grids = query_set.grids if query_set.grids.ndim == 2 else query_set.grids[[i] * batch]
    return grids, query_set.starts[[i] * batch], query_set.goals[[i] * batch]


def waypoint_figure_run(query_set: QuerySet, i: int, kernel, loop: dict, batch: int):
    """A waypoint planner (``kernel``, ``loop``: its ``wpn.plan_batch`` keywords, as
    ``planners.waypoint_kernel`` gives them) on query ``i``, ``batch`` copies of it (the
    shards' batch size), with the masks of the cells its A* calls searched: the
    ``wpn.WpnResult`` of that one query."""
    from wpn_jax import wpn

    found = wpn.plan_batch(kernel, *_repeated(query_set, i, batch), **loop,
                           return_masks=True)
    return dataclasses.replace(found, **{f.name: getattr(found, f.name)[:1]
                                         for f in dataclasses.fields(found)
                                         if isinstance(getattr(found, f.name), np.ndarray)})


def partial_figure_run(query_set: QuerySet, i: int, plan_fn, options, batch: int = 1):
    """A robot of the partial suite driven by ``plan_fn`` on query ``i``, ``batch`` copies
    (the shards' batch size, whose programs are compiled), the first one's frames kept."""
    return partial.run(*_repeated(query_set, i, batch), plan_fn, partial_config(options),
                       record=0)


def save_query_figure(query_set: QuerySet, i: int, planner_names, path: Path,
                      waypoint=None) -> None:
    """Query ``i`` of the set, as the paper's Figure 1: ``waypoint`` (``(name, found)``:
    a waypoint planner's :func:`waypoint_figure_run`) with its waypoints and the cells its
    A* calls searched, beside A*'s path and searched cells; with no waypoint planner
    (None), every search planner's."""
    grid = query_set.grids if query_set.grids.ndim == 2 else query_set.grids[i]
    start, goal = query_set.starts[i], query_set.goals[i]
    panels = {}
    if waypoint is not None:
        name, found = waypoint
        search = 100.0 * found.expanded[0] / grid.size
        panels[f"{name}: length {found.length[0]:.1f}, search {search:.1f}%"] = \
            viz.wpn_panel(found, 0)
        planner_names = ["A*"]
    for name in planner_names:
        if name not in planners.SEARCH_OPTIONS:
            continue
        result = astar.plan(grid, start, goal, return_masks=True,
                            **planners.SEARCH_OPTIONS[name])
        search = 100.0 * result.expanded / grid.size
        panels[f"{name}: length {result.length:.1f}, search {search:.1f}%"] = \
            viz.search_panel(result)
    viz.save_side_by_side(path, grid, start, goal, panels,
                          suptitle=f"{query_set.suite} {query_set.name}, query {i}")


def save_partial_figure(query_set: QuerySet, i: int, name: str, one, options,
                        path: Path) -> None:
    """Robot ``i`` of the partial suite frame by frame (the paper's Figure 7): ``one``, its
    :func:`partial_figure_run` with planner ``name``."""
    config = partial_config(options)
    viz.save_partial_frames(path, query_set.grids[i], query_set.starts[i], query_set.goals[i],
                            one.frames, title=f"{name} on a partial {query_set.name} map "
                            f"(sensor range {config.sensor.max_range:g}), query {i}: "
                            f"{'reached' if one.success[0] else 'failed'}, "
                            f"{one.replans[0]} replans")


def save_tradeoff_figure(rows: list[dict], path: Path, title: str) -> None:
    """Search % against path excess % of every planner of ``rows`` that runs a graph
    search (the Pareto view), with their 95% intervals."""
    viz.save_figure(viz.tradeoff_figure(rows, title=title), path)
