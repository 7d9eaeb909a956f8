"""A benchmark run split into shards, computed here or on a Dask cluster, and gathered.

A shard is (suite, query set, planner, query range). :func:`compute_shard`
(:mod:`.shards`) computes one from its small, picklable :class:`ShardSpec`
(:mod:`.specs`) alone: it rebuilds the query set from the run's eval config (generated
from the seed, or read from the bundled data) and the planner from the registry and the
weights directory (:mod:`.caches`: once per process), so nothing big travels. It returns
per-query arrays; rows are summarised from the gathered arrays (:mod:`.gather`), so they
are the same (timings aside) whether the shards ran in this process or on any number of
workers.

Every query set is cut into equal chunks (the last one padded for the JAX planners), so
a worker compiles each learned planner once per set shape. Finished shards can be kept
in a :class:`ShardStore` (:mod:`.store`) and reloaded by a resumed run. Dask reschedules
the shard of a worker that died; results are keyed by shard id, so a shard computed
twice still counts once (:mod:`.scheduler`). Every process keeps JAX's compiled programs
on disk (:func:`enable_compile_cache`), so workers do not each pay for compiling the map
generators and planners again; the waypoint loops cannot be kept there (host
callbacks), so :class:`ShardQueue` hands a worker more shards of the programs it has
already built. :mod:`.figures` draws a run's figures; :mod:`.report_runs` makes the
report's extra runs.
"""

from wpn_jax.distributed.caches import (
    enable_compile_cache,
    kernels,
    missing,
    query_set,
    release_programs,
    run_planner,
    suite_sets,
    untrained,
)
from wpn_jax.distributed.figures import (
    Drawing,
    figure_run,
    save_figures,
)
from wpn_jax.distributed.gather import (
    gather_rows,
)
from wpn_jax.distributed.report_runs import (
    FAITHFUL,
    faithful_runs,
    front_runs,
    latency,
    loop_label,
    replicate_runs,
    research_runs,
)
from wpn_jax.distributed.scheduler import (
    CONNECT_TIMEOUT_S,
    IN_FLIGHT_PER_THREAD,
    ShardQueue,
    connect,
    evaluate,
)
from wpn_jax.distributed.shards import (
    compute_shard,
    plan_shards,
)
from wpn_jax.distributed.specs import (
    DEFAULT_SHARD_SIZE,
    DistributedError,
    RunSpec,
    ShardSpec,
)
from wpn_jax.distributed.store import (
    RUN_FILE,
    ShardStore,
)
from wpn_jax.distributed.tasks import (
    check_complete,
    missing_shards,
    parse_task,
    run_task,
    task_shards,
)

__all__ = [
    "CONNECT_TIMEOUT_S", "DEFAULT_SHARD_SIZE", "DistributedError", "Drawing",
    "IN_FLIGHT_PER_THREAD", "RUN_FILE", "RunSpec", "ShardQueue", "ShardSpec", "ShardStore",
    "compute_shard", "connect", "enable_compile_cache", "evaluate", "figure_run", "FAITHFUL",
    "faithful_runs", "front_runs",
    "gather_rows", "kernels", "latency", "loop_label", "missing", "plan_shards", "query_set",
    "release_programs",
    "replicate_runs", "research_runs", "run_planner", "check_complete", "missing_shards",
    "parse_task",
    "run_task", "task_shards", "save_figures", "suite_sets", "untrained"
]
