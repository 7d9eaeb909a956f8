"""The classic front (A*, weighted A*, GBFS) and planners placed against it: at a
planner's path excess, how much less or more it searches than the front, with a
paired-bootstrap interval (:func:`placements`)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from wpn_jax import benchmark, metrics, planners, viz

WAYPOINT_PLANNERS = benchmark.WPN_PLANNERS
FRONT_SERIES = "classic front (A*, WA*-w, GBFS)"
LOOP_SERIES = "WPN over its loop (max_it, waypoint every)"
# The rates of a placement and of the paired differences.
PAIRED_METRICS = ("search_pct", "path_excess_pct")


def interval_text(ci) -> str:
    """A difference's 95% interval as RESULTS.md writes it ("n/a" without one)."""
    return "n/a" if ci is None else f"[{ci[0]:+.2f}, {ci[1]:+.2f}]"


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


def loop_outcomes(front: dict[str, benchmark.Evaluation]) -> list[benchmark.Outcome]:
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


def summary(placed: list[Placement]) -> str:
    """A sentence per placed planner, the largest maps first."""
    order = {m: i for i, m in enumerate(sorted({p.maps for p in placed},
                                               key=lambda m: -int(m.split("x")[0])
                                               if "x" in m else 0))}
    return "\n".join(f"- {p.sentence()}" for p in sorted(placed, key=lambda p: order[p.maps]))
