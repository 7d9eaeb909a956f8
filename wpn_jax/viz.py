"""Figures: a map with the cells a planner searched, its path, start and goal; partial-map
runs frame by frame; metric trade-offs of several planners.

Colours follow the WPN paper's Figure 1: obstacles black, searched cells gray, the path
blue, start red, goal green, waypoints cyan disks. The ``*_figure`` functions and
:func:`side_by_side` return a ``matplotlib.figure.Figure`` (shown inline in a notebook);
``save_*`` write PNG files. Figures are made without pyplot: no global figure state and
no display backend, so they work in threads, on headless machines and in notebooks alike.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from matplotlib.colors import ListedColormap
from matplotlib.figure import Figure

# Cell classes drawn by one colour map: free, generated (open), expanded, obstacle.
_CELL_COLOURS = ListedColormap(["white", "#d9d9d9", "#a6a6a6", "black"])


def draw_query(ax, grid, start, goal, *, path=None, expanded_mask=None,
               generated_mask=None, title: str | None = None, waypoints=None) -> None:
    """Draw one query on ``ax``; masks, path and waypoints ((K, 2) cells) are optional."""
    grid = np.asarray(grid, bool)
    cells = np.zeros(grid.shape, np.int8)
    if generated_mask is not None:
        cells[np.asarray(generated_mask, bool)] = 1
    if expanded_mask is not None:
        cells[np.asarray(expanded_mask, bool)] = 2
    cells[grid] = 3
    ax.imshow(cells, cmap=_CELL_COLOURS, vmin=0, vmax=3, interpolation="nearest")
    if path is not None and len(path):
        path = np.asarray(path)
        ax.plot(path[:, 1], path[:, 0], color="tab:blue", linewidth=1.5)
    marker = max(2.0, 120.0 / max(grid.shape))
    if waypoints is not None and len(waypoints):
        waypoints = np.asarray(waypoints)
        ax.plot(waypoints[:, 1], waypoints[:, 0], "o", color="cyan", markeredgecolor="teal",
                markersize=1.3 * marker, linestyle="none")
    ax.plot(start[1], start[0], "o", color="red", markersize=marker)
    ax.plot(goal[1], goal[0], "o", color="limegreen", markersize=marker)
    ax.set_xticks([])
    ax.set_yticks([])
    if title:
        ax.set_title(title, fontsize=9)


def save_wpn_figure(path, grid, start, goal, *, wpn_path, waypoints, wpn_expanded,
                    astar_path, astar_expanded, wpn_title: str = "WPN",
                    astar_title: str = "A*", suptitle: str | None = None) -> None:
    """WPN (path, cyan waypoints, cells its A* calls expanded) beside A* for one query."""
    save_side_by_side(path, grid, start, goal, {
        wpn_title: dict(path=wpn_path, waypoints=waypoints, expanded_mask=wpn_expanded),
        astar_title: dict(path=astar_path, expanded_mask=astar_expanded),
    }, suptitle=suptitle)


def search_panel(result) -> dict:
    """``draw_query`` keywords for an ``astar.plan(..., return_masks=True)`` result."""
    return dict(path=result.path, expanded_mask=result.expanded_mask,
                generated_mask=result.generated_mask)


def wpn_panel(result, i: int) -> dict:
    """``draw_query`` keywords for query ``i`` of a ``wpn.plan_batch`` result (its joined
    path, its waypoints and, with ``return_masks=True``, the cells its A* calls searched)."""
    masks = result.expanded_mask is not None
    return dict(path=None if result.path is None else result.path[i, :result.path_len[i]],
                waypoints=result.waypoints[i, :result.num_waypoints[i]],
                expanded_mask=result.expanded_mask[i] if masks else None,
                generated_mask=result.generated_mask[i] if masks else None)


def side_by_side(grid, start, goal, panels: dict[str, dict], suptitle: str | None = None
                 ) -> Figure:
    """One panel per entry of ``panels`` (title -> draw_query keywords), in a row."""
    fig = Figure(figsize=(3.2 * len(panels), 3.6), layout="tight")
    axes = fig.subplots(1, len(panels), squeeze=False)
    for ax, (title, drawn) in zip(axes[0], panels.items(), strict=True):
        draw_query(ax, grid, start, goal, title=title, **drawn)
    if suptitle:
        fig.suptitle(suptitle, fontsize=10)
    return fig


def save_side_by_side(path, grid, start, goal, panels: dict[str, dict],
                      suptitle: str | None = None) -> None:
    """:func:`side_by_side` saved as PNG."""
    side_by_side(grid, start, goal, panels, suptitle).savefig(path, dpi=120)


def maps_figure(grids, starts=None, goals=None, titles: Sequence[str] | None = None,
                columns: int = 4) -> Figure:
    """A grid of maps (N, H, W), with their starts and goals (N, 2) when given."""
    grids = np.asarray(grids, bool)
    n = len(grids)
    cols = max(1, min(columns, n))
    rows = -(-n // cols)
    fig = Figure(figsize=(2.4 * cols, 2.5 * rows), layout="tight")
    axes = fig.subplots(rows, cols, squeeze=False).ravel()
    for i, ax in enumerate(axes):
        if i >= n:
            ax.set_axis_off()
            continue
        ax.imshow(grids[i], cmap="gray_r", vmin=0, vmax=1, interpolation="nearest")
        marker = max(2.0, 100.0 / max(grids.shape[1:]))
        if starts is not None:
            ax.plot(starts[i][1], starts[i][0], "o", color="red", markersize=marker)
        if goals is not None:
            ax.plot(goals[i][1], goals[i][0], "o", color="limegreen", markersize=marker)
        ax.set_xticks([])
        ax.set_yticks([])
        if titles is not None:
            ax.set_title(titles[i], fontsize=9)
    return fig


# Partial maps: unknown, known free, known obstacle.
_PARTIAL_COLOURS = ListedColormap(["#c9d6e8", "white", "black"])


def partial_frames(grid, start, goal, frames, *, num_frames: int = 6,
                   columns: int | None = None, title: str | None = None) -> Figure:
    """A partial-map run as ``num_frames`` evenly spaced frames (the first and last
    included), ``columns`` per row (default: all in one row). ``frames``: objects with
    ``known`` (H, W), ``travelled`` (n, 2) and ``plan`` (m, 2)
    (:class:`wpn_jax.partial.Frame`). Unknown cells are pale blue, known obstacles black,
    the path so far orange, the current plan dashed blue."""
    grid = np.asarray(grid, bool)
    if not frames:
        raise ValueError("partial_frames needs at least one frame, got none")
    picks = np.unique(np.linspace(0, len(frames) - 1, max(1, num_frames)).round().astype(int))
    cols = len(picks) if columns is None else max(1, min(columns, len(picks)))
    rows = -(-len(picks) // cols)
    fig = Figure(figsize=(2.6 * cols, 2.9 * rows), layout="tight")
    axes = fig.subplots(rows, cols, squeeze=False).ravel()
    marker = max(2.0, 100.0 / max(grid.shape))
    for ax in axes[len(picks):]:
        ax.set_axis_off()
    for ax, i in zip(axes, picks, strict=False):
        frame = frames[i]
        known = np.asarray(frame.known, bool)
        cells = np.where(known, np.where(grid, 2, 1), 0)
        ax.imshow(cells, cmap=_PARTIAL_COLOURS, vmin=0, vmax=2, interpolation="nearest")
        plan = np.asarray(frame.plan).reshape(-1, 2)
        if len(plan) > 1:
            ax.plot(plan[:, 1], plan[:, 0], "--", color="tab:blue", linewidth=1.0)
        travelled = np.asarray(frame.travelled).reshape(-1, 2)
        if len(travelled) > 1:
            ax.plot(travelled[:, 1], travelled[:, 0], color="tab:orange", linewidth=1.5)
        ax.plot(start[1], start[0], "o", color="red", markersize=marker)
        ax.plot(goal[1], goal[0], "o", color="limegreen", markersize=marker)
        robot = travelled[-1]
        ax.plot(robot[1], robot[0], "s", color="tab:orange", markeredgecolor="black",
                markersize=marker)
        ax.set_title(f"step {len(travelled) - 1}", fontsize=8)
        ax.set_xticks([])
        ax.set_yticks([])
    if title:
        fig.suptitle(title, fontsize=10)
    return fig


def save_partial_frames(path, grid, start, goal, frames, *, num_frames: int = 6,
                        title: str | None = None) -> None:
    """:func:`partial_frames` in one row, saved as PNG."""
    partial_frames(grid, start, goal, frames, num_frames=num_frames,
                   title=title).savefig(path, dpi=120)


# ----------------------------------------------------------------------------- metrics

# Axis labels of the results rows' metrics (wpn_jax.metrics, DESIGN.md).
METRIC_LABELS = {
    "success_rate": "success (%)",
    "path_excess_pct": "path excess over optimal (%)",
    "search_pct": "search space (% of cells expanded)",
    "generated_pct": "cells generated (%)",
    "time_per_query_s": "time per query (s)",
    "dist_left": "distance left to goal (cells)",
}


def _series(rows) -> dict[str, list[dict]]:
    """Rows grouped by their ``series`` field (their planner when they have none)."""
    out: dict[str, list[dict]] = {}
    for row in rows:
        out.setdefault(row.get("series", row["planner"]), []).append(row)
    return out


def tradeoff_figure(rows: Sequence[dict], x: str = "search_pct", y: str = "path_excess_pct",
                    title: str | None = None) -> Figure:
    """Results rows (``benchmark.summarise``) as labelled points of metric ``x`` against
    metric ``y``; rows sharing a ``series`` field are joined by a line in row order."""
    fig = Figure(figsize=(6.0, 4.2), layout="tight")
    ax = fig.subplots()
    for name, members in _series(rows).items():
        xs = [r[x] for r in members]
        ys = [r[y] for r in members]
        ax.plot(xs, ys, "o-" if len(members) > 1 else "o", label=name)
        for r, px, py in zip(members, xs, ys, strict=True):
            ax.annotate(str(r.get("label", r["planner"])), (px, py), fontsize=7,
                        textcoords="offset points", xytext=(4, 3))
    ax.set_xlabel(METRIC_LABELS.get(x, x))
    ax.set_ylabel(METRIC_LABELS.get(y, y))
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    if title:
        ax.set_title(title, fontsize=10)
    return fig


def sweep_figure(rows: Sequence[dict], param: str,
                 metrics: Sequence[str] = ("search_pct", "path_excess_pct"),
                 title: str | None = None) -> Figure:
    """One panel per metric against the rows' field ``param`` (e.g. ``max_it``), one line
    per ``series``."""
    fig = Figure(figsize=(3.6 * len(metrics), 3.2), layout="tight")
    axes = fig.subplots(1, len(metrics), squeeze=False)[0]
    for ax, metric in zip(axes, metrics, strict=True):
        for name, members in _series(rows).items():
            ax.plot([r[param] for r in members], [r[metric] for r in members], "o-",
                    label=name)
        ax.set_xlabel(param)
        ax.set_ylabel(METRIC_LABELS.get(metric, metric))
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    if title:
        fig.suptitle(title, fontsize=10)
    return fig
