"""house64: the paper's setting trained on 64x64 house maps only.

Evaluate (classic planners until the learned kernels land):
    python eval.py --config house64 --suite generalized
Expected (A*, 64x64 uniform + house): success = the share of connected pairs, about
96-99% (unreachable pairs are kept, as in the paper); path excess 0%.
"""

import ml_collections
from _common import eval_config


def get_config() -> ml_collections.ConfigDict:
    c = ml_collections.ConfigDict()
    c.name = "house64"
    c.seed = 0
    c.maps = ml_collections.ConfigDict({"kinds": ("house",), "height": 64, "width": 64})
    c.eval = eval_config()
    return c
