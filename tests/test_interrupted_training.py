"""train.py killed for real (SIGKILL, no handler runs): mid-run, and in the middle of an
orbax save. The rerun resumes from the last complete checkpoint and ends with the
parameters of the uninterrupted run (conftest's ``smoke_run``); a half-written step
directory is never listed, restored or loaded."""

import json
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

from conftest import ROOT, assert_same_view_kernel, train_script, view_rows

from wpn_jax import training
from wpn_jax.checkpoint import ModelCheckpoints
from wpn_jax.config import load_config

# orbax 0.12 writes step N to ``N.orbax-checkpoint-tmp`` (inside it ``meta`` and ``state``
# are written to ``*.orbax-checkpoint-tmp`` too, each renamed when complete) and renames
# it to ``N`` last. Older orbax added ``-<timestamp>``.
TMP = ".orbax-checkpoint-tmp"

# Runs train.py as __main__ with one rename of orbax's made fatal: SIGKILL just before
# the rename that completes ``state`` of step KILL_STEP of the view kernel, so that the
# step is left half-written (``meta`` written, ``state`` still a temporary directory).
KILL_DURING_SAVE = f"""
import os, runpy, signal, sys
from pathlib import Path
KILL_STEP = sys.argv.pop(1)
real_rename = os.rename
def rename(src, dst, *args, **kwargs):
    src, dst = Path(src), Path(dst)
    if (dst.name == "state" and src.parent.name == KILL_STEP + "{TMP}"
            and src.parent.parent.name == "view"):
        os.kill(os.getpid(), signal.SIGKILL)
    return real_rename(src, dst, *args, **kwargs)
os.rename = rename
sys.argv = [sys.argv[1], *sys.argv[2:]]
runpy.run_path(sys.argv[0], run_name="__main__")
"""


def _args(workdir, dataset_dir):
    return ["--config", "smoke", "--workdir", str(workdir), "--data", str(dataset_dir),
            "--models", "view"]


def _steps(directory: Path) -> list[int]:
    if not directory.is_dir():
        return []
    return sorted(int(p.name) for p in directory.iterdir() if p.name.isdigit())


def _phases(workdir: Path) -> list[str]:
    path = workdir / "metrics.jsonl"
    lines = path.read_text().splitlines() if path.exists() else []
    return [json.loads(line)["model"] for line in lines if line]


def test_sigkill_mid_run_resumes_to_the_uninterrupted_parameters(smoke_run):
    root, dataset_dir, full = smoke_run
    workdir = root / "sigkilled"
    view = workdir / "checkpoints" / "view"
    proc = subprocess.Popen([sys.executable, str(ROOT / "train.py"),
                             *_args(workdir, dataset_dir)], cwd=ROOT,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    began = time.monotonic()
    try:
        while proc.poll() is None and not _steps(view) and time.monotonic() - began < 300:
            time.sleep(0.005)
        proc.send_signal(signal.SIGKILL)
    finally:
        proc.wait()
    assert proc.returncode == -signal.SIGKILL, "train.py ended before the kill"
    # Killed mid-run: a view checkpoint exists; the DAgger round (the last view phase)
    # was neither logged nor saved.
    assert _steps(view)
    final = training.final_phase(load_config("smoke"), "view")
    assert final == "view-dagger1"
    assert final not in _phases(workdir)
    assert not _steps(workdir / "checkpoints" / final)
    assert train_script.main(_args(workdir, dataset_dir)) == 0
    assert_same_view_kernel(workdir, full)
    assert view_rows(workdir) == view_rows(full)


def test_sigkill_during_a_save_leaves_a_step_that_is_never_loaded(smoke_run, tmp_path):
    root, dataset_dir, full = smoke_run
    workdir = root / "killed-saving"
    view = workdir / "checkpoints" / "view"
    script = tmp_path / "kill_during_save.py"
    script.write_text(KILL_DURING_SAVE)
    done = subprocess.run([sys.executable, str(script), "4", str(ROOT / "train.py"),
                           *_args(workdir, dataset_dir)], cwd=ROOT, capture_output=True,
                          text=True, timeout=300)
    assert done.returncode == -signal.SIGKILL, done.stderr[-2000:]
    # What orbax left: step 2 complete, step 4 half-written under its temporary name.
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
    assert "view" not in _phases(workdir)
    # The rerun starts from step 2 and saves step 4 again over the leftover.
    assert train_script.main(_args(workdir, dataset_dir)) == 0
    assert_same_view_kernel(workdir, full)
    assert view_rows(workdir) == view_rows(full)

    # A finished run with a half-written later step in every directory load_kernels
    # reads (the last phase and the best-epoch copies) loads its complete checkpoints.
    copy = tmp_path / "finished"
    shutil.copytree(full, copy)
    for directory in (copy / "checkpoints").iterdir():
        if training.model_of_phase(directory.name.removesuffix("-best")) != "view":
            continue
        latest = max(_steps(directory))
        for name in (f"{latest + 2}{TMP}", f"{latest + 4}{TMP}-1765620000"):
            shutil.copytree(leftover, directory / name)
        ckpt = ModelCheckpoints(copy, directory.name)
        try:
            assert ckpt.latest_step() == latest, directory.name
        finally:
            ckpt.close()
    assert_same_view_kernel(copy, full)
