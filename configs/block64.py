"""block64: kernels trained on 10,000 64x64 block maps (one of the paper's single-kind
training sets).

Make its dataset:
    python -m wpn_jax.data --config block64
Train the CAE, the view and the map kernel (workdir runs/block64; rerun to resume):
    python train.py --config block64
Evaluate (classic planners until the learned kernels land):
    python eval.py --config block64 --suite generalized
"""

import ml_collections
from _common import experiment_config


def get_config() -> ml_collections.ConfigDict:
    return experiment_config("block64", {"block": 10_000})
