"""Figures: a map with the cells a planner searched, its path, start and goal.

Colours follow the WPN paper's Figure 1: obstacles black, searched cells gray, the path
blue, start red, goal green (waypoints, cyan disks, join with the waypoint module).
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
               generated_mask=None, title: str | None = None) -> None:
    """Draw one query on ``ax``; masks and path are optional."""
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
    ax.plot(start[1], start[0], "o", color="red", markersize=marker)
    ax.plot(goal[1], goal[0], "o", color="limegreen", markersize=marker)
    ax.set_xticks([])
    ax.set_yticks([])
    if title:
        ax.set_title(title, fontsize=9)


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
