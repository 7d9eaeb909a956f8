"""The report that writes RESULTS.md, on the test split: what a reviewer asks of a result.

Beside the suites' tables (:mod:`wpn_jax.benchmark`), the report gives

- the paired-bootstrap differences the paper's claims rest on (WPN against A*; the
  waypoint planners against GBFS and WA*-2), in search % and in path excess;
- the classic front: search % against path excess % of A*, the weighted A* sweep and
  GBFS, with WPN over its loop settings and every waypoint planner placed against it
  (:func:`placements`: beyond, on or dominated, and by how much at equal path excess);
- the generalized 64x64 rows on more test seeds (mean and sd over the seeds);
- one query alone (batch of 1, warm) beside the amortized time per query;
- the commit it was made from.

The extra runs (the loop settings, the seeds) are evaluations like the main one, sharded
the same way (:mod:`wpn_jax.distributed`).
"""

from __future__ import annotations

import dataclasses
import statistics
import subprocess
from pathlib import Path

import ml_collections
import numpy as np

from wpn_jax import benchmark, metrics, planners, viz

REPO = Path(__file__).resolve().parent.parent
WAYPOINT_PLANNERS = benchmark.WPN_PLANNERS
# (planner, reference) pairs of the paper's claims: WPN's search against A*'s, and the
# waypoint planners against the greedy end of the classic front.
PAIRS = (("WPN", "A*"), ("WPN", "GBFS"), ("WPN", "WA*-2"), ("WPN-view", "GBFS"),
         ("WPN-view", "WA*-2"), ("WPN-map", "GBFS"), ("WPN-map", "WA*-2"))
PAIRED_METRICS = ("search_pct", "path_excess_pct")
LATENCY_PLANNERS = ("A*", "GBFS", "WPN", "WPN-view", "VIN")
LATENCY_SET = ("generalized", "64x64")
# The paper's latencies (s per map, Python, one map at a time), DESIGN.md.
PAPER_LATENCY = {"A*": 0.0327, "WPN": 1.667}
FRONT_SERIES = "classic front (A*, WA*-w, GBFS)"
LOOP_SERIES = "WPN over its loop (max_it, waypoint every)"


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


# ----------------------------------------------------------------------------- extra runs


# ----------------------------------------------------------------------------- latency


def with_eval(config: ml_collections.ConfigDict, **fields) -> ml_collections.ConfigDict:
    """A copy of the experiment ``config`` with these ``eval`` fields changed."""
    out = ml_collections.ConfigDict(config.to_dict())
    for key, value in fields.items():
        out.eval[key] = value
    return out


# ----------------------------------------------------------------------------- the front


@dataclasses.dataclass(frozen=True)
class Placement:
    """A planner against the classic front on one set: at its path excess the front
    (linear between its points, flat beyond GBFS) searches ``front_search`` %; ``gap`` is
    the planner's search minus that, with its paired-bootstrap interval."""

    planner: str
    maps: str
    search: float
    excess: float
    front_search: float
    gap: float
    gap_ci: list | None

    @property
    def verdict(self) -> str:
        if self.gap_ci is None:
            return "not placed"
        if self.gap_ci[1] < 0:
            return "beyond the front"
        if self.gap_ci[0] > 0:
            return "dominated by the front"
        return "on the front"

    def sentence(self) -> str:
        ratio = self.search / self.front_search if self.front_search > 0 else float("nan")
        ci = "" if self.gap_ci is None else f" [{self.gap_ci[0]:+.2f}, {self.gap_ci[1]:+.2f}]"
        return (f"{self.planner} on {self.maps}: {self.verdict}. At its path excess of "
                f"{self.excess:.2f}% it searches {self.search:.2f}% of the cells, the front "
                f"{self.front_search:.2f}%: {self.gap:+.2f} points{ci}, {ratio:.2f}x the "
                "front's search.")


# Short column titles of placement_table.
FRONT_COLUMNS = {"search_pct": "search %", "path_excess_pct": "path excess %",
                 "success_rate": "success %", "kernel_reach_pct": "kernel reach %"}


def placement_table(outcomes: list[benchmark.Outcome], to_place, columns) -> list[str]:
    """Markdown lines of one set's outcomes (A*'s among them): a row per planner with the
    rates ``columns`` (of FRONT_COLUMNS) and their intervals, the time per query (and x
    A*'s), and for the planners ``to_place`` their search minus the front's at their
    path excess with its paired interval (:func:`placements`). The benchmarks' table."""
    placed = {p.planner: p for p in placements(outcomes, to_place)}
    rows = {o.planner: benchmark.outcome_row(o) for o in outcomes}
    astar_ms = 1000 * rows["A*"]["time_per_query_s"]
    lines = ["| planner | " + " | ".join(FRONT_COLUMNS[c] for c in columns)
             + " | ms / query | search - front's at its excess |",
             "|---|" + "---|" * (len(columns) + 2)]
    for name, row in rows.items():
        gap = placed.get(name)
        where = "" if gap is None else (f"{gap.gap:+.2f} [{gap.gap_ci[0]:+.2f}, "
                                        f"{gap.gap_ci[1]:+.2f}] ({gap.verdict})")
        ms = 1000 * row["time_per_query_s"]
        lines.append(f"| {name} | " + " | ".join(benchmark.row_cell(c, row) for c in columns)
                     + f" | {ms:.3f} ({ms / astar_ms:.1f}x A*) | {where} |")
    return lines


def front_search_at(excess: np.ndarray, search: np.ndarray, at: float) -> float:
    """The least search the front's points (``excess``, ``search``) reach at path excess
    ``at`` or less, linear between points: a planner with more excess than a point
    could have had that point's search."""
    order = np.argsort(excess, kind="stable")
    ex, se = excess[order], np.minimum.accumulate(search[order])
    return float(np.interp(at, ex, se))


def _stats(outcome: benchmark.Outcome, indices: np.ndarray) -> dict[str, tuple]:
    terms = benchmark.rate_terms(outcome)
    return {m: (metrics.value(terms[m]), metrics.resampled(terms[m], indices))
            for m in PAIRED_METRICS}


def placements(outcomes: list[benchmark.Outcome], planners_to_place) -> list[Placement]:
    """Each of ``planners_to_place`` (names; outcomes may hold several sets, and loop
    settings as planners named "WPN (max_it M, every E)") against the front of its set."""
    by_set: dict[tuple[str, str], dict[str, benchmark.Outcome]] = {}
    for o in outcomes:
        by_set.setdefault((o.suite, o.maps), {})[o.planner] = o
    out = []
    for (_, maps), mine in by_set.items():
        front = [mine[n] for n in planners.FRONT if n in mine]
        if len(front) < 2:
            continue
        indices = front[0].bootstrap_indices()
        points = [_stats(o, indices) for o in front]
        ex = np.array([p["path_excess_pct"][0] for p in points])
        se = np.array([p["search_pct"][0] for p in points])
        ex_r = np.stack([p["path_excess_pct"][1] for p in points])  # (front, R)
        se_r = np.stack([p["search_pct"][1] for p in points])
        for name in planners_to_place:
            if name not in mine or mine[name].out.expanded is None:
                continue
            stats = _stats(mine[name], indices)
            (excess, ex_p), (search, se_p) = (stats["path_excess_pct"], stats["search_pct"])
            at = front_search_at(ex, se, excess)
            gaps = np.array([s - front_search_at(ex_r[:, r], se_r[:, r], e)
                             if np.isfinite(e) and np.all(np.isfinite(ex_r[:, r])) else np.nan
                             for r, (e, s) in enumerate(zip(ex_p, se_p, strict=True))])
            out.append(Placement(name, maps, search, excess, at, search - at,
                                 metrics.percentile_interval(gaps)))
    return out


def _loop_outcomes(front: dict[str, benchmark.Evaluation]) -> list[benchmark.Outcome]:
    """The loop settings' WPN outcomes, each renamed "WPN (<its loop>)"."""
    return [dataclasses.replace(o, planner=f"WPN ({label})")
            for label, evaluation in front.items() for o in evaluation.outcomes]


def front_rows(main: benchmark.Evaluation, front: dict[str, benchmark.Evaluation],
               suite: str) -> dict[str, list[dict]]:
    """Per set of ``suite``: the rows its front figure and table show, each with a
    ``series`` (the classic front, WPN over its loop, each waypoint planner alone) and a
    ``label``."""
    sets: dict[str, list[dict]] = {}
    for row in main.rows:
        if row["suite"] != suite or benchmark.is_pooled(row["maps"]):
            continue
        name = row["planner"]
        if name in planners.FRONT:
            sets.setdefault(row["maps"], []).append({**row, "series": FRONT_SERIES,
                                                     "label": name})
    for label, evaluation in front.items():
        for row in evaluation.rows:
            if row["suite"] == suite and row["maps"] in sets:
                sets[row["maps"]].append({**row, "series": LOOP_SERIES, "label": label})
    for row in main.rows:
        if (row["suite"] == suite and row["maps"] in sets
                and row["planner"] in WAYPOINT_PLANNERS):
            sets[row["maps"]].append({**row, "series": row["planner"], "label": row["planner"]})
    for rows in sets.values():  # the classic front in its order, the loop by max_it
        rows.sort(key=lambda r: (r["series"] != FRONT_SERIES, r["series"] != LOOP_SERIES))
    return sets


# ----------------------------------------------------------------------------- the text


def _interval(ci) -> str:
    return "n/a" if ci is None else f"[{ci[0]:+.2f}, {ci[1]:+.2f}]"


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
                parts.append(f"{diff:+.2f} {_interval(ci)}")
            cells.append(" / ".join(parts))
        lines.append(f"| {a} - {b} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def front_table(rows_by_set: dict[str, list[dict]]) -> str:
    """The front's points per set: search % and path excess % with their intervals."""
    lines = ["| maps | series | point | search % | path excess % | ms / query |",
             "|---|---|---|---|---|---|"]
    for maps, rows in rows_by_set.items():
        lines += [f"| {maps} | {r['series']} | {r['label']} | "
                  f"{benchmark.row_cell('search_pct', r)} | "
                  f"{benchmark.row_cell('path_excess_pct', r)} | "
                  f"{1000 * r['time_per_query_s']:.3g} |" for r in rows]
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


def save_front_figures(rows_by_suite: dict[str, dict[str, list[dict]]], directory: Path
                       ) -> list[Path]:
    """A front figure per suite (a panel per set): ``front-<suite>.png`` and ``.svg``."""
    directory.mkdir(parents=True, exist_ok=True)
    paths = []
    for suite, sets in rows_by_suite.items():
        path = directory / f"front-{suite}.png"
        viz.save_figure(viz.front_figure(
            sets, x="path_excess_pct", y="search_pct",
            title=f"{suite}: search against path excess, 95% intervals"), path)
        paths.append(path)
    return paths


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


def summary(placed: list[Placement]) -> str:
    """A sentence per placed planner, the largest maps first."""
    order = {m: i for i, m in enumerate(sorted({p.maps for p in placed},
                                               key=lambda m: -int(m.split("x")[0])
                                               if "x" in m else 0))}
    return "\n".join(f"- {p.sentence()}" for p in sorted(placed, key=lambda p: order[p.maps]))


def markdown(report: Report, header: str, figures: list[Path], where: Path,
             suite_figures: dict[str, list[Path]] | None = None) -> str:
    """RESULTS.md: header, the split, the paper comparison, the front (figure, table,
    sentences), the paired differences, the replicates, the latency, then the tables."""
    config = report.config.eval
    suite = "generalized"
    loops = _loop_outcomes(report.front)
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
        *research_section(report),
        *experiments(report, suite_figures or {}, where),
        "# All rows", "", benchmark.markdown_tables(report.main.rows)]
    return "\n".join(parts)


# ----------------------------------------------------------------------------- research

# The faithful variant whose WPN is the research's stronger global kernel (issue 23's first
# direction), and the name it is placed under.
STRONGER_BAG = ("a bag of view and map kernels", "WPN (view + map bag)")
# Issue 23's target set, and its factors of GBFS's search and path excess.
TARGET_SET = ("generalized", "64x64")
TARGET_SEARCH, TARGET_EXCESS = 0.8, 0.5
# The suites whose sets the research planners are placed on: the generalized sizes,
# HouseExpo under both rules, and the large maps pooled per group (city, mixed).
RESEARCH_SUITES = ("generalized", "houseexpo", "large")


def research_outcomes(report: Report) -> list[benchmark.Outcome]:
    """The research planners' outcomes, WPN's and the stronger bag's (renamed), with the
    main run's front on the same sets; the large maps' pooled per group."""
    if report.research is None:
        return []
    name, renamed = STRONGER_BAG
    bag = [dataclasses.replace(o, planner=renamed) for o in
           getattr(report.faithful.get(name), "outcomes", []) if o.planner == "WPN"]
    keep = set(planners.FRONT) | {"WPN"}
    outcomes = [o for o in report.main.outcomes + report.research.outcomes + bag
                if o.suite in RESEARCH_SUITES
                and (o.planner in keep or o.planner in research_names(report))]
    pooled = [o for o in outcomes if o.suite in benchmark.POOLED_SUITES]
    return ([o for o in outcomes if o.suite not in benchmark.POOLED_SUITES]
            + benchmark.pooled_outcomes(pooled))


def research_names(report: Report) -> tuple[str, ...]:
    return ("WPN", STRONGER_BAG[1], *report.config.eval.research_planners)


def _gbfs_terms(terms: metrics.Terms, factor: float) -> metrics.Terms:
    return metrics.Terms(factor * terms.num, terms.den)


def target_check(outcomes: list[benchmark.Outcome], names) -> list[str]:
    """Issue 23's target for each of ``names`` on TARGET_SET, as markdown lines: its
    search against TARGET_SEARCH x GBFS's and its path excess against GBFS's (or the
    excess against TARGET_EXCESS x GBFS's and the search against GBFS's), and its
    success against A*'s, each a paired difference with its 95% interval."""
    mine = {o.planner: o for o in outcomes if (o.suite, o.maps) == TARGET_SET}
    if "GBFS" not in mine or "A*" not in mine:
        return []
    gbfs, astar = benchmark.rate_terms(mine["GBFS"]), benchmark.rate_terms(mine["A*"])
    indices = mine["GBFS"].bootstrap_indices()
    lines = [f"| planner | search - {TARGET_SEARCH}x GBFS's | path excess - GBFS's | "
             f"path excess - {TARGET_EXCESS}x GBFS's | search - GBFS's | success - A*'s "
             "| target |", "|---|---|---|---|---|---|---|"]
    for name in names:
        if name not in mine or mine[name].out.expanded is None:
            continue
        terms = benchmark.rate_terms(mine[name])
        diffs = [metrics.paired_difference(terms[rate], _gbfs_terms(gbfs[rate], factor),
                                           indices)
                 for rate, factor in (("search_pct", TARGET_SEARCH), ("path_excess_pct", 1.0),
                                      ("path_excess_pct", TARGET_EXCESS),
                                      ("search_pct", 1.0))]
        success = metrics.paired_difference(terms["success_rate"], astar["success_rate"],
                                            indices)
        below = [ci is not None and ci[1] < 0 for _, ci in diffs]
        not_above = [ci is not None and ci[0] <= 0 for _, ci in diffs]
        success_kept = success[1] is not None and success[1][1] >= 0
        met = success_kept and ((below[0] and not_above[1]) or (below[2] and not_above[3]))
        lines.append(f"| {name} | " + " | ".join(f"{d:+.2f} {_interval(ci)}"
                                                   for d, ci in (*diffs, success))
                     + f" | {'met' if met else 'not met'} |")
    return lines


def research_table(outcomes: list[benchmark.Outcome], names) -> list[str]:
    """A row per set and planner of ``names``: success, search and path excess with their
    intervals, and the search minus the front's at its path excess (:func:`placements`)."""
    placed = {(p.maps, p.planner): p for p in placements(outcomes, names)}
    lines = ["| maps | planner | success % | search % | path excess % | search - front's at "
             "its excess | verdict |", "|---|---|---|---|---|---|---|"]
    sets = list(dict.fromkeys((o.suite, o.maps) for o in outcomes))
    mine = [o for o in outcomes if o.planner in names and (o.maps, o.planner) in placed]
    for o in sorted(mine, key=lambda o: (sets.index((o.suite, o.maps)),
                                         names.index(o.planner))):
        where = placed[(o.maps, o.planner)]
        row = benchmark.outcome_row(o)
        lines.append(f"| {o.suite} {o.maps} | {o.planner} | "
                     + " | ".join(benchmark.row_cell(c, row) for c in
                                  ("success_rate", "search_pct", "path_excess_pct"))
                     + f" | {where.gap:+.2f} {_interval(where.gap_ci)} | {where.verdict} |")
    return lines


def research_section(report: Report) -> list[str]:
    """Issue 23's directions on the test split: its target on the 64x64 maps, then every
    direction against the front of each set."""
    outcomes = research_outcomes(report)
    if not outcomes:
        return []
    names = research_names(report)
    missing: dict[str, list[str]] = {}
    for gap in report.research.missing:
        if gap["suite"] in RESEARCH_SUITES:
            missing.setdefault(gap["planner"], []).append(gap["maps"])
    return [
        "## Beyond the paper: attempts to get beyond the front", "",
        "Each research direction, with the settings chosen on the dev split "
        "(`benchmarks/README.md`), run once here: a stronger global kernel in the same "
        f"loop ({STRONGER_BAG[1]}: the bag of every view and map kernel), the local kernel "
        "informed by the global one (A*-VIN-h: A* with the VIN's values as its estimate; "
        "A*-trace-h: A* pulled towards the view kernel's trace), and waypoints chosen by "
        "the kernels' confidence (WPN-confident); WPN beside them.", "",
        f"The target, on the generalized {TARGET_SET[1]} test maps: a planner that searches "
        f"at most {TARGET_SEARCH}x GBFS's cells at no more path excess than GBFS's, or has "
        f"at most {TARGET_EXCESS}x GBFS's path excess at no more search, with A*'s success. "
        "Met here when the paired 95% interval of the first difference lies below 0, that "
        "of the second does not lie above 0, and that of success minus A*'s does not lie "
        "below 0.", "",
        *target_check(outcomes, names), "",
        "Against the front of each set (the main run's A*, WA*-w and GBFS on the same "
        "queries; the large maps pooled per group):", "",
        *research_table(outcomes, names), "",
        *(["Not run for want of weights of that map size: "
           + "; ".join(f"{p} on {', '.join(m)}" for p, m in missing.items()) + "."]
          if missing else []),
        ""]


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
