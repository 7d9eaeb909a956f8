"""house64: the paper's setting trained on 10,000 64x64 house maps only.

Make its dataset:
    python -m wpn_jax.data --config house64
Train the CAE, the view and the map kernel (workdir runs/house64; rerun to resume):
    python train.py --config house64
Evaluate (classic planners until the learned kernels land):
    python eval.py --config house64 --suite generalized
Expected (A*, 64x64 uniform + house): success = the share of connected pairs, about
96-99% (unreachable pairs are kept, as in the paper); path excess 0%.
"""

import ml_collections
from _common import experiment_config


def get_config() -> ml_collections.ConfigDict:
    return experiment_config("house64", {"house": 10_000})
