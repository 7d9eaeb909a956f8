"""The figures of a run: each set's longest solvable query with WPN beside every search
planner (the paper's Figure 1; on partial maps one robot frame by frame), and the
search / path-excess trade-off of every search planner."""

from __future__ import annotations

import dataclasses
import types
from collections.abc import Callable
from pathlib import Path

import numpy as np

from wpn_jax import astar, drawing, partial, planners, viz, wpn
from wpn_jax.benchmark.selection import partial_config
from wpn_jax.benchmark.sets import QuerySet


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


def waypoint_figure_run(query_set: QuerySet, i: int, kernel, loop: wpn.LoopOptions,
                        batch: int):
    """A waypoint planner (``kernel`` and its ``loop``, as ``planners.waypoint_kernel``
    gives them) on query ``i``, ``batch`` copies of it (the
    shards' batch size), with the masks of the cells its A* calls searched: the
    ``wpn.WpnResult`` of that one query."""

    found = wpn.plan_batch(kernel, *_repeated(query_set, i, batch), options=loop,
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
                      waypoint=None, draw: Callable = drawing.now) -> None:
    """Query ``i`` of the set, as the paper's Figure 1: ``waypoint`` (``(name, found)``:
    a waypoint planner's :func:`waypoint_figure_run`) with its waypoints and the cells its
    A* calls searched, beside A*'s path and searched cells; with no waypoint planner
    (None), every search planner's. The searches run here; ``draw`` makes the saving call
    (``drawing.Drawer.submit``: in another process; default: now)."""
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
    draw(viz.save_side_by_side, path, grid, start, goal, panels,
         suptitle=f"{query_set.suite} {query_set.name}, query {i}")


def save_partial_figure(query_set: QuerySet, i: int, name: str, one, options,
                        path: Path, draw: Callable = drawing.now) -> None:
    """Robot ``i`` of the partial suite frame by frame (the paper's Figure 7): ``one``, its
    :func:`partial_figure_run` with planner ``name`` (``draw``: as for
    :func:`save_query_figure`)."""
    config = partial_config(options)
    # Plain namespaces: a partial.Frame would make a drawing process import JAX.
    frames = [types.SimpleNamespace(known=f.known, travelled=f.travelled, plan=f.plan)
              for f in one.frames]
    draw(viz.save_partial_frames, path, query_set.grids[i], query_set.starts[i],
         query_set.goals[i], frames,
         title=f"{name} on a partial {query_set.name} map (sensor range "
               f"{config.sensor.max_range:g}), query {i}: "
               f"{'reached' if one.success[0] else 'failed'}, {one.replans[0]} replans")


def save_tradeoff_figure(rows: list[dict], path: Path, title: str,
                         draw: Callable = drawing.now) -> None:
    """Search % against path excess % of every planner of ``rows`` that runs a graph
    search (the Pareto view), with their 95% intervals (``draw``: as for
    :func:`save_query_figure`)."""
    draw(viz.save_tradeoff_figure, path, rows, title=title)
