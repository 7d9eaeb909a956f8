"""mixed64: the paper's 30k training set, 10,000 each of uniform, block and house maps
at 64x64.

Make its dataset (about 13 s on 2 cores: benchmarks/README.md):
    python -m wpn_jax.data --config mixed64
Train the CAE, the view and the map kernel (workdir runs/mixed64; rerun to resume):
    python train.py --config mixed64
Evaluate (classic planners until the learned kernels land):
    python eval.py --config mixed64 --suite generalized
"""

import ml_collections
from _common import data_config, eval_config, train_config

KINDS = ("uniform", "block", "house")


def get_config() -> ml_collections.ConfigDict:
    c = ml_collections.ConfigDict()
    c.name = "mixed64"
    c.seed = 0
    c.maps = ml_collections.ConfigDict({"kinds": KINDS, "height": 64, "width": 64})
    c.data = data_config({kind: 10_000 for kind in KINDS})
    c.train = train_config()
    c.eval = eval_config()
    return c
