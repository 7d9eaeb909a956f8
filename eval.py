"""Evaluate planners on the paper's benchmark suites.

    python eval.py --quick                       # a small version of every suite
    python eval.py --config house64 --suite generalized --out results/house64
    python eval.py --config house64 --workers 2          # on a 2-process Dask LocalCluster
    python eval.py --config house64 --workers 1 --threads-per-worker 2
    python eval.py --config house64 --workers 2 --pin-cores   # each worker on its own core
    python eval.py --config house64 --scheduler tcp://HOST:8786 --resume
    python eval.py --config mixed64 --suite generalized --report RESULTS.md

Runs the dev split (eval.split) unless told otherwise: the test split is for the report
(--report runs it by default), once per result. Writes results.json (a list of rows,
DESIGN.md; every rate with its 95% bootstrap interval), results.csv, results.md (the
paper's tables, then every row) and figures/ (per set: its longest query, WPN's
waypoints and searched cells beside the searches'; the search % against path excess %
scatter; not with --no-figures) to --out; --report FILE also writes a report
(RESULTS.md: command, commit, machine, wall time, ours beside the paper's numbers, the
classic front, paired differences, more test seeds, latency) and the rows behind it to
results/<FILE stem>.json beside FILE. Learned planners use the config's shipped weights,
weights/<config>, or --weights DIR (a training workdir or exported weights); one whose
weights are missing is left out and shown "not trained".

Every query set is cut into shards (wpn_jax.distributed), computed in this process, on a
LocalCluster (--workers N) or on a running Dask scheduler (--scheduler ADDR); the rows
are the same either way, timings aside. Finished shards are kept in OUT/shards/; after an
interruption (Ctrl-C, SIGTERM, a kill), the same command with --resume computes only the
missing ones. One run at a time per OUT (OUT/.lock: a second is refused, naming the first).
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import io
import json
import logging
import math
import os
import platform
import sys
import time
from pathlib import Path

from wpn_jax import (
    benchmark,
    checkpoint,
    cli,
    distributed,
    interrupts,
    locks,
    partial,
    planners,
    report,
)
from wpn_jax.atomic import write_bytes_atomic, write_text_atomic
from wpn_jax.config import load_config, split_config_overrides
from wpn_jax.errors import WpnError

log = logging.getLogger("wpn_jax.eval")


def parse_args(argv: list[str]) -> tuple[argparse.Namespace, list[str]]:
    overrides, rest = split_config_overrides(argv)
    parser = argparse.ArgumentParser(prog="python eval.py", description=__doc__.splitlines()[0])
    cli.add_common_arguments(parser, "house64")
    parser.add_argument("--suite", action="append", choices=benchmark.SUITES,
                        help="suite to run (repeatable); default: all")
    parser.add_argument("--planner", action="append",
                        help="planner to run (repeatable); default: the config's")
    parser.add_argument("--weights", type=Path, default=None,
                        help="trained weights for the learned planners (default: "
                             "weights/<config>)")
    parser.add_argument("--out", type=Path, default=None,
                        help="output folder (default: results/<config>[-quick])")
    parser.add_argument("--split", choices=benchmark.SPLITS, default=None,
                        help="the maps and queries: dev (for anything that chooses) or test "
                             "(for the report); default: test with --report, else the "
                             "config's eval.split (dev)")
    parser.add_argument("--quick", action="store_true",
                        help="a small version of every suite (about a minute on 2 cores, compiling "
                             "included)")
    where = parser.add_mutually_exclusive_group()
    where.add_argument("--workers", type=int, default=None,
                       help="run the shards on a Dask LocalCluster of N worker processes")
    where.add_argument("--scheduler", default=None,
                       help="run the shards on the Dask scheduler at this address "
                            "(tcp://HOST:PORT)")
    where.add_argument("--scheduler-file", default=None, metavar="PATH",
                       help="run the shards on the Dask scheduler this file names (written "
                            "by `dask scheduler --scheduler-file PATH`)")
    where.add_argument("--task", default=None, metavar="I/N",
                       help="a job array's task: compute the I-th of N slices of the shards "
                            "into OUT/shards (shared by the tasks) and stop; then --merge")
    where.add_argument("--merge", action="store_true",
                       help="after the --task runs: gather every shard in OUT/shards into "
                            "the results (an error names the missing ones)")
    parser.add_argument("--dashboard", nargs="?", const=":8787", default=None, metavar="ADDR",
                        help="the Dask dashboard: served by the --workers cluster at ADDR "
                             "(default :8787), or the --scheduler's link logged")
    parser.add_argument("--threads-per-worker", type=int, default=1,
                        help="threads of each --workers process (default 1)")
    parser.add_argument("--pin-cores", action="store_true",
                        help="pin each --workers process to a core of its own, round-robin "
                             "over this process's cores (Linux)")
    parser.add_argument("--resume", action="store_true",
                        help="reuse the finished shards in OUT/shards (of the same run)")
    parser.add_argument("--report", type=Path, default=None,
                        help="also write this markdown report (RESULTS.md): the command, "
                             "machine and wall time, ours beside the paper's numbers, "
                             "the tables")
    parser.add_argument("--shard-size", type=int, default=None,
                        help="queries per shard (default: config.eval.shard_size, else "
                             f"{distributed.DEFAULT_SHARD_SIZE})")
    parser.add_argument("--no-figures", action="store_true",
                        help="write the results without OUT/figures (not with --report, "
                             "which shows them)")
    args = parser.parse_args(rest)
    if args.no_figures and args.report is not None:
        parser.error("--no-figures: the --report shows the run's figures; leave one out")
    return args, overrides


def chosen_split(args: argparse.Namespace, configured: str) -> str:
    """The split a run uses: --split when given, else test for the report (--report),
    else the config's (dev): the test split is the report's alone."""
    return args.split or ("test" if args.report is not None else configured)


def _json_safe(row: dict) -> dict:
    # NaN / inf are not JSON: a metric with nothing to average over is null.
    return {k: (None if isinstance(v, float) and not math.isfinite(v) else v)
            for k, v in row.items()}


def results_markdown(rows: list[dict], missing: list[dict], header: str) -> str:
    """results.md: the header, the paper's tables, then every row, suite by suite."""
    return (f"{header}\n\n{benchmark.paper_tables(rows, missing)}\n# All rows\n\n"
            f"{benchmark.markdown_tables(rows)}")


def write_results(rows: list[dict], out: Path, header: str, missing: list[dict] = ()) -> None:
    """results.json, results.csv and results.md in ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    safe = [_json_safe(r) for r in rows]
    write_text_atomic(out / "results.json", json.dumps(safe, indent=1) + "\n")
    table = io.StringIO()
    writer = csv.DictWriter(table, fieldnames=list(safe[0]))
    writer.writeheader()
    writer.writerows(safe)
    write_text_atomic(out / "results.csv", table.getvalue())
    write_text_atomic(out / "results.md", results_markdown(rows, list(missing), header))


def machine() -> str:
    """The machine in words: CPU cores, platform, JAX and the load average now."""
    import jax

    load = ", ".join(f"{x:.1f}" for x in os.getloadavg())
    return (f"{os.cpu_count()} CPU cores ({platform.machine()}, {platform.system()}), "
            f"Python {platform.python_version()}, jax {jax.__version__} on "
            f"{jax.default_backend()}; load average {load} (1, 5, 15 min)")


def report_paths(path: Path) -> tuple[Path, Path]:
    """Where the report's rows and figures go: results/<stem>.json and results/figures/
    beside the report file."""
    return path.parent / "results" / f"{path.stem}.json", path.parent / "results" / "figures"


# The main run's figures the report shows, per suite (OUT/figures/<suite>-<set>.png): a
# figure per real map, and the partial maps' robots frame by frame.
REPORT_FIGURE_SUITES = ("realworld", "partial")


def copy_suite_figures(run_figures: Path, figures_dir: Path) -> dict[str, list[Path]]:
    """{suite: its figures}: the main run's figures of REPORT_FIGURE_SUITES, copied from
    ``run_figures`` into the report's ``figures_dir``."""
    out = {}
    for suite in REPORT_FIGURE_SUITES:
        for source in sorted(run_figures.glob(f"{suite}-*.png")):
            dest = figures_dir / source.name
            write_bytes_atomic(dest, source.read_bytes())
            out.setdefault(suite, []).append(dest)
    return out


def write_report(path: Path, made: report.Report, header: str, began_on: str,
                 run_figures: Path) -> None:
    """The report (RESULTS.md, :func:`wpn_jax.report.markdown`) and the rows behind it."""
    rows_path, figures_dir = report_paths(path)
    figures = report.save_front_figures(
        {"generalized": report.front_rows(made.main, made.front, "generalized")}, figures_dir)
    suite_figures = copy_suite_figures(run_figures, figures_dir)
    header = (f"{header}\n\nStarted {began_on}; machine at the end: {machine()}. The machine "
              "may be shared with other jobs (the load averages say how much): times are "
              "upper bounds.")
    write_text_atomic(path, report.markdown(made, header, figures, path.parent, suite_figures))
    rows_path.parent.mkdir(parents=True, exist_ok=True)
    write_text_atomic(rows_path, json.dumps([_json_safe(r) for r in made.rows()], indent=1)
                      + "\n")


def extra_runs(config, names, args, weights, out: Path, client) -> dict[str, dict]:
    """The report's other evaluations (the fields of :class:`wpn_jax.report.Report`):
    WPN over its loop settings, the replicate test seeds, the paper-faithful waypoint
    planners and the research planners, each with its own shard store under ``out``."""
    def evaluate(run, name):
        # The runs before hold programs this one does not use (each run builds its own
        # planners); kept, they exhaust the process's memory mappings.
        distributed.release_programs()
        if client is not None:
            client.run(distributed.release_programs)
        store = distributed.ShardStore(out / "report-shards" / name, run, resume=args.resume)
        return distributed.evaluate(run, client=client, store=store,
                                    progress=cli.progress_wanted(args))
    front = {label: evaluate(run, f"front {label}") for label, run in distributed.front_runs(
        config, args.suite or list(benchmark.SUITES), quick=args.quick, weights=weights,
        shard_size=args.shard_size).items()}
    seeds = {seed: evaluate(run, f"seed {seed}") for seed, run in distributed.replicate_runs(
        config, names, quick=args.quick, weights=weights, shard_size=args.shard_size).items()}
    faithful = {label: evaluate(run, f"faithful {label}") for label, run in
                distributed.faithful_runs(config, args.suite or list(benchmark.SUITES),
                                          quick=args.quick, weights=weights,
                                          shard_size=args.shard_size).items()}
    research = {label: evaluate(run, label) for label, run in distributed.research_runs(
        config, args.suite or list(benchmark.SUITES), quick=args.quick, weights=weights,
        shard_size=args.shard_size).items()}
    return {"front": front, "replicates": seeds, "faithful": faithful,
            "research": research.get("research")}


def run_task(run, out: Path, task: tuple[int, int], args) -> int:
    """``--task I/N``: the task's slice of the shards into OUT/shards; no results yet."""
    index, count = task
    try:
        # Always resuming: the other tasks' shards in the shared store are kept.
        store = distributed.ShardStore(out / "shards", run, resume=True)
        computed, there = distributed.run_task(run, store, index, count,
                                               cli.progress_wanted(args))
    except WpnError as err:
        print(f"eval.py: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as stop:
        print(f"eval.py: {interrupts.describe(stop)}: task {index}/{count} stopped; its "
              f"finished shards are kept in {out / 'shards'}: rerun it to compute the rest",
              file=sys.stderr)
        return interrupts.exit_status(stop)
    print(f"task {index}/{count}: {computed} shards computed, {there} already there, in "
          f"{out / 'shards'}; when every task is done: the same command with --merge "
          "instead of --task")
    return 0


def check_planner_names(names) -> None:
    """Every name is a registered planner (or a partial-map one); else get_planner's error,
    which lists the known names."""
    for name in names:
        if name not in partial.PLANNERS and name not in planners.LEARNED:
            planners.get_planner(name)


@locks.command  # SIGTERM stops it like Ctrl-C; OUT's lock is released at the end
def main(argv: list[str]) -> int:
    args, overrides = parse_args(argv)
    cli.setup_logging()
    try:
        config = load_config(args.config, overrides)
        config.eval.split = chosen_split(args, config.eval.split)
        names = args.planner or list(config.eval.planners)
        check_planner_names(names)
        weights = args.weights or checkpoint.WEIGHTS_DIR / config.name
        if args.workers is not None and args.workers < 1:
            raise ValueError(f"--workers must be at least 1, got {args.workers}")
        if args.threads_per_worker != 1 and args.workers is None:
            raise ValueError("--threads-per-worker is for the processes of --workers N")
        if args.pin_cores and args.workers is None:
            raise ValueError("--pin-cores is for the processes of --workers N")
        if args.dashboard is not None and args.workers is None and args.scheduler is None \
                and args.scheduler_file is None:
            raise ValueError("--dashboard is for a Dask cluster: --workers N or --scheduler")
        task = None if args.task is None else distributed.parse_task(args.task)
        if task is not None and args.report is not None:
            raise ValueError("--report is for the merge (--merge --report FILE), not a --task")
        out = args.out or Path("results") / (config.name + ("-quick" if args.quick else ""))
        # Before any work, so that a second run is refused at once; the tasks of a job
        # array share OUT, each holding a lock of its own.
        locks.hold(out if task is None else out / "tasks" / f"{task[0]}-of-{task[1]}",
                   "eval.py")
        suites = args.suite or list(benchmark.SUITES)
        run = distributed.RunSpec.make(config, names, suites, quick=args.quick,
                                       weights=weights, shard_size=args.shard_size)
        # Weights named with --weights must exist; the config's own may be missing (their
        # planners are "not trained" in the tables). Checked before any shard is sent off;
        # loaded once in this process (distributed.kernels), the shards use them too.
        if args.weights is not None:
            benchmark.load_weights(run.every_planner(), weights, (), required=True,
                                   load=False)
        kernels = distributed.kernels(run)
        missing = distributed.missing(run)
    except (WpnError, ValueError) as err:
        print(f"eval.py: error: {err}", file=sys.stderr)
        return 2
    for gap in missing:
        print(f"eval.py: {gap['planner']} not trained, left out of {gap['suite']} "
              f"{gap['maps']}: {gap['reason']}", file=sys.stderr)
    began_on = f"{time.strftime('%Y-%m-%d %H:%M %Z')} on {machine()}"
    began = time.perf_counter()
    if task is not None:
        return run_task(run, out, task, args)
    try:
        # The tasks' shards are the merge's: it reuses them all, and computes none.
        store = distributed.ShardStore(out / "shards", run, resume=args.resume or args.merge)
        if args.merge:
            distributed.check_complete(run, store)
        if store.removed:
            print(f"eval.py: removed {store.removed} shards of an earlier run from "
                  f"{store.directory} (--resume reuses them)", file=sys.stderr)
        with contextlib.ExitStack() as stack:
            client = (None if args.workers is None and args.scheduler is None
                      and args.scheduler_file is None else
                      stack.enter_context(distributed.connect(
                          args.scheduler, args.workers, args.threads_per_worker,
                          args.dashboard, args.scheduler_file, pin_cores=args.pin_cores)))
            result = distributed.evaluate(run, client=client, store=store,
                                          figures_dir=None if args.no_figures
                                          else out / "figures",
                                          progress=cli.progress_wanted(args))
            if args.report is not None:
                made = report.Report(config, result, latencies=distributed.latency(run),
                                     **extra_runs(config, names, args, weights, out, client))
    except WpnError as err:
        print(f"eval.py: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as stop:
        print(f"eval.py: {interrupts.describe(stop)}: stopped; the finished shards are kept "
              f"in {out / 'shards'}: the same command with --resume computes only the "
              "missing ones", file=sys.stderr)
        return interrupts.exit_status(stop)
    seconds = time.perf_counter() - began
    threads = f" of {args.threads_per_worker} threads" if args.threads_per_worker > 1 else ""
    threads += ", each pinned to one core" if args.pin_cores else ""
    where = (f"{args.workers} LocalCluster workers{threads}" if args.workers else
             f"the Dask scheduler at {args.scheduler}" if args.scheduler else
             f"the Dask scheduler of {args.scheduler_file}" if args.scheduler_file else
             "the tasks of a job array, merged" if args.merge else "one process")
    header = (f"# Results: config {config.name}{' (quick)' if args.quick else ''}, "
              f"{benchmark.split_label(config.eval)} split\n\n"
              f"Command: `python eval.py {' '.join(argv)}`; {seconds:.1f} s on {where}; "
              f"{len(result.computed)} shards computed, {len(result.loaded)} reused; commit "
              f"{report.commit()}.")
    if kernels is not None:
        header += f" Weights: `{weights}`."
    write_results(result.rows, out, header, result.missing)
    if args.report is not None:
        write_report(args.report, made, header, began_on, out / "figures")
    print(benchmark.paper_tables(result.rows, result.missing))
    print(f"wrote {out}/results.json, results.csv, results.md ({seconds:.1f} s; "
          f"{len(result.computed)} shards computed, {len(result.loaded)} reused)")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
