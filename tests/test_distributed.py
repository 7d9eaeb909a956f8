"""Sharded evaluation: the same rows in one process and on Dask workers, a worker killed
mid-shard, resuming from stored shards, and shard stores of another run refused."""

import json
import os
from dataclasses import replace as dataclasses_replace
from types import SimpleNamespace

import numpy as np
import pytest

from wpn_jax import benchmark, distributed, planners
from wpn_jax.config import load_config

PLANNERS = ("A*", "Dijkstra", "GBFS", "WA*-2")
# The suites on full maps; the partial and ablation suites have tests of their own here.
FULL_MAP_SUITES = ("generalized", "houseexpo", "realworld", "large")


def _run(shard_size=4, seed=0, planner_names=PLANNERS, suites=FULL_MAP_SUITES, weights=None,
         **overrides):
    config = load_config("smoke", [f"eval.seed={seed}"])
    for key, value in overrides.items():
        config.eval[key] = value
    return distributed.RunSpec.make(config, planner_names, suites, quick=True,
                                    shard_size=shard_size, weights=weights)


def _without_times(rows):
    # JSON text: bit-identical floats, NaN included (NaN != NaN would hide nothing here).
    return json.dumps([{k: v for k, v in r.items() if k != "time_per_query_s"}
                       for r in rows])


@pytest.fixture(scope="module")
def local_rows():
    return distributed.evaluate(_run(), progress=False).rows


# Pinning is Linux's: elsewhere the workers run unpinned and the pinning test is skipped.
PINNING = hasattr(os, "sched_setaffinity")


@pytest.fixture(scope="module")
def client():
    """Two workers, each pinned to one core where the OS can: one cluster for every test
    of two workers here (each new one pays two workers' start and compiles). Pinning
    changes no row (the pinning test checks that), and a worker the nanny restarts after
    the kill test is pinned again before it takes a task (the pinning test runs later)."""
    with distributed.connect(workers=2, pin_cores=PINNING) as c:
        yield c


def test_shards_cover_every_query_once_with_one_shape_per_set():
    from wpn_jax.checkpoint import WEIGHTS_DIR

    run = _run(planner_names=("Dijkstra", "view"), weights=WEIGHTS_DIR / "house64")
    specs = distributed.plan_shards(run)
    for suite in run.suites:
        for name, query_set in distributed.suite_sets(suite, run.eval_config, True).items():
            # Sets without optimal lengths get A* shards (the optimum), the others not.
            extra = ("A*",) if query_set.optimal_length is None else ()
            assert {s.planner for s in specs if s.maps == name} == {*extra, "Dijkstra", "view"}
            for planner in (*extra, "Dijkstra", "view"):
                mine = [s for s in specs if (s.suite, s.maps, s.planner) == (suite, name, planner)]
                covered = np.concatenate([np.arange(s.start, s.stop) for s in mine])
                np.testing.assert_array_equal(covered, np.arange(query_set.num_queries))
                assert all(s.stop - s.start <= 4 for s in mine)
                # JAX planners see one batch size per set (one compile); searches no padding.
                padded = {s.padded for s in mine} if planner == "view" else {
                    s.padded - (s.stop - s.start) for s in mine}
                assert len(padded) == 1 and (planner == "view" or padded == {0})
    # The smoke quick sets have 10 queries: at most 8 a shard, 5 + 5 need no padding
    # (8 + 2 would pad the JAX planners' second shard with 6).
    specs = distributed.plan_shards(_run(shard_size=8, planner_names=("view",),
                                         weights=WEIGHTS_DIR / "house64"))
    assert [(s.stop - s.start, s.padded) for s in specs
            if s.maps == "8x8" and s.planner == "view"] == [(5, 5), (5, 5)]


def test_a_set_alone_is_the_suite_s_set():
    config = load_config("smoke").eval
    for suite in benchmark.SUITES:
        for query_set in benchmark.query_sets(suite, config, quick=True):
            alone = benchmark.query_set(suite, config, query_set.name, quick=True)
            for field in ("grids", "starts", "goals", "connected"):
                np.testing.assert_array_equal(getattr(alone, field), getattr(query_set, field))
    with pytest.raises(ValueError, match="no set '12x12'; its sets: 8x8, 16x16"):
        benchmark.query_set("generalized", config, "12x12")


def test_shard_rows_equal_whole_set_rows(local_rows):
    # Shards of 4 queries give the rows of one batch per set (searches are per query).
    config = _run().eval()
    whole = distributed.evaluate(_run(shard_size=1000), progress=False).rows
    assert _without_times(whole) == _without_times(local_rows)
    query_set = next(benchmark.query_sets("generalized", config, quick=True))
    out = planners.get_planner("GBFS")(query_set.grids, query_set.starts, query_set.goals)
    row = next(r for r in local_rows if r["maps"] == query_set.name and r["planner"] == "GBFS")
    assert row["success_rate"] == 100.0 * out.success.mean()


def _rows_by_shard_size(names):
    from wpn_jax.checkpoint import WEIGHTS_DIR

    config = load_config("mixed64", ["eval.quick_maps_per_size=10", "eval.sets=('8x8',)"])
    names = tuple(config.eval.planners) if names is None else names
    rows = {size: distributed.evaluate(distributed.RunSpec.make(
        config, names, ("generalized",), quick=True, shard_size=size,
        weights=WEIGHTS_DIR / "mixed64"), progress=False).rows for size in (4, 10)}
    assert {r["planner"] for r in rows[4]} == set(names)
    assert _without_times(rows[4]) == _without_times(rows[10])


def test_each_kind_of_planner_gives_the_same_rows_whatever_the_shard_size():
    # Each learned planner compiles per batch size, and MPNet draws dropout masks: the
    # rows must still not depend on how a set is cut (MPNet seeds each query itself).
    # One planner of each kind: a search, a single-shot kernel, the bag's waypoint loop,
    # VIN and MPNet; the slow test below runs every planner of the config.
    _rows_by_shard_size(("A*", "GBFS", "view", "WPN", "VIN", "MPNet"))


@pytest.mark.slow
def test_every_planner_gives_the_same_rows_whatever_the_shard_size():
    _rows_by_shard_size(None)


def test_two_workers_give_the_local_rows_bit_for_bit(client, local_rows):
    result = distributed.evaluate(_run(), client=client, progress=False)
    assert _without_times(result.rows) == _without_times(local_rows)
    assert len(result.computed) == len(distributed.plan_shards(_run()))


def test_another_seed_gives_other_rows(local_rows):
    other = distributed.evaluate(_run(seed=1), progress=False).rows
    assert _without_times(other) != _without_times(local_rows)


def test_a_worker_killed_mid_shard_loses_and_doubles_nothing(client, local_rows, tmp_path):
    marker = tmp_path / "killed"
    run = _run()
    store = distributed.ShardStore(tmp_path / "shards", run, resume=False)

    def dies_once(spec):
        """compute_shard, but the first worker here dies mid-shard (pickled by value: a
        local function, so the workers need not import this test)."""
        try:  # O_EXCL: of workers racing here, one dies
            os.close(os.open(marker, os.O_CREAT | os.O_EXCL | os.O_WRONLY))
            os._exit(17)
        except FileExistsError:
            pass
        return distributed.compute_shard(spec)

    result = distributed.evaluate(run, client=client, store=store, progress=False,
                                  compute=dies_once)
    assert marker.exists()  # a worker did die in the middle of a shard
    assert _without_times(result.rows) == _without_times(local_rows)
    specs = distributed.plan_shards(run)
    assert sorted(result.computed) == sorted(s.shard_id for s in specs)
    assert len(list((tmp_path / "shards").glob("*_*.json"))) == len(specs)


def test_resume_computes_only_the_missing_shards(local_rows, tmp_path):
    run = _run()
    first = distributed.evaluate(run, store=distributed.ShardStore(tmp_path, run, resume=False),
                                 progress=False)
    assert first.loaded == []
    specs = distributed.plan_shards(run)
    lost = [specs[1], specs[7], specs[-1]]
    for spec in lost:
        (tmp_path / spec.file_name).unlink()
    (tmp_path / "half-written.json.tmp").write_text("{")  # an interrupted write
    again = distributed.evaluate(run, store=distributed.ShardStore(tmp_path, run, resume=True),
                                 progress=False)
    assert again.computed == [s.shard_id for s in lost]
    assert len(again.loaded) == len(specs) - len(lost)
    assert _without_times(again.rows) == _without_times(local_rows)
    # Every stored float came back exactly, timings included.
    assert json.dumps(again.rows) == json.dumps(
        distributed.evaluate(run, store=distributed.ShardStore(tmp_path, run, resume=True),
                             progress=False).rows)


@pytest.mark.parametrize("changed, fragment", [
    (dict(seed=1), "eval_config.seed: 0 in the shards, 1 now"),
    (dict(planner_names=("A*",)), "planners: ['A*', 'Dijkstra', 'GBFS', 'WA*-2'] in the "
                                  "shards, ['A*'] now"),
    (dict(shard_size=5), "shard_size: 4 in the shards, 5 now"),
])
def test_resume_refuses_the_shards_of_another_run(tmp_path, changed, fragment):
    distributed.ShardStore(tmp_path, _run(), resume=False)
    with pytest.raises(distributed.DistributedError, match="differing fields") as err:
        distributed.ShardStore(tmp_path, _run(**changed), resume=True)
    assert fragment in str(err.value)


def test_a_new_run_never_mixes_in_old_shards(tmp_path):
    run = _run()
    spec = distributed.plan_shards(run)[0]
    store = distributed.ShardStore(tmp_path, run, resume=False)
    store.save(spec, distributed.compute_shard(spec))
    (tmp_path / distributed.RUN_FILE).unlink()
    with pytest.raises(distributed.DistributedError, match="holds shards but no run.json"):
        distributed.ShardStore(tmp_path, run, resume=True)
    fresh = distributed.ShardStore(tmp_path, _run(seed=1), resume=False)
    assert fresh.removed == 1
    assert [p.name for p in tmp_path.iterdir()] == [distributed.RUN_FILE]


def test_a_stored_shard_of_another_spec_is_refused(tmp_path):
    run = _run()
    first, second = distributed.plan_shards(run)[:2]
    store = distributed.ShardStore(tmp_path, run, resume=False)
    store.save(first, distributed.compute_shard(first))
    (tmp_path / first.file_name).rename(tmp_path / second.file_name)
    with pytest.raises(distributed.DistributedError, match="holds shard"):
        store.load(second)


@pytest.mark.parametrize("size", [0, -3, 2.5, True])
def test_bad_shard_sizes_are_refused(size):
    with pytest.raises(distributed.DistributedError, match=f"got {size!r}"):
        _run(shard_size=size)


def test_a_jax_planner_compiles_once_for_every_shard_of_a_set():
    from wpn_jax import checkpoint, rollout

    config = load_config("smoke")
    run = distributed.RunSpec.make(config, ["view"], ["generalized"], quick=True,
                                   weights=checkpoint.WEIGHTS_DIR / "house64", shard_size=4)
    shards = [s for s in distributed.plan_shards(run) if s.maps == "8x8" and s.planner == "view"]
    assert [s.stop - s.start for s in shards] == [4, 4, 2]  # the last one padded to 4
    results = [distributed.compute_shard(shards[0])]
    compiled = rollout.cache_size()
    results += [distributed.compute_shard(s) for s in shards[1:]]
    assert rollout.cache_size() == compiled  # the padded shard reused the program
    assert [len(r["success"]) for r in results] == [4, 4, 2]


def test_the_shard_queue_keeps_each_program_on_as_few_workers_as_keep_them_busy():
    run = _run(shard_size=1000, planner_names=("A*",), suites=("generalized",))
    spec = distributed.plan_shards(run)[0]

    def shards(planner, count):
        return [dataclasses_replace(spec, planner=planner, start=i, stop=i + 1, padded=1)
                for i in range(count)]

    queue = distributed.ShardQueue(shards("WPN", 4) + shards("view", 2) + shards("A*", 1))
    taken = [(w, queue.next_for(w)) for w in ("a", "b", "a", "b")]
    # a starts WPN, b (WPN taken) the next group; each goes on with its own.
    assert [(w, s.planner, s.start) for w, s in taken] == [
        ("a", "WPN", 0), ("b", "view", 0), ("a", "WPN", 1), ("b", "view", 1)]
    # b's group is done: the next group nobody has, then half of a's, from its end.
    rest = [(w, s.planner, s.start) for w in ("b", "b", "a") if (s := queue.next_for(w))]
    assert rest == [("b", "A*", 0), ("b", "WPN", 3), ("a", "WPN", 2)]
    assert queue.next_for("a") is None and queue.next_for("b") is None and len(queue) == 0


def test_partial_and_ablation_on_two_workers_give_the_local_rows(client):
    # No smoke weights: their learned planners are left out ("not trained"), the
    # partial-map searches and A* run.
    run = _run(suites=("partial", "ablation"), partial_size=16, quick_partial_maps=5)
    local = distributed.evaluate(run, progress=False)
    spread = distributed.evaluate(run, client=client, progress=False)
    assert _without_times(spread.rows) == _without_times(local.rows)
    assert {(r["suite"], r["planner"]) for r in local.rows} == {
        ("partial", "A*"), ("partial", "A*-optimistic"), ("partial", "A*+frontier"),
        ("ablation", "A*")}
    assert {(m["suite"], m["planner"]) for m in local.missing} == {
        ("ablation", "view"), ("ablation", "map")}
    # Robots of 8 per shard at most (one batch size for the waypoint loop), here 4.
    partial_shards = [s for s in distributed.plan_shards(run) if s.suite == "partial"]
    assert max(s.stop - s.start for s in partial_shards) <= 4


@pytest.fixture(scope="module")
def two_thread_runs(tmp_path_factory):
    """WPN-view (the waypoint figure) beside A* and GBFS on the generalized sets, and
    A*+frontier robots, with figures: first on one worker of two threads, then in this
    process. The worker's threads get shards of different programs; waypoint loops (host
    callbacks) run one at a time in the process (two at once hung a 2-thread XLA pool).
    One run for the two tests below: apart, each compiled the waypoint loops on fresh
    workers and in this process again."""
    from wpn_jax import wpn
    from wpn_jax.checkpoint import WEIGHTS_DIR

    figures = tmp_path_factory.mktemp("figures")
    # The generalized 8x8 set alone: each set's waypoint loop compiles on the worker and
    # again here (a program with host callbacks is not in the disk cache), about 10 s each.
    run = _run(planner_names=("A*", "GBFS", "WPN-view"), suites=("generalized", "partial"),
               weights=WEIGHTS_DIR / "house64", partial_size=16, quick_partial_maps=3,
               quick_partial_planners=("A*+frontier",), quick_sizes=(8,))
    compiled = wpn.cache_size()
    with distributed.connect(workers=1, threads_per_worker=2) as client:
        threads = list(client.nthreads().values())
        spread = distributed.evaluate(run, client=client, progress=False,
                                      figures_dir=figures / "spread")
    driver_compiled = wpn.cache_size() - compiled
    local = distributed.evaluate(run, progress=False, figures_dir=figures / "local")
    return SimpleNamespace(threads=threads, spread=spread, local=local, figures=figures,
                           driver_compiled=driver_compiled)


def test_the_figures_runs_are_computed_on_the_workers_and_drawn_the_same(two_thread_runs):
    from PIL import Image

    runs = two_thread_runs
    # The driver compiled no waypoint loop: the worker ran what the figures draw.
    assert runs.driver_compiled == 0
    names = sorted(p.name for p in (runs.figures / "local").glob("*.png"))
    assert names == sorted(p.name for p in (runs.figures / "spread").glob("*.png"))
    assert {"generalized-8x8.png", "partial-16x16.png"} <= set(names)
    for name in names:
        here, there = (np.asarray(Image.open(runs.figures / d / name).convert("RGB"))
                       for d in ("local", "spread"))
        np.testing.assert_array_equal(here, there, err_msg=name)


def test_a_worker_of_two_threads_gives_the_local_rows(two_thread_runs):
    runs = two_thread_runs
    assert runs.threads == [2]
    assert _without_times(runs.spread.rows) == _without_times(runs.local.rows)
    assert {r["planner"] for r in runs.local.rows if r["suite"] == "generalized"} == {
        "A*", "GBFS", "WPN-view"}
    assert "A*+frontier" in {r["planner"] for r in runs.local.rows if r["suite"] == "partial"}


def test_a_sets_time_comes_from_its_warm_shards():
    # Three shards of 100, 100 and 50 queries; the first ran cold (first run of its
    # program in that process): the set's time is the warm ones' per query times 250.
    specs = [SimpleNamespace(start=a, stop=b) for a, b in ((0, 100), (100, 200), (200, 250))]
    parts = [{"seconds": 9.0, "warm": False}, {"seconds": 1.0, "warm": True},
             {"seconds": 0.5, "warm": True}]
    assert distributed.gather._set_seconds(specs, parts) == pytest.approx(1.5 / 150 * 250)
    # No warm shard (a one-shard set, or shards stored before "warm" existed): all of it.
    assert distributed.gather._set_seconds(specs, [{"seconds": 2.0}] * 3) == 6.0



def _threads_cores() -> set[frozenset]:
    """The cores of every thread of this process (run on a worker)."""
    return {frozenset(os.sched_getaffinity(int(tid))) for tid in os.listdir("/proc/self/task")}


@pytest.mark.skipif(not PINNING, reason="pinning is Linux's")
def test_workers_pinned_one_core_each_give_the_local_rows_bit_for_bit(client, local_rows,
                                                                      tmp_path):
    import wpn_jax

    run = _run(suites=("generalized",))  # its rows are local_rows' of that suite
    local = [r for r in local_rows if r["suite"] == "generalized"]
    cores = sorted(os.sched_getaffinity(0))
    store = distributed.ShardStore(tmp_path / "shards", run, resume=False)
    client.wait_for_workers(2, timeout=120)  # the one the kill test's nanny restarted
    names = {a: w["name"] for a, w in client.scheduler_info()["workers"].items()}
    assert sorted(names.values()) == [0, 1]
    pinned = client.run(os.sched_getaffinity, 0)
    # Round-robin over this process's cores, by worker number; every thread of the
    # process, not just the one asked, and XLA's pool keeps the callback's 2 threads.
    assert pinned == {a: {cores[n % len(cores)]} for a, n in names.items()}
    assert client.run(_threads_cores) == {a: {frozenset(c)} for a, c in pinned.items()}
    assert set(client.run(wpn_jax.xla_cpu_threads).values()) == {2}
    spread = distributed.evaluate(run, client=client, store=store, progress=False)
    assert _without_times(spread.rows) == _without_times(local)
    assert {r["planner"] for r in local} == set(PLANNERS)
    # Each stored shard says where and when it ran, on one of the two workers.
    timings = [json.loads(f.read_text())["result"]["timing"]
               for f in (tmp_path / "shards").glob("*_*.json")]
    assert len(timings) == len(distributed.plan_shards(run))
    assert all(t["process_began"] <= t["began"] <= t["ended"] for t in timings)
    assert 1 <= len({t["process"] for t in timings}) <= 2


def test_pinning_is_refused_for_a_scheduler_s_workers():
    with pytest.raises(distributed.DistributedError, match="--pin-cores is for the "
                                                           "LocalCluster"):
        with distributed.connect("tcp://127.0.0.1:1", pin_cores=True):
            pass
