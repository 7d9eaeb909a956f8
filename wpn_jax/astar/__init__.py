"""The A* local kernel: exact A*, weighted A*, Dijkstra and greedy best-first on a grid.

``plan`` (one query), ``plan_batch`` (many, one compiled loop), ``plan_segments`` (many
segments a map, maps and searched cells as bits), ``plan_callback`` (a
``jax.pure_callback`` for jit / vmap / lax loops) and ``plan_segments_callback`` (the
waypoint loop's: ``plan_segments`` in one host call) share one numba search (compiled
twice: for the named heuristics, and with per-cell estimates and re-opening) over a
padded, flat copy of the grid (an obstacle border removes bounds checks). The open list
is a binary heap on preallocated arrays with one int64 key per entry; the expanded cell's
best child takes over the root, open cells are decreased in place when their slot is
still known and pushed again otherwise (stale entries are skipped when popped).
Buffers are cached per thread and grid shape, and a generation stamp tells which cells
the current search has seen, so nothing of size H*W is cleared per query.

Heuristics: a name of :data:`HEURISTICS` (``octile`` by default), computed in the kernel
from the offset to the goal, or a per-cell array of estimates. ``weight``, ``greedy`` and
``tie_break`` apply to either. With weight <= 1 a closed cell is opened again when a
shorter path to it turns up, which only an inconsistent heuristic allows: an admissible
heuristic then gives optimal lengths even when it is inconsistent, at the price of
re-expansions. Known consistent heuristics (a name under a movement model it does not
overestimate) skip that check, and so do weighted A* (weight > 1) and greedy search.
:func:`is_consistent` checks an array of estimates on a map.

Counting (the same for every search-based planner): ``expanded`` = distinct cells
closed, the goal included when it is popped; ``generated`` = distinct cells put on the
open list, the start included; so ``expanded <= generated``; ``expansions`` = cells
expanded with re-expansions, equal to ``expanded`` under a consistent heuristic.

Where: :mod:`.search` (``plan``, ``plan_batch``), :mod:`.callback` (``plan_callback``),
:mod:`.heuristics`, :mod:`.kernel` (numba) with :mod:`.heap`, :mod:`.inputs` and
:mod:`.options`.
"""

from wpn_jax.astar.callback import (
    CALLBACK_PROGRAM_LOCK,
    CallbackResult,
    count_cells,
    pack_cells,
    plan_callback,
    plan_segments_callback,
    unpack_cells,
)
from wpn_jax.astar.heap import TIE_BREAKS
from wpn_jax.astar.heuristics import (
    HEURISTICS,
    Consistency,
    heuristic_is_admissible,
    heuristic_map,
    is_consistent,
)
from wpn_jax.astar.inputs import check_grid
from wpn_jax.astar.search import (
    BatchPlanResult,
    PlanResult,
    SegmentsResult,
    plan,
    plan_batch,
    plan_segments,
)

__all__ = ["CALLBACK_PROGRAM_LOCK", "HEURISTICS", "TIE_BREAKS", "BatchPlanResult",
           "CallbackResult", "Consistency", "PlanResult", "SegmentsResult", "check_grid",
           "count_cells", "heuristic_is_admissible", "heuristic_map", "is_consistent",
           "pack_cells", "plan", "plan_batch", "plan_callback", "plan_segments",
           "plan_segments_callback", "unpack_cells"]
