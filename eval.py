"""Evaluate planners on the paper's benchmark suites.

    python eval.py --quick                       # a small version of every suite
    python eval.py --config house64 --suite generalized --out results/house64

Writes results.json (a list of rows, DESIGN.md), results.csv, results.md and figures/
(one query per set, every planner's path and searched cells) to --out. Learned planners
(view, map) use the config's shipped weights, weights/<config>, or --weights DIR (a
training workdir or exported weights).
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

from wpn_jax import benchmark, checkpoint, planners
from wpn_jax.atomic import write_text_atomic
from wpn_jax.config import ConfigError, load_config, split_config_overrides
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


def load_weights(planner_names, directory: Path, bag: tuple[str, ...]) -> dict | None:
    """The trained models the learned planners among ``planner_names`` need (None if
    they are all classic searches): ``directory``'s, and for the bags (WPN, bagging)
    ``"bag"``: the shipped weights of each config named in ``bag``."""
    learned = [name for name in planner_names if name in planners.LEARNED]
    if not learned:
        return None
    kernels = checkpoint.load_kernels(_existing(directory, learned))[0]
    if {"WPN", "bagging"} & set(learned):
        kernels["bag"] = [checkpoint.load_kernels(_existing(checkpoint.WEIGHTS_DIR / name,
                                                            learned))[0] for name in bag]
    return kernels


def _existing(directory: Path, learned) -> Path:
    if not directory.exists():
        raise ValueError(f"no trained weights in {directory} (learned planners "
                         f"{', '.join(learned)}); train them with python train.py --config "
                         "NAME --export DIR, or pass --weights DIR")
    return directory


def main(argv: list[str]) -> int:
    args, overrides = parse_args(argv)
    try:
        config = load_config(args.config, overrides)
        names = args.planner or list(config.eval.planners)
        kernels = load_weights(names, args.weights or checkpoint.WEIGHTS_DIR / config.name,
                               tuple(config.eval.bag))
        for name in names:
            planners.get_planner(name, kernels, config.eval)
    except (ConfigError, ValueError) as err:
        print(f"eval.py: error: {err}", file=sys.stderr)
        return 2
    suites = args.suite or list(benchmark.SUITES)
    out = args.out or Path("results") / (config.name + ("-quick" if args.quick else ""))
    began = time.perf_counter()
    rows = []
    try:
        for suite in suites:
            rows += benchmark.run_suite(suite, config.eval, names, quick=args.quick,
                                        figures_dir=out / "figures", kernels=kernels)
    except WpnError as err:
        print(f"eval.py: error: {err}", file=sys.stderr)
        return 2
    seconds = time.perf_counter() - began
    header = (f"# Results: config {config.name}{' (quick)' if args.quick else ''}\n\n"
              f"Command: `python eval.py {' '.join(argv)}`; {seconds:.1f} s.")
    if kernels is not None:
        header += f" Weights: `{args.weights or checkpoint.WEIGHTS_DIR / config.name}`."
    write_results(rows, out, header)
    print(benchmark.markdown_tables(rows))
    print(f"wrote {out}/results.json, results.csv, results.md ({seconds:.1f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
