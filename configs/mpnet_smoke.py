"""mpnet_smoke: a tiny MPNet config for tests (the frozen CAE of weights/mixed64); seconds
end to end.

    python train.py --config mpnet_smoke
"""

import ml_collections
from wpn_jax.configs.mpnet64 import mpnet_config, mpnet_train_config


def get_config() -> ml_collections.ConfigDict:
    c = mpnet_config("mpnet_smoke", {"uniform": 12, "house": 12}, size=8, pairs_per_map=2,
                     shard_size=8, val_fraction=0.25)
    c.mpnet.hidden = (16,)
    c.eval.mpnet.update(max_steps=8, replan_rounds=1, replan_steps=4)
    c.train = mpnet_train_config(batch_size=16, epochs=2, checkpoint_every_steps=3,
                                 val_plan_queries=4, progress=False)
    c.eval.maps_per_size = (20, 20, 20, 20)
    c.eval.quick_maps_per_size = 10
    return c
