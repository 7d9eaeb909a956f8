"""smoke: a tiny config for tests; seconds end to end.

    python eval.py --config smoke
"""

import ml_collections
from _common import eval_config


def get_config() -> ml_collections.ConfigDict:
    c = ml_collections.ConfigDict()
    c.name = "smoke"
    c.seed = 0
    c.maps = ml_collections.ConfigDict({"kinds": ("house",), "height": 16, "width": 16})
    c.eval = eval_config()
    c.eval.sizes = (8, 16)
    c.eval.maps_per_size = (20, 20)
    c.eval.large_maps = ("random/random512-10-0",)
    c.eval.large_queries_per_map = 1
    c.eval.quick_maps_per_size = 10
    c.eval.quick_large_queries_per_map = 1
    return c
