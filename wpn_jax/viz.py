"""Figures: a map with the cells a planner searched, its path, start and goal.

Colours follow the WPN paper's Figure 1: obstacles black, searched cells gray, the path
blue, start red, goal green, waypoints cyan disks.
"""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")  # figures are files; no display is needed or assumed

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.colors import ListedColormap  # noqa: E402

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


def save_side_by_side(path, grid, start, goal, panels: dict[str, dict],
                      suptitle: str | None = None) -> None:
    """One panel per entry of ``panels`` (title -> draw_query keywords), saved as PNG."""
    fig, axes = plt.subplots(1, len(panels), figsize=(3.2 * len(panels), 3.6),
                             squeeze=False)
    for ax, (title, drawn) in zip(axes[0], panels.items(), strict=True):
        draw_query(ax, grid, start, goal, title=title, **drawn)
    if suptitle:
        fig.suptitle(suptitle, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


# Partial maps: unknown, known free, known obstacle.
_PARTIAL_COLOURS = ListedColormap(["#c9d6e8", "white", "black"])


def save_partial_frames(path, grid, start, goal, frames, *, num_frames: int = 6,
                        title: str | None = None) -> None:
    """A partial-map run as a strip of ``num_frames`` evenly spaced frames (the last one
    included), saved as PNG. ``frames``: objects with ``known`` (H, W), ``travelled``
    (n, 2) and ``plan`` (m, 2) (:class:`wpn_jax.partial.Frame`). Unknown cells are pale
    blue, known obstacles black, the path so far orange, the current plan dashed blue."""
    grid = np.asarray(grid, bool)
    if not frames:
        raise ValueError("save_partial_frames needs at least one frame, got none")
    picks = np.unique(np.linspace(0, len(frames) - 1, max(1, num_frames)).round().astype(int))
    fig, axes = plt.subplots(1, len(picks), figsize=(2.6 * len(picks), 2.9), squeeze=False)
    marker = max(2.0, 100.0 / max(grid.shape))
    for ax, i in zip(axes[0], picks, strict=True):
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
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
