"""vin8: the VIN baseline at 8x8 (K = 10), trained on A* demonstrations.

Make its dataset (20,000 maps, 10,000 each uniform and house, the test suite's kinds; 2
start/goal pairs per map: 37,244 demonstrations, 173,481 labelled states; 16 s), train
(workdir runs/vin8; rerun to resume) and export the weights the VIN planner loads:
    python -m wpn_jax.data --config vin8
    python train.py --config vin8 --export weights/vin8
Evaluate (unseen test maps of the generalized suite, success against A*, throughput):
    python benchmarks/vin.py --sizes 8

Why 20,000 maps and not the paper's 60,000: an epoch over them takes 25-70 s on this
shared 2-core machine, and validation accuracy had flattened by epoch 8 of 10.
Shipped weights (weights/vin8, trained 2026-12-13 on this 2-core machine with a training
run and two other helpers' jobs beside it, load average 8-14, so times are upper bounds):
10 epochs, 9.4 min, RMSprop lr 0.005 cosine-decayed, batch 32; validation accuracy
0.977 (loss 0.074) on the held-out 10% of the maps. Expected (benchmarks/vin.py, 3,000
unseen 8x8 maps, unreachable pairs kept): A* 92.30%, VIN 91.13% = 98.74% of A*'s
(target >= 98.5%), path excess 0.14%.
"""

import ml_collections
from wpn_jax.configs._vin import vin_config


def get_config() -> ml_collections.ConfigDict:
    return vin_config("vin8", 8, {"uniform": 10_000, "house": 10_000}, iterations=10,
                      pairs_per_map=2)
