"""Demonstration datasets on disk: the format, the lazy reader and the batch iterator.

A dataset is a directory (made by :mod:`wpn_jax.data`)::

    manifest.json      what the dataset is and which shards are complete
    shard-00000.npz    one file per shard of ``shard_size`` maps of one kind
    ...

``manifest.json`` holds ``format`` ("wpn_jax.demonstrations"), ``format_version``,
``wpn_jax_version``, ``jax_version``, ``numpy_version``, ``name`` (the experiment
config's), ``config`` (the data config that made it, seed included), ``num_shards``
(planned), ``complete`` and ``shards``: one entry per complete shard with ``index``,
``file``, ``kind``, ``first_map`` (global index of its first map), ``kind_first_map``
(the same among its kind's maps), ``num_maps``, ``num_pairs``, ``num_demos``,
``num_steps``, ``unreachable`` (pairs A* could not solve), ``too_long`` (solvable pairs
of more than ``max_steps`` moves, dropped), ``max_moves`` (longest optimal path seen,
dropped ones included), ``bytes`` and ``sha256`` of the file. Global map indices run
over the kinds in ``maps.KINDS`` order, each kind's maps in shard order.

A shard is an uncompressed ``.npz`` (a zip of ``.npy`` files with fixed timestamps, so
the same arrays give the same bytes); M maps, D demonstrations, S steps in all:

==========  =========================  ==================================================
array       dtype, shape               meaning
==========  =========================  ==================================================
maps        uint8 (M, H, ceil(W / 8))  ``np.packbits(grid, axis=-1)``, True = obstacle
demo_map    int32 (D,)                 global map index of each demonstration
demo_pair   int16 (D,)                 its query of that map (0 = the generator's)
start       int16 (D, 2)               (row, col)
goal        int16 (D, 2)               (row, col)
length      float64 (D,)               A*'s optimal length (1 straight, sqrt(2) diagonal)
offsets     int64 (D + 1,)             demonstration d's steps: offsets[d]:offsets[d + 1]
cells       int16 (S, 2)               agent cell c_t of each step
features    float32 (S, 12)            ``features.compute(grid, c_t, goal)``
actions     int8 (S,)                  index in ``actions.DELTAS`` of c_{t+1} - c_t
==========  =========================  ==================================================

For an A* path c_0 = start, ..., c_L = goal a demonstration has the L steps t < L (none
at the goal). Steps are stored ragged; batches are padded to ``max_steps`` when read.
Validation = the last ``round(val_fraction * n)`` maps of each kind's n maps (whole
maps, so the splits share no map), with all their demonstrations.
"""

from __future__ import annotations

import collections
import dataclasses
import hashlib
import io
import json
import os
import zipfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any, NamedTuple

import jax
import numpy as np

from wpn_jax.atomic import atomic_write, write_text_atomic
from wpn_jax.errors import WpnError
from wpn_jax.features import NUM_FEATURES
from wpn_jax.maps.generators import KINDS

FORMAT = "wpn_jax.demonstrations"
FORMAT_VERSION = 1
MANIFEST = "manifest.json"
SPLITS = ("train", "val", "all")
ENTRY_KEYS = ("file", "kind", "first_map", "kind_first_map", "num_maps", "num_pairs",
              "num_demos", "num_steps", "unreachable", "too_long", "max_moves", "bytes",
              "sha256")
# name: (dtype, shape); M maps, D demonstrations, S steps (the manifest entry's counts),
# H the height, W8 = ceil(W / 8) packed bytes per row.
SHARD_ARRAYS = {
    "maps": (np.uint8, ("M", "H", "W8")),
    "demo_map": (np.int32, ("D",)),
    "demo_pair": (np.int16, ("D",)),
    "start": (np.int16, ("D", 2)),
    "goal": (np.int16, ("D", 2)),
    "length": (np.float64, ("D",)),
    "offsets": (np.int64, ("D+1",)),
    "cells": (np.int16, ("S", 2)),
    "features": (np.float32, ("S", NUM_FEATURES)),
    "actions": (np.int8, ("S",)),
}


class DatasetError(WpnError, ValueError):
    """A dataset config that cannot be made, or a dataset directory that cannot be used."""


class CorruptShardError(DatasetError):
    """A shard file that is missing, truncated, altered or malformed; names the file."""

    def __init__(self, path: str | os.PathLike, message: str):
        self.path = os.fspath(path)
        self.reason = message
        super().__init__(f"{self.path}: {message}")


class Batch(NamedTuple):
    """Padded sequences; rows past the data (``map_index`` -1) have an all-False mask."""

    features: np.ndarray  # (B, T, 12) float32, zeros where mask is False
    actions: np.ndarray  # (B, T) int32, zeros where mask is False
    mask: np.ndarray  # (B, T) bool, True on the demonstration's steps
    map_index: np.ndarray  # (B,) int32 global map index, -1 for padding rows
    grids: np.ndarray  # (B, H, W) bool, the map of each sequence (all free for padding)


# ----------------------------------------------------------------------------- files


def write_shard(path: Path, arrays: dict[str, np.ndarray]) -> tuple[int, str]:
    """Write ``arrays`` as an .npz at ``path`` (via a temp file of its own, fsynced;
    WriteError if the disk is full); returns (bytes, sha256)."""
    with atomic_write(path) as out, zipfile.ZipFile(out, "w", zipfile.ZIP_STORED) as zf:
        for name in SHARD_ARRAYS:
            info = zipfile.ZipInfo(name + ".npy", date_time=(1980, 1, 1, 0, 0, 0))
            with zf.open(info, "w", force_zip64=True) as f:
                np.lib.format.write_array(f, np.ascontiguousarray(arrays[name]),
                                          allow_pickle=False)
    data = path.read_bytes()
    return len(data), hashlib.sha256(data).hexdigest()


def write_json_atomic(path: Path, obj: Any) -> None:
    """JSON to ``path`` via a temp file and os.replace: readers never see half a file."""
    write_text_atomic(path, json.dumps(obj, indent=1) + "\n")


def read_manifest(directory: Path) -> dict:
    """The manifest of ``directory``, checked for the keys the reader relies on."""
    path = directory / MANIFEST
    try:
        manifest = json.loads(path.read_text())
    except FileNotFoundError:
        raise DatasetError(f"{directory}: no {MANIFEST}; not a dataset (make one with "
                           "python -m wpn_jax.data --config NAME)") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise DatasetError(f"{path}: unreadable manifest: {err}") from None
    if not isinstance(manifest, dict) or manifest.get("format") != FORMAT:
        raise DatasetError(f"{path}: not a {FORMAT} manifest")
    if manifest.get("format_version") != FORMAT_VERSION:
        raise DatasetError(f"{path}: format version {manifest.get('format_version')!r}, "
                           f"this library reads {FORMAT_VERSION}; regenerate the dataset")
    for key in ("config", "num_shards", "complete", "shards"):
        if key not in manifest:
            raise DatasetError(f"{path}: manifest has no {key!r}")
    return manifest


def _check_array(path, name, arr, counts) -> None:
    dtype, dims = SHARD_ARRAYS[name]
    shape = tuple(d if isinstance(d, int) else counts[d] for d in dims)
    if arr.dtype != dtype or arr.shape != shape:
        raise CorruptShardError(path, f"array {name!r} is {arr.dtype} {arr.shape}, "
                                      f"expected {np.dtype(dtype)} {shape}")


def load_shard_arrays(path: Path, entry: dict, height: int, width: int) -> dict:
    """Read, verify (size, sha256, arrays, shapes, offsets) and return one shard's arrays."""
    try:
        data = path.read_bytes()
    except OSError as err:
        raise CorruptShardError(path, f"cannot read: {err.strerror or err}") from None
    if len(data) != entry["bytes"]:
        raise CorruptShardError(path, f"{len(data)} bytes, the manifest says "
                                      f"{entry['bytes']} (truncated or replaced)")
    if hashlib.sha256(data).hexdigest() != entry["sha256"]:
        raise CorruptShardError(path, "sha256 differs from the manifest (altered file)")
    try:
        with np.load(io.BytesIO(data), allow_pickle=False) as npz:
            arrays = {name: npz[name] for name in npz.files}
    except (OSError, ValueError, EOFError, zipfile.BadZipFile, KeyError) as err:
        raise CorruptShardError(path, f"not a readable .npz: {err}") from None
    missing = [name for name in SHARD_ARRAYS if name not in arrays]
    if missing:
        raise CorruptShardError(path, f"missing array(s) {', '.join(missing)}")
    counts = {"M": entry["num_maps"], "H": height, "W8": -(-width // 8),
              "D": entry["num_demos"], "D+1": entry["num_demos"] + 1,
              "S": entry["num_steps"]}
    for name, arr in arrays.items():
        if name in SHARD_ARRAYS:
            _check_array(path, name, arr, counts)
    offsets = arrays["offsets"]
    if offsets[0] != 0 or offsets[-1] != counts["S"] or np.any(np.diff(offsets) < 1):
        raise CorruptShardError(path, "offsets are not increasing from 0 to the step count")
    return arrays


# ----------------------------------------------------------------------------- reader


@dataclasses.dataclass(frozen=True, eq=False)
class Shard:
    """One loaded shard: its manifest entry and verified arrays (see the module doc)."""

    path: Path
    entry: dict
    arrays: dict
    width: int

    def grids(self) -> np.ndarray:
        """The shard's maps, bool (M, H, W)."""
        return np.unpackbits(self.arrays["maps"], axis=-1, count=self.width).astype(bool)

    def __getattr__(self, name: str):
        try:
            return self.__dict__["arrays"][name]
        except KeyError:
            raise AttributeError(name) from None


def pad_steps(begin, count, features, actions, steps: int):
    """Ragged rows (first step ``begin``, ``count`` steps) padded to ``steps``:
    (features (n, steps, 12), actions (n, steps) int32, mask (n, steps))."""
    t = np.arange(steps)
    mask = t[None, :] < np.asarray(count)[:, None]
    index = np.where(mask, np.asarray(begin)[:, None] + t[None, :], 0)
    feats = np.where(mask[..., None], features[index], np.float32(0))
    acts = np.where(mask, actions[index].astype(np.int32), 0)
    return feats, acts, mask


class Dataset:
    """A dataset directory opened lazily: the manifest now, each shard when first needed."""

    def __init__(self, directory: Path, manifest: dict, val_fraction: float | None = None,
                 cache_shards: int = 64):
        self.directory = Path(directory)
        self.manifest = manifest
        self.config = manifest["config"]
        self.val_fraction = float(self.config["val_fraction"] if val_fraction is None
                                  else val_fraction)
        if not 0.0 <= self.val_fraction < 1.0:
            raise DatasetError(f"val_fraction must be in [0, 1), got {self.val_fraction}")
        self.entries = manifest["shards"]
        self.height, self.width = int(self.config["height"]), int(self.config["width"])
        self.max_steps = int(self.config["max_steps"])
        self._cache: collections.OrderedDict[int, Shard] = collections.OrderedDict()
        self._cache_shards = max(1, int(cache_shards))
        self.loaded_shards: list[int] = []  # shard indices in the order they were read
        self._val_from = self._val_starts()

    @classmethod
    def open(cls, directory: str | os.PathLike, *, val_fraction: float | None = None,
             cache_shards: int = 64) -> Dataset:
        """Open a complete dataset; reads only ``manifest.json``."""
        directory = Path(directory)
        manifest = read_manifest(directory)
        if not manifest["complete"]:
            raise DatasetError(f"{directory}: incomplete ({len(manifest['shards'])} of "
                               f"{manifest['num_shards']} shards); rerun the generation "
                               "to finish it")
        for i, entry in enumerate(manifest["shards"]):
            if not isinstance(entry, dict) or entry.get("index") != i or not set(
                    ENTRY_KEYS) <= set(entry):
                raise DatasetError(f"{directory / MANIFEST}: shard entry {i} is malformed "
                                   f"(needs index {i} and {', '.join(ENTRY_KEYS)})")
        return cls(directory, manifest, val_fraction, cache_shards)

    def stats(self) -> dict[str, int]:
        """Totals over the shards: maps, pairs, demos, steps, unreachable, too_long,
        max_moves (the longest optimal path seen) and bytes on disk."""
        out = {k: sum(e[f] for e in self.entries) for k, f in (
            ("maps", "num_maps"), ("pairs", "num_pairs"), ("demos", "num_demos"),
            ("steps", "num_steps"), ("unreachable", "unreachable"), ("too_long", "too_long"),
            ("bytes", "bytes"))}
        out["max_moves"] = max((e["max_moves"] for e in self.entries), default=0)
        return out

    def __len__(self) -> int:
        return sum(e["num_demos"] for e in self.entries)

    def __repr__(self) -> str:
        return (f"Dataset({str(self.directory)!r}: {self.num_maps} maps, {len(self)} "
                f"demonstrations, {self.num_steps} steps, {len(self.entries)} shards)")

    @property
    def num_maps(self) -> int:
        return sum(e["num_maps"] for e in self.entries)

    @property
    def num_steps(self) -> int:
        return sum(e["num_steps"] for e in self.entries)

    def shard(self, index: int) -> Shard:
        """Shard ``index``, read and verified on first use (an LRU cache keeps a few)."""
        if index in self._cache:
            self._cache.move_to_end(index)
            return self._cache[index]
        entry = self.entries[index]
        path = self.directory / entry["file"]
        try:
            arrays = load_shard_arrays(path, entry, self.height, self.width)
        except CorruptShardError as err:
            name = self.manifest.get("name") or "NAME"
            raise CorruptShardError(path, f"{err.reason}; rerunning python -m wpn_jax.data "
                                          f"--config {name} --out {self.directory} remakes "
                                          "it") from None
        shard = Shard(path, entry, arrays, self.width)
        self.loaded_shards.append(index)
        self._cache[index] = shard
        while len(self._cache) > self._cache_shards:
            self._cache.popitem(last=False)
        return shard

    # --- the split: whole maps, the last val_fraction of each kind
    def _val_starts(self) -> dict[str, int]:
        totals = {k: int(self.config["mixture"].get(k, 0)) for k in KINDS}
        return {k: n - int(round(self.val_fraction * n)) for k, n in totals.items()}

    def _split_rows(self, entry: dict, split: str) -> np.ndarray:
        """Bool (num_maps,) of the shard's maps that belong to ``split``."""
        if split not in SPLITS:
            raise DatasetError(f"split must be one of {', '.join(SPLITS)}, got {split!r}")
        in_kind = entry["kind_first_map"] + np.arange(entry["num_maps"])
        val = in_kind >= self._val_from[entry["kind"]]
        return np.ones_like(val) if split == "all" else val if split == "val" else ~val

    def is_validation(self) -> np.ndarray:
        """Bool (num_maps,): whether each map (global index) is in the validation split."""
        return np.concatenate([self._split_rows(e, "val") for e in self.entries])

    def maps(self, split: str = "all") -> np.ndarray:
        """Every map of ``split`` in global index order, bool (n, H, W) (for the CAE)."""
        parts = [self.shard(i).grids()[self._split_rows(e, split)]
                 for i, e in enumerate(self.entries) if self._split_rows(e, split).any()]
        return np.concatenate(parts) if parts else np.zeros((0, self.height, self.width), bool)

    def num_sequences(self, split: str = "all") -> int:
        """Demonstrations in ``split`` (reads the shards that hold the split's maps)."""
        return sum(len(self._demo_rows(i, split)) for i in self._shards_of(split))

    def queries(self, split: str = "all") -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The demonstrations' queries of ``split`` in stored order: (map_index (D,)
        global, starts (D, 2), goals (D, 2))."""
        rows = [(self.shard(i), self._demo_rows(i, split)) for i in self._shards_of(split)]
        if not rows:
            return np.zeros(0, np.int32), np.zeros((0, 2), np.int32), np.zeros((0, 2), np.int32)
        return (np.concatenate([s.demo_map[r] for s, r in rows]).astype(np.int32),
                np.concatenate([s.start[r] for s, r in rows]).astype(np.int32),
                np.concatenate([s.goal[r] for s, r in rows]).astype(np.int32))

    def _shards_of(self, split: str) -> list[int]:
        return [i for i, e in enumerate(self.entries) if self._split_rows(e, split).any()]

    def _demo_rows(self, index: int, split: str) -> np.ndarray:
        shard, entry = self.shard(index), self.entries[index]
        keep = self._split_rows(entry, split)[shard.demo_map - entry["first_map"]]
        return np.flatnonzero(keep)

    def iterate_batches(self, batch_size: int, key=None, *, split: str = "train",
                        drop_remainder: bool = False, shards_per_pool: int = 8
                        ) -> Iterator[Batch]:
        """One pass over ``split`` in batches of ``batch_size`` padded to ``max_steps``.

        ``key`` (a JAX key or an int) shuffles: shard order, then demonstrations within
        pools of ``shards_per_pool`` shards (leftovers carry over). ``key=None`` keeps
        the stored order. The last partial batch is dropped or padded with empty rows.
        Shards are read when a pool first needs them; shards without maps of the split
        are never read.
        """
        if batch_size < 1 or shards_per_pool < 1:
            raise DatasetError(f"batch_size and shards_per_pool must be >= 1, got "
                               f"{batch_size} and {shards_per_pool}")
        rng = None if key is None else np.random.default_rng(_seed_words(key))
        order = self._shards_of(split)
        if rng is not None:
            order = [order[i] for i in rng.permutation(len(order))]
        carry: list[_Pool] = []
        for begin in range(0, len(order), shards_per_pool):
            pool = _Pool.concat(carry + [
                _Pool.from_shard(self.shard(i), self._demo_rows(i, split))
                for i in order[begin:begin + shards_per_pool]])
            if rng is not None:
                pool = pool.take(rng.permutation(pool.size))
            full = pool.size // batch_size * batch_size
            for start in range(0, full, batch_size):
                yield pool.batch(start, batch_size, self.max_steps)
            carry = [pool.take(np.arange(full, pool.size)).compact()]
        if carry and carry[0].size and not drop_remainder:
            yield carry[0].batch(0, batch_size, self.max_steps)


def _seed_words(key) -> list[int]:
    """NumPy seed words of an int or a JAX key (typed or raw uint32)."""
    if isinstance(key, (int, np.integer)):
        return [int(key)]
    if jax.dtypes.issubdtype(key.dtype, jax.dtypes.prng_key):
        key = jax.random.key_data(key)
    return np.asarray(key, np.uint32).ravel().tolist()


@dataclasses.dataclass
class _Pool:
    """Rows (demonstrations) over shared step arrays and grids; ``take`` copies no steps."""

    features: np.ndarray  # (S, 12)
    actions: np.ndarray  # (S,)
    grids: np.ndarray  # (G, H, W) bool
    begin: np.ndarray  # (n,) first step of each row
    count: np.ndarray  # (n,) its steps
    map_index: np.ndarray  # (n,) global map index
    grid_row: np.ndarray  # (n,) its row of grids

    @property
    def size(self) -> int:
        return len(self.begin)

    @classmethod
    def from_shard(cls, shard: Shard, rows: np.ndarray) -> _Pool:
        off = shard.offsets
        return cls(shard.features, shard.actions, shard.grids(), off[rows],
                   off[rows + 1] - off[rows], shard.demo_map[rows],
                   shard.demo_map[rows] - shard.entry["first_map"])

    @classmethod
    def concat(cls, pools: list[_Pool]) -> _Pool:
        step_shift = np.cumsum([0] + [len(p.actions) for p in pools[:-1]])
        grid_shift = np.cumsum([0] + [len(p.grids) for p in pools[:-1]])

        def cat(name, shifts=None):
            parts = [getattr(p, name) for p in pools]
            if shifts is not None:
                parts = [a + s for a, s in zip(parts, shifts, strict=True)]
            return np.concatenate(parts)

        return cls(cat("features"), cat("actions"), cat("grids"), cat("begin", step_shift),
                   cat("count"), cat("map_index"), cat("grid_row", grid_shift))

    def take(self, rows: np.ndarray) -> _Pool:
        return dataclasses.replace(self, begin=self.begin[rows], count=self.count[rows],
                                   map_index=self.map_index[rows],
                                   grid_row=self.grid_row[rows])

    def compact(self) -> _Pool:
        """A copy holding only this pool's own steps and grids (for the carried rows)."""
        total = int(self.count.sum())
        first = np.cumsum(self.count) - self.count
        steps = np.repeat(self.begin - first, self.count) + np.arange(total)
        grids, grid_row = np.unique(self.grid_row, return_inverse=True)
        return _Pool(self.features[steps], self.actions[steps], self.grids[grids], first,
                     self.count, self.map_index, grid_row.reshape(-1))

    def batch(self, start: int, batch_size: int, steps: int) -> Batch:
        """Rows start:start + batch_size, padded with empty rows past the pool's end."""
        rows = np.arange(start, min(start + batch_size, self.size))
        feats, acts, mask = pad_steps(self.begin[rows], self.count[rows], self.features,
                                      self.actions, steps)
        map_index = self.map_index[rows].astype(np.int32)
        grids = self.grids[self.grid_row[rows]]
        missing = batch_size - len(rows)
        if missing:
            def pad(a):
                return np.concatenate([a, np.zeros((missing, *a.shape[1:]), a.dtype)])

            feats, acts, mask, grids = pad(feats), pad(acts), pad(mask), pad(grids)
            map_index = np.concatenate([map_index, np.full(missing, -1, np.int32)])
        return Batch(feats, acts, mask, map_index, grids)
