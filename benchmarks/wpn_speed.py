"""WPN's speed against an earlier version of the package, in one run, results compared.

    python benchmarks/wpn_speed.py --before CHECKOUT [--maps 1500] [--latency-queries 20]
        [--repeats 3] [--rounds 2]

``CHECKOUT``: a directory holding another version of the package (``git worktree add
/tmp/before REV``). Child processes take turns, this checkout's package then the other's,
``--rounds`` times each (so that a quiet or busy spell of the shared machine is not all
one version's), each timing on the same maps (benchmarks/wpn_floor.py's: the dev split's
first ``--maps`` generalized 64x64 maps, half uniform, half house): A*, GBFS, WPN-view
and WPN as the registry builds them with mixed64's config, (1) one warm batch of all the
maps, best of ``--repeats``, and (2) the first ``--latency-queries`` / 2 uniform and house
maps each alone (batch 1, warm, best of ``--repeats``, mean per query). Each version's
best over its rounds is shown, as ms and as multiples of its own children's A*. Its
children's per-query results (success, lengths, expanded, generated, expansions,
touched, kernel_reached) must be the other version's: counts equal, lengths within 1e-9
relative (float32 sums of segments in another order); the run exits 1 if they are not.
Children use only the public API that both versions have.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
PLANNERS = ("A*", "GBFS", "WPN-view", "WPN")
COUNTS = ("success", "expanded", "generated", "expansions", "touched", "kernel_reached")
LENGTH_RTOL = 1e-9


def child(maps: int, latency_queries: int, repeats: int, save: str) -> dict:
    """This process's package: seconds per planner (batch, and one query's mean), and its
    batch results saved to ``save`` (.npz)."""
    from wpn_floor import query_set  # the same maps, whatever package this process has

    from wpn_jax import checkpoint, config, planners

    options = config.load_config("mixed64").eval
    kernels, _ = checkpoint.load_kernels(checkpoint.WEIGHTS_DIR / "mixed64")
    grids, starts, goals = query_set(64, maps)
    half, k = len(grids) // 2, latency_queries // 2
    queries = [*range(k), *range(half, half + k)]
    built = {name: planners.get_planner(name, kernels=kernels, options=options)
             for name in PLANNERS}
    batch, alone, results = {}, {}, {}
    for name, planner in built.items():
        outs = [planner(grids, starts, goals) for _ in range(repeats + 1)]
        batch[name] = min(out.seconds for out in outs[1:])
        results.update({f"{name}/{field}": np.asarray(getattr(outs[-1], field))
                        for field in (*COUNTS, "length") if getattr(outs[-1], field) is not None})
        alone[name] = float(np.mean([
            min(planner(grids[i:i + 1], starts[i:i + 1], goals[i:i + 1]).seconds
                for _ in range(repeats + 1)) for i in queries]))
    np.savez(save, **results)
    return dict(batch=batch, alone=alone, queries=len(grids), load=os.getloadavg()[0])


def run_child(checkout: Path, args, save: Path) -> dict:
    """One child process on ``checkout``'s package (first on its path)."""
    env = dict(os.environ, PYTHONPATH=f"{checkout}{os.pathsep}{ROOT / 'benchmarks'}")
    done = subprocess.run(
        [sys.executable, __file__, "--child", str(save), "--maps", str(args.maps),
         "--latency-queries", str(args.latency_queries), "--repeats", str(args.repeats)],
        env=env, cwd=checkout, capture_output=True, text=True)
    if done.returncode:
        sys.exit(f"the child on {checkout} failed:\n{done.stderr[-3000:]}")
    return json.loads(done.stdout.strip().splitlines()[-1])


def differences(now: Path, before: Path) -> list[str]:
    """Per-query results that differ between the two versions' saved runs."""
    a, b = np.load(now), np.load(before)
    out = []
    for key in sorted(set(a.files) | set(b.files)):
        if key not in a.files or key not in b.files:
            out.append(f"{key}: only in one version")
        elif key.endswith("/length"):
            x, y = a[key], b[key]
            same = (np.isinf(x) == np.isinf(y)) & np.isclose(x, y, rtol=LENGTH_RTOL, atol=0)
            if not same.all():
                out.append(f"{key}: {np.count_nonzero(~same)} queries differ")
        elif not np.array_equal(a[key], b[key]):
            out.append(f"{key}: {np.count_nonzero(a[key] != b[key])} queries differ")
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--before", type=Path, help="a checkout of the earlier version")
    ap.add_argument("--maps", type=int, default=1500)
    ap.add_argument("--latency-queries", type=int, default=20)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--child", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        print(json.dumps(child(args.maps, args.latency_queries, args.repeats, args.child)))
        return
    if args.before is None or not (args.before / "wpn_jax" / "__init__.py").is_file():
        sys.exit(f"--before must name a checkout of wpn-jax (a directory holding "
                 f"wpn_jax/__init__.py), got {args.before}")
    began = time.perf_counter()
    versions = {"now": ROOT, "before": args.before.resolve()}
    runs = {name: [] for name in versions}
    with tempfile.TemporaryDirectory(prefix="wpn-speed-") as tmp:
        for r in range(args.rounds):
            for name, checkout in versions.items():
                runs[name].append(run_child(checkout, args, Path(tmp) / f"{name}.npz"))
                print(f"  round {r + 1}, {name} ({checkout}): load {runs[name][-1]['load']:.1f}"
                      f", {time.perf_counter() - began:.0f} s", flush=True)
        diffs = differences(Path(tmp) / "now.npz", Path(tmp) / "before.npz")
    best = {name: {kind: {p: min(run[kind][p] for run in rs) for p in PLANNERS}
                   for kind in ("batch", "alone")} for name, rs in runs.items()}
    n = runs["now"][0]["queries"]
    print(f"\n{n} dev 64x64 maps; ms per query, best of {args.rounds} rounds x "
          f"{args.repeats}; x A*: of the same version's A*\n")
    print("| planner | batch: now | x A* | before | x A* | before / now "
          "| alone: now | x A* | before | x A* | before / now |")
    print("|---|" + "---:|" * 10)
    for p in PLANNERS:
        cells = [p]
        for kind, per in (("batch", n), ("alone", 1)):
            now, old = best["now"][kind][p] / per, best["before"][kind][p] / per
            cells += [f"{1e3 * now:.3f}", f"{now / (best['now'][kind]['A*'] / per):.1f}",
                      f"{1e3 * old:.3f}", f"{old / (best['before'][kind]['A*'] / per):.1f}",
                      f"{old / now:.2f}"]
        print("| " + " | ".join(cells) + " |")
    print("\nresults: " + ("identical (counts equal, lengths within "
                           f"{LENGTH_RTOL:g} relative)" if not diffs else "DIFFER: "
                           + "; ".join(diffs)))
    print(f"({time.perf_counter() - began:.0f} s in all)")
    sys.exit(1 if diffs else 0)


if __name__ == "__main__":
    main()
