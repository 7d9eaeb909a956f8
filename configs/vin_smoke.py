"""vin_smoke: a tiny VIN config for tests; seconds end to end.

    python train.py --config vin_smoke
"""

import ml_collections
from wpn_jax.configs._vin import vin_config, vin_train_config


def get_config() -> ml_collections.ConfigDict:
    c = vin_config("vin_smoke", 8, {"uniform": 12, "house": 12}, iterations=6,
                   pairs_per_map=2, shard_size=8, val_fraction=0.25)
    c.vin.hidden = 8
    c.train = vin_train_config(batch_size=8, vin_epochs=2, checkpoint_every_steps=3,
                               progress=False)
    c.eval.maps_per_size = (20,)
    c.eval.quick_maps_per_size = 10
    return c
