"""The figures of a run, their runs computed where the shards of that planner and set
ran (a worker that compiled it)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from wpn_jax import benchmark, drawing, planners
from wpn_jax.distributed.caches import (
    _partial_plan_fn,
    enable_compile_cache,
    kernels,
    query_set,
)
from wpn_jax.distributed.specs import RunSpec


@dataclasses.dataclass(frozen=True)
class Drawing:
    """What a set's figures show: its rows, its optimal lengths and each planner's shard
    batch size (the figures' runs reuse those compiled programs)."""

    query_set: benchmark.QuerySet
    rows: list[dict]
    optimal: np.ndarray
    batches: dict[str, int]

    def drawn_planner(self) -> str | None:
        """The planner whose run is drawn beside the searches: the first waypoint planner
        of the rows (on partial maps, else A*+frontier); None when there is none."""
        names = [r["planner"] for r in self.rows]
        planner = next((n for n in benchmark.WPN_PLANNERS if n in names), None)
        if self.query_set.suite == "partial" and planner is None and "A*+frontier" in names:
            planner = "A*+frontier"
        return planner


def figure_run(run: RunSpec, suite: str, maps: str, planner: str, i: int, batch: int):
    """The run a set's figure draws: waypoint ``planner`` (or, on partial maps, that
    robot) on query ``i``, ``batch`` copies: the shape of its shards, so that the program
    they compiled serves (the waypoint loops are compiled per process)."""
    enable_compile_cache()
    queries = query_set(suite, maps, run.eval_config, run.quick)
    if suite == "partial":
        return benchmark.partial_figure_run(queries, i, _partial_plan_fn(planner, run),
                                            run.eval(), batch)
    kernel, loop = planners.waypoint_kernel(planner, kernels(run), run.eval())
    return benchmark.waypoint_figure_run(queries, i, kernel, loop, batch)


def save_figures(run: RunSpec, drawings: list[Drawing], figures_dir: Path, client=None,
                 owners: dict | None = None) -> None:
    """Per set, ``<suite>-<set>.png``: the first waypoint planner of the run that has
    weights beside the search planners on the set's longest query (the paper's Figure 1;
    on partial maps, that robot frame by frame, or A*+frontier's); and
    ``pareto-<suite>-<set>.png``: search % against path excess % of every planner (the
    Pareto view). The drawn runs are computed on the Dask ``client``'s workers when given,
    each on a worker that ran the planner's shards of the set (``owners``: (suite, set,
    planner) -> workers), all at once, else in this process. They are drawn by this
    process and a child process at once (:class:`drawing.Drawer`)."""
    figures_dir.mkdir(parents=True, exist_ok=True)
    owners = owners or {}
    jobs = []  # (drawing, its query, drawn planner, its figure_run or the future of it)
    for d in drawings:
        i = benchmark.longest_solvable(d.query_set, d.optimal)
        planner = None if i is None else d.drawn_planner()
        found = None
        if planner is not None:
            args = (run, d.query_set.suite, d.query_set.name, planner, i, d.batches[planner])
            if client is None:
                found = figure_run(*args)
            else:  # "" owns the shards handed out before any worker was known
                where = sorted(w for w in owners.get(args[1:4], ()) if w)
                found = client.submit(figure_run, *args, pure=False, retries=2,
                                      workers=where or None, allow_other_workers=True)
        jobs.append((d, i, planner, found))
    with drawing.Drawer() as drawer:
        for d, i, planner, found in jobs:
            query_set = d.query_set
            # Spaces in set names ("100x100 zero-pad") would break markdown links.
            stem = f"{query_set.suite}-{query_set.name}".replace(" ", "_")
            if client is not None and found is not None:
                found = found.result()
            if query_set.suite != "partial" and i is not None:
                benchmark.save_query_figure(query_set, i, [r["planner"] for r in d.rows],
                                            figures_dir / f"{stem}.png",
                                            None if found is None else (planner, found),
                                            draw=drawer.submit)
            elif found is not None:
                benchmark.save_partial_figure(query_set, i, planner, found, run.eval(),
                                              figures_dir / f"{stem}.png", draw=drawer.submit)
            benchmark.save_tradeoff_figure(d.rows, figures_dir / f"pareto-{stem}.png",
                                           f"{query_set.suite} {query_set.name}: search "
                                           "against path excess", draw=drawer.submit)
