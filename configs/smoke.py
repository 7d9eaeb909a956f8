"""smoke: a tiny config for tests; seconds end to end.

    python eval.py --config smoke
    python -m wpn_jax.data --config smoke     # 36 16x16 maps, 2 pairs each, 6 shards
"""

import ml_collections
from wpn_jax.configs._common import experiment_config, train_config


def get_config() -> ml_collections.ConfigDict:
    c = experiment_config("smoke", {"uniform": 12, "block": 12, "house": 12}, size=16,
                          pairs_per_map=2, shard_size=8, val_fraction=0.25)
    # 16x16 maps reach a 16x16 CAE (1x1 bottleneck); 2 epochs of a few batches each.
    c.train = train_config(batch_size=8, view_epochs=2, map_epochs=2, cae_epochs=2,
                           cae_batch_size=8, cae_size=16, latent_size=16,
                           checkpoint_every_steps=2, dagger_rounds=1, dagger_epochs=1,
                           val_rollout_queries=8, progress=False)
    c.eval.sizes = (8, 16)
    c.eval.maps_per_size = (20, 20)
    c.eval.large_city_maps = ("street/Berlin_0_512", "street/Paris_1_512")
    c.eval.large_city_queries_per_map = 1
    c.eval.quick_large_city_maps = 1
    c.eval.large_maps = ("random/random512-10-0",)
    c.eval.large_queries_per_map = 1
    c.eval.quick_maps_per_size = 10
    c.eval.quick_large_queries_per_map = 1
    return c
