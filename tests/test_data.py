"""Demonstration datasets: labels against A*, features, keys, storage, restart, bad input."""

from __future__ import annotations

import hashlib
import json
import math
import shutil
import zipfile

import jax
import numpy as np
import pytest

from wpn_jax import astar, data, features
from wpn_jax.actions import DELTAS
from wpn_jax.config import load_config
from wpn_jax.dataset import MANIFEST, CorruptShardError, Dataset, DatasetError, write_shard
from wpn_jax.maps.generators import GENERATORS, add_queries, generate_batch

CONFIG = load_config("smoke")
ARRAYS = ("maps", "demo_map", "demo_pair", "start", "goal", "length", "offsets", "cells",
          "features", "actions")


def smoke_data(**changes):
    cfg = CONFIG.data.copy_and_resolve_references()
    cfg.update(changes)
    return cfg


def make(path, **changes) -> Dataset:
    return data.generate(smoke_data(**changes), path, name="smoke", progress=False)


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> Dataset:
    return make(tmp_path_factory.mktemp("reference") / "smoke")


def all_arrays(ds: Dataset) -> list[dict]:
    return [ds.shard(i).arrays for i in range(len(ds.entries))]


def assert_same_data(a: Dataset, b: Dataset) -> None:
    assert [e["sha256"] for e in a.entries] == [e["sha256"] for e in b.entries]
    for x, y in zip(all_arrays(a), all_arrays(b), strict=True):
        for name in ARRAYS:
            np.testing.assert_array_equal(x[name], y[name], err_msg=name)


def demos(ds: Dataset):
    """(grid, start, goal, cells, actions, features, length) per demonstration."""
    for i in range(len(ds.entries)):
        shard = ds.shard(i)
        grids = shard.grids()
        for d in range(len(shard.demo_map)):
            lo, hi = shard.offsets[d], shard.offsets[d + 1]
            yield (grids[shard.demo_map[d] - shard.entry["first_map"]], shard.start[d],
                   shard.goal[d], shard.cells[lo:hi], shard.actions[lo:hi],
                   shard.features[lo:hi], shard.length[d])


# ----------------------------------------------------------------------------- labels


def test_actions_replay_the_optimal_astar_path(reference):
    count = 0
    for grid, start, goal, cells, actions, _, length in demos(reference):
        plan = astar.plan(grid, start, goal)
        cell, visited, cost = np.asarray(start, int), [np.asarray(start, int)], 0.0
        for action in actions:
            dr, dc = DELTAS[action]
            nxt = cell + (dr, dc)
            assert 0 <= nxt[0] < grid.shape[0] and 0 <= nxt[1] < grid.shape[1]
            assert not grid[nxt[0], nxt[1]]
            if dr and dc:  # no corner cutting
                assert not grid[cell[0] + dr, cell[1]] and not grid[cell[0], cell[1] + dc]
            cost += math.sqrt(2) if dr and dc else 1.0
            cell = nxt
            visited.append(cell)
        np.testing.assert_array_equal(cell, goal)  # the last label reaches the goal
        np.testing.assert_array_equal(np.array(visited), plan.path)
        np.testing.assert_array_equal(cells, plan.path[:-1])  # no step at the goal
        assert len(actions) == len(plan.path) - 1
        assert math.isclose(cost, plan.length, rel_tol=1e-9) and length == plan.length
        count += 1
    assert count == len(reference) > 30


def test_stored_features_equal_compute(reference):
    rng = np.random.default_rng(0)
    checked = 0
    for grid, _, goal, cells, _, feats, _ in demos(reference):
        for t in rng.choice(len(cells), size=min(2, len(cells)), replace=False):
            want = features.compute(grid, cells[t], goal, ray_cap=CONFIG.data.ray_cap,
                                    dist_cap=CONFIG.data.dist_cap)
            np.testing.assert_allclose(feats[t], np.asarray(want), rtol=1e-6, atol=1e-7)
            checked += 1
    assert checked > 50


def test_batches_pad_and_mask_exactly_the_steps(reference):
    shard = reference.shard(0)
    seen = 0
    for batch in reference.iterate_batches(4, split="all"):
        assert batch.features.shape == (4, CONFIG.data.max_steps, features.NUM_FEATURES)
        assert batch.features.dtype == np.float32 and batch.actions.dtype == np.int32
        real = batch.map_index >= 0
        steps = batch.mask.sum(1)
        assert np.all(steps[real] >= 1) and np.all(steps[~real] == 0)
        # The mask is a prefix; padding is zero.
        assert np.all(batch.mask == (np.arange(batch.mask.shape[1]) < steps[:, None]))
        assert not batch.features[~batch.mask].any() and not batch.actions[~batch.mask].any()
        seen += int(real.sum())
    assert seen == len(reference)
    # Stored order, first sequence: exactly shard 0's first demonstration.
    first = next(reference.iterate_batches(1, split="all"))
    n = shard.offsets[1]
    np.testing.assert_array_equal(first.actions[0, :n], shard.actions[:n])
    np.testing.assert_array_equal(first.features[0, :n], shard.features[:n])
    np.testing.assert_array_equal(first.grids[0], shard.grids()[0])


def test_only_solvable_pairs_several_per_map_from_the_documented_keys(reference):
    cfg = data.validate_config(CONFIG.data)
    for plan, entry in zip(data.plan_shards(cfg), reference.entries, strict=True):
        shard = reference.shard(plan.index)
        key = data.shard_key(cfg["seed"], plan.kind, plan.kind_shard)
        first = generate_batch(jax.random.fold_in(key, 0), GENERATORS[plan.kind],
                               data.generator_params(cfg, plan.kind), cfg["shard_size"])
        second = add_queries(jax.random.fold_in(key, 1), first.grid)
        grids = np.asarray(first.grid)[:plan.num_maps]
        np.testing.assert_array_equal(shard.grids(), grids)
        solvable = []
        for m in range(plan.num_maps):
            for p, q in enumerate((first, second)):
                start, goal = np.asarray(q.start[m]), np.asarray(q.goal[m])
                if bool(q.connected[m]) and astar.plan(grids[m], start, goal).success:
                    solvable.append((plan.first_map + m, p, *start, *goal))
        stored = list(zip(shard.demo_map, shard.demo_pair, *shard.start.T, *shard.goal.T,
                          strict=True))
        assert [tuple(map(int, s)) for s in stored] == solvable
        assert entry["num_pairs"] == 2 * plan.num_maps
        assert entry["num_demos"] + entry["unreachable"] + entry["too_long"] == (
            entry["num_pairs"])
    assert set(np.concatenate([reference.shard(i).demo_pair
                               for i in range(len(reference.entries))])) == {0, 1}


def test_longer_paths_than_max_steps_are_dropped_and_counted(tmp_path):
    ds = make(tmp_path / "short", max_steps=6)
    stats = ds.stats()
    assert stats["too_long"] > 0 and stats["max_moves"] > 6
    assert stats["demos"] + stats["unreachable"] + stats["too_long"] == stats["pairs"]
    for i in range(len(ds.entries)):
        assert np.all(np.diff(ds.shard(i).offsets) <= 6)


# ----------------------------------------------------------------------------- storage


def test_same_seed_same_bits_other_seed_differs(reference, tmp_path):
    assert_same_data(reference, make(tmp_path / "again"))
    other = make(tmp_path / "seed1", seed=1)
    assert not np.array_equal(other.shard(0).maps, reference.shard(0).maps)


def test_interrupted_generation_resumes_to_the_same_result(reference, tmp_path, monkeypatch):
    path = tmp_path / "cut"
    calls = []

    def dying_write(target, arrays):
        if len(calls) == 2:  # third shard: leave half a temp file, then die
            target.with_name(target.name + ".tmp").write_bytes(b"PK\x03\x04half")
            raise KeyboardInterrupt
        calls.append(target)
        return write_shard(target, arrays)

    monkeypatch.setattr(data, "write_shard", dying_write)
    with pytest.raises(KeyboardInterrupt):
        make(path)
    monkeypatch.undo()
    manifest = json.loads((path / MANIFEST).read_text())
    assert len(manifest["shards"]) == 2 and not manifest["complete"]
    with pytest.raises(DatasetError, match="incomplete"):
        Dataset.open(path)
    (path / "shard-00004.npz").write_bytes(b"an unlisted shard from the crash")
    manifest["jax_version"] = "0.0.1"
    (path / MANIFEST).write_text(json.dumps(manifest))
    with pytest.raises(DatasetError, match="partial dataset made with"):
        make(path)  # another JAX could draw other bits: never mixed
    manifest["jax_version"] = jax.__version__
    (path / MANIFEST).write_text(json.dumps(manifest))
    resumed = make(path)
    assert_same_data(reference, resumed)
    assert not list(path.glob("*.tmp"))
    assert sorted(p.name for p in path.iterdir()) == sorted(
        [MANIFEST] + [e["file"] for e in reference.entries])


def test_a_listed_shard_that_is_damaged_is_remade_on_rerun(reference, tmp_path):
    path = tmp_path / "damaged"
    make(path)
    truncated, flipped = path / "shard-00001.npz", path / "shard-00004.npz"
    truncated.write_bytes(truncated.read_bytes()[:100])
    blob = bytearray(flipped.read_bytes())
    blob[-300] ^= 0xFF  # same size, other bytes
    flipped.write_bytes(bytes(blob))
    assert_same_data(reference, make(path))


def test_another_config_in_the_same_directory_is_an_error(reference, tmp_path):
    path = tmp_path / "copy"
    shutil.copytree(reference.directory, path)
    with pytest.raises(DatasetError, match=r"another data config.*seed: 0 on disk, 1 now"):
        make(path, seed=1)
    # val_fraction changes no bits: the same data, another split (and a new manifest).
    assert make(path, val_fraction=0.5).val_fraction == 0.5
    assert Dataset.open(path).val_fraction == 0.5


def test_overwrite_replaces_a_dataset(tmp_path):
    path = tmp_path / "over"
    make(path, seed=1)
    ds = data.generate(smoke_data(seed=2), path, name="smoke", overwrite=True, progress=False)
    assert ds.config["seed"] == 2


def _rewrite_shard(path, manifest_path, change):
    """Rewrite shard 0 with ``change(arrays)`` and a manifest that vouches for it."""
    with np.load(path) as npz:
        arrays = {k: npz[k] for k in npz.files}
    change(arrays)
    with zipfile.ZipFile(path, "w") as zf:
        for name, arr in arrays.items():
            with zf.open(name + ".npy", "w") as f:
                np.lib.format.write_array(f, arr)
    _vouch(path, manifest_path)


def _vouch(path, manifest_path):
    """Make the manifest's size and checksum of shard 0 match the file as it is now."""
    manifest = json.loads(manifest_path.read_text())
    blob = path.read_bytes()
    manifest["shards"][0].update(bytes=len(blob), sha256=hashlib.sha256(blob).hexdigest())
    manifest_path.write_text(json.dumps(manifest))


@pytest.mark.parametrize("damage, fragment", [
    (lambda p, m: p.write_bytes(p.read_bytes()[:-50]), "truncated"),
    (lambda p, m: p.write_bytes(p.read_bytes()[:200] + b"\xff" * 8 + p.read_bytes()[208:]),
     "sha256"),
    (lambda p, m: p.unlink(), "cannot read"),
    (lambda p, m: _rewrite_shard(p, m, lambda a: a.pop("actions")), "missing array.*actions"),
    (lambda p, m: _rewrite_shard(p, m, lambda a: a.update(features=a["features"][:, :11])),
     "'features' is float32"),
    (lambda p, m: (p.write_bytes(b"not a zip"), _vouch(p, m)), "not a readable .npz"),
])
def test_a_corrupt_shard_is_a_clear_error_naming_the_file(reference, tmp_path, damage,
                                                          fragment):
    path = tmp_path / "corrupt"
    make(path)
    shard = path / "shard-00000.npz"
    damage(shard, path / MANIFEST)
    ds = Dataset.open(path)
    with pytest.raises(CorruptShardError, match=fragment) as info:
        next(ds.iterate_batches(2, split="all"))
    assert "shard-00000.npz" in str(info.value)


def test_a_broken_manifest_is_a_clear_error(tmp_path):
    (tmp_path / MANIFEST).write_text("{not json")
    with pytest.raises(DatasetError, match="unreadable manifest"):
        Dataset.open(tmp_path)
    with pytest.raises(DatasetError, match="not a dataset"):
        Dataset.open(tmp_path / "nowhere")


# ----------------------------------------------------------------------------- bad configs


@pytest.mark.parametrize("changes, fragment", [
    ({"fill_rate": (0.2, 1.0)}, "data.fill_rate"),
    ({"fill_rate": (0.5, 0.2)}, "data.fill_rate"),
    ({"height": 3}, "data.height must be an integer >= 4"),
    ({"width": 2}, "data.width"),
    ({"mixture": {"uniform": 0, "block": 0, "house": 0}}, "data.mixture has zero maps"),
    ({"mixture": {"uniform": -1, "block": 0, "house": 3}}, "data.mixture.uniform"),
    ({"mixture": {"castle": 3}}, "unknown kind"),
    ({"max_steps": 0}, "data.max_steps"),
    ({"shard_size": 0}, "data.shard_size"),
    ({"pairs_per_map": 0}, "data.pairs_per_map"),
    ({"val_fraction": 1.0}, "data.val_fraction"),
    ({"ray_cap": 0.0}, "data.ray_cap"),
    ({"num_blocks": (0, 2)}, "data.num_blocks"),
])
def test_impossible_configs_are_clear_errors(changes, fragment, tmp_path):
    cfg = smoke_data().to_dict()
    cfg.update(changes)
    with pytest.raises(DatasetError, match=fragment):
        data.generate(cfg, tmp_path / "bad", progress=False)
    assert not (tmp_path / "bad").exists()


def test_cli_makes_a_dataset_and_reports_bad_fields(tmp_path, capsys):
    assert data.main(["--config", "smoke", "--quiet", "--out", str(tmp_path / "cli")]) == 0
    assert "demos" in capsys.readouterr().out
    assert data.main(["--config", "smoke", "--out", str(tmp_path / "x"),
                      "--config.data.height=3"]) == 2
    assert "data.height" in capsys.readouterr().err


# ----------------------------------------------------------------------------- reading


def test_open_is_lazy_and_batches_read_shards_on_demand(reference):
    ds = Dataset.open(reference.directory)
    assert ds.loaded_shards == [] and len(ds) == len(reference)
    next(ds.iterate_batches(2, key=0, shards_per_pool=1))
    assert len(ds.loaded_shards) == 1


def test_split_is_by_map_disjoint_and_deterministic(reference):
    ds = Dataset.open(reference.directory)

    def maps_of(split, key):
        return np.concatenate([b.map_index[b.map_index >= 0]
                               for b in ds.iterate_batches(3, key, split=split)])

    train, val = maps_of("train", 1), maps_of("val", None)
    assert not set(train) & set(val)
    assert len(train) + len(val) == len(ds)
    assert ds.num_sequences("train") == len(train) and ds.num_sequences("val") == len(val)
    # Validation holds the last quarter of each kind's maps (12 per kind, 3 validate).
    assert np.flatnonzero(ds.is_validation()).tolist() == [9, 10, 11, 21, 22, 23, 33, 34, 35]
    np.testing.assert_array_equal(maps_of("train", 1), train)  # same key, same order
    assert not np.array_equal(maps_of("train", 2), train)
    assert ds.maps("val").shape == (9, 16, 16) and ds.maps().shape == (36, 16, 16)
    # Only the shards with validation maps were needed for the validation pass.
    fresh = Dataset.open(reference.directory)
    list(fresh.iterate_batches(3, split="val"))
    assert sorted(set(fresh.loaded_shards)) == [1, 3, 5]


@pytest.mark.slow
def test_cli_killed_mid_run_then_rerun_gives_the_uninterrupted_result(tmp_path):
    import os
    import signal
    import subprocess
    import sys
    import time

    changes = ["data.mixture.uniform=600", "data.shard_size=10"]
    path = tmp_path / "killed"
    cmd = [sys.executable, "-m", "wpn_jax.data", "--config", "smoke", "--quiet", "--out",
           str(path), *(f"--config.{c}" for c in changes)]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        while proc.poll() is None:
            try:
                if json.loads((path / MANIFEST).read_text())["shards"]:
                    break
            except (FileNotFoundError, json.JSONDecodeError):
                pass
            time.sleep(0.005)
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.wait()
    manifest = json.loads((path / MANIFEST).read_text())
    assert not manifest["complete"], "finished before the kill: make the run longer"
    config = load_config("smoke", changes)
    resumed = data.generate(config.data, path, name="smoke", progress=False)
    fresh = data.generate(config.data, tmp_path / "fresh", name="smoke", progress=False)
    assert_same_data(fresh, resumed)
    assert not list(path.glob("*.tmp"))
