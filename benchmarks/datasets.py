"""Dataset generation: wall time, peak memory and size on disk of a config's dataset.

    python benchmarks/datasets.py [--config mixed64] [--out DIR] [--compression]

Makes the config's demonstration dataset from scratch (in a temp directory unless
``--out``, which is overwritten), in this process, compile time included, and reports
wall time (also split into maps + queries, A*, features and writing), peak RSS
(``resource.getrusage``, the whole process), size on disk and the manifest's counts. Then
one epoch of reading: ``Dataset.open`` and every training batch of 50, shuffled.
``--compression`` also times ``np.savez_compressed`` on every shard, for comparison with
the uncompressed shards the library writes. Target (30k 64x64 set, mixed64): <= 120 s.
"""

from __future__ import annotations

import time

STARTED = time.perf_counter()  # before the imports: JAX's import is part of a real run

import argparse  # noqa: E402
import collections  # noqa: E402
import functools  # noqa: E402
import io  # noqa: E402
import resource  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
from pathlib import Path  # noqa: E402

import jax  # noqa: E402
import numpy as np  # noqa: E402

from wpn_jax import data  # noqa: E402
from wpn_jax.config import load_config, split_config_overrides  # noqa: E402

PHASES = {"_maps_and_queries": "maps + queries (JAX)", "_solve": "A* (numba)",
          "step_features": "features (JAX)", "write_shard": "writing shards"}


def timed_phases() -> collections.Counter:
    """Wrap the generation's phases so that each call adds its seconds to the counter."""
    seconds = collections.Counter()

    def wrap(name, fn):
        @functools.wraps(fn)
        def timed(*args, **kwargs):
            began = time.perf_counter()
            out = fn(*args, **kwargs)
            seconds[name] += time.perf_counter() - began
            return out

        return timed

    for name in PHASES:
        setattr(data, name, wrap(name, getattr(data, name)))
    return seconds


def peak_rss_mib() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024  # KiB on Linux


def read_epoch(directory: Path, batch_size: int) -> tuple[float, int]:
    began = time.perf_counter()
    dataset = data.Dataset.open(directory)
    batches = sum(1 for _ in dataset.iterate_batches(batch_size, jax.random.key(0)))
    return time.perf_counter() - began, batches


def compressed(directory: Path) -> tuple[int, float]:
    """(bytes, seconds) of np.savez_compressed over every shard's arrays."""
    total, seconds = 0, 0.0
    for path in sorted(directory.glob("shard-*.npz")):
        with np.load(path) as npz:
            arrays = {k: npz[k] for k in npz.files}
        buffer = io.BytesIO()
        began = time.perf_counter()
        np.savez_compressed(buffer, **arrays)
        seconds += time.perf_counter() - began
        total += buffer.tell()
    return total, seconds


def main() -> None:
    overrides, rest = split_config_overrides(sys.argv[1:])
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--config", default="mixed64")
    parser.add_argument("--out", type=Path, default=None, help="(overwritten) dataset dir")
    parser.add_argument("--batch-size", type=int, default=50)
    parser.add_argument("--compression", action="store_true")
    args = parser.parse_args(rest)
    config = load_config(args.config, overrides)
    tmp = tempfile.TemporaryDirectory(prefix="wpn-datasets-") if args.out is None else None
    directory = Path(tmp.name) / config.name if tmp else args.out
    seconds = timed_phases()
    imported = time.perf_counter() - STARTED
    began = time.perf_counter()
    dataset = data.prepare(config, directory, overwrite=True)
    wall = time.perf_counter() - began
    peak = peak_rss_mib()
    stats = dataset.stats()
    disk = sum(p.stat().st_size for p in directory.iterdir())
    read_s, batches = read_epoch(directory, args.batch_size)

    print(f"\nconfig {config.name}: {config.data.height}x{config.data.width}, "
          f"{dict(config.data.mixture)}, jax {jax.__version__}, "
          f"{len(dataset.entries)} shards")
    print("| measure | value |\n|---|---:|")
    rows = [("generation wall time (s), compile included", f"{wall:.1f}"),
            ("process wall time incl. imports (s)", f"{wall + imported:.1f}"),
            *((f"  {label} (s)", f"{seconds[name]:.1f}") for name, label in PHASES.items()),
            ("peak RSS (MiB)", f"{peak:,.0f}"),
            ("size on disk (MB)", f"{disk / 1e6:.1f}"),
            *((k, f"{v:,}") for k, v in stats.items() if k != "bytes"),
            (f"one training epoch read, batch {args.batch_size} (s)", f"{read_s:.1f}"),
            ("training batches", f"{batches:,}")]
    if args.compression:
        size, comp_s = compressed(directory)
        rows += [("savez_compressed size (MB)", f"{size / 1e6:.1f}"),
                 ("savez_compressed time (s)", f"{comp_s:.1f}")]
    for name, value in rows:
        print(f"| {name} | {value} |")
    if tmp:
        tmp.cleanup()


if __name__ == "__main__":
    main()
