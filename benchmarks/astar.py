"""Time the A* local kernel against pyastar2d and a plain-Python heapq A* on 512x512 maps,
and the named heuristics on the Moving AI maps.

    PYTHONPATH=. python benchmarks/astar.py                 # ~4 minutes on 2 cores
    PYTHONPATH=. python benchmarks/astar.py --reference /tmp/ref_astar.py   # + an old A*
    PYTHONPATH=. python benchmarks/astar.py --queries 200 --rounds 5 --python-queries 20

(``PYTHONPATH=.``: a script's folder, not the current one, heads ``sys.path``, so without
it this times the installed ``wpn_jax``.) Kernel part, per map: the longest-bucket Moving
AI scenarios. Every query runs each planner in turn (the order rotates per round) so
machine noise hits them alike; a query's time is its fastest round in thread CPU time,
compile time is excluded (warm-up first). Planners: pyastar2d (cost 1 per move, diagonal
included, corner cutting), ours on that same model (diagonal_cost=1,
corner_cutting=True), ours on the octile model (sqrt 2, no corner cutting; the default),
heapq A* on pyastar2d's model for a few queries, and with ``--reference FILE`` another
version of ``wpn_jax/astar.py`` (e.g. ``git show main:wpn_jax/astar.py >
/tmp/ref_astar.py``) on the octile model, to compare versions in one run. Answers are
checked while timing: pyastar2d's model by path steps, octile against optimal_length.

Heuristic part (``--heuristic-queries``, 0 skips it): on every map under data/movingai,
the longest-bucket scenarios planned with each named heuristic and with the octile
distance given as a per-cell array (built outside the timed part), default movement
model, interleaved the same way: time, cells expanded (distinct, and with
re-expansions) and path excess over the .scen optimal length.
"""

from __future__ import annotations

import argparse
import heapq
import importlib.util
import math
import sys
import time
from pathlib import Path

import numpy as np
import pyastar2d

from wpn_jax import astar, maps

DATA = Path(__file__).resolve().parents[1] / "data" / "movingai"
# Thread CPU time: on these shared cores wall time also counts other jobs' turns. Every
# planner timed here runs on the calling thread.
clock = time.thread_time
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


def load_reference(path: Path):
    """Another version of wpn_jax/astar.py as a module of its own (its numba cache, too)."""
    spec = importlib.util.spec_from_file_location(f"reference_{path.stem}", path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up while building
    spec.loader.exec_module(module)
    return module


def planners(grid: np.ndarray, reference=None):
    """name -> run(start, goal) returning (length, expanded or None)."""
    weights = np.where(grid, np.inf, 1.0).astype(np.float32)

    def run_pyastar(start, goal):
        path = pyastar2d.astar_path(weights, start, goal, allow_diagonal=True)
        return (math.inf if path is None else len(path) - 1), None

    def ours(module=astar, **options):
        def run(start, goal):
            result = module.plan(grid, start, goal, **options)
            return result.length, result.expanded
        return run

    runs = {
        "pyastar2d": run_pyastar,
        "ours, pyastar2d's model": ours(diagonal_cost=1.0, corner_cutting=True),
        "ours, octile": ours(),
    }
    if reference is not None:
        runs["reference, octile"] = ours(reference)
    runs["heapq A*, pyastar2d's model"] = lambda s, t: heapq_astar(grid, s, t)
    return runs


def time_map(name: str, queries: int, rounds: int, python_queries: int, reference=None) -> dict:
    grid = maps.load(DATA / f"{name}.map")
    scen = sorted(load_scen(DATA / f"{name}.map.scen"), key=lambda s: s[0])[-queries:]
    runs = planners(grid, reference)
    for n, run in runs.items():  # compile / warm up
        if not n.startswith("heapq"):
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
                began = clock()
                lengths[n], expanded[n][q] = runs[n](start, goal)
                seconds[n][q] = min(seconds[n][q], clock() - began)
            assert lengths["ours, pyastar2d's model"] == lengths["pyastar2d"], (name, start, goal)
            for n in ("ours, octile", "reference, octile"):
                if n in lengths:
                    assert abs(lengths[n] - optimal) < 1e-4, (n, name, start, goal)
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
    if "reference, octile" in seconds:
        ratio = seconds["ours, octile"] / seconds["reference, octile"]
        lines += ["", f"ours, octile / reference, octile: median {np.median(ratio):.3f}, "
                  f"sum {seconds['ours, octile'].sum() / seconds['reference, octile'].sum():.3f}"]
    return "\n".join(lines)


def heuristic_runs(grid: np.ndarray, goal) -> dict:
    """name -> run(start) returning (length, expanded, expansions); the octile array for
    this goal is built here, outside the timed call."""
    def run_with(heuristic):
        def run(start):
            result = astar.plan(grid, start, goal, heuristic=heuristic)
            return result.length, result.expanded, result.expansions
        return run

    runs = {name: run_with(name) for name in astar.HEURISTICS}
    runs["octile, per-cell array"] = run_with(astar.heuristic_map("octile", grid.shape, goal))
    return runs


def time_heuristics(name: str, queries: int, rounds: int) -> dict:
    grid = maps.load(DATA / f"{name}.map")
    scen = sorted(load_scen(DATA / f"{name}.map.scen"), key=lambda s: s[0])[-queries:]
    names = list(heuristic_runs(grid, scen[0][2]))
    for run in heuristic_runs(grid, scen[0][2]).values():  # compile / warm up
        run(scen[0][1])
    shape = (len(names), len(scen))
    seconds, stats = np.full(shape, np.inf), np.zeros((*shape, 3))  # length, expanded, exps
    for q, (_, start, goal, optimal) in enumerate(scen):
        runs = heuristic_runs(grid, goal)
        for rnd in range(rounds):
            for k in np.roll(np.arange(len(names)), -rnd):
                began = clock()
                stats[k, q] = runs[names[k]](start)
                seconds[k, q] = min(seconds[k, q], clock() - began)
        for k, n in enumerate(names):
            if astar.heuristic_is_admissible(n.split(",")[0]):
                assert abs(stats[k, q, 0] - optimal) < 1e-4, (n, name, start, goal)
    optimal = np.array([s[3] for s in scen])
    return dict(names=names, seconds=seconds, stats=stats, optimal=optimal,
                buckets=(scen[0][0], scen[-1][0]))


def heuristics_table(results: dict) -> str:
    lines = ["| map | heuristic | admissible | median ms/query | x octile | expanded/query | "
             "expansions/query | excess % (mean, max) |", "|---|---|---|---:|---:|---:|---:|---:|"]
    for name, res in results.items():
        base = res["seconds"][res["names"].index("octile")]
        for k, n in enumerate(res["names"]):
            t, (length, exp, exps) = res["seconds"][k], res["stats"][k].T
            excess = 100.0 * (length - res["optimal"]) / res["optimal"]
            label = f"{name.split('/')[-1]} ({res['buckets'][0]}-{res['buckets'][1]})"
            lines.append(
                f"| {label if k == 0 else ''} | {n} | "
                f"{'yes' if astar.heuristic_is_admissible(n.split(',')[0]) else 'no'} | "
                f"{np.median(t) * 1e3:.2f} | {np.median(t / base):.2f} | {exp.mean():,.0f} | "
                f"{exps.mean():,.0f} | {excess.mean():.2f}, {excess.max():.2f} |")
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
    parser.add_argument("--reference", type=Path, default=None,
                        help="another wpn_jax/astar.py to time beside ours (octile model)")
    parser.add_argument("--heuristic-queries", type=int, default=50,
                        help="longest-bucket scenarios per map for the heuristics (0: skip)")
    parser.add_argument("--heuristic-rounds", type=int, default=3)
    args = parser.parse_args()
    reference = None if args.reference is None else load_reference(args.reference)
    print(f"pyastar2d vs wpn_jax.astar ({astar.__file__}); ratio = median over queries of "
          f"time / pyastar2d's; expansions/s = sum expanded / sum time. {args.rounds} "
          f"rounds, min per query.\n")
    for name in args.maps:
        print(table(name, time_map(name, args.queries, args.rounds, args.python_queries,
                                   reference)))
        print()
    if args.heuristic_queries > 0:
        every_map = sorted(str(p.relative_to(DATA).with_suffix("")) for p in DATA.glob("*/*.map"))
        print(f"Named heuristics, default model, {args.heuristic_queries} longest-bucket "
              f"queries per map, {args.heuristic_rounds} rounds (min per query); x octile = "
              f"median over queries of time / octile's; excess over the .scen optimum.\n")
        print(heuristics_table({name: time_heuristics(name, args.heuristic_queries,
                                                      args.heuristic_rounds)
                                for name in every_map}))


if __name__ == "__main__":
    main()
