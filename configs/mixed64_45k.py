"""mixed64_45k: the paper's 45k training set, 15,000 each of uniform, block and house
maps at 64x64.

Make its dataset:
    python -m wpn_jax.data --config mixed64_45k
Train the CAE, the view and the map kernel (workdir runs/mixed64_45k; rerun to resume):
    python train.py --config mixed64_45k
Evaluate (classic planners until the learned kernels land):
    python eval.py --config mixed64_45k --suite generalized
"""

import ml_collections
from wpn_jax.configs._common import experiment_config

KINDS = ("uniform", "block", "house")


def get_config() -> ml_collections.ConfigDict:
    return experiment_config("mixed64_45k", {kind: 15_000 for kind in KINDS})
