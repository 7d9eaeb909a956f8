"""house64: the paper's setting trained on 10,000 64x64 house maps only.

Make its dataset:
    python -m wpn_jax.data --config house64
Train the CAE, the view and the map kernel (workdir runs/house64; rerun to resume) and
export the weights eval.py uses by default:
    python train.py --config house64 --export weights/house64
Evaluate (the classic searches, the view and map kernels, and WPN with the bag of
eval.bag's view kernels):
    python eval.py --config house64 --suite generalized

Shipped weights (weights/house64, trained 2026-12-13 on this 2-core machine, other jobs
running, so times are upper bounds). CAE: 20 epochs, 37 min, validation MSE 0.025 (maps in
[-1, 1]); frozen for the map kernel. The kernels (hidden size 32) were trained on that
CAE, taken from the earlier shipped weights (a CAE serves kernels of another size):
    python train.py --config house64 --start-from weights/house64
view kernel 100 epochs, 10 min, kept epoch 91 (validation rollout success 0.64 on 500
queries, per-step accuracy 0.947); map kernel 50 epochs, 8 min, kept epoch 46 (0.60,
0.925). Their BatchNorm statistics are training's running means (not remeasured; at
hidden size 8 remeasuring lowered both kernels' rollout success).
Expected (python benchmarks/rollout.py --weights weights/house64, the generalized
suite's 1,500 64x64 maps): A* success 95.93% (unreachable pairs kept); single-shot view
33.33% (60.93% on house maps, 5.73% on uniform ones, which it never saw), map 31.20%
(56.67%, 5.73%). At hidden size 8: view 25.6% (46.4% on house maps), map 20.3%.
"""

import ml_collections
from wpn_jax.configs._common import CLASSIC_PLANNERS, KERNEL_PLANNERS, experiment_config


def get_config() -> ml_collections.ConfigDict:
    c = experiment_config("house64", {"house": 10_000})
    # Not the paper's 8 (as mixed64): validation rollout success 0.64 (500 queries)
    # against 0.48 at 8 (930 queries) for the view kernel, 0.60 against 0.38 for the map.
    c.train.hidden_size = 32
    # weights/house64; WPN's bag: weights/<each of eval.bag>.
    c.eval.planners = CLASSIC_PLANNERS + KERNEL_PLANNERS + ("WPN",)
    return c
