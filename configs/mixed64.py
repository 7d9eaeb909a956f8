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
from _common import experiment_config

KINDS = ("uniform", "block", "house")


def get_config() -> ml_collections.ConfigDict:
    return experiment_config("mixed64", {kind: 10_000 for kind in KINDS})
