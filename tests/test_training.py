"""train.py end to end on the smoke config: logs, checkpoints, resume, bad checkpoints;
and the CAE's latent carries the map."""

import json
import shutil
import signal
import warnings

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import assert_same_models, metrics_rows, train_script
from flax import nnx

from wpn_jax import data, maps, train_state, training
from wpn_jax.checkpoint import (
    CheckpointError,
    ModelCheckpoints,
    export_weights,
    import_weights,
    load_kernels,
)
from wpn_jax.config import load_config


def _params(model):
    return jax.tree.leaves(nnx.state(model))


def test_smoke_trains_end_to_end(smoke_run):
    _, dataset_dir, workdir = smoke_run
    config = load_config("smoke")
    rows = [json.loads(line) for line in (workdir / "metrics.jsonl").read_text().splitlines()]
    # The kernels' own 2 epochs, then the smoke config's one DAgger round of 1 epoch.
    expected = [("cae", e) for e in (1, 2)] + [("view", e) for e in (1, 2)] + [
        ("view-dagger1", 1)] + [("map", e) for e in (1, 2)] + [("map-dagger1", 1)]
    assert [(r["model"], r["epoch"]) for r in rows] == expected
    for r in rows:
        assert {"model", "epoch", "train_loss", "val_loss", "val_accuracy"} <= set(r)
        assert np.isfinite(r["train_loss"]) and np.isfinite(r["val_loss"])
        assert (r["val_accuracy"] is None) == (r["model"] == "cae")
        assert ("val_rollout_success" in r) == (r["model"] != "cae")
    # A DAgger epoch holds the demonstrations and as many recovery sequences.
    steps = {r["model"]: r["step"] for r in rows}
    assert steps["view-dagger1"] > steps["view"] // config.train.view_epochs * 1.5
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
    state = train_state.init_state_like(config, "view", params, stats)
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
    # Stops (the Ctrl-C path) after 5 steps of a phase, off the periodic checkpoint steps:
    # mid-epoch 1 of the view kernel, then in its second epoch, then mid DAgger round 1.
    for _ in range(3):
        assert train_script.main(args + ["--config.train.stop_after_steps=5"]) == 130
        assert "rerun the same command to resume" in capsys.readouterr().err
    assert train_script.main(args) == 0
    assert_same_models(workdir, full)
    assert metrics_rows(workdir, "view") == metrics_rows(full, "view")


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
    last = broken / "checkpoints" / train_state.final_phase(load_config("smoke"), "view")
    step_dir = last / str(max(int(p.name) for p in last.iterdir() if p.name.isdigit()))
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
    """Held-out block maps: the decoder's reconstruction beats the mean map (fast version:
    16x16 maps, a 1x1 bottleneck, 200 training maps; about 0.67 of the mean map's MSE).
    Block maps, not houses: PathBench's house rule makes 16x16 houses of many small rooms
    that 200 maps do not teach a bottleneck this small (about 1.0 of the mean map's)."""
    config = load_config("smoke", ["train.cae_learning_rate=0.003"])
    grids = np.asarray(maps.generate(jax.random.key(0), "block", 16, 16, num_maps=240).grid)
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


def test_training_goes_on_from_exported_weights(smoke_run, tmp_path, capsys):
    root, dataset_dir, full = smoke_run
    args = ["--config", "smoke", "--data", str(dataset_dir), "--models", "view",
            "--start-from", str(root / "weights")]
    # Another experiment's weights are refused, naming the field; with kernels of another
    # size the CAE alone is taken.
    assert train_script.main(args + ["--workdir", str(tmp_path / "other"),
                                     "--config.train.latent_size=8"]) == 2
    assert "train.latent_size: 16 saved, 8 now" in capsys.readouterr().err
    wider = load_config("smoke", ["train.hidden_size=4"])
    assert import_weights(root / "weights", tmp_path / "wider", wider) == ["cae"]
    # The smoke weights are DAgger round 1's: with 2 rounds only round 2 trains.
    workdir = tmp_path / "more"
    assert train_script.main(args + ["--workdir", str(workdir),
                                     "--config.train.dagger_rounds=2"]) == 0
    rows = [json.loads(x) for x in (workdir / "metrics.jsonl").read_text().splitlines()]
    source = [json.loads(x) for x in (full / "metrics.jsonl").read_text().splitlines()]
    source = [r for r in source if train_state.model_of_phase(r["model"]) == "view"]
    assert rows[:len(source)] == source  # the view kernel's records, then round 2's
    assert [(r["model"], r["epoch"]) for r in rows[len(source):]] == [("view-dagger2", 1)]
    config = load_config("smoke", ["train.dagger_rounds=2"])
    exported = load_kernels(root / "weights", ["view"])[0]["view"]
    graphdef, params, stats = nnx.split(exported, nnx.Param, nnx.BatchStat)
    like = train_state.init_state_like(config, "view", params, stats)
    ckpt = ModelCheckpoints(workdir, "view-dagger1")
    imported, meta = ckpt.restore(like)
    ckpt.close()
    assert meta["done"]
    for a, b in zip(jax.tree.leaves(imported["params"]), jax.tree.leaves(params), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    final = load_kernels(workdir, ["view"])[0]["view"]
    assert any(not np.array_equal(np.asarray(a), np.asarray(b))
               for a, b in zip(_params(final), _params(exported), strict=True))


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
        # raise_signal: delivered to this thread at once (one sent to the process may
        # land on one of orbax's or JAX's threads).
        signal.raise_signal(signal.SIGINT)
        return real_save(*args, **kwargs)

    monkeypatch.setattr(ckpt.manager, "save", save_interrupted)
    # The deferral hands the signal to the handler it found: Python's Ctrl-C handler here.
    # In whole-suite runs (xdist) this worker has held SIG_IGN at this point, left by
    # something earlier in it not yet found; the warning names such a handler.
    inherited = signal.signal(signal.SIGINT, signal.default_int_handler)
    if inherited is not signal.default_int_handler:
        warnings.warn(f"SIGINT's handler was {inherited!r} before this test", stacklevel=1)
    try:
        with pytest.raises(KeyboardInterrupt):
            ckpt.save(3, state, {"epoch": 0, "batch": 3, "step": 3, "done": False})
    finally:
        signal.signal(signal.SIGINT, inherited)
    assert ckpt.latest_step() == 3
    _, meta = ckpt.restore(state)
    ckpt.close()
    assert meta["batch"] == 3


def test_a_torn_last_log_line_is_dropped_on_resume(tmp_path):
    """A kill in the middle of an append leaves half a line: resuming drops it."""
    logger = training.Logger(tmp_path)
    lines = [{"model": "view", "epoch": e, "train_loss": 1.0} for e in (1, 2)]
    logger.path.write_text("".join(json.dumps(r) + "\n" for r in lines) + '{"model": "vi')
    assert logger.records() == lines
    logger.forget("view", after_epoch=2)
    assert logger.path.read_text() == "".join(json.dumps(r) + "\n" for r in lines)


def test_recomputed_batch_stats_are_kept_only_where_they_help(smoke_run, tmp_path, capsys):
    root, dataset_dir, _ = smoke_run
    weights = tmp_path / "weights"
    shutil.copytree(root / "weights", weights)
    before = {n: m for n, m in load_kernels(weights)[0].items()}
    assert train_script.main(["--config", "smoke", "--data", str(dataset_dir),
                              "--recompute-batch-stats", str(weights),
                              "--stats-batches", "3"]) == 0
    report = json.loads((weights / training.BATCH_STATS_RECORD).read_text())
    assert set(report) == {"view", "map"}
    after = load_kernels(weights)[0]
    printed = capsys.readouterr().out
    for name in ("view", "map"):
        assert f"{name}: validation rollout success" in printed
        old, new = (np.asarray(m.norm_in.mean[...]) for m in (before[name], after[name]))
        assert report[name]["kept"] == (report[name]["after"] > report[name]["before"])
        assert np.array_equal(old, new) != report[name]["kept"]
        for a, b in zip(jax.tree.leaves(nnx.state(before[name], nnx.Param)),
                        jax.tree.leaves(nnx.state(after[name], nnx.Param)), strict=True):
            np.testing.assert_array_equal(np.asarray(a), np.asarray(b))  # weights untouched
    # The CAE is rewritten unchanged.
    for a, b in zip(jax.tree.leaves(nnx.state(before["cae"])),
                    jax.tree.leaves(nnx.state(after["cae"])), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
