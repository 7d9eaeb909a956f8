"""The report that writes RESULTS.md, on the test split: what a reviewer asks of a result.

Beside the suites' tables (:mod:`wpn_jax.benchmark`), the report gives

- the paired-bootstrap differences the paper's claims rest on (WPN against A*; the
  waypoint planners against GBFS and WA*-2), in search % and in path excess;
- the classic front (:mod:`.front`): search % against path excess % of A*, the weighted
  A* sweep and GBFS, with WPN over its loop settings and every waypoint planner placed
  against it (:func:`placements`: beyond, on or dominated, and by how much at equal path
  excess);
- the research directions of issue 23 (:mod:`.research`) against its target and the front;
- the generalized 64x64 rows on more test seeds (mean and sd over the seeds);
- one query alone (batch of 1, warm) beside the amortized time per query;
- the commit it was made from.

:mod:`.document` puts RESULTS.md together. The extra runs (the loop settings, the seeds,
the paper-faithful and research planners) are evaluations like the main one, sharded the
same way (:mod:`wpn_jax.distributed`).
"""

from wpn_jax.report.document import (
    LATENCY_PLANNERS,
    LATENCY_SET,
    PAIRS,
    PAPER_LATENCY,
    Report,
    commit,
    faithful_table,
    latency_table,
    markdown,
    paired_table,
    replicate_table,
    with_eval,
)
from wpn_jax.report.front import (
    FRONT_SERIES,
    LOOP_SERIES,
    WAYPOINT_PLANNERS,
    Placement,
    front_rows,
    front_search_at,
    front_table,
    placement_table,
    placements,
    save_front_figures,
    summary,
)
from wpn_jax.report.research import (
    STRONGER_BAG,
    TARGET_SET,
    research_outcomes,
    research_section,
    target_check,
)

__all__ = [
    "FRONT_SERIES", "LATENCY_PLANNERS", "LATENCY_SET", "LOOP_SERIES", "PAIRS", "PAPER_LATENCY",
    "STRONGER_BAG", "TARGET_SET", "WAYPOINT_PLANNERS", "Placement", "Report", "commit",
    "faithful_table", "front_rows", "front_search_at", "front_table", "latency_table",
    "markdown", "paired_table", "placement_table", "placements", "replicate_table",
    "research_outcomes", "research_section", "save_front_figures", "summary",
    "target_check", "with_eval",
]
