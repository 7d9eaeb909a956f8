"""mixed64: the paper's 30k training set, 10,000 each of uniform, block and house maps
at 64x64.

Make its dataset (about 13 s on 2 cores: benchmarks/README.md):
    python -m wpn_jax.data --config mixed64
Train the CAE, the view and the map kernel (workdir runs/mixed64; rerun to resume) and
export the weights eval.py uses by default:
    python train.py --config mixed64 --export weights/mixed64
Evaluate:
    python eval.py --config mixed64 --suite generalized

Shipped weights (weights/mixed64, trained 2026-12-13 on this 2-core machine under heavy
load from other jobs, so times are upper bounds; trained in pieces, which resuming makes
the same run): CAE 5 epochs, 53 min, validation MSE 0.234 (the uniform maps are noise a
100-d latent cannot hold; house maps alone reach 0.03); view kernel 50 epochs, 13 min,
validation accuracy 0.793 at the end (0.876 at epoch 45: the loss jumped in the last
epochs although the rate was near 0); map kernel 30 epochs, 14 min, 0.856. Frozen CAE.
Expected (python benchmarks/rollout.py, the generalized suite's 1,500 64x64 maps): A*
95.9% (unreachable pairs kept); single-shot view 26.1% (27.2% of A*'s), map 30.1%
(31.3%), far below the paper's 57.33% and 46.13% of 98.13%: benchmarks/README.md.
"""

import ml_collections
from _common import CLASSIC_PLANNERS, KERNEL_PLANNERS, experiment_config

KINDS = ("uniform", "block", "house")


def get_config() -> ml_collections.ConfigDict:
    c = experiment_config("mixed64", {kind: 10_000 for kind in KINDS})
    c.eval.planners = CLASSIC_PLANNERS + KERNEL_PLANNERS  # weights/mixed64
    # An epoch here is 3x house64's (27,000 training maps, 540 steps): 5 epochs are 2,700
    # CAE steps, 75% of house64's 20 x 180, in a quarter of the time 20 epochs would take.
    c.train.cae_epochs = 5
    # Likewise the kernels: 50 view epochs are 27,000 steps (house64: 100 x 180 = 18,000),
    # 30 map epochs 16,200 (house64: 9,000); the paper's 100 and 50 would take 2-3x longer.
    c.train.view_epochs = 50
    c.train.map_epochs = 30
    return c
