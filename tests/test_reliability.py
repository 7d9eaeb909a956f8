"""Planner inputs from anywhere: a legal answer or a PlanningInputError, nothing else;
the same bits on one Dask worker as in one process; damaged shipped weights refused; two
eval.py on one --out, and SIGTERM to eval.py."""

import json
import re
import shutil
import socket
import traceback
from pathlib import Path

import faults
import hypothesis.extra.numpy as hnp
import jax
import numpy as np
import pytest
from flax import nnx
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from wpn_jax import (
    astar,
    checkpoint,
    checksums,
    data,
    distributed,
    features,
    locks,
    planners,
    rollout,
    wpn,
)
from wpn_jax.checkpoint import CheckpointError
from wpn_jax.config import load_config
from wpn_jax.errors import PlanningInputError
from wpn_jax.maps import KINDS
from wpn_jax.mpnet_weights import load_mpnet
from wpn_jax.vin_weights import load_vin

cells = st.tuples(st.integers(-3, 14), st.integers(-3, 14))
grids = hnp.arrays(bool, hnp.array_shapes(min_dims=2, max_dims=2, min_side=1, max_side=12))


def _assert_legal(grid, start, goal, result):
    path = result.path
    if not result.success:
        assert result.length == np.inf and len(path) == 0
        return
    assert tuple(path[0]) == tuple(start) and tuple(path[-1]) == tuple(goal)
    assert not grid[path[:, 0], path[:, 1]].any()
    steps = np.diff(path, axis=0)
    assert (np.abs(steps).max(axis=1) == 1).all() if len(steps) else True
    for (r, c), (dr, dc) in zip(path[:-1], steps, strict=True):
        if dr and dc:  # no corner cutting
            assert not grid[r + dr, c] and not grid[r, c + dc]


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(grid=grids, start=cells, goal=cells, weight=st.sampled_from([0.0, 1.0, 2.0]),
       greedy=st.booleans())
def test_plan_never_crashes_and_never_returns_an_illegal_path(grid, start, goal, weight,
                                                              greedy):
    try:
        result = astar.plan(grid, start, goal, weight=weight, greedy=greedy)
    except PlanningInputError as err:
        h, w = grid.shape
        inside = [0 <= p[0] < h and 0 <= p[1] < w for p in (start, goal)]
        assert not all(inside) or grid[start] or grid[goal], err
        return
    _assert_legal(grid, start, goal, result)


@pytest.mark.parametrize("grid, start, goal, fragment", [
    (np.zeros((4, 4), bool), (4, 0), (0, 0), r"start \(4, 0\) is outside the 4x4 grid"),
    (np.zeros((4, 4), bool), (0, 0), (-1, 2), r"goal \(-1, 2\) is outside"),
    (np.eye(4, dtype=bool), (0, 0), (1, 0), r"start \(0, 0\) is on an obstacle"),
    (np.ones((3, 5), bool), (0, 0), (2, 4), "on an obstacle"),
    (np.zeros((0, 3), bool), (0, 0), (0, 0), "non-empty"),
])
def test_bad_queries_name_the_argument(grid, start, goal, fragment):
    with pytest.raises(PlanningInputError, match=fragment):
        astar.plan(grid, start, goal)


def test_non_square_and_one_cell_maps():
    grid = np.zeros((1, 9), bool)
    assert astar.plan(grid, (0, 0), (0, 8)).length == 8.0
    # East: cells 1..8 free, step 9 leaves the map.
    assert features.compute(grid, (0, 0), (0, 8))[2] == pytest.approx(9 / 50)
    assert astar.plan(np.zeros((1, 1), bool), (0, 0), (0, 0)).success


# --- every registered planner, bad queries ------------------------------------------

# "map" is left out: it compiles its CAE for the batch before it checks the queries
# (planners.kernel_planner), a compile per batch shape that would dominate this test.
PLANNER_NAMES = ["A*", "Dijkstra", "GBFS", "WA*-2", "view", "bagging", "WPN", "WPN-view",
                 "WPN-map"]
BAD_CELL = re.compile(r"(?:query|map) (\d+): (start|goal) \((-?\d+), (-?\d+)\) is "
                      r"(outside the (\d+)x(\d+) grid|on an obstacle)")


@pytest.fixture(scope="module")
def shipped_kernels():
    """Real trained kernels without training: the shipped house64 weights."""
    return checkpoint.load_kernels(checkpoint.WEIGHTS_DIR / "house64")[0]


@st.composite
def bad_batches(draw):
    """(grids (N, H, W) or a shared (H, W), starts, goals) with one query made bad for
    sure (off the map, or on an obstacle put there) and the others random."""
    n, h, w = draw(st.integers(1, 3)), draw(st.integers(1, 6)), draw(st.integers(1, 6))
    shared = draw(st.booleans())
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    grids = rng.random((h, w) if shared else (n, h, w)) < draw(st.sampled_from([0, .3, 1]))
    starts = np.array(draw(st.lists(cells, min_size=n, max_size=n)))
    goals = np.array(draw(st.lists(cells, min_size=n, max_size=n)))
    bad, which = draw(st.integers(0, n - 1)), draw(st.sampled_from(["start", "goal"]))
    cells_of = starts if which == "start" else goals
    if draw(st.booleans()):
        cells_of[bad] = draw(st.sampled_from([(-1, 0), (0, -2), (h, 0), (0, w + 3)]))
    else:
        cells_of[bad] = np.clip(cells_of[bad], 0, (h - 1, w - 1))
        (grids if shared else grids[bad])[tuple(cells_of[bad])] = True
    return grids, starts, goals


@settings(max_examples=60, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow])
@given(name=st.sampled_from(PLANNER_NAMES), batch=bad_batches())
def test_every_planner_names_a_bad_query(shipped_kernels, name, batch):
    """Bad queries among good ones: a PlanningInputError raised before any JAX work,
    naming a query, start or goal and a cell that is truly off its map or blocked."""
    grids, starts, goals = batch
    planner = planners.get_planner(name, shipped_kernels)
    with pytest.raises(PlanningInputError) as info:
        planner(grids, starts, goals)
    assert not any("/jax/" in frame.filename
                   for frame in traceback.extract_tb(info.value.__traceback__))
    found = BAD_CELL.search(str(info.value))
    assert found, str(info.value)
    i, which, r, c = int(found[1]), found[2], int(found[3]), int(found[4])
    assert (r, c) == tuple((starts if which == "start" else goals)[i])
    grid = grids if grids.ndim == 2 else grids[i]
    h, w = grid.shape
    inside = 0 <= r < h and 0 <= c < w
    assert found[5].startswith("outside") == (not inside)
    assert inside or (int(found[6]), int(found[7])) == (h, w)
    assert not inside or grid[r, c]


def test_wpn_on_one_cell_and_one_row_maps():
    """WPN's waypoint loop on the smallest and a non-square map (the step-towards-goal
    kernel: no weights needed)."""
    kernel = wpn.step_kernel(rollout.towards_goal_step)
    row = np.zeros((1, 9), bool)
    row[0, 4] = True  # unreachable: a wall across the only row
    out = wpn.plan_batch(kernel, row, [[0, 0], [0, 5], [0, 0]], [[0, 3], [0, 8], [0, 8]],
                         max_it=3)
    assert out.success.tolist() == [True, True, False]
    assert out.length.tolist() == [3.0, 3.0, np.inf]
    one = wpn.plan_batch(kernel, np.zeros((1, 1), bool), [[0, 0]], [[0, 0]], max_it=3)
    assert one.success[0] and one.length[0] == 0.0


# --- determinism on Dask ----------------------------------------------------------------

def test_one_dask_worker_gives_the_local_maps_datasets_and_rows_bit_for_bit():
    """On one LocalCluster worker, the first dataset shard of every map kind and a sharded
    eval (the quick generalized sets, shards of 2 queries) have the bits of the local run.
    tests/test_distributed.py shows the local rows on 2 workers and for any shard size."""
    from test_distributed import _without_times

    config = load_config("smoke")
    cfg = data.validate_config(config.data)
    plans = [next(p for p in data.plan_shards(cfg) if p.kind == kind) for kind in KINDS]
    run = distributed.RunSpec.make(config, ("A*", "GBFS"), ("generalized",), quick=True,
                                   shard_size=2)
    local_rows = distributed.evaluate(run, progress=False).rows
    local_shards = [data.make_shard(cfg, plan) for plan in plans]
    with distributed.connect(workers=1) as client:
        # The worker reuses what this process compiled (evaluate turned the cache on).
        client.run(distributed.enable_compile_cache)
        remote_shards = client.gather([client.submit(data.make_shard, cfg, plan, pure=False)
                                       for plan in plans])
        remote_rows = distributed.evaluate(run, client=client, progress=False).rows
    assert _without_times(remote_rows) == _without_times(local_rows)
    for plan, (arrays, counts), (remote_arrays, remote_counts) in zip(
            plans, local_shards, remote_shards, strict=True):
        assert remote_counts == counts, plan
        assert sorted(remote_arrays) == sorted(arrays)
        for key, value in arrays.items():
            np.testing.assert_array_equal(remote_arrays[key], value, err_msg=key)
            assert remote_arrays[key].dtype == value.dtype


# --- damaged shipped weights ----------------------------------------------------------

def test_every_shipped_weight_set_matches_its_checksums():
    sets = sorted(p for p in checkpoint.WEIGHTS_DIR.iterdir() if p.is_dir())
    assert len(sets) >= 9
    for directory in sets:
        assert checksums.problems(directory) == [], directory
        assert "config.json" in (directory / checksums.MANIFEST).read_text()


def _largest_weight_file(directory: Path) -> Path:
    return max((directory / name for name in checksums.weight_files(directory)
                if name != "config.json"), key=lambda p: p.stat().st_size)


def _truncate(path):
    path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])


def _flip_a_byte(path):
    blob = bytearray(path.read_bytes())
    blob[len(blob) // 2] ^= 0x01  # one bit: the size stays
    path.write_bytes(bytes(blob))


DAMAGE = {  # what is done -> the file the error must name
    "truncated": lambda d: (_truncate(f := _largest_weight_file(d)), f)[1],
    "one bit flipped": lambda d: (_flip_a_byte(f := _largest_weight_file(d)), f)[1],
    "config edited": lambda d: (_flip_a_byte(d / "config.json"), d / "config.json")[1],
    "file removed": lambda d: ((f := _largest_weight_file(d)).unlink(), f)[1],
    "stray file": lambda d: ((f := _largest_weight_file(d).with_name("stray")).write_text("x"),
                             f)[1],
    "no manifest": lambda d: ((f := d / checksums.MANIFEST).unlink(), f)[1],
}


@pytest.mark.parametrize("damage", DAMAGE)
@pytest.mark.parametrize("name, load", [("house64", checkpoint.load_kernels),
                                        ("vin8", load_vin), ("mpnet64", load_mpnet)])
def test_damaged_shipped_weights_are_a_checkpoint_error_naming_the_file(tmp_path, name, load,
                                                                        damage):
    copy = tmp_path / name
    shutil.copytree(checkpoint.WEIGHTS_DIR / name, copy)
    damaged = DAMAGE[damage](copy)
    with pytest.raises(CheckpointError, match=re.escape(str(damaged))):
        load(copy)


def test_without_the_checksums_flipped_bits_would_load_as_another_kernel(tmp_path):
    """Why the manifest: orbax reads a view kernel with 3 bits flipped in its data file
    without a word, as weights that are not the shipped ones."""
    copy = tmp_path / "house64"
    shutil.copytree(checkpoint.WEIGHTS_DIR / "house64", copy)
    target = _largest_weight_file(copy / "view")
    blob = bytearray(target.read_bytes())
    for at in (0.3, 0.5, 0.9):
        blob[int(len(blob) * at)] ^= 0x01
    target.write_bytes(bytes(blob))
    with pytest.raises(CheckpointError, match=re.escape(str(target))):
        checkpoint.load_kernels(copy, ["view"])
    checksums.write_manifest(copy)  # vouch for the damage: only orbax's checks are left
    damaged = checkpoint.load_kernels(copy, ["view"])[0]["view"]
    shipped = checkpoint.load_kernels(checkpoint.WEIGHTS_DIR / "house64", ["view"])[0]["view"]
    assert any(not np.array_equal(np.asarray(a), np.asarray(b)) for a, b in zip(
        jax.tree.leaves(nnx.state(damaged)), jax.tree.leaves(nnx.state(shipped)), strict=True))


# --- two eval.py on one --out; SIGTERM ---------------------------------------------------

def test_two_evals_on_one_out_then_sigterm_mid_suite(tmp_path, capsys):
    """Two eval.py on one --out started together: one is refused, naming the other; that
    one, SIGTERMed in its fifth shard, exits 143 saying how to resume, its four finished
    shards kept; --resume computes only the rest, and every row is there once."""
    from test_eval import _main

    out = tmp_path / "out"
    small = "eval.quick_sizes=(8,)"  # one set of 10 queries, one compile
    args = ["--config", "smoke", f"--config.{small}", "--quick", "--suite", "generalized",
            "--planner", "A*", "--shard-size", "1", "--out", out]
    marker = tmp_path / "paused"
    runs = [faults.start(tmp_path, "call:wpn_jax.distributed.scheduler:compute_shard:5:pause",
                         "eval.py", args, marker, tmp_path / f"eval{i}.err") for i in range(2)]
    owner = faults.paused(runs, marker)
    refused = next(p for p in runs if p is not owner)
    assert refused.wait(timeout=120) == 2
    assert (f"{out} is in use by eval.py (pid {owner.pid} on host {socket.gethostname()}, "
            "since ") in faults.stderr(refused), faults.stderr(refused)
    status, err = faults.terminate_paused(owner, marker)
    assert status == 143, err
    assert f"SIGTERM: stopped; the finished shards are kept in {out / 'shards'}" in err
    assert "the same command with --resume" in err and "Traceback" not in err
    assert len(list((out / "shards").glob("*_*.json"))) == 4
    assert not (out / locks.LOCK_FILE).exists() and not list(out.rglob("*.tmp"))

    assert _main(*map(str, args), "--resume", "--no-figures") == 0
    n = load_config("smoke").eval.quick_maps_per_size  # shards of 1 query
    assert f"{n - 4} shards computed, 4 reused" in capsys.readouterr().out
    rows = json.loads((out / "results.json").read_text())
    assert [(r["maps"], r["planner"], r["queries"]) for r in rows] == [("8x8", "A*", n)]
