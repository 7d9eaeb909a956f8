"""A benchmark run split into shards, computed here or on a Dask cluster, and gathered.

A shard is (suite, query set, planner, query range). :func:`compute_shard` computes one
from its small, picklable :class:`ShardSpec` alone: it rebuilds the query set from the
run's eval config (generated from the seed, or read from the bundled data) and the
planner from the registry and the weights directory, so nothing big travels. It returns
per-query arrays; rows are summarised from the gathered arrays, so they are the same
(timings aside) whether the shards ran in this process or on any number of workers.

Every query set is cut into equal chunks (the last one padded for the JAX planners), so
a worker compiles each learned planner once per set shape. Finished shards can be kept
in a :class:`ShardStore` (one JSON file each, written atomically) and reloaded by a
resumed run. Dask reschedules the shard of a worker that died; results are keyed by
shard id, so a shard computed twice still counts once. Every process keeps JAX's
compiled programs on disk (:func:`enable_compile_cache`), so workers do not each pay
for compiling the map generators and planners again; the waypoint loops cannot be kept
there (host callbacks), so :class:`ShardQueue` hands a worker more shards of the programs
it has already built.
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import json
import logging
import math
import os
import sys
import urllib.parse
from collections.abc import Callable, Iterable
from pathlib import Path

import ml_collections
import numpy as np
from tqdm import tqdm

from wpn_jax import benchmark, planners
from wpn_jax.atomic import write_text_atomic
from wpn_jax.errors import WpnError

DEFAULT_SHARD_SIZE = 250
CONNECT_TIMEOUT_S = 5
RUN_FILE = "run.json"
# (planner, grids shape) this process has planned before: its later shards are "warm".
# The first run of a compiled program on XLA's CPU backend costs about half a compile
# more (measured on jax 0.10.2, whether or not it was compiled ahead), so a set's time
# per query comes from its warm shards where it has some.
_PLANNED_SHAPES: set = set()


class DistributedError(WpnError, RuntimeError):
    """A scheduler that does not answer, a shard store of another run, a lost shard."""


@dataclasses.dataclass(frozen=True)
class RunSpec:
    """Everything the shards of a run depend on. ``eval_config`` is the config's ``eval``
    section as sorted JSON (hashable, picklable, and the same text on every worker);
    ``weights`` an absolute directory, or None when no planner is learned."""

    config: str
    eval_config: str
    planners: tuple[str, ...]
    suites: tuple[str, ...]
    quick: bool
    weights: str | None
    shard_size: int

    @classmethod
    def make(cls, config: ml_collections.ConfigDict, planner_names: Iterable[str],
             suites: Iterable[str], *, quick: bool = False, weights: Path | None = None,
             shard_size: int | None = None) -> RunSpec:
        """The run of ``planner_names`` on ``suites`` with the experiment ``config``;
        ``shard_size`` defaults to ``config.eval.shard_size`` if set, else 250."""
        names, suites = tuple(planner_names), tuple(suites)
        size = shard_size if shard_size is not None else config.eval.get("shard_size", None)
        size = DEFAULT_SHARD_SIZE if size is None else size
        if isinstance(size, bool) or not isinstance(size, int) or size < 1:
            raise DistributedError(f"shard size must be a positive integer, got {size!r}")
        every = {n for suite in suites
                 for n in benchmark.suite_planners(suite, config.eval, names, quick)}
        learned = bool(every & (set(planners.LEARNED) | set(benchmark.WPN_PLANNERS)))
        return cls(config=config.name,
                   eval_config=json.dumps(config.eval.to_dict(), sort_keys=True),
                   planners=names, suites=suites, quick=bool(quick),
                   weights=str(Path(weights).resolve()) if learned and weights else None,
                   shard_size=size)

    def eval(self) -> ml_collections.ConfigDict:
        """The eval config (tuples come back as lists; nothing here minds)."""
        return _eval_config(self.eval_config)

    def suite_planners(self, suite: str) -> tuple[str, ...]:
        """The planners this run gives rows of on ``suite`` (benchmark.suite_planners)."""
        return benchmark.suite_planners(suite, self.eval(), self.planners, self.quick)

    def every_planner(self) -> tuple[str, ...]:
        """The planners of every suite of the run, in order, once each."""
        return tuple(dict.fromkeys(n for suite in self.suites
                                   for n in self.suite_planners(suite)))

    def as_dict(self) -> dict:
        """The run as plain JSON data (the eval config nested, to name differing fields)."""
        fields = dataclasses.asdict(self)
        fields["eval_config"] = json.loads(self.eval_config)
        fields["planners"], fields["suites"] = list(self.planners), list(self.suites)
        return fields


@dataclasses.dataclass(frozen=True)
class ShardSpec:
    """Queries ``start:stop`` of set ``maps`` of ``suite``, planned by ``planner``; the
    planner sees ``padded`` queries (the rest repeat the last one) so that every shard of
    a set has one shape."""

    run: RunSpec
    suite: str
    maps: str
    planner: str
    start: int
    stop: int
    padded: int

    @property
    def shard_id(self) -> str:
        return f"{self.suite}/{self.maps}/{self.planner}/{self.start}-{self.stop}"

    @property
    def file_name(self) -> str:
        # Planner names hold '*' ("A*", "WA*-2"): quote every part for a plain file name.
        parts = (self.suite, self.maps, self.planner, f"{self.start}-{self.stop}")
        return "_".join(urllib.parse.quote(p, safe="-.") for p in parts) + ".json"

    def as_dict(self) -> dict:
        """The shard's own fields (its run is stored once per store)."""
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)
                if f.name != "run"}


@functools.lru_cache(maxsize=8)
def _eval_config(eval_json: str) -> ml_collections.ConfigDict:
    return ml_collections.ConfigDict(json.loads(eval_json))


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


def clear_caches() -> None:
    """Forget the query sets, weights and planners built in this process (for timings
    that start cold; JAX's compiled programs stay)."""
    _SETS.clear()
    _SET_NAMES.clear()
    _kernels.cache_clear()
    run_planner.cache_clear()
    _partial_plan_fn.cache_clear()
    untrained.cache_clear()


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


def plan_shards(run: RunSpec) -> list[ShardSpec]:
    """Every shard of ``run``, in row order: per suite and set, A* first where the set
    has no optimal lengths (its lengths are the optimum), then the run's planners."""
    specs = []
    for suite in run.suites:
        for query_set in suite_sets(suite, run.eval_config, run.quick).values():
            shape = query_set.grids.shape[-2:]
            names = [n for n in run.suite_planners(suite) if untrained(n, run, shape) is None]
            if query_set.optimal_length is None and "A*" not in names:
                names.insert(0, "A*")
            n = query_set.num_queries
            # Equal chunks (at most shard_size): the least padding for one shape per set.
            most = (min(run.shard_size, run.eval().partial_shard_size) if suite == "partial"
                    else run.shard_size)
            count = math.ceil(n / most)
            size = math.ceil(n / count)
            for name in names:
                for start in range(0, n, size):
                    stop = min(n, start + size)
                    # Only the JAX planners compile per shape; padding a search is waste.
                    jax_planner = name in planners.LEARNED or name in benchmark.WPN_PLANNERS
                    padded = size if jax_planner else stop - start
                    specs.append(ShardSpec(run, suite, query_set.name, name, start, stop,
                                           padded))
    return specs


def enable_compile_cache(directory: str | os.PathLike | None = None) -> None:
    """Keep JAX's compiled programs on disk (``directory``, default
    ``~/.cache/wpn_jax/jax``) unless a cache is set already (JAX_COMPILATION_CACHE_DIR).
    Why: every worker process builds the query sets it needs, and compiling the map
    generators is most of a small shard's time (27 s -> 4 s for the smoke sets, measured);
    a worker then compiles what another worker, or an earlier run, compiled once."""
    import jax

    if jax.config.jax_compilation_cache_dir:
        return
    directory = Path(directory or Path.home() / ".cache" / "wpn_jax" / "jax")
    jax.config.update("jax_compilation_cache_dir", str(directory.expanduser()))


def compute_shard(spec: ShardSpec, fault_marker: str | None = None) -> dict:
    """The shard's per-query results: the fields of ``planners.QUERY_FIELDS`` (lists,
    JSON-ready; None where the planner has none) and ``seconds`` (its share of the
    planner's wall time). ``fault_marker`` is for tests: if that file does not exist
    yet, create it and kill this process (a worker dying mid-shard)."""
    if fault_marker is not None:
        try:  # O_EXCL: of workers racing here, one dies
            os.close(os.open(fault_marker, os.O_CREAT | os.O_EXCL | os.O_WRONLY))
            os._exit(17)
        except FileExistsError:
            pass
    enable_compile_cache()
    queries = query_set(spec.suite, spec.maps, spec.run.eval_config, spec.run.quick)
    rows = np.arange(spec.start, spec.stop)
    rows = np.concatenate([rows, np.full(spec.padded - len(rows), spec.stop - 1)])
    grids = queries.grids if queries.grids.ndim == 2 else queries.grids[rows]
    starts, goals = queries.starts[rows], queries.goals[rows]
    if spec.suite == "partial" and spec.planner != "A*":  # A*: on the full map, the optimum
        out = benchmark.plan_partial(_partial_plan_fn(spec.planner, spec.run), grids, starts,
                                     goals, spec.run.eval())
    else:
        out = run_planner(spec.planner, spec.run)(grids, starts, goals)
    n = spec.stop - spec.start
    # Per-query lists (JSON-ready), None for a field the planner does not have.
    result = {field: None if getattr(out, field) is None
              else np.asarray(getattr(out, field))[:n].astype(kind).tolist()
              for field, kind in planners.QUERY_FIELDS.items()}
    result["shard"] = spec.shard_id
    result["seconds"] = float(out.seconds) * n / spec.padded  # padding is not the set's
    shape = (spec.suite == "partial", spec.planner, np.shape(grids), np.shape(starts))
    result["warm"] = shape in _PLANNED_SHAPES
    _PLANNED_SHAPES.add(shape)
    return result


class ShardStore:
    """Finished shards of one run in ``directory``: ``run.json`` (the :class:`RunSpec`)
    and one JSON file per shard (its spec and results; floats round-trip exactly)."""

    def __init__(self, directory: Path, run: RunSpec, *, resume: bool):
        """Open ``directory`` for ``run``. ``resume``: keep its shards, refusing a store of
        another run (naming the fields that differ); otherwise its old shards are
        removed, so that a new run never mixes in another's."""
        self.directory = Path(directory)
        self.run = run
        self.removed = 0
        path = self.directory / RUN_FILE
        if path.exists() and resume:
            try:
                saved = json.loads(path.read_text())
            except (OSError, ValueError) as err:
                raise DistributedError(f"{path}: unreadable ({err}); remove "
                                       f"{self.directory} to start over") from None
            diff = _differences(saved, run.as_dict())
            if diff:
                raise DistributedError(f"--resume: {self.directory} holds shards of another "
                                       f"run; differing fields: {'; '.join(diff)} (rerun "
                                       "without --resume to start over)")
        elif resume and any(self.directory.glob("*_*.json")):
            raise DistributedError(f"--resume: {self.directory} holds shards but no "
                                   f"{RUN_FILE} to say of which run; remove it to start over")
        elif self.directory.exists():
            for old in [*self.directory.glob("*.json"), *self.directory.glob("*.tmp")]:
                self.removed += old.suffix == ".json" and old.name != RUN_FILE
                old.unlink()
        self.directory.mkdir(parents=True, exist_ok=True)
        write_text_atomic(path, json.dumps(run.as_dict(), indent=1, sort_keys=True) + "\n")

    def load(self, spec: ShardSpec) -> dict | None:
        """The stored result of ``spec``, or None if it is not finished."""
        path = self.directory / spec.file_name
        if not path.exists():
            return None
        try:
            stored = json.loads(path.read_text())
        except (OSError, ValueError) as err:
            raise DistributedError(f"{path}: unreadable ({err})") from None
        if stored.get("spec") != spec.as_dict():
            raise DistributedError(f"{path}: holds shard {stored.get('spec')}, expected "
                                   f"{spec.as_dict()}")
        return stored["result"]

    def save(self, spec: ShardSpec, result: dict) -> None:
        write_text_atomic(self.directory / spec.file_name,
                          json.dumps({"spec": spec.as_dict(), "result": result}) + "\n")


def _flatten(tree, prefix: str = "") -> dict:
    out = {}
    for key, value in tree.items():
        if isinstance(value, dict):
            out.update(_flatten(value, f"{prefix}{key}."))
        else:
            out[f"{prefix}{key}"] = value
    return out


def _differences(saved: dict, now: dict) -> list[str]:
    old, new = _flatten(saved), _flatten(now)
    return [f"{k}: {old.get(k)!r} in the shards, {new.get(k)!r} now"
            for k in sorted(set(old) | set(new)) if old.get(k) != new.get(k)]


@dataclasses.dataclass(frozen=True)
class Evaluation:
    """A finished run: its rows, which shards were computed or loaded from a store, the
    planners left out for want of trained weights (:func:`missing`), and the per-query
    outcomes of the per-set rows (for paired comparisons)."""

    rows: list[dict]
    computed: list[str]
    loaded: list[str]
    missing: list[dict] = dataclasses.field(default_factory=list)
    outcomes: list = dataclasses.field(default_factory=list)  # benchmark.Outcome per row


def evaluate(run: RunSpec, *, client=None, store: ShardStore | None = None,
             progress: bool = True, fault_marker: str | None = None,
             figures_dir: Path | None = None) -> Evaluation:
    """Every shard of ``run`` (from ``store`` where finished; else computed in this process,
    or on the Dask ``client``'s workers), gathered into one row per (suite, set, planner),
    and a figure per set in ``figures_dir`` when given."""
    specs = plan_shards(run)
    results, loaded = {}, []
    if store is not None:
        for spec in specs:
            stored = store.load(spec)
            if stored is not None:
                results[spec.shard_id] = stored
                loaded.append(spec.shard_id)
    todo = [spec for spec in specs if spec.shard_id not in results]

    def finished(spec: ShardSpec, result: dict) -> None:
        if result["shard"] != spec.shard_id:
            raise DistributedError(f"shard {spec.shard_id} came back as {result['shard']}")
        if store is not None:
            store.save(spec, result)
        results[spec.shard_id] = result  # by id: a shard computed twice counts once

    owners = {}
    with tqdm(total=len(specs), initial=len(loaded), desc="shards", unit="shard",
              disable=not progress) as bar:
        if client is None:
            for spec in todo:
                bar.set_postfix_str(f"{spec.suite} {spec.maps} {spec.planner}")
                finished(spec, compute_shard(spec, fault_marker))
                bar.update()
        else:
            owners = _run_on_client(client, todo, fault_marker, finished, bar)
    computed = [spec.shard_id for spec in todo]
    rows, outcomes = gather_rows(run, specs, results, figures_dir, client, owners)
    return Evaluation(rows, computed, loaded, missing(run), outcomes)


class ShardQueue:
    """The shards left to hand out, by program: a (suite, set, planner) group shares one
    compiled program, and on a worker the first shard of a group pays for compiling or
    loading it (the waypoint loops, whose A* is a host callback, never reach JAX's disk
    cache: every process compiles them, ~4-8 s a shape). So a worker gets more of the
    groups it has started, then the next group nobody has, then half of the group with
    the most shards left: each program is built on as few workers as keep all of them
    busy. A "worker" here is any hashable name: ``_run_on_client`` uses one per worker
    thread, so that two threads of a process do not both compile one program at once."""

    def __init__(self, specs: Iterable[ShardSpec]):
        self.groups: dict[tuple[str, str, str], list[ShardSpec]] = {}
        for spec in specs:
            self.groups.setdefault((spec.suite, spec.maps, spec.planner), []).append(spec)
        self.started: dict[str, list[tuple[str, str, str]]] = {}  # worker -> its groups
        self.owners: dict[tuple[str, str, str], set[str]] = {}

    def __len__(self) -> int:
        return sum(len(g) for g in self.groups.values())

    def next_for(self, worker: str) -> ShardSpec | None:
        """The shard ``worker`` should compute next (None: none left)."""
        left = [key for key, specs in self.groups.items() if specs]
        if not left:
            return None
        mine = [key for key in self.started.get(worker, ()) if self.groups[key]]
        fresh = [key for key in left if key not in self.owners]
        if mine or fresh:
            key, end = (mine[-1] if mine else fresh[0]), 0
        else:  # share the group with the most shards per worker on it, from its end (its
            # first owner goes on from the front)
            key, end = max(left, key=lambda k: len(self.groups[k]) / len(self.owners[k])), -1
        self._own(worker, key)
        return self.groups[key].pop(end)

    def _own(self, worker: str, key) -> None:
        if worker not in self.owners.setdefault(key, set()):
            self.owners[key].add(worker)
            self.started.setdefault(worker, []).append(key)


# Shards handed to a worker ahead of the one it computes: it never waits on the driver.
IN_FLIGHT_PER_THREAD = 2


def _run_on_client(client, todo: list[ShardSpec], fault_marker, finished: Callable,
                   bar) -> dict:
    """Compute ``todo`` on the client's workers, handing each worker shards from
    :class:`ShardQueue` as it finishes others; the workers each (suite, set, planner) was
    handed to."""
    from distributed import as_completed

    queue = ShardQueue(todo)  # its workers: (worker address, thread number)
    running = as_completed()
    in_flight: dict = {}  # future -> (its shard, the worker thread it was handed to)

    def submit(thread: tuple[str, int]) -> None:
        spec, worker = queue.next_for(thread), thread[0]
        # pure=False: every run computes afresh. retries: a shard that raised (say, a
        # worker out of memory) runs again. allow_other_workers: if that worker dies, Dask
        # reschedules its shards on another.
        future = client.submit(compute_shard, spec, fault_marker, key=f"shard-{spec.shard_id}",
                               pure=False, retries=2, workers=[worker] if worker else None,
                               allow_other_workers=True)
        in_flight[future] = spec, thread
        running.add(future)

    def feed() -> None:
        workers = client.scheduler_info().get("workers", {})
        if not workers:  # none yet (SLURM jobs queued, say): Dask places them as they come
            while len(queue):
                submit(("", 0))
            return
        # A worker runs its tasks in the order they came: hand its threads one shard each
        # in turn, so that its threads start on different programs.
        threads = [(w, t) for w, info in workers.items() for t in range(info.get("nthreads", 1))]
        for _ in range(IN_FLIGHT_PER_THREAD):
            for thread in threads:
                held = [t for _, t in in_flight.values()].count(thread)
                if held < IN_FLIGHT_PER_THREAD and len(queue):
                    submit(thread)

    feed()
    for future in running:
        spec, _ = in_flight.pop(future)
        try:
            result = future.result()
        except WpnError:
            raise
        except Exception as err:  # noqa: BLE001 (say which shard, keep what finished)
            # KilledWorker (it took down more workers than Dask allows), an unpicklable
            # error...: the shards finished so far are stored; --resume continues.
            raise DistributedError(f"shard {spec.shard_id} failed on the cluster "
                                   f"({type(err).__name__}: {err})") from None
        finished(spec, result)
        bar.set_postfix_str(f"{spec.suite} {spec.maps} {spec.planner}")
        bar.update()
        feed()
    return {key: {worker for worker, _ in threads} for key, threads in queue.owners.items()}


def gather_rows(run: RunSpec, specs: list[ShardSpec], results: dict,
                figures_dir: Path | None = None, client=None,
                owners: dict | None = None) -> tuple[list[dict], list[benchmark.Outcome]]:
    """One row per (suite, set, planner of the suite that has its weights) from the
    shards' per-query results, and the per-query outcomes behind them; the A* shards give
    the optimum of sets without one; the suites of ``benchmark.POOLED_SUITES`` also get a
    row per planner of all their sets together. Checks that every query of every set was
    computed exactly once. With ``figures_dir``, the figures of every set
    (:func:`save_figures`; ``client`` and ``owners``: where the shards ran, to compute
    the figures' runs there)."""
    groups: dict[tuple[str, str, str], list[ShardSpec]] = {}
    for spec in specs:
        groups.setdefault((spec.suite, spec.maps, spec.planner), []).append(spec)
    rows, outcomes, drawings = [], [], []
    for suite in run.suites:
        of_suite = []
        for query_set in suite_sets(suite, run.eval_config, run.quick).values():
            names = list(dict.fromkeys(s.planner for s in specs
                                       if (s.suite, s.maps) == (suite, query_set.name)))
            outputs = {name: _concatenate(query_set, groups[(suite, query_set.name, name)],
                                          results) for name in names}
            optimal = (query_set.optimal_length if query_set.optimal_length is not None
                       else outputs["A*"].length)
            mine = [benchmark.Outcome.of(query_set, name, outputs[name], optimal)
                    for name in run.suite_planners(suite) if name in outputs]
            of_suite += mine
            set_rows = [benchmark.outcome_row(o) for o in mine]
            rows += set_rows
            batches = {name: max(s.padded for s in groups[(suite, query_set.name, name)])
                       for name in names}
            drawings.append(Drawing(query_set, set_rows, optimal, batches))
        outcomes += of_suite
        if suite in benchmark.POOLED_SUITES:
            rows += [benchmark.outcome_row(o) for o in benchmark.pooled_outcomes(of_suite)]
    if figures_dir is not None:
        save_figures(run, drawings, Path(figures_dir), client, owners)
    return rows, outcomes


@dataclasses.dataclass(frozen=True)
class Drawing:
    """What a set's figures show: its rows, its optimal lengths and each planner's shard
    batch size (the figures' runs reuse those compiled programs)."""

    query_set: benchmark.QuerySet
    rows: list[dict]
    optimal: np.ndarray
    batches: dict[str, int]

    def drawn_planner(self) -> str | None:
        """The planner whose run is drawn beside the searches: the first waypoint planner
        of the rows (on partial maps, else A*+frontier); None when there is none."""
        names = [r["planner"] for r in self.rows]
        planner = next((n for n in benchmark.WPN_PLANNERS if n in names), None)
        if self.query_set.suite == "partial" and planner is None and "A*+frontier" in names:
            planner = "A*+frontier"
        return planner


def figure_run(run: RunSpec, suite: str, maps: str, planner: str, i: int, batch: int):
    """The run a set's figure draws: waypoint ``planner`` (or, on partial maps, that
    robot) on query ``i``, ``batch`` copies: the shape of its shards, so that the program
    they compiled serves (the waypoint loops are compiled per process)."""
    enable_compile_cache()
    queries = query_set(suite, maps, run.eval_config, run.quick)
    if suite == "partial":
        return benchmark.partial_figure_run(queries, i, _partial_plan_fn(planner, run),
                                            run.eval(), batch)
    kernel, loop = planners.waypoint_kernel(planner, kernels(run), run.eval())
    return benchmark.waypoint_figure_run(queries, i, kernel, loop, batch)


def save_figures(run: RunSpec, drawings: list[Drawing], figures_dir: Path, client=None,
                 owners: dict | None = None) -> None:
    """Per set, ``<suite>-<set>.png``: the first waypoint planner of the run that has
    weights beside the search planners on the set's longest query (the paper's Figure 1;
    on partial maps, that robot frame by frame, or A*+frontier's); and
    ``pareto-<suite>-<set>.png``: search % against path excess % of every planner (the
    Pareto view). The drawn runs are computed on the Dask ``client``'s workers when given,
    each on a worker that ran the planner's shards of the set (``owners``: (suite, set,
    planner) -> workers), all at once, else in this process."""
    figures_dir.mkdir(parents=True, exist_ok=True)
    owners = owners or {}
    jobs = []  # (drawing, its query, drawn planner, its figure_run or the future of it)
    for d in drawings:
        i = benchmark.longest_solvable(d.query_set, d.optimal)
        planner = None if i is None else d.drawn_planner()
        found = None
        if planner is not None:
            args = (run, d.query_set.suite, d.query_set.name, planner, i, d.batches[planner])
            if client is None:
                found = figure_run(*args)
            else:  # "" owns the shards handed out before any worker was known
                where = sorted(w for w in owners.get(args[1:4], ()) if w)
                found = client.submit(figure_run, *args, pure=False, retries=2,
                                      workers=where or None, allow_other_workers=True)
        jobs.append((d, i, planner, found))
    for d, i, planner, found in jobs:
        query_set, stem = d.query_set, f"{d.query_set.suite}-{d.query_set.name}"
        if client is not None and found is not None:
            found = found.result()
        if query_set.suite != "partial" and i is not None:
            benchmark.save_query_figure(query_set, i, [r["planner"] for r in d.rows],
                                        figures_dir / f"{stem}.png",
                                        None if found is None else (planner, found))
        elif found is not None:
            benchmark.save_partial_figure(query_set, i, planner, found, run.eval(),
                                          figures_dir / f"{stem}.png")
        benchmark.save_tradeoff_figure(d.rows, figures_dir / f"pareto-{stem}.png",
                                       f"{query_set.suite} {query_set.name}: search against "
                                       "path excess")


def _concatenate(query_set, specs: list[ShardSpec], results: dict) -> planners.PlannerOutput:
    specs = sorted(specs, key=lambda s: s.start)
    covered = [(s.start, s.stop) for s in specs]
    expected = list(zip([0] + [b for _, b in covered[:-1]], [b for _, b in covered],
                        strict=True))
    if covered != expected or covered[-1][1] != query_set.num_queries:
        raise DistributedError(f"shards of {specs[0].suite} {specs[0].maps} "
                               f"{specs[0].planner} do not cover its "
                               f"{query_set.num_queries} queries once: {covered}")
    missing = [s.shard_id for s in specs if s.shard_id not in results]
    if missing:
        raise DistributedError(f"shards never finished: {', '.join(missing)}")
    parts = [results[s.shard_id] for s in specs]
    output = planners.concatenate_outputs(
        planners.PlannerOutput(**{f: p[f] for f in planners.QUERY_FIELDS}, seconds=0.0)
        for p in parts)
    return dataclasses.replace(output, seconds=_set_seconds(specs, parts))


def _set_seconds(specs, parts) -> float:
    """The set's planning time: its warm shards' time per query (``_PLANNED_SHAPES``)
    times its queries when it has warm shards, else all its shards' time."""
    warm = [(s, p) for s, p in zip(specs, parts, strict=True) if p.get("warm")]
    if not warm:
        return sum(p["seconds"] for p in parts)
    queries = sum(s.stop - s.start for s in specs)
    return sum(p["seconds"] for _, p in warm) * queries / sum(s.stop - s.start
                                                              for s, _ in warm)


@contextlib.contextmanager
def connect(scheduler: str | None = None, workers: int | None = None,
            threads_per_worker: int = 1):
    """A Dask client (a context manager): on the scheduler at ``scheduler``
    (``tcp://HOST:PORT``; one that does not answer within CONNECT_TIMEOUT_S is a
    DistributedError naming it), or on a new LocalCluster of ``workers`` processes with
    ``threads_per_worker`` threads each, closed on exit."""
    from distributed import Client, LocalCluster

    if scheduler is not None:
        try:
            client = Client(scheduler, timeout=CONNECT_TIMEOUT_S)
        except Exception as err:  # noqa: BLE001 (whatever failed, no scheduler is there)
            # Not only OSError: something else listening on the port makes Dask fail to
            # decode its answer (seen: a 3 EiB allocation), which is no scheduler either.
            detail = f"{type(err).__name__}: {err}"[:200]
            raise DistributedError(f"no Dask scheduler answered at {scheduler!r} within "
                                   f"{CONNECT_TIMEOUT_S} s ({detail})") from None
        with client:
            if not client.scheduler_info().get("workers"):
                # Not an error: SLURM workers, say, may still be queued. But say so.
                print(f"the Dask scheduler at {scheduler} has no workers yet; the shards "
                      "wait for them", file=sys.stderr)
            yield client
        return
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise DistributedError(f"workers must be a positive integer, got {workers!r}")
    # Logs at ERROR only: closing under load makes Dask log lost connections at INFO /
    # WARNING with tracebacks that are no failure.
    if (isinstance(threads_per_worker, bool) or not isinstance(threads_per_worker, int)
            or threads_per_worker < 1):
        raise DistributedError(f"threads per worker must be a positive integer, got "
                               f"{threads_per_worker!r}")
    with LocalCluster(n_workers=workers, threads_per_worker=threads_per_worker, processes=True,
                      dashboard_address=None, silence_logs=logging.ERROR) as cluster, \
            Client(cluster) as client:
        yield client
