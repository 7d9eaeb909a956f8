"""Time the A* local kernel against pyastar2d and a plain-Python heapq A* on 512x512 maps.

    python benchmarks/astar.py                      # ~2 minutes on 2 cores
    python benchmarks/astar.py --queries 200 --rounds 5 --python-queries 20

Per map, the longest-bucket Moving AI scenarios. Every query runs each planner in turn
(the order rotates per round) so machine noise hits them alike; a query's time is its
fastest round, compile time is excluded (warm-up first). Planners: pyastar2d (cost 1
per move, diagonal included, corner cutting), ours on that same model
(diagonal_cost=1, corner_cutting=True), ours on the octile model (sqrt 2, no corner
cutting; the default), and heapq A* on pyastar2d's model for a few queries. Answers are
checked while timing: pyastar2d's model by path steps, octile against optimal_length.
"""

from __future__ import annotations

import argparse
import heapq
import math
import time
from pathlib import Path

import numpy as np
import pyastar2d

from wpn_jax import astar, maps

DATA = Path(__file__).resolve().parents[1] / "data" / "movingai"
MAPS = ("random/random512-10-0", "street/Berlin_0_512")
MOVES = [(dr, dc) for dr in (-1, 0, 1) for dc in (-1, 0, 1) if (dr, dc) != (0, 0)]


def load_scen(path: Path) -> list[tuple[int, tuple, tuple, float]]:
    return [(s.bucket, s.start, s.goal, s.optimal_length) for s in maps.load_scen(path)]


def heapq_astar(grid: np.ndarray, start, goal, diagonal_cost=1.0, corner_cutting=True):
    """Textbook A* in plain Python (heapq, dicts); returns (length, expanded)."""
    h, w = grid.shape
    blocked = grid.tolist()
    gr, gc = goal

    def heuristic(r, c):
        a, b = abs(r - gr), abs(c - gc)
        return max(a, b) + (diagonal_cost - 1.0) * min(a, b)

    best = {tuple(start): 0.0}
    closed = set()
    frontier = [(heuristic(*start), -0.0, tuple(start))]  # ties: larger g first
    while frontier:
        _, neg_g, cell = heapq.heappop(frontier)
        g = -neg_g
        if cell in closed:
            continue
        closed.add(cell)
        if cell == tuple(goal):
            return g, len(closed)
        r, c = cell
        for dr, dc in MOVES:
            nr, nc = r + dr, c + dc
            if not (0 <= nr < h and 0 <= nc < w) or blocked[nr][nc] or (nr, nc) in closed:
                continue
            diagonal = dr != 0 and dc != 0
            if diagonal and not corner_cutting and (blocked[r + dr][c] or blocked[r][c + dc]):
                continue
            ng = g + (diagonal_cost if diagonal else 1.0)
            if ng < best.get((nr, nc), math.inf):
                best[(nr, nc)] = ng
                heapq.heappush(frontier, (ng + heuristic(nr, nc), -ng, (nr, nc)))
    return math.inf, len(closed)


def planners(grid: np.ndarray):
    """name -> run(start, goal) returning (length, expanded or None)."""
    weights = np.where(grid, np.inf, 1.0).astype(np.float32)

    def run_pyastar(start, goal):
        path = pyastar2d.astar_path(weights, start, goal, allow_diagonal=True)
        return (math.inf if path is None else len(path) - 1), None

    def ours(**options):
        def run(start, goal):
            result = astar.plan(grid, start, goal, **options)
            return result.length, result.expanded
        return run

    return {
        "pyastar2d": run_pyastar,
        "ours, pyastar2d's model": ours(diagonal_cost=1.0, corner_cutting=True),
        "ours, octile": ours(),
        "heapq A*, pyastar2d's model": lambda s, t: heapq_astar(grid, s, t),
    }


def time_map(name: str, queries: int, rounds: int, python_queries: int) -> dict:
    grid = maps.load(DATA / f"{name}.map")
    scen = sorted(load_scen(DATA / f"{name}.map.scen"), key=lambda s: s[0])[-queries:]
    runs = planners(grid)
    for run in list(runs.values())[:3]:  # compile / warm up
        run(scen[0][1], scen[0][2])
    names = list(runs)
    seconds = {n: np.full(len(scen), np.inf) for n in names}
    expanded = {n: np.zeros(len(scen)) for n in names}
    for rnd in range(rounds):
        order = names[rnd % len(names):] + names[:rnd % len(names)]
        for q, (_, start, goal, optimal) in enumerate(scen):
            lengths = {}
            for n in order:
                if n.startswith("heapq") and (rnd > 0 or q >= python_queries):
                    continue  # slow: one round on the first few queries
                began = time.perf_counter()
                lengths[n], expanded[n][q] = runs[n](start, goal)
                seconds[n][q] = min(seconds[n][q], time.perf_counter() - began)
            assert lengths["ours, pyastar2d's model"] == lengths["pyastar2d"], (name, start, goal)
            assert abs(lengths["ours, octile"] - optimal) < 1e-4, (name, start, goal)
            if "heapq A*, pyastar2d's model" in lengths:
                assert lengths["heapq A*, pyastar2d's model"] == lengths["pyastar2d"]
    return dict(seconds=seconds, expanded=expanded, buckets=(scen[0][0], scen[-1][0]))


def table(name: str, res: dict) -> str:
    seconds, expanded = res["seconds"], res["expanded"]
    base = seconds["pyastar2d"]
    lines = [f"**{name}** (buckets {res['buckets'][0]}-{res['buckets'][1]})", "",
             "| planner | queries | median ms/query | x pyastar2d | expanded/query | "
             "expansions/s |", "|---|---|---|---|---|---|"]
    for n, t in seconds.items():
        done = np.isfinite(t)
        ratio = np.median(t[done] / base[done])
        exp = expanded[n][done]
        exp_cols = ("-", "-") if n == "pyastar2d" else (
            f"{np.median(exp):,.0f}", f"{exp.sum() / t[done].sum() / 1e6:.1f} M")
        lines.append(f"| {n} | {done.sum()} | {np.median(t[done]) * 1e3:.2f} | {ratio:.2f} | "
                     f"{exp_cols[0]} | {exp_cols[1]} |")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--maps", nargs="+", default=list(MAPS),
                        help="Moving AI maps under data/movingai (dir/name)")
    parser.add_argument("--queries", type=int, default=200,
                        help="longest-bucket scenarios per map")
    parser.add_argument("--rounds", type=int, default=5, help="timing rounds (min is kept)")
    parser.add_argument("--python-queries", type=int, default=10,
                        help="queries for the plain-Python A* (one round)")
    args = parser.parse_args()
    print(f"pyastar2d vs wpn_jax.astar; ratio = median over queries of time / pyastar2d's; "
          f"expansions/s = sum expanded / sum time. {args.rounds} rounds, min per query.\n")
    for name in args.maps:
        print(table(name, time_map(name, args.queries, args.rounds, args.python_queries)))
        print()


if __name__ == "__main__":
    main()
