"""vin16: the VIN baseline at 16x16 (K = 20), trained on A* demonstrations.

Make its dataset (20,000 maps, 10,000 each uniform and house, the test suite's kinds:
18,893 demonstrations, 174,075 labelled states; 24 s), train (workdir runs/vin16; rerun
to resume) and export the weights the VIN planner loads:
    python -m wpn_jax.data --config vin16
    python train.py --config vin16 --export weights/vin16
Evaluate (unseen test maps of the generalized suite, success against A*, throughput):
    python benchmarks/vin.py --sizes 16

Shipped weights (weights/vin16, trained 2026-12-13 on this 2-core machine beside a
training run and other helpers' jobs, load average 7-14, so times are upper bounds):
6 epochs, 37 min (epochs of 230-450 s), RMSprop lr 0.005 cosine-decayed, batch 32;
validation accuracy 0.782 (loss 0.651), still rising by ~0.01 per epoch: undertrained.
Expected (benchmarks/vin.py, 3,000 unseen 16x16 maps, unreachable pairs kept): A*
94.60%, VIN 59.07% = 62.4% of A*'s within 2x the optimal moves, path excess 4.5%: short
of the issue's >= 95% (the paper: 92.20 / 97.07 = 95.0% after 60,000 maps). More
epochs and maps are the next step. A 200-step trial of other settings (--config.vin.
init_scale, --config.train.optimizer): init_scale 0.3 with Adam ended at train loss 1.04,
with RMSprop 1.14, the defaults (0.01, RMSprop) 1.17: a small gain, not pursued.
"""

import ml_collections
from _vin import vin_config


def get_config() -> ml_collections.ConfigDict:
    c = vin_config("vin16", 16, {"uniform": 10_000, "house": 10_000}, iterations=20)
    c.train.vin_epochs = 6
    return c
