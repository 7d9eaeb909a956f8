"""block64: kernels trained on 10,000 64x64 block maps (one of the paper's single-kind
training sets).

Make its dataset:
    python -m wpn_jax.data --config block64
Train the CAE, the view and the map kernel (workdir runs/block64; rerun to resume):
    python train.py --config block64
The shipped weights (weights/block64) hold the view kernel only, a member of WPN's bag
(configs/_common.py, eval.bag), trained with
    python train.py --config block64 --models view --export weights/block64
(2026-12-13, 2 cores under load: 100 epochs, 11 min, validation accuracy 0.952).
Its BatchNorm statistics were then measured over 300 training batches (validation
rollout success 0.886 -> 0.891 on 2,000 queries, so kept; batch_stats.json):
    python train.py --config block64 --recompute-batch-stats weights/block64 --models view \
        --config.train.val_rollout_queries=2000
Evaluate (the classic planners; add --planner view for the shipped kernel):
    python eval.py --config block64 --suite generalized
"""

import ml_collections
from wpn_jax.configs._common import experiment_config


def get_config() -> ml_collections.ConfigDict:
    return experiment_config("block64", {"block": 10_000})
