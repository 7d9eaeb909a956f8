"""train.py end to end on the smoke config: logs, checkpoints, resume, bad checkpoints;
and the CAE's latent carries the map."""

import json
import os
import shutil
import signal

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import train_script
from flax import nnx

from wpn_jax import data, maps, training
from wpn_jax.checkpoint import CheckpointError, ModelCheckpoints, export_weights, load_kernels
from wpn_jax.config import load_config


def _params(model):
    return jax.tree.leaves(nnx.state(model))


def test_smoke_trains_end_to_end(smoke_run):
    _, dataset_dir, workdir = smoke_run
    config = load_config("smoke")
    rows = [json.loads(line) for line in (workdir / "metrics.jsonl").read_text().splitlines()]
    expected = [("cae", e) for e in (1, 2)] + [("view", e) for e in (1, 2)] + [
        ("map", e) for e in (1, 2)]
    assert [(r["model"], r["epoch"]) for r in rows] == expected
    for r in rows:
        assert {"model", "epoch", "train_loss", "val_loss", "val_accuracy"} <= set(r)
        assert np.isfinite(r["train_loss"]) and np.isfinite(r["val_loss"])
        assert (r["val_accuracy"] is None) == (r["model"] == "cae")
    for name in ("cae", "view", "map"):
        assert (workdir / f"curves_{name}.png").stat().st_size > 0
    assert list((workdir / "tb").glob("events.out.tfevents.*"))
    assert json.loads((workdir / "config.json").read_text())["name"] == "smoke"
    # A rerun finds every model finished: nothing trained, nothing logged twice.
    assert train_script.main(["--config", "smoke", "--workdir", str(workdir),
                              "--data", str(dataset_dir)]) == 0
    assert len((workdir / "metrics.jsonl").read_text().splitlines()) == len(rows)
    models, saved = load_kernels(workdir)
    assert set(models) == {"cae", "view", "map"} and saved.train.to_dict() == (
        config.train.to_dict())


def test_checkpoint_round_trips(smoke_run, tmp_path):
    _, _, workdir = smoke_run
    config = load_config("smoke")
    view = load_kernels(workdir, ["view"])[0]["view"]
    _, params, stats = nnx.split(view, nnx.Param, nnx.BatchStat)
    state = training.init_state_like(config, "view", params, stats)
    ckpt = ModelCheckpoints(tmp_path, "view")
    ckpt.save(7, state, {"epoch": 1, "batch": 0, "step": 7, "done": True})
    fresh = training.make_train(config, "view").init()
    restored, meta = ckpt.restore(fresh)
    ckpt.close()
    assert meta["step"] == 7
    for a, b in zip(jax.tree.leaves(restored), jax.tree.leaves(state), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


def test_resume_after_interruption_gives_the_same_parameters(smoke_run, capsys):
    root, dataset_dir, full = smoke_run
    workdir = root / "resumed"
    args = ["--config", "smoke", "--workdir", str(workdir), "--data", str(dataset_dir),
            "--models", "view"]
    # Stops (the Ctrl-C path) mid-epoch 1, off the periodic checkpoint steps.
    assert train_script.main(args + ["--config.train.stop_after_steps=3"]) == 130
    assert "rerun the same command to resume" in capsys.readouterr().err
    assert train_script.main(args) == 0
    ref, got = load_kernels(full, ["view"])[0]["view"], load_kernels(workdir, ["view"])[0]["view"]
    for a, b in zip(_params(ref), _params(got), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))

    def view_rows(d):
        rows = [json.loads(x) for x in (d / "metrics.jsonl").read_text().splitlines()]
        return [{k: v for k, v in r.items() if k != "time_s"} for r in rows
                if r["model"] == "view"]

    assert view_rows(workdir) == view_rows(full)


def test_checkpoint_of_another_config_lists_the_fields(smoke_run, capsys):
    _, dataset_dir, workdir = smoke_run
    config = load_config("smoke", ["train.hidden_size=4", "data.seed=3"])
    with pytest.raises(CheckpointError, match=r"data.seed: 0 saved, 3 now.*train.hidden_size"):
        training.run(config, workdir, data.Dataset.open(dataset_dir))
    assert train_script.main(["--config", "smoke", "--workdir", str(workdir), "--data",
                              str(dataset_dir), "--config.train.hidden_size=4"]) == 2
    assert "train.hidden_size: 8 saved, 4 now" in capsys.readouterr().err


def test_corrupt_checkpoint_is_a_clear_error(smoke_run, tmp_path):
    _, _, workdir = smoke_run
    broken = tmp_path / "broken"
    shutil.copytree(workdir, broken)
    step_dir = broken / "checkpoints" / "view" / str(
        max(int(p.name) for p in (broken / "checkpoints" / "view").iterdir()
            if p.name.isdigit()))
    files = sorted(p for p in (step_dir / "state").rglob("*") if p.is_file())
    for p in files:
        if p.stat().st_size > 0:
            p.write_bytes(p.read_bytes()[: p.stat().st_size // 2])
    with pytest.raises(CheckpointError, match=str(step_dir)):
        load_kernels(broken, ["view"])


def test_bad_command_lines_exit_2(capsys):
    assert train_script.main(["--config", "house65"]) == 2
    assert "known configs" in capsys.readouterr().err
    assert train_script.main(["--config", "smoke", "--config.train.epochz=1"]) == 2
    assert train_script.main(["--config", "smoke", "--models", "cae,vin"]) == 2


def test_latent_carries_the_map():
    """Held-out house maps: the decoder's reconstruction beats the mean map (fast version:
    16x16 maps, a 1x1 bottleneck, 200 training maps; about 0.74 of the mean map's MSE)."""
    config = load_config("smoke", ["train.cae_learning_rate=0.003"])
    grids = np.asarray(maps.generate(jax.random.key(0), "house", 16, 16, num_maps=240).grid)
    x = np.asarray(training.cae_inputs(grids, 16), np.float32)
    train_x, val_x = x[:200], x[200:]
    fns = training.make_train(config, "cae")
    state = fns.init()
    for epoch in range(40):
        for batch in training.cae_batches(train_x, 40, jax.random.key(epoch)):
            state = fns.train_step(state, *batch)
    cae = training.to_model(fns, state)
    recon = np.asarray(jax.jit(lambda s, v: nnx.merge(*s)(v))(nnx.split(cae), jnp.asarray(val_x)))
    model_mse = float(((recon - val_x) ** 2).mean())
    mean_mse = float(((train_x.mean(0) - val_x) ** 2).mean())
    assert model_mse < 0.85 * mean_mse, (model_mse, mean_mse)


def test_exported_weights_load_as_the_run_and_are_small(smoke_run):
    root, _, workdir = smoke_run
    dest = root / "weights"
    shipped, config = load_kernels(dest)
    trained, _ = load_kernels(workdir)
    assert config.name == "smoke" and set(shipped) == {"cae", "view", "map"}
    for name in shipped:
        for a, b in zip(_params(shipped[name]), _params(trained[name]), strict=True):
            np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    assert (dest / "metrics.jsonl").read_text() == (workdir / "metrics.jsonl").read_text()
    # No optimizer state: smaller than one training checkpoint of the CAE.
    def size(d):
        return sum(p.stat().st_size for p in d.rglob("*") if p.is_file())
    cae_checkpoint = max((workdir / "checkpoints" / "cae").iterdir(), key=lambda p: p.name)
    assert size(dest / "cae") < size(cae_checkpoint)


def test_export_refuses_an_unfinished_model(smoke_run, tmp_path, capsys):
    root, dataset_dir, _ = smoke_run
    workdir = root / "unfinished"
    args = ["--config", "smoke", "--workdir", str(workdir), "--data", str(dataset_dir),
            "--models", "view"]
    assert train_script.main(args + ["--config.train.stop_after_steps=2"]) == 130
    with pytest.raises(CheckpointError, match="view has not finished training"):
        export_weights(workdir, tmp_path / "out", ["view"])
    assert not (tmp_path / "out").exists()
    with pytest.raises(CheckpointError, match="not a training run or exported weights"):
        load_kernels(tmp_path)


def test_ctrl_c_during_a_save_waits_for_it(tmp_path, monkeypatch):
    """SIGINT arriving while orbax writes: the save completes, then KeyboardInterrupt."""
    config = load_config("smoke")
    state = training.make_train(config, "view").init()
    ckpt = ModelCheckpoints(tmp_path, "view")
    real_save = ckpt.manager.save

    def save_interrupted(*args, **kwargs):
        os.kill(os.getpid(), signal.SIGINT)
        return real_save(*args, **kwargs)

    monkeypatch.setattr(ckpt.manager, "save", save_interrupted)
    with pytest.raises(KeyboardInterrupt):
        ckpt.save(3, state, {"epoch": 0, "batch": 3, "step": 3, "done": False})
    assert ckpt.latest_step() == 3
    _, meta = ckpt.restore(state)
    ckpt.close()
    assert meta["batch"] == 3
