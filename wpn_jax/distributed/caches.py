"""What a process (the driver or a worker) builds once per run: its query sets, trained
weights and planners, which planners have no weights, and JAX's compile cache on disk."""

from __future__ import annotations

import functools
import gc
import os
from pathlib import Path

import jax

from wpn_jax import benchmark, planners
from wpn_jax.distributed.specs import RunSpec, _eval_config

# Query sets built in this process (driver or worker), by (suite, eval JSON, quick, name):
# a worker builds only the sets its shards need, each once.
_SETS: dict[tuple[str, str, bool, str], benchmark.QuerySet] = {}
_SET_NAMES: dict[tuple[str, str, bool], list[str]] = {}


def suite_sets(suite: str, eval_json: str, quick: bool) -> dict[str, benchmark.QuerySet]:
    """The query sets of ``suite`` by name, in the suite's order."""
    names = _SET_NAMES.get((suite, eval_json, quick))
    if names is None:
        enable_compile_cache()
        sets = list(benchmark.query_sets(suite, _eval_config(eval_json), quick))
        for s in sets:
            _SETS[(suite, eval_json, quick, s.name)] = s
        names = _SET_NAMES[(suite, eval_json, quick)] = [s.name for s in sets]
    return {name: query_set(suite, name, eval_json, quick) for name in names}


def query_set(suite: str, name: str, eval_json: str, quick: bool) -> benchmark.QuerySet:
    """The set ``name`` of ``suite``, built once per process."""
    key = (suite, eval_json, quick, name)
    if key not in _SETS:
        enable_compile_cache()
        _SETS[key] = benchmark.query_set(suite, _eval_config(eval_json), name, quick)
    return _SETS[key]


@functools.lru_cache(maxsize=4)
def _kernels(weights: str | None, run_planners: tuple[str, ...], bag: tuple[str, ...]):
    return benchmark.load_weights(run_planners, Path(weights) if weights else None, bag)


def kernels(run: RunSpec) -> dict | None:
    """The trained models of the run's learned planners (benchmark.load_weights), loaded
    once per process."""
    return _kernels(run.weights, run.every_planner(), tuple(run.eval().bag))


@functools.lru_cache(maxsize=32)
def run_planner(name: str, run: RunSpec) -> planners.Planner:
    """Planner ``name`` of the run (its weights), built once per process."""
    return planners.get_planner(name, kernels(run) if name in planners.LEARNED else None,
                                run.eval())


@functools.lru_cache(maxsize=32)
def _partial_plan_fn(name: str, run: RunSpec):
    return benchmark.partial_plan_fn(name, kernels(run), run.eval())


@functools.lru_cache(maxsize=256)
def untrained(name: str, run: RunSpec, shape: tuple[int, int]) -> str | None:
    """benchmark.untrained for the run's weights: why ``name`` has no rows on maps of
    ``shape`` (None: it runs)."""
    learned = name in planners.LEARNED or name in benchmark.WPN_PLANNERS
    reason = benchmark.untrained(name, kernels(run) if learned else None, run.eval(), shape)
    if reason is not None and name not in planners.OWN_WEIGHTS:
        reason += f" (weights: {run.weights})"
    return reason


def release_programs() -> None:
    """Drop this process's planners and JAX's compiled programs in memory. Each compiled
    XLA program holds memory mappings of its own, and Linux gives a process 65,530 of
    them by default (``vm.max_map_count``): a process that evaluates run after run (the
    report's extra runs) ran out of them and crashed. A run's planners are its own
    (``run_planner`` is keyed by the run), so none is lost; JAX's disk cache serves the
    programs that are compiled again."""
    run_planner.cache_clear()
    _partial_plan_fn.cache_clear()
    jax.clear_caches()
    gc.collect()


def missing(run: RunSpec) -> list[dict]:
    """The (suite, set, planner) of the run that cannot run for want of trained weights,
    with the reason: ``suite``, ``maps``, ``planner``, ``reason``."""
    out = []
    for suite in run.suites:
        for query_set in suite_sets(suite, run.eval_config, run.quick).values():
            for name in run.suite_planners(suite):
                reason = untrained(name, run, query_set.grids.shape[-2:])
                if reason is not None:
                    out.append({"suite": suite, "maps": query_set.name, "planner": name,
                                "reason": reason})
    return out


def enable_compile_cache(directory: str | os.PathLike | None = None) -> None:
    """Keep JAX's compiled programs on disk (``directory``, default
    ``~/.cache/wpn_jax/jax``) unless a cache is set already (JAX_COMPILATION_CACHE_DIR).
    Why: every worker process builds the query sets it needs, and compiling the map
    generators is most of a small shard's time (benchmarks/README.md, "Figures from
    docstrings"); a worker then compiles what another worker, or an earlier run, compiled
    once. Every program is kept, however quickly it compiled, unless
    JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS says otherwise: JAX's default keeps only
    those that took a second or more, and most of a run's (each kernel's rollout per map
    shape, the generators) take less, so a second run compiled them all again."""
    if "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS" not in os.environ:
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    if jax.config.jax_compilation_cache_dir:
        return
    directory = Path(directory or Path.home() / ".cache" / "wpn_jax" / "jax")
    jax.config.update("jax_compilation_cache_dir", str(directory.expanduser()))
