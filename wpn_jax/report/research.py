"""The report's research section (issue 23, not in the paper): each direction that tried
to get beyond the classic front, checked against the issue's target on the 64x64 maps and
placed against the front of every set, on the test split."""

from __future__ import annotations

import dataclasses

from wpn_jax import benchmark, metrics, planners
from wpn_jax.report.front import interval_text, placements

# The faithful variant whose WPN is the research's stronger global kernel (issue 23's first
# direction), and the name it is placed under.
STRONGER_BAG = ("a bag of view and map kernels", "WPN (view + map bag)")
# Issue 23's target set, and its factors of GBFS's search and path excess.
TARGET_SET = ("generalized", "64x64")
TARGET_SEARCH, TARGET_EXCESS = 0.8, 0.5
# The suites whose sets the research planners are placed on: the generalized sizes,
# HouseExpo under both rules, and the large maps pooled per group (city, mixed).
RESEARCH_SUITES = ("generalized", "houseexpo", "large")


def research_names(research_planners) -> tuple[str, ...]:
    """The planners the section shows: WPN, the stronger bag and ``research_planners``."""
    return ("WPN", STRONGER_BAG[1], *research_planners)


def research_outcomes(main: benchmark.Evaluation, research: benchmark.Evaluation,
                      faithful: dict[str, benchmark.Evaluation], names
                      ) -> list[benchmark.Outcome]:
    """The outcomes of ``names`` (:func:`research_names`) in the main, ``research`` and
    ``faithful`` runs (the stronger bag's renamed), with the main run's front on the
    same sets; the large maps' pooled per group."""
    label, renamed = STRONGER_BAG
    bag = [dataclasses.replace(o, planner=renamed) for o in
           getattr(faithful.get(label), "outcomes", []) if o.planner == "WPN"]
    keep = set(planners.FRONT) | set(names)
    outcomes = [o for o in main.outcomes + research.outcomes + bag
                if o.suite in RESEARCH_SUITES and o.planner in keep]
    pooled = [o for o in outcomes if o.suite in benchmark.POOLED_SUITES]
    return ([o for o in outcomes if o.suite not in benchmark.POOLED_SUITES]
            + benchmark.pooled_outcomes(pooled))


def _scaled(terms: metrics.Terms, factor: float) -> metrics.Terms:
    """``factor`` times the rate of ``terms`` (its numerators scaled)."""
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
        diffs = [metrics.paired_difference(terms[rate], _scaled(gbfs[rate], factor),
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
        lines.append(f"| {name} | " + " | ".join(f"{d:+.2f} {interval_text(ci)}"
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
                     + f" | {where.gap:+.2f} {interval_text(where.gap_ci)} | {where.verdict} |")
    return lines


def research_section(main: benchmark.Evaluation, research: benchmark.Evaluation | None,
                     faithful: dict[str, benchmark.Evaluation], research_planners
                     ) -> list[str]:
    """Markdown lines: the ``research`` run's planners (``eval.research_planners``) and
    the stronger bag of the ``faithful`` runs against issue 23's target on the 64x64
    maps, then against the front of each set of the ``main`` run (none without a run)."""
    if research is None:
        return []
    names = research_names(research_planners)
    outcomes = research_outcomes(main, research, faithful, names)
    if not outcomes:
        return []
    missing: dict[str, list[str]] = {}
    for gap in research.missing:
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
