"""The VIN experiment configs (vin8, vin16, vin28, vin64, vin_smoke): one builder."""

import ml_collections
from wpn_jax.configs._common import experiment_config


def vin_train_config(**overrides) -> ml_collections.ConfigDict:
    """VIN training on A* demonstrations (``python train.py --config vin8``).

    RMSprop at lr 0.005 as the issue's setup asks (Tamar et al. used RMSprop), decayed
    along a cosine over the run, gradients clipped at norm 1 (the project's kernels needed
    both; see ``_common.train_config``). Batches of 32 demonstrations: each is one VIN
    forward pass read at every cell of its A* path. vin16, vin28 and vin64 start from the
    next smaller size's weights (``init_from``) at lr 0.001: a curriculum 8 -> 16 -> 28
    -> 64 that learns far faster than a fresh start (configs/vin16.py says by how much).
    """
    c = ml_collections.ConfigDict()
    c.batch_size = 32
    c.optimizer = "rmsprop"  # or "adam"
    c.learning_rate = 0.005
    c.lr_schedule = "cosine"  # or "constant"
    c.grad_clip_norm = 1.0  # 0: no clipping
    c.vin_epochs = 10
    # Exported VIN weights to start from ("vin8": weights/vin8; or a path to weights or a
    # run): the parameters are the same at every map size and K. "": a fresh start.
    c.init_from = ""
    # The value-iteration convs as fused shifted multiply-adds (models.vin.conv3x3): 5x
    # faster steps at 16x16 (60 against 317 ms, batch 32, K = 20) but 2-3x longer
    # compiles (~70 s against ~27 s here); at 8x8 the steps cost the same.
    c.fused_loop = False
    c.checkpoint_every_steps = 500  # also at every epoch end and on Ctrl-C
    c.stop_after_steps = 0  # > 0: stop (as on Ctrl-C) after this many steps
    c.progress = True
    c.update(overrides)
    return c


def vin_config(name: str, size: int, mixture: dict, iterations: int, fused_loop=False,
               **data_overrides) -> ml_collections.ConfigDict:
    """A VIN experiment at ``size`` x ``size``: its dataset (``mixture`` of map kinds),
    the model (l_h 150, l_q 10, K ``iterations``), training and evaluation."""
    c = experiment_config(name, mixture, size, **data_overrides)
    c.vin = ml_collections.ConfigDict()
    c.vin.hidden = 150  # l_h
    c.vin.q_channels = 10  # l_q
    c.vin.iterations = iterations  # K
    c.vin.init_scale = 0.01  # std of the initial q weights (models.vin.VIN)
    c.train = vin_train_config(fused_loop=fused_loop)
    c.eval.sizes = (size,)
    c.eval.maps_per_size = (3000 if size < 64 else 1500,)
    c.eval.planners = ("A*", "VIN")
    return c
