"""RESULTS.md itself: the :class:`Report` of a run and its extra runs, the tables the
paper's claims rest on (paired differences, replicate seeds, latency, the paper-faithful
variants), a section per experiment, and :func:`markdown`, which puts them together."""

from __future__ import annotations

import dataclasses
import statistics
import subprocess
from pathlib import Path

import ml_collections

from wpn_jax import benchmark, metrics
from wpn_jax.report.front import (
    PAIRED_METRICS,
    WAYPOINT_PLANNERS,
    front_rows,
    front_table,
    interval_text,
    loop_outcomes,
    placements,
    summary,
)
from wpn_jax.report.research import research_section

REPO = Path(__file__).resolve().parents[2]
# (planner, reference) pairs of the paper's claims: WPN's search against A*'s, and the
# waypoint planners against the greedy end of the classic front.
PAIRS = (("WPN", "A*"), ("WPN", "GBFS"), ("WPN", "WA*-2"), ("WPN-view", "GBFS"),
         ("WPN-view", "WA*-2"), ("WPN-map", "GBFS"), ("WPN-map", "WA*-2"))
LATENCY_PLANNERS = ("A*", "GBFS", "WPN", "WPN-view", "VIN")
LATENCY_SET = ("generalized", "64x64")
# The paper's latencies (s per map, Python, one map at a time), DESIGN.md.
PAPER_LATENCY = {"A*": 0.0327, "WPN": 1.667}


def commit() -> str:
    """The commit the checkout is at, with a note when it has uncommitted changes."""
    try:
        head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=REPO, capture_output=True,
                              text=True, check=True, timeout=10).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"],
                               cwd=REPO, capture_output=True, text=True, check=True,
                               timeout=10).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return "unknown (not a git checkout)"
    return head + (" with uncommitted changes" if dirty else "")


def with_eval(config: ml_collections.ConfigDict, **fields) -> ml_collections.ConfigDict:
    """A copy of the experiment ``config`` with these ``eval`` fields changed."""
    out = ml_collections.ConfigDict(config.to_dict())
    for key, value in fields.items():
        out.eval[key] = value
    return out


# ----------------------------------------------------------------------------- the text


def paired_table(outcomes: list[benchmark.Outcome], suite: str = "generalized") -> str:
    """The paired-bootstrap differences of PAIRS on every set of ``suite``: planner minus
    reference, in search points and path-excess points, with 95% intervals."""
    by_set: dict[str, dict[str, benchmark.Outcome]] = {}
    for o in outcomes:
        if o.suite == suite:
            by_set.setdefault(o.maps, {})[o.planner] = o
    lines = ["| planner - reference | " + " | ".join(by_set) + " |",
             "|---|" + "---|" * len(by_set)]
    for a, b in PAIRS:
        cells = []
        for mine in by_set.values():
            if a not in mine or b not in mine:
                cells.append("not run")
                continue
            indices = mine[a].bootstrap_indices()
            ta, tb = benchmark.rate_terms(mine[a]), benchmark.rate_terms(mine[b])
            parts = []
            for metric in PAIRED_METRICS:
                diff, ci = metrics.paired_difference(ta[metric], tb[metric], indices)
                parts.append(f"{diff:+.2f} {interval_text(ci)}")
            cells.append(" / ".join(parts))
        lines.append(f"| {a} - {b} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def replicate_table(seed_rows: dict[int, list[dict]], main_rows: list[dict]) -> str:
    """The generalized 64x64 rows on the replicate seeds: mean +- sd over them per
    metric, the main run's (seed of the test split) beside."""
    metrics_shown = ("success_rate", "path_excess_pct", "search_pct", "touched_pct",
                     "kernel_reach_pct")
    main = {r["planner"]: r for r in main_rows
            if (r["suite"], r["maps"]) == LATENCY_SET}
    names = list(dict.fromkeys(r["planner"] for rows in seed_rows.values() for r in rows))
    lines = ["| planner | " + " | ".join(metrics_shown) + " |",
             "|---|" + "---|" * len(metrics_shown)]
    for name in names:
        cells = []
        for metric in metrics_shown:
            values = [r[metric] for rows in seed_rows.values() for r in rows
                      if r["planner"] == name and r[metric] is not None]
            if not values:
                cells.append("n/a")
                continue
            sd = statistics.stdev(values) if len(values) > 1 else 0.0
            mine = main.get(name, {}).get(metric)
            cells.append(f"{statistics.mean(values):.2f} ± {sd:.2f}"
                         + (f" ({mine:.2f})" if mine is not None else ""))
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def latency_table(latencies: list[dict], main_rows: list[dict]) -> str:
    """One query alone beside the amortized time per query (and the paper's latency)."""
    amortized = {r["planner"]: r["time_per_query_s"] for r in main_rows
                 if (r["suite"], r["maps"]) == LATENCY_SET}
    base = next((r["latency_median_s"] for r in latencies if r["planner"] == "A*"), None)
    lines = ["| planner | latency, median ms | p90 ms | x A*'s latency | amortized ms / query "
             "| paper's s per map |", "|---|---|---|---|---|---|"]
    for r in latencies:
        ratio = f"{r['latency_median_s'] / base:.1f}" if base else "n/a"
        paper = PAPER_LATENCY.get(r["planner"])
        lines.append(f"| {r['planner']} | {1000 * r['latency_median_s']:.3g} | "
                     f"{1000 * r['latency_p90_s']:.3g} | {ratio} | "
                     f"{1000 * amortized.get(r['planner'], float('nan')):.3g} | "
                     f"{'n/a' if paper is None else paper} |")
    return "\n".join(lines) + "\n"


# ----------------------------------------------------------------------------- RESULTS.md


FAITHFUL_COLUMNS = ("success_rate", "path_excess_pct", "search_pct", "touched_pct",
                    "time_per_query_s")
OURS = "ours (configs/_common.py)"


def faithful_table(suite: str, main_rows: list[dict], faithful: dict[str, list[dict]]) -> str:
    """Per set of ``suite``, each waypoint planner as we run it and as the paper did
    (``faithful``: variant label -> rows), rates with their 95% intervals."""
    lines = ["| maps | planner | variant | " + " | ".join(FAITHFUL_COLUMNS) + " |",
             "|---|---|---|" + "---|" * len(FAITHFUL_COLUMNS)]
    mine = [dict(r, variant=OURS) for r in main_rows
            if r["suite"] == suite and r["planner"] in WAYPOINT_PLANNERS]
    theirs = [dict(r, variant=label) for label, rows in faithful.items() for r in rows
              if r["suite"] == suite]
    order = {m: i for i, m in enumerate(dict.fromkeys(r["maps"] for r in mine + theirs))}
    every = sorted(mine + theirs, key=lambda r: (order[r["maps"]],
                                                 WAYPOINT_PLANNERS.index(r["planner"])))
    for r in every:
        lines.append(f"| {r['maps']} | {r['planner']} | {r['variant']} | "
                     + " | ".join(benchmark.row_cell(c, r) for c in FAITHFUL_COLUMNS) + " |")
    return "\n".join(lines) + "\n" if len(lines) > 2 else ""


# What each experiment is, above its tables in RESULTS.md.
EXPERIMENTS = {
    "generalized": "Unseen uniform and house maps at 8, 16, 28 and 64 cells a side (the "
                   "paper's main table); one random query per map, unreachable pairs kept.",
    "houseexpo": "HouseExpo floor plans at 100x100, one random query each. Two rules for "
                 "the plan's outside: ours (`100x100`: the padding and the free margin "
                 "around the outer wall block, so queries are inside the house) and the "
                 "paper's (`100x100 zero-pad`: both free, so that queries may start or end "
                 "outside it).",
    "realworld": "SLAM maps (intel, aces, csail), the ROS TurtleBot3 world and PathBench's "
                 "map10 / 12 / 14, unknown cells blocked; seeded random pairs that A* "
                 "joins (map10: its own start and goal markers). A figure per map below: "
                 "the longest query, WPN's waypoints and searched cells beside A*'s.",
    "large": "Moving AI 512x512 maps: the paper's 30 city maps with 2 queries each (the "
             ".scen's longest bucket, shuffled by a seed of the map's name; test the first "
             "2), then our mixed set (random, room, maze, arena; the longest queries). The "
             "kernels are mixed64's (30,000 training maps), not the paper's 45,000-map "
             "ones: configs/mixed64_45k.py is not trained yet.",
    "partial": "Robots with a laser (range 10 cells, 360 beams) that know only what they "
               "have seen, on unseen 64x64 house maps and on the TurtleBot3 world at "
               "128x128 (the paper's Gazebo run): WPN, WPN-view and WPN-map plan on the "
               "belief; A*-optimistic takes unknown cells as free; A*+frontier explores "
               "frontiers first; A* on the full map gives the optimum. Path excess is "
               "the travelled length against the full-map optimum.",
    "ablation": "WPN against its modules (view, map, bagging, WPN-view, WPN-map) on the "
                "first 250 64x64 test maps, as the paper's section on the modules argues.",
}


@dataclasses.dataclass(frozen=True)
class Report:
    """What RESULTS.md is made of: the main run and the extra ones."""

    config: ml_collections.ConfigDict
    main: benchmark.Evaluation
    front: dict[str, benchmark.Evaluation]  # loop label -> WPN alone with that loop
    replicates: dict[int, benchmark.Evaluation]  # test seed -> the 64x64 rows
    latencies: list[dict]
    # variant label -> the waypoint planners as the paper ran them (distributed.FAITHFUL)
    faithful: dict[str, benchmark.Evaluation] = dataclasses.field(default_factory=dict)
    research: benchmark.Evaluation | None = None  # eval.research_planners (issue 23)

    def rows(self) -> list[dict]:
        """Every row behind the report (results/RESULTS.json): the main run's, the loop
        settings' (``loop``), the replicate seeds' (``seed``), the paper-faithful
        variants' (``variant``) and the latencies'."""
        out = [dict(r, run="main") for r in self.main.rows]
        out += [dict(r, run="front", loop=label) for label, e in self.front.items()
                for r in e.rows]
        out += [dict(r, run="replicate", seed=seed) for seed, e in self.replicates.items()
                for r in e.rows]
        out += [dict(r, run="faithful", variant=label) for label, e in self.faithful.items()
                for r in e.rows]
        out += [dict(r, run="latency", suite=LATENCY_SET[0], maps=LATENCY_SET[1])
                for r in self.latencies]
        if self.research is not None:
            out += [dict(r, run="research") for r in self.research.rows]
        return out


def _replicate_queries(report: Report) -> str:
    counts = {r["queries"] for e in report.replicates.values() for r in e.rows}
    return "/".join(f"{c:,}" for c in sorted(counts)) or "no"


def markdown(report: Report, header: str, figures: list[Path], where: Path,
             suite_figures: dict[str, list[Path]] | None = None) -> str:
    """RESULTS.md: header, the split, the paper comparison, the front (figure, table,
    sentences), the paired differences, the replicates, the latency, then the tables."""
    config = report.config.eval
    suite = "generalized"
    loops = loop_outcomes(report.front)
    placed = placements(report.main.outcomes + loops, WAYPOINT_PLANNERS)
    rows_by_set = front_rows(report.main, report.front, suite)
    seeds = ", ".join(str(s) for s in report.replicates)
    parts = [
        header, "",
        f"Every table here is the **{benchmark.split_label(config)}** split, made once for "
        "this report; everything that chose a setting (the scripts in `benchmarks/`, the "
        "notebooks, training's selection) ran on the dev split "
        f"({benchmark.split_label(with_eval(report.config, split='dev', seed=None).eval)}). "
        "Rates carry 95% bootstrap intervals over queries in brackets "
        f"({metrics.BOOTSTRAP_RESAMPLES} resamples, seeded per query set, so that the "
        "intervals of planners on the same queries are paired). Search % counts the cells "
        "expanded by graph searches (A*, its variants, WPN's A* calls) and is n/a for "
        "planners that run none; touched % counts every cell a planner stepped on or "
        "expanded (WPN: its A* calls and every bag member's rollouts; VIN: the whole map).",
        "",
        "## Ours beside the paper (generalized, 64x64)", "",
        "Cells: ours [95% interval] (the paper's, where DESIGN.md quotes them from the "
        "paper's main table). The paper's times are Python, one map at a time, with the "
        "models reloaded per query; ours are batched on CPU, compilation excluded (one "
        "query alone: the latency table below).", "",
        benchmark.paper_comparison(report.main.rows, report.main.missing),
        "Where the paper's number lies outside our interval:", "",
        *(benchmark.paper_gaps(report.main.rows) or ["- none."]), "",
        "## The classic front: search against path excess", "",
        "A*, weighted A* (w = 1.25, 1.5, 2, 3, 5, 10) and greedy best-first search (GBFS) "
        "trace how much search buys how much path excess; WPN is drawn over its loop "
        "settings (`eval.front_wpn_loops`: rollout steps max_it and a waypoint every so "
        "many steps), WPN-view and WPN-map at theirs. A planner is beyond the front when "
        "the 95% interval of its search minus the front's at its path excess lies below 0, "
        "dominated when it lies above, on the front otherwise.", "",
        *[f"![The search / path-excess front, {suite}]({p.relative_to(where)})"
          for p in figures], "",
        summary(placed), "",
        front_table(rows_by_set),
        "## Paired differences", "",
        "Planner minus reference on the same queries, paired bootstrap: search points / "
        "path-excess points, 95% intervals. An interval that holds 0 says the data do not "
        "tell the two apart.", "",
        paired_table(report.main.outcomes), "",
        f"## The 64x64 rows on {len(report.replicates)} more test seeds ({seeds})", "",
        f"Mean ± sd over those seeds' {_replicate_queries(report)} maps each; in "
        f"parentheses the main table's seed ({benchmark.split_seed(config)}).", "",
        replicate_table({s: e.rows for s, e in report.replicates.items()},
                        report.main.rows), "",
        "## One query alone (latency)", "",
        "Each planner called on one 64x64 query at a time (batch of 1), warm (a first call "
        "compiled it), on the first queries of the test set; beside it, the amortized time "
        "per query of the batched run above. The paper's times are latencies.", "",
        latency_table(report.latencies, report.main.rows), "",
        *research_section(report.main, report.research, report.faithful,
                          config.research_planners),
        *experiments(report, suite_figures or {}, where),
        "# All rows", "", benchmark.markdown_tables(report.main.rows)]
    return "\n".join(parts)


def experiments(report: Report, suite_figures: dict[str, list[Path]], where: Path
                ) -> list[str]:
    """A section per suite of the main run: what it is, its tables, the waypoint planners
    beside their paper-faithful variants, and its figures; then the maps' occupancy
    beside the paper's."""
    rows, missing = report.main.rows, report.main.missing
    faithful = {label: e.rows for label, e in report.faithful.items()}
    parts = ["# The experiments", ""]
    for suite in dict.fromkeys(r["suite"] for r in rows):
        parts += [f"## {benchmark.TITLES[suite]}", "", EXPERIMENTS.get(suite, ""), "",
                  *benchmark.suite_tables(suite, rows, missing)]
        table = faithful_table(suite, rows, faithful)
        if table:
            parts += ["The waypoint planners as we run them and as the paper did (its loop: "
                      "max_it 10, the kernels' own moves, loops kept; its bag: view and map "
                      "kernels):", "", table]
        parts += [f"![{suite} {p.stem}]({p.relative_to(where)})"
                  for p in suite_figures.get(suite, [])]
        parts.append("")
    parts += ["## Occupancy of the maps", "",
              "Obstacle cells / all cells, beside the paper's where it gives them.", "",
              benchmark.occupancy_comparison(rows)]
    return parts
