"""Shared fixtures: one smoke training run for every test that needs trained models."""

import importlib.util
import json
import os
import shutil
import tempfile
from pathlib import Path

# One JAX compile cache on disk for the session and every process it starts (train.py,
# eval.py, notebook kernels, Dask workers), set before JAX is imported: tests build the
# same programs again and again (each closure or process compiles anew), and a fresh one
# per session keeps runs independent of each other and of ~/.cache.
# pytest-xdist's workers inherit the controller's environment, so they share its cache.
# Every program is kept, however quickly it compiled: most of the suite's take well
# under JAX's default threshold of a second (benchmarks/README.md, "The test suite").
_COMPILE_CACHE = (os.environ.get("WPN_JAX_TESTS_COMPILE_CACHE")
                  or tempfile.mkdtemp(prefix="wpn-jax-tests-jax-cache-"))
os.environ["WPN_JAX_TESTS_COMPILE_CACHE"] = _COMPILE_CACHE
os.environ["JAX_COMPILATION_CACHE_DIR"] = _COMPILE_CACHE
os.environ["JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS"] = "0"
# The suite's programs run on toy inputs, so compiling them is much of its time. LLVM at
# optimisation level 1 (XLA's default is 3) compiles XLA's CPU programs faster and runs
# them nearly as fast; level 0 compiles faster still but runs convolutions about 3x
# slower (benchmarks/README.md, "The test suite"). Floats may differ from level 3's in
# their last bits, as between machines: the oracle checks
# have tolerances, and every process the suite starts inherits the flag, so the
# bit-for-bit comparisons between processes compare like with like. LLVM's expensive
# passes are skipped too: that shortened the compile-heavy test files a little more in
# paired runs, and moved the whole suite less than the machine's noise. XLA's older
# fusion emitters (LLVM IR built directly, not through MLIR) compile these programs in
# about three quarters of the CPU time, and one LLVM module a program (not split for
# parallel code generation: the suite keeps both cores busy anyway) in about 10% less
# again (benchmarks/README.md, "The test suite"). An XLA_FLAGS that sets any of the
# flags itself is kept. benchmarks/ and users keep XLA's defaults.
for _flag, _value in (("xla_backend_optimization_level", "1"),
                      ("xla_llvm_disable_expensive_passes", "true"),
                      ("xla_cpu_use_fusion_emitters", "false"),
                      ("xla_cpu_parallel_codegen_split_count", "1")):
    if _flag not in os.environ.get("XLA_FLAGS", ""):
        os.environ["XLA_FLAGS"] = " ".join(filter(None, [os.environ.get("XLA_FLAGS"),
                                                         f"--{_flag}={_value}"]))

import jax  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from flax import nnx  # noqa: E402

from wpn_jax import data, train_state  # noqa: E402
from wpn_jax.checkpoint import load_kernels  # noqa: E402
from wpn_jax.config import load_config  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
_spec = importlib.util.spec_from_file_location("train_script", ROOT / "train.py")
train_script = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(train_script)


def pytest_unconfigure(config):
    if "PYTEST_XDIST_WORKER" not in os.environ:  # the controller, after its workers
        shutil.rmtree(_COMPILE_CACHE, ignore_errors=True)


@pytest.hookimpl(tryfirst=True)
def pytest_collection_modifyitems(items):
    """Under pytest-xdist (``-n 2 --dist loadgroup``, pyproject's addopts) a test file runs
    on one worker, so its module fixtures are built once, and the files that use the
    session's smoke training run share one worker, so it is trained once. That group, the
    longest, goes first: the other worker meanwhile runs the rest."""
    smoke_files = {item.path for item in items if "smoke_run" in item.fixturenames}
    for item in items:
        group = "smoke_run" if item.path in smoke_files else item.path.name
        item.add_marker(pytest.mark.xdist_group(group))
    if "PYTEST_XDIST_WORKER" in os.environ:  # xdist hands groups out in collection order
        items.sort(key=lambda item: item.path not in smoke_files)


@pytest.fixture(scope="session")
def smoke_run(tmp_path_factory):
    """The smoke config's dataset and one uninterrupted train.py run, its weights exported
    to ``root / "weights"``: (root, dataset dir, workdir). It checkpoints at epoch ends
    only: the tests that interrupt runs need the smoke config's checkpoint every 2 steps,
    this reference does not (its parameters are the same, its saves fewer)."""
    root = tmp_path_factory.mktemp("train")
    dataset_dir, workdir = root / "dataset", root / "full"
    data.prepare(load_config("smoke"), dataset_dir, progress=False)
    assert train_script.main(["--config", "smoke", "--workdir", str(workdir),
                              "--data", str(dataset_dir), "--export",
                              str(root / "weights"),
                              "--config.train.checkpoint_every_steps=0"]) == 0
    return root, dataset_dir, workdir


def assert_same_models(workdir, reference, models=("view",)):
    """The ``models`` the two runs selected are bit for bit the same."""
    def params(d):
        found = load_kernels(d, models)[0]
        assert sorted(found) == sorted(models), d
        return {name: jax.tree.leaves(nnx.state(m)) for name, m in found.items()}

    mine, theirs = params(workdir), params(reference)
    for name in models:
        for a, b in zip(theirs[name], mine[name], strict=True):
            np.testing.assert_array_equal(np.asarray(a), np.asarray(b), err_msg=name)


def metrics_rows(workdir, model=None):
    """The metrics.jsonl lines (every phase; only ``model``'s phases when given), timings
    left out."""
    rows = [json.loads(x) for x in (workdir / "metrics.jsonl").read_text().splitlines()]
    return [{k: v for k, v in r.items() if k != "time_s"} for r in rows
            if model is None or train_state.model_of_phase(r["model"]) == model]
