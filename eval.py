"""Evaluate planners on the paper's benchmark suites.

    python eval.py --quick                       # a small version of every suite
    python eval.py --config house64 --suite generalized --out results/house64
    python eval.py --config house64 --workers 2          # on a 2-process Dask LocalCluster
    python eval.py --config house64 --scheduler tcp://HOST:8786 --resume

Writes results.json (a list of rows, DESIGN.md), results.csv, results.md and figures/
(one query per set, every planner's path and searched cells) to --out. Learned planners
(view, map) use the config's shipped weights, weights/<config>, or --weights DIR (a
training workdir or exported weights).

Every query set is cut into shards (wpn_jax.distributed), computed in this process, on a
LocalCluster (--workers N) or on a running Dask scheduler (--scheduler ADDR); the rows
are the same either way, timings aside. Finished shards are kept in OUT/shards/; after an
interruption, the same command with --resume computes only the missing ones.
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import math
import sys
import time
from pathlib import Path

from wpn_jax import benchmark, checkpoint, distributed, planners
from wpn_jax.atomic import write_text_atomic
from wpn_jax.config import load_config, split_config_overrides
from wpn_jax.errors import WpnError


def parse_args(argv: list[str]) -> tuple[argparse.Namespace, list[str]]:
    overrides, rest = split_config_overrides(argv)
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--config", default="house64", help="a config name in configs/")
    parser.add_argument("--suite", action="append", choices=benchmark.SUITES,
                        help="suite to run (repeatable); default: all")
    parser.add_argument("--planner", action="append",
                        help="planner to run (repeatable); default: the config's")
    parser.add_argument("--weights", type=Path, default=None,
                        help="trained weights for the learned planners (default: "
                             "weights/<config>)")
    parser.add_argument("--out", type=Path, default=None,
                        help="output folder (default: results/<config>[-quick])")
    parser.add_argument("--quick", action="store_true",
                        help="a small version of every suite (well under a minute)")
    where = parser.add_mutually_exclusive_group()
    where.add_argument("--workers", type=int, default=None,
                       help="run the shards on a Dask LocalCluster of N worker processes")
    where.add_argument("--scheduler", default=None,
                       help="run the shards on the Dask scheduler at this address "
                            "(tcp://HOST:PORT)")
    parser.add_argument("--resume", action="store_true",
                        help="reuse the finished shards in OUT/shards (of the same run)")
    parser.add_argument("--shard-size", type=int, default=None,
                        help="queries per shard (default: config.eval.shard_size, else "
                             f"{distributed.DEFAULT_SHARD_SIZE})")
    return parser.parse_args(rest), overrides


def _json_safe(row: dict) -> dict:
    # NaN / inf are not JSON: a metric with nothing to average over is null.
    return {k: (None if isinstance(v, float) and not math.isfinite(v) else v)
            for k, v in row.items()}


def write_results(rows: list[dict], out: Path, header: str) -> None:
    """results.json, results.csv and results.md in ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    safe = [_json_safe(r) for r in rows]
    write_text_atomic(out / "results.json", json.dumps(safe, indent=1) + "\n")
    table = io.StringIO()
    writer = csv.DictWriter(table, fieldnames=list(safe[0]))
    writer.writeheader()
    writer.writerows(safe)
    write_text_atomic(out / "results.csv", table.getvalue())
    write_text_atomic(out / "results.md", header + "\n\n" + benchmark.markdown_tables(rows))


def main(argv: list[str]) -> int:
    args, overrides = parse_args(argv)
    try:
        config = load_config(args.config, overrides)
        names = args.planner or list(config.eval.planners)
        weights = args.weights or checkpoint.WEIGHTS_DIR / config.name
        # Check every planner here, before any shard is sent off.
        kernels = benchmark.load_weights(names, weights, tuple(config.eval.bag))
        for name in names:
            planners.get_planner(name, kernels, config.eval)
        if args.workers is not None and args.workers < 1:
            raise ValueError(f"--workers must be at least 1, got {args.workers}")
        suites = args.suite or list(benchmark.SUITES)
        run = distributed.RunSpec.make(config, names, suites, quick=args.quick,
                                       weights=weights, shard_size=args.shard_size)
    except (WpnError, ValueError) as err:
        print(f"eval.py: error: {err}", file=sys.stderr)
        return 2
    out = args.out or Path("results") / (config.name + ("-quick" if args.quick else ""))
    began = time.perf_counter()
    try:
        store = distributed.ShardStore(out / "shards", run, resume=args.resume)
        if store.removed:
            print(f"eval.py: removed {store.removed} shards of an earlier run from "
                  f"{store.directory} (--resume reuses them)", file=sys.stderr)
        if args.workers is None and args.scheduler is None:
            result = distributed.evaluate(run, store=store, figures_dir=out / "figures")
        else:
            with distributed.connect(args.scheduler, args.workers) as client:
                result = distributed.evaluate(run, client=client, store=store,
                                              figures_dir=out / "figures")
    except WpnError as err:
        print(f"eval.py: error: {err}", file=sys.stderr)
        return 2
    seconds = time.perf_counter() - began
    where = (f"{args.workers} LocalCluster workers" if args.workers else
             f"the Dask scheduler at {args.scheduler}" if args.scheduler else "one process")
    header = (f"# Results: config {config.name}{' (quick)' if args.quick else ''}\n\n"
              f"Command: `python eval.py {' '.join(argv)}`; {seconds:.1f} s on {where}; "
              f"{len(result.computed)} shards computed, {len(result.loaded)} reused.")
    if kernels is not None:
        header += f" Weights: `{weights}`."
    write_results(result.rows, out, header)
    print(benchmark.markdown_tables(result.rows))
    print(f"wrote {out}/results.json, results.csv, results.md ({seconds:.1f} s; "
          f"{len(result.computed)} shards computed, {len(result.loaded)} reused)")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
