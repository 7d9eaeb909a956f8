"""Waypoint Planning Networks: global kernels, bagging and the batched waypoint loop.

A :class:`GlobalKernel` (:mod:`.kernels`) is one or more *members*: a view kernel
(``view_kernel``), a map kernel with its CAE (``map_kernel``), any hand-made ``step_fn``
(``step_kernel``), or a bag of those (``bag``). Members of one architecture roll out
together, vmapped over their stacked parameters (and over the maps inside the rollout).

Bagging (:mod:`.bagging`, :func:`bag_winner`): the member whose trace reached the goal
with the shortest length wins; if none reached, the member whose final cell is nearest
the goal (Euclidean); ties go to the earliest member.

The waypoint loop (:mod:`.loop`, settings :class:`LoopOptions`) runs for the whole batch
inside one jitted ``lax.while_loop``. Per iteration: every member rolls out ``max_it``
steps from the current waypoint (fresh carry), the bag's winner's end cell is the next
waypoint; a map stops when its kernel reached the goal, the new waypoint repeats an
earlier one (the start and the current one included) or it holds ``max_waypoints``
waypoints; otherwise A* (``astar.plan_segments_callback``, one host call per iteration
for the batch and all its waypoints, finished maps skipped) plans current -> next.
After the loop a final A* (on the host, in float64) plans the last waypoint -> goal, so
WPN succeeds whenever A* does (:mod:`.plan`, :func:`plan_batch`).

Waypoints along the trace (not in the paper; ``waypoint_every < max_it``): the winner's
cells every ``waypoint_every`` steps are waypoints too, in order, each planned to by its
own A* call; one that repeats an earlier waypoint is passed over, and only a repeated end
cell (or the goal) stops the map. A long rollout then decides where to go while A* only
joins nearby cells (benchmarks/README.md, "WPN", has what it searched).

Loops (not in the paper; ``erase_loops=False`` keeps them): the joined path revisits a
cell whenever the kernel walked into a dead end and came back, and each revisit's loop
is cut out as the path is joined (:mod:`.trail`). That costs no search and keeps every
move legal.

Partial maps: with ``known``, ``grids`` is the belief (True only on known obstacles); the
kernels see unknown cells as blocked and cannot move onto them, the CAE gets the known
mask, and A* plans on ``grids`` (unknown = free). The kernel's trace is then free on
``grids`` too, so every segment A* succeeds with a cost <= the trace's.
"""

from wpn_jax.wpn.bagging import bag_rollout, bag_winner, make_bagging_planner
from wpn_jax.wpn.kernels import GlobalKernel, Member, bag, map_kernel, step_kernel, view_kernel
from wpn_jax.wpn.loop import (
    SMALLEST_LEVEL,
    LoopOptions,
    batch_levels,
    cache_size,
    segment_cells,
    waypoint_steps,
)
from wpn_jax.wpn.plan import WpnResult, make_planner, plan_batch

__all__ = ["GlobalKernel", "LoopOptions", "Member", "SMALLEST_LEVEL", "WpnResult", "bag",
           "bag_rollout", "bag_winner", "batch_levels", "cache_size", "make_bagging_planner",
           "make_planner", "map_kernel", "plan_batch", "segment_cells", "step_kernel",
           "view_kernel", "waypoint_steps"]
