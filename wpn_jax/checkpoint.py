"""Orbax checkpoints of the CAE and the LSTM kernels, with the config saved beside them.

A workdir holds ``config.json`` (the experiment config) and ``checkpoints/<model>/<step>``
(orbax ``CheckpointManager`` directories: written to a temporary name and renamed when
complete, so a half-written checkpoint is never listed or loaded). Each checkpoint has
``state`` (parameters, BatchNorm statistics, optimizer state, epoch sums) and ``meta``
(epoch, batch within the epoch, step, done).
"""

from __future__ import annotations

import json
from pathlib import Path

import jax
import ml_collections
import orbax.checkpoint as ocp
from flax import nnx

from wpn_jax.atomic import write_text_atomic
from wpn_jax.errors import WpnError

CONFIG_FILE = "config.json"
# Fields that change no trained bit of what is already saved: more epochs continue a
# run; logging, stopping and evaluation settings do not touch the trajectory.
IGNORED = ("name", "eval", "train.cae_epochs", "train.view_epochs", "train.map_epochs",
           "train.checkpoint_every_steps", "train.stop_after_steps", "train.progress")
MODELS = ("cae", "view", "map")


class CheckpointError(WpnError, ValueError):
    """A checkpoint of another config, or one that cannot be read."""


def _flatten(tree, prefix="") -> dict:
    out = {}
    for key, value in tree.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            out.update(_flatten(value, name + "."))
        else:
            out[name] = list(value) if isinstance(value, tuple) else value
    return out


def _ignored(field: str) -> bool:
    return any(field == p or field.startswith(p + ".") for p in IGNORED)


def config_differences(saved: dict, config: dict) -> list[str]:
    """Fields (that matter) whose values differ: ``'field: saved -> now'``."""
    old, new = _flatten(saved), _flatten(json.loads(json.dumps(config)))
    return [f"{k}: {old.get(k)!r} saved, {new.get(k)!r} now"
            for k in sorted(set(old) | set(new)) if not _ignored(k) and old.get(k) != new.get(k)]


def save_or_check_config(workdir: Path, config: ml_collections.ConfigDict) -> None:
    """Write ``config.json`` in a new workdir; in an old one, fail if fields that matter
    differ (then the checkpoints there belong to another experiment)."""
    path = Path(workdir) / CONFIG_FILE
    cfg = config.to_dict()
    if path.exists():
        try:
            saved = json.loads(path.read_text())
        except (OSError, ValueError) as err:
            raise CheckpointError(f"{path}: unreadable ({err}); delete {workdir} to start "
                                  "over") from None
        diff = config_differences(saved, cfg)
        if diff:
            raise CheckpointError(f"{workdir} holds a run of another config; differing "
                                  f"fields: {'; '.join(diff)} (use another --workdir)")
        return
    path.parent.mkdir(parents=True, exist_ok=True)
    write_text_atomic(path, json.dumps(cfg, indent=1, sort_keys=True))


def load_config(workdir: Path) -> ml_collections.ConfigDict:
    """The config saved in ``workdir``."""
    path = Path(workdir) / CONFIG_FILE
    try:
        return ml_collections.ConfigDict(json.loads(path.read_text()))
    except (OSError, ValueError) as err:
        raise CheckpointError(f"{path}: cannot read the run's config ({err})") from None


class ModelCheckpoints:
    """The checkpoints of one model in ``workdir/checkpoints/<name>`` (last two kept)."""

    def __init__(self, workdir: Path, name: str):
        self.directory = (Path(workdir) / "checkpoints" / name).resolve()
        options = ocp.CheckpointManagerOptions(max_to_keep=2, create=True,
                                               enable_async_checkpointing=False)
        self.manager = ocp.CheckpointManager(self.directory, options=options)

    def latest_step(self) -> int | None:
        return self.manager.latest_step()

    def save(self, step: int, state, meta: dict) -> None:
        if step in self.manager.all_steps():
            self.manager.delete(step)  # e.g. an epoch end right after a periodic save
        self.manager.save(step, args=ocp.args.Composite(
            state=ocp.args.StandardSave(state), meta=ocp.args.JsonSave(meta)), force=True)
        self.manager.wait_until_finished()

    def restore(self, like, step: int | None = None):
        """(state, meta) of ``step`` (default: the latest), shaped like ``like``."""
        step = self.latest_step() if step is None else step
        abstract = jax.tree.map(ocp.utils.to_shape_dtype_struct, like)
        try:
            out = self.manager.restore(step, args=ocp.args.Composite(
                state=ocp.args.StandardRestore(abstract), meta=ocp.args.JsonRestore()))
            state, meta = out["state"], out["meta"]
            if jax.tree.structure(state) != jax.tree.structure(like) or any(
                    a.shape != b.shape for a, b in zip(jax.tree.leaves(state),
                                                      jax.tree.leaves(like), strict=True)):
                raise ValueError("the saved arrays do not match the model's shapes")
            if not isinstance(meta, dict) or not {"epoch", "batch", "step", "done"} <= set(meta):
                raise ValueError(f"meta data incomplete: {meta!r}")
        except Exception as err:  # orbax raises many types for a damaged directory
            raise CheckpointError(
                f"{self.directory / str(step)}: corrupt or incompatible checkpoint "
                f"({type(err).__name__}: {str(err)[:300]}); delete "
                f"{self.directory} to retrain this model") from None
        return state, meta

    def close(self) -> None:
        self.manager.close()


def load_kernels(workdir, models=MODELS):
    """({name: trained model} for the models with a checkpoint, config) of a workdir.

    Models are in eval use: call them with ``train=False`` (the default).
    """
    from wpn_jax import training

    workdir = Path(workdir)
    config = load_config(workdir)
    out = {}
    for name in models:
        ckpt = ModelCheckpoints(workdir, name)
        try:
            if ckpt.latest_step() is None:
                continue
            # Traced, not run: no initialiser is compiled just to be overwritten.
            abstract = nnx.eval_shape(lambda n=name: training.create_model(config, n))
            graphdef, params, stats = nnx.split(abstract, nnx.Param, nnx.BatchStat)
            like = jax.eval_shape(lambda n=name, p=params, s=stats:
                                  training.init_state_like(config, n, p, s))
            state, _ = ckpt.restore(like)
            model = nnx.merge(graphdef, state["params"], state["batch_stats"])
            out[name] = model
        finally:
            ckpt.close()
    return out, config
