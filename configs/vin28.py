"""vin28: the VIN baseline at 28x28 (K = 36), trained on A* demonstrations.

Make its dataset (6,000 maps, 3,000 each uniform and house, the test suite's kinds:
5,689 demonstrations, 93,571 labelled states; 49 s), train (workdir runs/vin28; rerun to
resume) and export the weights the VIN planner loads:
    python -m wpn_jax.data --config vin28
    python train.py --config vin28 --export weights/vin28
Evaluate (unseen test maps of the generalized suite, success against A*, throughput):
    python benchmarks/vin.py --sizes 28

6,000 maps, not the paper's 60,000: a step of 32 demonstrations takes ~1 s on this
shared 2-core machine (fused value-iteration convs, train.fused_loop), so an epoch of
159 steps takes 3-7 min. Shipped weights (weights/vin28, trained 2026-12-13 beside other
helpers' jobs and a test run, load average 9-16, so times are upper bounds): started
from weights/vin16 (train.init_from), 3 epochs, RMSprop lr 0.001 cosine-decayed, batch
32: 16 min of logged epochs (255-436 s each) plus ~3 min of compilation; validation
accuracy 0.902 after epoch 1, 0.915 (loss 0.274) after 3. Expected (benchmarks/vin.py,
3,000 unseen 28x28 maps, unreachable pairs kept): A* 94.43%, VIN 87.60% = 92.8% of A*'s
within 2x the optimal moves (target >= 81%; the paper 79.06 / 97.07), path excess 0.70%;
evaluation 1,473 maps/s (value iteration and rollout of 3,000 maps in 2.04 s, best of 3,
load average 5-7; target >= 1,000), A* 35,077 maps/s in the same run.

The earlier weights, from a fresh start (RMSprop lr 0.005, 6 epochs, 28 min), reached
validation accuracy 0.568 and 24.2% of A*'s; weights/vin8 run unchanged with K = 36
solved 58.8% of A*'s on 1,000 of these maps.
"""

import ml_collections
from wpn_jax.configs._vin import vin_config


def get_config() -> ml_collections.ConfigDict:
    c = vin_config("vin28", 28, {"uniform": 3000, "house": 3000}, iterations=36,
                   fused_loop=True)
    c.train.init_from = "vin16"  # weights/vin16
    c.train.learning_rate = 0.001  # fine-tuning: 0.005 is for a fresh start
    c.train.vin_epochs = 3
    return c
