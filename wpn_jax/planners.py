"""One interface for every planner, and the registry of the names used in results.

A planner takes a batch of maps, starts and goals and returns a :class:`PlannerOutput`.
``grids`` is (N, H, W) or one (H, W) map shared by all N queries; starts and goals are
(N, 2) (row, col). Classic searches need nothing else; learned planners are built
from trained models (``checkpoint.load_kernels``) by a factory registered in ``LEARNED``.
A planner's ``seconds`` leave out JAX compilation (done ahead of the timed part):
compiling is once per shape, planning is per query.
"""

from __future__ import annotations

import dataclasses
import functools
import time
from collections.abc import Callable

import jax
import numpy as np

from wpn_jax import astar, rollout
from wpn_jax.models import kernel_policy
from wpn_jax.models.cae import precompile_encode


@dataclasses.dataclass(frozen=True)
class PlannerOutput:
    """Per-query results of one planner on a batch; ``seconds`` is the batch's wall time.

    One accounting for every planner (DESIGN.md, "Search space"): ``expanded``,
    ``generated`` and ``expansions`` count graph searches only and are None for a planner
    that runs none (a rollout, VIN, MPNet); ``touched`` is every cell a planner stepped
    on or expanded, for every planner.
    """

    success: np.ndarray  # (N,) bool
    length: np.ndarray  # (N,) float64, inf where not solved
    final_cell: np.ndarray  # (N, 2) int, where the planner stopped (the goal when solved)
    expanded: np.ndarray | None  # (N,) int, distinct cells closed by all searches
    generated: np.ndarray | None  # (N,) int, distinct cells expanded or put on the open list
    touched: np.ndarray  # (N,) int, distinct cells stepped on (rollouts) or expanded
    expansions: np.ndarray | None  # (N,) int, expansions summed over the query's searches
    kernel_reached: np.ndarray | None  # (N,) bool, waypoint planners: the kernel reached
    seconds: float


Planner = Callable[[np.ndarray, np.ndarray, np.ndarray], PlannerOutput]
# The per-query fields of a PlannerOutput (all but ``seconds``) and their types; those
# that may be None for a planner.
QUERY_FIELDS = {"success": bool, "length": np.float64, "final_cell": np.int64,
                "expanded": np.int64, "generated": np.int64, "touched": np.int64,
                "expansions": np.int64, "kernel_reached": bool}
OPTIONAL_FIELDS = ("expanded", "generated", "expansions", "kernel_reached")


def concatenate_outputs(outputs) -> PlannerOutput:
    """Outputs of one planner on consecutive batches as one, queries in order, seconds
    summed. A field is None in the result when it is None in every part."""
    outputs = list(outputs)
    fields = {}
    for name, kind in QUERY_FIELDS.items():
        parts = [getattr(o, name) for o in outputs]
        given = [p is not None for p in parts]
        if any(given) and not all(given):
            raise ValueError(f"PlannerOutput field {name!r} is None in some parts only")
        fields[name] = (np.concatenate([np.asarray(p, kind) for p in parts])
                        if all(given) else None)
    fields["final_cell"] = fields["final_cell"].reshape(-1, 2)
    return PlannerOutput(**fields, seconds=float(sum(o.seconds for o in outputs)))


def _search_planner(grids, starts, goals, **options) -> PlannerOutput:
    starts, goals = np.asarray(starts), np.asarray(goals)
    began = time.perf_counter()
    # Metrics need lengths and counts only: no path buffers or masks (2 MB a 512x512 query).
    result = astar.plan_batch(grids, starts, goals, max_path_len=0, return_masks=False,
                              **options)
    seconds = time.perf_counter() - began
    # A search either reaches the goal or never leaves the start.
    final_cell = np.where(result.success[:, None], goals, starts)
    # The cells a search touched are those it expanded (its path's included).
    return PlannerOutput(success=result.success, length=result.length, final_cell=final_cell,
                         expanded=result.expanded, generated=result.generated,
                         touched=result.expanded, expansions=result.expansions,
                         kernel_reached=None, seconds=seconds)


# The classic searches: options of wpn_jax.astar, one entry per planner name.
SEARCH_OPTIONS: dict[str, dict] = {
    "A*": {"weight": 1.0},
    "Dijkstra": {"weight": 0.0},
    **{f"WA*-{w:g}": {"weight": w} for w in (1.25, 1.5, 2.0, 3.0, 5.0, 10.0)},
    "GBFS": {"greedy": True},
}
# The classic front, in order of falling search: A*, weighted A* by weight, greedy
# best-first (weight -> infinity). Every learned planner is placed against it.
FRONT = ("A*", "WA*-1.25", "WA*-1.5", "WA*-2", "WA*-3", "WA*-5", "WA*-10", "GBFS")

PLANNERS: dict[str, Planner] = {
    name: functools.partial(_search_planner, **options)
    for name, options in SEARCH_OPTIONS.items()
}


def as_query_batch(grids, starts, goals) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(N, H, W) bool grids (a shared (H, W) map repeated), (N, 2) starts and goals."""
    starts, goals = np.asarray(starts), np.asarray(goals)
    grids = astar.check_grid(grids, 2 if np.ndim(grids) == 2 else 3)  # no NaN -> True
    if grids.ndim == 2:
        grids = np.broadcast_to(grids, (len(starts), *grids.shape))
    return grids, starts, goals


def distinct_cells(traces: np.ndarray, width: int) -> np.ndarray:
    """(N,) number of distinct cells in each (N, T, 2) trace of (row, col) cells."""
    flat = np.sort(traces[..., 0].astype(np.int64) * width + traces[..., 1], axis=1)
    return 1 + (np.diff(flat, axis=1) != 0).sum(axis=1)


def trace_output(traces, goals, seconds: float, touched=None) -> PlannerOutput:
    """The PlannerOutput of single-shot rollouts, traces (N, T + 1, 2) ending where each
    stopped: solved when the last cell is the goal. A rollout runs no graph search; it
    touched the distinct cells of its trace, or ``touched`` (N,) when given (a bag: every
    member's traces)."""
    traces = np.asarray(traces)
    final = traces[:, -1]
    success = np.all(final == np.asarray(goals), axis=1)
    if touched is None:  # any width above the largest column codes cells uniquely
        touched = distinct_cells(traces, int(traces[..., 1].max()) + 1)
    return PlannerOutput(success=success,
                         length=np.where(success, rollout.trace_lengths(traces), np.inf),
                         final_cell=final, expanded=None, generated=None, touched=touched,
                         expansions=None, kernel_reached=None, seconds=seconds)


def timed_rollout(make_policy, grids, starts, goals, max_steps: int) -> PlannerOutput:
    """A single-shot planner's output: ``make_policy() -> (step_fn, params, carry)`` (its
    compiled parts compiled ahead by the caller) timed, then one greedy rollout, compiled
    ahead and timed."""
    began = time.perf_counter()
    step_fn, params, carry = jax.block_until_ready(make_policy())
    seconds = time.perf_counter() - began
    rollout.precompile(step_fn, params, carry, grids, starts, goals, max_steps=max_steps)
    began = time.perf_counter()
    result = jax.block_until_ready(
        rollout.rollout(step_fn, params, carry, grids, starts, goals, max_steps=max_steps))
    return trace_output(result.trace, goals, seconds + time.perf_counter() - began)


def kernel_planner(model, cae=None, *, steps_per_side: float = 2.0) -> Planner:
    """A view kernel (``cae`` None) or map kernel rolled out once from start towards goal
    (the paper's single-shot "view" and "map" planners). The rollout stops at the goal,
    on the stuck rule or after ``steps_per_side * (H + W)`` steps."""

    def plan(grids, starts, goals) -> PlannerOutput:
        grids, starts, goals = as_query_batch(grids, starts, goals)
        n, h, w = grids.shape
        max_steps = max(1, int(steps_per_side * (h + w)))
        if cae is not None:
            precompile_encode(cae, n)
        return timed_rollout(lambda: kernel_policy(model, grids, cae=cae), grids, starts,
                             goals, max_steps)

    return plan


def _needs(kernels: dict, *names: str):
    missing = [n for n in names if n not in kernels]
    if missing:
        raise ValueError(f"the trained weights given have no {' or '.join(missing)} model "
                         f"(they hold: {', '.join(kernels) or 'none'})")
    return [kernels[n] for n in names]


def _view(kernels):
    from wpn_jax import wpn

    return wpn.view_kernel(*_needs(kernels, "view"))


def _map(kernels):
    from wpn_jax import wpn

    return wpn.map_kernel(*_needs(kernels, "map", "cae"))


def bag_kernel(kernels, models):
    """The kernels named in ``models`` ("view", "map"; a config's ``eval.bag_models``) of
    every weight set in ``kernels["bag"]`` (default: the evaluated config's own), set by
    set in that order; a set without one of them gives the others."""
    from wpn_jax import wpn

    builders = {"view": _view, "map": _map}
    models = tuple(models)
    if not models or not set(models) <= set(builders):
        raise ValueError(f"eval.bag_models must be some of 'view', 'map', got {models!r}")
    sets = kernels.get("bag") or [kernels]
    return wpn.bag([builders[m](found) for found in sets for m in models if m in found])


def waypoint_kernel(name: str, kernels: dict, options):
    """(global kernel, loop keywords of ``wpn.plan_batch``) of the waypoint planner
    ``name``: WPN the bag with ``wpn_max_it``, ``wpn_waypoint_every`` and
    ``wpn_legal_moves_only``; WPN-view / WPN-map one kernel with ``wpn_kernel_max_it`` and
    the paper's loop otherwise (also what the partial-map robots plan with); loops erased
    unless ``wpn_erase_loops`` is False."""
    if name == "WPN":
        loop = dict(max_it=options.wpn_max_it, waypoint_every=options.wpn_waypoint_every,
                    legal_moves_only=options.wpn_legal_moves_only,
                    erase_loops=options.wpn_erase_loops)
        return bag_kernel(kernels, options.bag_models), loop
    loop = dict(max_it=options.wpn_kernel_max_it, erase_loops=options.wpn_erase_loops)
    return {"WPN-view": _view, "WPN-map": _map}[name](kernels), loop


def _wpn(name, kernels, options):
    from wpn_jax import wpn

    kernel, loop = waypoint_kernel(name, kernels, options)
    return wpn.make_planner(kernel, **loop)


def _bagging(global_kernel, steps_per_side):
    from wpn_jax import wpn

    return wpn.make_bagging_planner(global_kernel, steps_per_side=steps_per_side)


# Learned planners: name -> factory(kernels, options) -> Planner. ``kernels`` holds the
# trained models of one config ({"cae", "view", "map"}, checkpoint.load_kernels) and, for
# the bags, "bag": a list of such dicts; ``options`` is the config's ``eval`` section.
LEARNED: dict[str, Callable[[dict, object], Planner]] = {
    "view": lambda k, o: kernel_planner(*_needs(k, "view"), steps_per_side=o.steps_per_side),
    "map": lambda k, o: kernel_planner(*_needs(k, "map", "cae"),
                                       steps_per_side=o.steps_per_side),
    "bagging": lambda k, o: _bagging(bag_kernel(k, o.bag_models), o.steps_per_side),
    "WPN": functools.partial(_wpn, "WPN"),
    "WPN-view": functools.partial(_wpn, "WPN-view"),
    "WPN-map": functools.partial(_wpn, "WPN-map"),
}


def get_planner(name: str, kernels: dict | None = None, options=None) -> Planner:
    """The planner registered as ``name``; learned ones are built from ``kernels`` (the
    models of ``checkpoint.load_kernels``) with ``options`` (a config's ``eval`` section;
    default: the shared defaults). An unknown name lists the known ones."""
    if name in PLANNERS:
        return PLANNERS[name]
    if name in LEARNED:
        if kernels is None:
            raise ValueError(f"planner {name!r} is learned: it needs trained weights")
        return LEARNED[name](kernels, options or default_options())
    raise ValueError(f"unknown planner {name!r}; known planners: "
                     f"{', '.join([*PLANNERS, *LEARNED])}")


def default_options():
    """The learned planners' options of the shared eval config (configs/_common.py)."""
    from wpn_jax.config import shared_eval_config

    return shared_eval_config()


# VIN (Tamar et al. 2016; wpn_jax.models.vin, trained by wpn_jax.vin_training).


def per_size_vin_weights(h: int, w: int) -> str | None:
    """The per-size VIN's weights for H x W maps: ``weights/vin<S>`` for S x S maps (the
    paper's), none for other maps."""
    return f"vin{h}" if h == w else None


def vin_planner(model=None, *, weights: str | None = None,
                steps_per_side: float = 2.0) -> Planner:
    """The VIN rolled out greedily once (a blocked move stays; the stuck rule; at most
    ``steps_per_side * (H + W)`` steps). ``model``: one trained VIN for every map size;
    else the exported weights ``weights/<weights>`` (``"vin64"``: the paper's VIN64), or
    by default ``weights/vin<S>`` for S x S maps (the paper's per-size VIN). Timed: the
    value iteration and the rollout, not the compilation or the loading."""
    from flax import nnx

    from wpn_jax.checkpoint import WEIGHTS_DIR
    from wpn_jax.models.vin import policy_maps, vin_policy
    from wpn_jax.vin_training import load_vin

    loaded = {}

    def model_for(h: int, w: int):
        if model is not None:
            return model
        name = weights or per_size_vin_weights(h, w)
        if name is None or not (WEIGHTS_DIR / name).is_dir():
            raise ValueError(f"no VIN weights for {h}x{w} maps ({WEIGHTS_DIR / str(name)}); "
                             "train them: python train.py --config vin<S> --export "
                             "weights/vin<S>")
        if name not in loaded:
            loaded[name] = load_vin(WEIGHTS_DIR / name)[0]
        return loaded[name]

    def plan(grids, starts, goals) -> PlannerOutput:
        grids, starts, goals = as_query_batch(grids, starts, goals)
        n, h, w = grids.shape
        rollout.check_cells("starts", starts, grids)
        rollout.check_cells("goals", goals, grids)
        vin = model_for(h, w)
        max_steps = max(1, int(steps_per_side * (h + w)))
        graphdef, state = nnx.split(vin)
        policy_maps.lower(graphdef, state, jax.ShapeDtypeStruct(grids.shape, bool),
                          jax.ShapeDtypeStruct((n, 2), np.int32)).compile()
        out = timed_rollout(lambda: vin_policy(vin, grids, starts, goals), grids, starts,
                            goals, max_steps)
        # Value iteration updates every cell of the map: that is what VIN touches.
        return dataclasses.replace(out, touched=np.full(n, h * w, np.int64))

    return plan


LEARNED["VIN"] = lambda k, o: vin_planner((k or {}).get("vin"),
                                          steps_per_side=o.steps_per_side)
# Learned planners that find their own weights, not a config's kernels: these in
# weights/<name>, and VIN (without a "vin" model given) per map size.
OWN_WEIGHTS_NAMES = {"VIN64": "vin64", "MPNet": "mpnet64"}
LEARNED["VIN64"] = lambda k, o: vin_planner(weights=OWN_WEIGHTS_NAMES["VIN64"],
                                            steps_per_side=o.steps_per_side)


# MPNet (Qureshi et al. 2019, adapted to grids; wpn_jax.models.mpnet, trained by
# wpn_jax.mpnet_training).


def mpnet_planner(weights: str = "mpnet64", *, loaded=None) -> Planner:
    """MPNet with the exported weights ``weights/<weights>`` (loaded on the first call) or
    ``loaded`` = (network, cae, config) of ``mpnet_training.load_mpnet``; its planning
    options are the weights' config's ``eval.mpnet``. MPNet runs no graph search; it
    touches the distinct cells it collision-checked. Timed: encoding and planning, not the
    compilation or the loading."""
    from wpn_jax.checkpoint import WEIGHTS_DIR
    from wpn_jax.models import mpnet
    from wpn_jax.mpnet_training import load_mpnet

    cache = {} if loaded is None else {"models": loaded}

    def plan(grids, starts, goals) -> PlannerOutput:
        grids, starts, goals = as_query_batch(grids, starts, goals)
        rollout.check_cells("starts", starts, grids)
        rollout.check_cells("goals", goals, grids)
        if "models" not in cache:
            if not (WEIGHTS_DIR / weights).is_dir():
                raise ValueError(f"no MPNet weights {WEIGHTS_DIR / weights}; train them: "
                                 "python train.py --config mpnet64 --export weights/mpnet64")
            cache["models"] = load_mpnet(WEIGHTS_DIR / weights)
        network, cae, config = cache["models"]
        result = mpnet.plan_batch(network, cae, grids, starts, goals,
                                  **config.eval.mpnet.to_dict())
        return PlannerOutput(success=result.success, length=result.length,
                             final_cell=result.final_cell, expanded=None, generated=None,
                             touched=result.searched, expansions=None, kernel_reached=None,
                             seconds=result.seconds)

    return plan


LEARNED["MPNet"] = lambda k, o: mpnet_planner(OWN_WEIGHTS_NAMES["MPNet"])
OWN_WEIGHTS = ("VIN", *OWN_WEIGHTS_NAMES)


def own_weights_name(name: str, shape) -> str | None:
    """The weights (``weights/<it>``) planner ``name`` of OWN_WEIGHTS loads for maps of
    ``shape`` when it is given no model (None: it has none for that shape)."""
    if name == "VIN":
        return per_size_vin_weights(*shape)
    return OWN_WEIGHTS_NAMES[name]
