"""vin64: the VIN baseline at 64x64 (K = 48), the paper's VIN64 (evaluated on every size).

Make its dataset (3,000 maps, 1,500 each uniform and house: 2,888 demonstrations, 105,199
labelled states; 46 s), train (workdir runs/vin64; rerun to resume; it starts from
weights/vin28, so train vin8 -> vin16 -> vin28 first) and export:
    python -m wpn_jax.data --config vin64
    python train.py --config vin64 --export weights/vin64
    python benchmarks/vin.py --sizes 64 --maps 1500    # and --sizes 8 16 28: VIN64 rows

3,000 maps and one epoch, not the paper's 30,000 maps: a step of 16 demonstrations takes
~3 s here (66x66 maps, K = 48). Shipped weights (weights/vin64, trained 2026-12-13 beside
other helpers' jobs and a test run, load average 9-13): started from weights/vin28
(train.init_from), 1 epoch of 162 steps, RMSprop lr 0.001 cosine-decayed, batch 16: 8.5
min of logged epoch plus ~2.5 min of compilation; validation accuracy 0.799 (loss 0.563).
Expected (benchmarks/vin.py, best of 3, load average 5-7): on 1,500 unseen 64x64 maps A*
95.93%, VIN64 53.20% = 55.5% of A*'s within 2x the optimal moves (the paper's VIN: 26.2%
success), path excess 1.8%, 363 maps/s; on the 3,000 maps of each smaller size 99.3%
(8x8), 98.0% (16x16) and 94.7% (28x28) of A*'s, above the per-size weights there (its K
of 48 carries values further). Weak at 64x64 because undertrained: weights/vin28 run
unchanged with K = 48 solved 53.3% of A*'s on the same 1,500 maps, so this epoch added
2 points; more maps and epochs at 64x64 are the next step.
"""

import ml_collections
from wpn_jax.configs._vin import vin_config


def get_config() -> ml_collections.ConfigDict:
    c = vin_config("vin64", 64, {"uniform": 1500, "house": 1500}, iterations=48,
                   fused_loop=True)
    c.train.init_from = "vin28"  # weights/vin28
    c.train.learning_rate = 0.001  # fine-tuning: 0.005 is for a fresh start
    c.train.batch_size = 16
    c.train.vin_epochs = 1
    return c
