"""train.py killed for real (SIGKILL, no handler runs) in each training phase: mid-CAE,
inside an orbax save of the view kernel, mid-map kernel. One run is killed three times
and resumed each time; it ends with the parameters and metrics of the uninterrupted run
(conftest's ``smoke_run``). A half-written step directory is never listed, restored or
loaded. Why one chain of kills: each killed process pays JAX's start and compiles anew,
and the resumed chain trains every phase once, as the reference did."""

import json
import shutil
import signal
import subprocess
import sys
from pathlib import Path

from conftest import ROOT, assert_same_models, metrics_rows, train_script

from wpn_jax import training
from wpn_jax.checkpoint import MODELS, ModelCheckpoints
from wpn_jax.config import load_config

# orbax 0.12 writes step N to ``N.orbax-checkpoint-tmp`` (inside it ``meta`` and ``state``
# are written to ``*.orbax-checkpoint-tmp`` too, each renamed when complete) and renames
# it to ``N`` last. Older orbax added ``-<timestamp>``.
TMP = ".orbax-checkpoint-tmp"

# Runs train.py as __main__ with one rename of orbax's made fatal. ``PHASE:STEP:saving``
# SIGKILLs just before the rename that completes ``state`` of that step (the step is left
# half-written: ``meta`` written, ``state`` still a temporary directory);
# ``PHASE:STEP:saved`` just after the rename that completes the step (killed mid-epoch
# with that checkpoint whole).
KILL_AT = f"""
import os, runpy, signal, sys
from pathlib import Path
PHASE, STEP, WHEN = sys.argv.pop(1).split(":")
real_rename = os.rename
def rename(src, dst, *args, **kwargs):
    src, dst = Path(src), Path(dst)
    if (WHEN == "saving" and dst.name == "state" and src.parent.name == STEP + "{TMP}"
            and src.parent.parent.name == PHASE):
        os.kill(os.getpid(), signal.SIGKILL)
    out = real_rename(src, dst, *args, **kwargs)
    if WHEN == "saved" and dst.name == STEP and dst.parent.name == PHASE:
        os.kill(os.getpid(), signal.SIGKILL)
    return out
os.rename = rename
sys.argv = [sys.argv[1], *sys.argv[2:]]
runpy.run_path(sys.argv[0], run_name="__main__")
"""


def _args(workdir, dataset_dir):
    return ["--config", "smoke", "--workdir", str(workdir), "--data", str(dataset_dir)]


def _steps(directory: Path) -> list[int]:
    if not directory.is_dir():
        return []
    return sorted(int(p.name) for p in directory.iterdir() if p.name.isdigit())


def _phases(workdir: Path) -> list[str]:
    path = workdir / "metrics.jsonl"
    lines = path.read_text().splitlines() if path.exists() else []
    return [json.loads(line)["model"] for line in lines if line]


def _killed_at(point: str, workdir: Path, dataset_dir: Path, script: Path) -> None:
    # The killed processes share the session's JAX compile cache (conftest): each would
    # otherwise compile again every step function its predecessor compiled.
    done = subprocess.run([sys.executable, str(script), point, str(ROOT / "train.py"),
                           *_args(workdir, dataset_dir)], cwd=ROOT, capture_output=True,
                          text=True, timeout=600)
    assert done.returncode == -signal.SIGKILL, f"{point}: {done.stderr[-2000:]}"


def test_sigkill_in_every_phase_resumes_to_the_uninterrupted_parameters(smoke_run, tmp_path):
    root, dataset_dir, full = smoke_run
    workdir = tmp_path / "killed"
    checkpoints = workdir / "checkpoints"
    script = tmp_path / "kill_at.py"
    script.write_text(KILL_AT)
    config = load_config("smoke")

    # 1. Mid-CAE: killed just after its step-2 checkpoint, inside epoch 1.
    _killed_at("cae:2:saved", workdir, dataset_dir, script)
    assert _steps(checkpoints / "cae") == [2] and _phases(workdir) == []
    assert not (checkpoints / "view").exists()

    # 2. Inside a save of the view kernel: step 2 complete, step 4 half-written under
    # orbax's temporary name; the CAE is finished and the DAgger round not begun.
    _killed_at("view:4:saving", workdir, dataset_dir, script)
    view = checkpoints / "view"
    half = view / f"4{TMP}"
    assert _steps(view) == [2]
    assert half.is_dir() and (half / f"state{TMP}").is_dir()
    assert not (half / "state").exists() and (half / "meta").is_dir()
    leftover = tmp_path / "leftover"
    shutil.copytree(half, leftover)
    ckpt = ModelCheckpoints(workdir, "view")
    try:
        assert ckpt.latest_step() == 2 and ckpt.manager.all_steps() == [2]
    finally:
        ckpt.close()
    assert ModelCheckpoints.read_meta(workdir, "view")["step"] == 2
    assert ModelCheckpoints.finished(workdir, "cae")
    assert "cae" in _phases(workdir) and "view" not in _phases(workdir)
    assert not _steps(checkpoints / training.final_phase(config, "view"))

    # 3. Mid-map kernel: killed just after its step-4 checkpoint (the rerun resumed the
    # view kernel from step 2, over the leftover, and finished it).
    _killed_at("map:4:saved", workdir, dataset_dir, script)
    assert max(_steps(checkpoints / "map")) == 4
    assert ModelCheckpoints.finished(workdir, training.final_phase(config, "view"))
    assert "map" not in _phases(workdir)

    # The last rerun finishes from there: the uninterrupted run's models and log lines.
    assert train_script.main(_args(workdir, dataset_dir)) == 0
    assert_same_models(workdir, full, MODELS)
    assert metrics_rows(workdir) == metrics_rows(full)

    # A finished run with a half-written later step in every directory load_kernels
    # reads (each model's last phase and the best-epoch copies) loads its complete ones.
    copy = tmp_path / "finished"
    shutil.copytree(full, copy)
    for directory in (copy / "checkpoints").iterdir():
        latest = max(_steps(directory))
        for name in (f"{latest + 2}{TMP}", f"{latest + 4}{TMP}-1765620000"):
            shutil.copytree(leftover, directory / name)
        ckpt = ModelCheckpoints(copy, directory.name)
        try:
            assert ckpt.latest_step() == latest, directory.name
        finally:
            ckpt.close()
    assert_same_models(copy, full, MODELS)
