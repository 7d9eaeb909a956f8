"""Planners of the LSTM kernels: single-shot rollouts (view, map, bagging) and the
waypoint planners (WPN, WPN-view, WPN-map), built from trained models.

``kernels`` is what ``checkpoint.load_kernels`` returns ({"cae", "view", "map"}) and, for
the bags, ``"bag"``: a list of such dicts, one per weight set of the config's
``eval.bag`` (:func:`load_bag`); ``options`` is a config's ``eval`` section.
"""

from __future__ import annotations

import time

import jax

from wpn_jax import checkpoint, rollout, wpn
from wpn_jax.errors import MissingWeightsError
from wpn_jax.models import kernel_policy
from wpn_jax.models.cae import precompile_encode
from wpn_jax.outputs import Planner, PlannerOutput, trace_output
from wpn_jax.planners.search import as_query_batch
from wpn_jax.wpn import LoopOptions


def timed_trace(make_policy, grids, starts, goals, max_steps: int):
    """(traces (N, T + 1, 2), seconds) of one greedy rollout of ``make_policy() ->
    (step_fn, params, carry)`` (its compiled parts compiled ahead by the caller): the
    policy's making and the rollout timed, the rollout compiled ahead."""
    began = time.perf_counter()
    step_fn, params, carry = jax.block_until_ready(make_policy())
    seconds = time.perf_counter() - began
    rollout.precompile(step_fn, params, carry, grids, starts, goals, max_steps=max_steps)
    began = time.perf_counter()
    result = jax.block_until_ready(
        rollout.rollout(step_fn, params, carry, grids, starts, goals, max_steps=max_steps))
    return result.trace, seconds + time.perf_counter() - began


def timed_rollout(make_policy, grids, starts, goals, max_steps: int) -> PlannerOutput:
    """A single-shot planner's output: :func:`timed_trace`'s rollout as the path."""
    trace, seconds = timed_trace(make_policy, grids, starts, goals, max_steps)
    return trace_output(trace, goals, seconds)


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
        raise MissingWeightsError(f"the trained weights given have no {' or '.join(missing)} "
                                  f"model (they hold: {', '.join(kernels) or 'none'})")
    return [kernels[n] for n in names]


def _view(kernels):
    return wpn.view_kernel(*_needs(kernels, "view"))


def _map(kernels):
    return wpn.map_kernel(*_needs(kernels, "map", "cae"))


def load_bag(names) -> list[dict]:
    """The models of each shipped weight set ``weights/<name>`` of ``names`` (a config's
    ``eval.bag``), in order; MissingWeightsError naming those that are missing."""
    directories = [checkpoint.WEIGHTS_DIR / name for name in names]
    missing = [str(d) for d in directories if not d.is_dir()]
    if missing:
        raise MissingWeightsError(f"the bag (eval.bag) needs {', '.join(missing)}; train "
                                  "them (python train.py --config NAME --export "
                                  "weights/NAME) or name others in --config.eval.bag")
    return [checkpoint.load_kernels(d)[0] for d in directories]


def config_bag(kernels: dict, options) -> list[dict]:
    """The weight sets a config's bag holds: ``kernels["bag"]`` when given (loaded once
    by the caller), else those named in ``options.bag`` (:func:`load_bag`), or the
    evaluated config's own ``kernels`` when ``options.bag`` is empty."""
    if kernels.get("bag"):
        return kernels["bag"]
    return load_bag(options.bag) if tuple(options.bag) else [kernels]


def bag_kernel(kernels, models):
    """The kernels named in ``models`` ("view", "map"; a config's ``eval.bag_models``) of
    every weight set in ``kernels["bag"]`` (default: ``kernels`` itself), set by set in
    that order; a set without one of them gives the others."""
    builders = {"view": _view, "map": _map}
    models = tuple(models)
    if not models or not set(models) <= set(builders):
        raise ValueError(f"eval.bag_models must be some of 'view', 'map', got {models!r}")
    sets = kernels.get("bag") or [kernels]
    members = [builders[m](found) for found in sets for m in models if m in found]
    if not members:
        raise MissingWeightsError(f"the bag has no {' or '.join(models)} kernel (eval."
                                  f"bag_models) in its {len(sets)} weight set(s)")
    return wpn.bag(members)


def waypoint_kernel(name: str, kernels: dict, options) -> tuple[wpn.GlobalKernel, LoopOptions]:
    """(global kernel, loop options) of the waypoint planner ``name`` as the config's
    ``eval`` section ``options`` sets them: WPN and WPN-confident the config's bag
    (:func:`config_bag`, ``bag_models`` of each set), WPN-view / WPN-map one kernel;
    :meth:`wpn.LoopOptions.from_config` gives the loop."""
    loop = LoopOptions.from_config(options, name)
    if name in ("WPN", "WPN-confident"):
        return bag_kernel({"bag": config_bag(kernels, options)}, options.bag_models), loop
    return {"WPN-view": _view, "WPN-map": _map}[name](kernels), loop


def _wpn(name, kernels, options):
    return wpn.make_planner(*waypoint_kernel(name, kernels, options))


def _bagging(kernels, options):
    kernel = bag_kernel({"bag": config_bag(kernels, options)}, options.bag_models)
    return wpn.make_bagging_planner(kernel, steps_per_side=options.steps_per_side)
