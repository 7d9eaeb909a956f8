"""Figures: a map with the cells a planner searched, its path, start and goal; heuristic
maps beside them; partial-map runs frame by frame; metric trade-offs of several planners;
the search / path-excess front.

The layout follows the WPN paper's Figure 1 (obstacles black, searched cells gray, the
path, start, goal, waypoints as disks), in colours that colour-blind readers and gray
print tell apart: the Okabe-Ito palette, start and goal told apart by shape (a triangle
and a star) as well as colour, and one marker per planner in the metric plots. The
``*_figure`` functions and :func:`side_by_side` return a ``matplotlib.figure.Figure``
(shown inline in a notebook); ``save_*`` write a PNG and a vector copy (SVG) beside it.
Figures are made without pyplot: no global figure state and no display backend, so they
work in threads, on headless machines and in notebooks alike.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
from matplotlib import colormaps
from matplotlib.colors import ListedColormap
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch

# Okabe & Ito's colour-blind-safe palette (black aside), and a marker for each colour.
PALETTE = ("#0072B2", "#E69F00", "#009E73", "#CC79A7", "#56B4E9", "#D55E00", "#F0E442",
           "#000000")
MARKERS = ("o", "s", "^", "D", "v", "P", "X", "*", "<", ">", "h", "p")
PATH_COLOUR, WAYPOINT_COLOUR = "#0072B2", "#56B4E9"
START_COLOUR, GOAL_COLOUR = "#E69F00", "#CC79A7"
# Cell classes drawn by one colour map: free, generated (open), expanded, obstacle.
CELL_COLOURS = ("white", "#d9d9d9", "#969696", "black")
_CELL_MAP = ListedColormap(CELL_COLOURS)
# Heuristic estimates: a perceptually uniform map that gray print keeps in order; masked
# cells (obstacles) black.
_ESTIMATE_MAP = colormaps["viridis"].with_extremes(bad="black")
VECTOR_SUFFIX = ".svg"


def save_figure(fig: Figure, path, dpi: int = 120) -> None:
    """``fig`` as a PNG at ``path`` and as SVG beside it (same name, ``.svg``).

    The layout is worked out once, for the PNG; the SVG keeps it (each save with a layout
    engine would otherwise draw the whole figure once more to lay it out), so ``fig`` is
    left without a layout engine."""
    path = Path(path)
    fig.savefig(path, dpi=dpi)
    fig.set_layout_engine("none")
    fig.savefig(path.with_suffix(VECTOR_SUFFIX))


def _endpoints(ax, start, goal, size: float) -> None:
    ax.plot(start[1], start[0], "^", color=START_COLOUR, markeredgecolor="black",
            markersize=1.3 * size, linestyle="none")
    ax.plot(goal[1], goal[0], "*", color=GOAL_COLOUR, markeredgecolor="black",
            markersize=1.7 * size, linestyle="none")


def cell_legend(fig: Figure, *, searched: bool = True, waypoints: bool = False) -> None:
    """A legend of the query drawings' symbols below ``fig``'s panels."""
    handles = [Patch(facecolor=CELL_COLOURS[3], label="obstacle")]
    if searched:
        handles += [Patch(facecolor=CELL_COLOURS[2], edgecolor="gray", label="expanded"),
                    Patch(facecolor=CELL_COLOURS[1], edgecolor="gray", label="generated")]
    handles += [Line2D([], [], color=PATH_COLOUR, label="path")]
    if waypoints:
        handles.append(Line2D([], [], marker="o", color=WAYPOINT_COLOUR, markeredgecolor="black",
                              linestyle="none", label="waypoint"))
    handles += [Line2D([], [], marker="^", color=START_COLOUR, markeredgecolor="black",
                       linestyle="none", label="start"),
                Line2D([], [], marker="*", color=GOAL_COLOUR, markeredgecolor="black",
                       markersize=10, linestyle="none", label="goal")]
    fig.legend(handles=handles, loc="lower center", ncol=len(handles), fontsize=7,
               frameon=False)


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
    ax.imshow(cells, cmap=_CELL_MAP, vmin=0, vmax=3, interpolation="nearest")
    if path is not None and len(path):
        path = np.asarray(path)
        ax.plot(path[:, 1], path[:, 0], color=PATH_COLOUR, linewidth=1.5)
    marker = max(2.5, 120.0 / max(grid.shape))
    if waypoints is not None and len(waypoints):
        waypoints = np.asarray(waypoints)
        ax.plot(waypoints[:, 1], waypoints[:, 0], "o", color=WAYPOINT_COLOUR,
                markeredgecolor="black", markeredgewidth=0.5, markersize=1.1 * marker,
                linestyle="none")
    _endpoints(ax, start, goal, marker)
    ax.set_xticks([])
    ax.set_yticks([])
    if title:
        ax.set_title(title, fontsize=9)


def save_wpn_figure(path, grid, start, goal, *, wpn_path, waypoints, wpn_expanded,
                    astar_path, astar_expanded, wpn_title: str = "WPN",
                    astar_title: str = "A*", suptitle: str | None = None) -> None:
    """WPN (path, waypoints, cells its A* calls expanded) beside A* for one query."""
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
    """One panel per entry of ``panels`` (title -> draw_query keywords), in a row, with
    a legend of the symbols below."""
    fig = Figure(figsize=(3.2 * len(panels), 3.9), layout="constrained")
    axes = fig.subplots(1, len(panels), squeeze=False)
    for ax, (title, drawn) in zip(axes[0], panels.items(), strict=True):
        draw_query(ax, grid, start, goal, title=title, **drawn)
    fig.get_layout_engine().set(rect=(0, 0.07, 1, 0.93))
    cell_legend(fig, searched=any(d.get("expanded_mask") is not None
                                  for d in panels.values()),
                waypoints=any(d.get("waypoints") is not None for d in panels.values()))
    if suptitle:
        fig.suptitle(suptitle, fontsize=10)
    return fig


def heuristic_figure(grid, start, goal, estimates: dict[str, np.ndarray],
                     searches: dict[str, dict], suptitle: str | None = None) -> Figure:
    """Heuristic maps beside searches on one query: a panel per entry of ``estimates``
    (title -> (H, W) values, drawn as an image with a colour bar, obstacles black), then
    a panel per entry of ``searches`` (title -> draw_query keywords), in a row."""
    grid = np.asarray(grid, bool)
    count = len(estimates) + len(searches)
    fig = Figure(figsize=(3.3 * count, 3.9), layout="constrained")
    axes = fig.subplots(1, count, squeeze=False)[0]
    marker = max(2.5, 120.0 / max(grid.shape))
    for ax, (title, values) in zip(axes[:len(estimates)], estimates.items(), strict=True):
        shown = np.ma.masked_array(np.asarray(values, float), mask=grid)
        image = ax.imshow(shown, cmap=_ESTIMATE_MAP, interpolation="nearest")
        fig.colorbar(image, ax=ax, shrink=0.75)
        _endpoints(ax, start, goal, marker)
        ax.set_xticks([])
        ax.set_yticks([])
        ax.set_title(title, fontsize=9)
    for ax, (title, drawn) in zip(axes[len(estimates):], searches.items(), strict=True):
        draw_query(ax, grid, start, goal, title=title, **drawn)
    fig.get_layout_engine().set(rect=(0, 0.07, 1, 0.93))
    cell_legend(fig, searched=bool(searches))
    if suptitle:
        fig.suptitle(suptitle, fontsize=10)
    return fig


def save_side_by_side(path, grid, start, goal, panels: dict[str, dict],
                      suptitle: str | None = None) -> None:
    """:func:`side_by_side` saved as PNG and SVG."""
    save_figure(side_by_side(grid, start, goal, panels, suptitle), path)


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
        marker = max(2.5, 100.0 / max(grids.shape[1:]))
        if starts is not None and goals is not None:
            _endpoints(ax, starts[i], goals[i], marker)
        ax.set_xticks([])
        ax.set_yticks([])
        if titles is not None:
            ax.set_title(titles[i], fontsize=9)
    return fig


# Partial maps: unknown, known free, known obstacle; the robot's travelled path.
_PARTIAL_COLOURS = ListedColormap(["#c9d6e8", "white", "black"])
TRAVELLED_COLOUR = "#D55E00"


def partial_frames(grid, start, goal, frames, *, num_frames: int = 6,
                   columns: int | None = None, title: str | None = None) -> Figure:
    """A partial-map run as ``num_frames`` evenly spaced frames (the first and last
    included), ``columns`` per row (default: all in one row). ``frames``: objects with
    ``known`` (H, W), ``travelled`` (n, 2) and ``plan`` (m, 2)
    (:class:`wpn_jax.partial.Frame`). Unknown cells are pale blue, known obstacles black,
    the path so far vermillion, the current plan dashed blue, the robot a vermillion
    square."""
    grid = np.asarray(grid, bool)
    if not frames:
        raise ValueError("partial_frames needs at least one frame, got none")
    picks = np.unique(np.linspace(0, len(frames) - 1, max(1, num_frames)).round().astype(int))
    cols = len(picks) if columns is None else max(1, min(columns, len(picks)))
    rows = -(-len(picks) // cols)
    fig = Figure(figsize=(2.6 * cols, 2.9 * rows), layout="tight")
    axes = fig.subplots(rows, cols, squeeze=False).ravel()
    marker = max(2.5, 100.0 / max(grid.shape))
    for ax in axes[len(picks):]:
        ax.set_axis_off()
    for ax, i in zip(axes, picks, strict=False):
        frame = frames[i]
        known = np.asarray(frame.known, bool)
        cells = np.where(known, np.where(grid, 2, 1), 0)
        ax.imshow(cells, cmap=_PARTIAL_COLOURS, vmin=0, vmax=2, interpolation="nearest")
        plan = np.asarray(frame.plan).reshape(-1, 2)
        if len(plan) > 1:
            ax.plot(plan[:, 1], plan[:, 0], "--", color=PATH_COLOUR, linewidth=1.0)
        travelled = np.asarray(frame.travelled).reshape(-1, 2)
        if len(travelled) > 1:
            ax.plot(travelled[:, 1], travelled[:, 0], color=TRAVELLED_COLOUR, linewidth=1.5)
        _endpoints(ax, start, goal, marker)
        robot = travelled[-1]
        ax.plot(robot[1], robot[0], "s", color=TRAVELLED_COLOUR, markeredgecolor="black",
                markersize=marker)
        ax.set_title(f"step {len(travelled) - 1}", fontsize=8)
        ax.set_xticks([])
        ax.set_yticks([])
    if title:
        fig.suptitle(title, fontsize=10)
    return fig


def save_partial_frames(path, grid, start, goal, frames, *, num_frames: int = 6,
                        title: str | None = None) -> None:
    """:func:`partial_frames` in one row, saved as PNG and SVG."""
    save_figure(partial_frames(grid, start, goal, frames, num_frames=num_frames,
                               title=title), path)


# ----------------------------------------------------------------------------- metrics

# Axis labels of the results rows' metrics (wpn_jax.metrics, DESIGN.md).
METRIC_LABELS = {
    "success_rate": "success (%)",
    "path_excess_pct": "path excess over optimal (%)",
    "search_pct": "search space (% of cells expanded)",
    "generated_pct": "cells generated (%)",
    "touched_pct": "cells touched (%)",
    "kernel_reach_pct": "kernel reached the goal (% of solvable)",
    "time_per_query_s": "time per query (s)",
    "dist_left": "distance left to goal (cells)",
}


def _series(rows) -> dict[str, list[dict]]:
    """Rows grouped by their ``series`` field (their planner when they have none)."""
    out: dict[str, list[dict]] = {}
    for row in rows:
        out.setdefault(row.get("series", row["planner"]), []).append(row)
    return out


def _finite(row: dict, *columns: str) -> bool:
    return all(isinstance(row.get(c), (int, float)) and np.isfinite(row[c]) for c in columns)


def _error(rows: list[dict], column: str):
    """(2, n) distances from each row's value down and up to its ``<column>_ci95`` ends
    (zero where a row has no interval), for ``errorbar``."""
    out = np.zeros((2, len(rows)))
    for i, row in enumerate(rows):
        interval = row.get(f"{column}_ci95")
        if interval is not None:
            out[:, i] = row[column] - interval[0], interval[1] - row[column]
    return np.maximum(out, 0.0)


def plot_series(ax, rows: Sequence[dict], x: str, y: str, *, annotate: bool = True) -> None:
    """Rows as points of ``x`` against ``y`` with their 95% intervals as error bars, one
    colour and marker per series (rows sharing a ``series`` field, joined in row order);
    rows where either metric does not apply (None) are left out."""
    drawn = [(name, [r for r in members if _finite(r, x, y)])
             for name, members in _series(rows).items()]
    for k, (name, members) in enumerate(m for m in drawn if m[1]):
        xs, ys = [r[x] for r in members], [r[y] for r in members]
        ax.errorbar(xs, ys, xerr=_error(members, x), yerr=_error(members, y),
                    color=PALETTE[k % len(PALETTE)], marker=MARKERS[k % len(MARKERS)],
                    markeredgecolor="black", markeredgewidth=0.5, markersize=6,
                    linestyle="-" if len(members) > 1 else "none", linewidth=1.0,
                    elinewidth=0.8, capsize=2, label=name)
        if annotate:
            for r, px, py in zip(members, xs, ys, strict=True):
                if "label" in r:
                    ax.annotate(str(r["label"]), (px, py), fontsize=6,
                                textcoords="offset points", xytext=(4, 3))
    ax.set_xlabel(METRIC_LABELS.get(x, x))
    ax.set_ylabel(METRIC_LABELS.get(y, y))
    ax.grid(alpha=0.3)


def tradeoff_figure(rows: Sequence[dict], x: str = "search_pct", y: str = "path_excess_pct",
                    title: str | None = None) -> Figure:
    """Results rows (``benchmark.summarise``) as points of metric ``x`` against metric
    ``y`` (:func:`plot_series`), a legend beside."""
    fig = Figure(figsize=(7.0, 4.2), layout="constrained")
    ax = fig.subplots()
    plot_series(ax, rows, x, y)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=7, loc="center left", bbox_to_anchor=(1.02, 0.5))
    if title:
        ax.set_title(title, fontsize=10)
    return fig


def save_tradeoff_figure(path, rows: Sequence[dict], x: str = "search_pct",
                         y: str = "path_excess_pct", title: str | None = None) -> None:
    """:func:`tradeoff_figure` saved as PNG and SVG."""
    save_figure(tradeoff_figure(rows, x, y, title), path)


def front_figure(panels: dict[str, Sequence[dict]], x: str = "search_pct",
                 y: str = "path_excess_pct", title: str | None = None) -> Figure:
    """One :func:`plot_series` panel per entry of ``panels`` (title -> rows), one legend
    for all of them: the search / path-excess front of several map sets."""
    cols = min(len(panels), 2)
    rows_n = -(-len(panels) // cols)
    fig = Figure(figsize=(4.6 * cols, 3.6 * rows_n + 0.8), layout="constrained")
    axes = fig.subplots(rows_n, cols, squeeze=False).ravel()
    for ax, (name, rows) in zip(axes, panels.items(), strict=False):
        plot_series(ax, rows, x, y, annotate=False)
        ax.set_title(name, fontsize=9)
    for ax in axes[len(panels):]:
        ax.set_axis_off()
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncol=min(len(labels), 4),
               fontsize=7, frameon=False)
    if title:
        fig.suptitle(title, fontsize=10)
    return fig


def sweep_figure(rows: Sequence[dict], param: str,
                 metrics: Sequence[str] = ("search_pct", "path_excess_pct"),
                 title: str | None = None) -> Figure:
    """One panel per metric against the rows' field ``param`` (e.g. ``max_it``), one line
    and marker per ``series``."""
    fig = Figure(figsize=(3.6 * len(metrics), 3.2), layout="tight")
    axes = fig.subplots(1, len(metrics), squeeze=False)[0]
    for ax, metric in zip(axes, metrics, strict=True):
        for k, (name, members) in enumerate(_series(rows).items()):
            ax.plot([r[param] for r in members], [r[metric] for r in members], "-",
                    marker=MARKERS[k % len(MARKERS)], color=PALETTE[k % len(PALETTE)],
                    label=name)
        ax.set_xlabel(param)
        ax.set_ylabel(METRIC_LABELS.get(metric, metric))
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    if title:
        fig.suptitle(title, fontsize=10)
    return fig
