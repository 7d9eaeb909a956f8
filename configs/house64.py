"""house64: the paper's setting trained on 10,000 64x64 house maps only.

Make its dataset:
    python -m wpn_jax.data --config house64
Train the CAE, the view and the map kernel (workdir runs/house64; rerun to resume) and
export the weights eval.py uses by default:
    python train.py --config house64 --export weights/house64
Evaluate:
    python eval.py --config house64 --suite generalized

Shipped weights (weights/house64, trained 2026-12-13 on this 2-core machine while other
jobs shared it, so times are upper bounds): CAE 20 epochs, 37 min, validation MSE 0.025
(maps in [-1, 1]); view kernel 100 epochs, 9 min, validation accuracy 0.883; map kernel
50 epochs, 8 min, validation accuracy 0.863. The CAE is frozen for the map kernel.
Expected (python benchmarks/rollout.py --weights weights/house64, the generalized
suite's 1,500 64x64 maps): A* success 95.9% (unreachable pairs kept); single-shot view
25.6% (46.4% on house maps, 4.8% on uniform ones, which it never saw), map 20.3%.
BatchNorm statistics measured over 300 training batches (python train.py --config
house64 --recompute-batch-stats weights/house64 --config.train.val_rollout_queries=2000)
lowered both kernels' validation rollout success (view 0.4774 -> 0.4559, map 0.3753 ->
0.3742 on 2,000 queries), so the training statistics stay (batch_stats.json).
"""

import ml_collections
from _common import CLASSIC_PLANNERS, KERNEL_PLANNERS, experiment_config


def get_config() -> ml_collections.ConfigDict:
    c = experiment_config("house64", {"house": 10_000})
    c.eval.planners = CLASSIC_PLANNERS + KERNEL_PLANNERS  # weights/house64
    return c
