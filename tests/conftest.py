"""Shared fixtures: one smoke training run for every test that needs trained models."""

import importlib.util
from pathlib import Path

import pytest

from wpn_jax import data
from wpn_jax.config import load_config

ROOT = Path(__file__).resolve().parent.parent
_spec = importlib.util.spec_from_file_location("train_script", ROOT / "train.py")
train_script = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(train_script)


@pytest.fixture(scope="session")
def smoke_run(tmp_path_factory):
    """The smoke config's dataset and one uninterrupted train.py run, its weights exported
    to ``root / "weights"``: (root, dataset dir, workdir)."""
    root = tmp_path_factory.mktemp("train")
    dataset_dir, workdir = root / "dataset", root / "full"
    data.prepare(load_config("smoke"), dataset_dir, progress=False)
    assert train_script.main(["--config", "smoke", "--workdir", str(workdir),
                              "--data", str(dataset_dir), "--export",
                              str(root / "weights")]) == 0
    return root, dataset_dir, workdir
