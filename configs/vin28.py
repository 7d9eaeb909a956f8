"""vin28: the VIN baseline at 28x28 (K = 36), trained on A* demonstrations.

Make its dataset (6,000 maps, 3,000 each uniform and house, the test suite's kinds:
5,689 demonstrations, 93,571 labelled states; 49 s), train (workdir runs/vin28; rerun to
resume) and export the weights the VIN planner loads:
    python -m wpn_jax.data --config vin28
    python train.py --config vin28 --export weights/vin28
Evaluate (unseen test maps of the generalized suite, success against A*, throughput):
    python benchmarks/vin.py --sizes 28

6,000 maps, not the paper's 60,000: a step of 32 demonstrations took 0.8-2 s on this
shared 2-core machine (fused value-iteration convs, train.fused_loop), so an epoch of
159 steps took 2-8 min. Shipped weights (weights/vin28, trained 2026-12-13 beside a
training run and other helpers' jobs, load average 5-14, so times are upper bounds):
6 epochs (stopped after epoch 3 and resumed), 28 min of logged epochs plus ~4 min lost
to the stop, RMSprop lr 0.005 cosine-decayed, batch 32; validation accuracy 0.568
(loss 1.155): far from trained. Expected (benchmarks/vin.py, 3,000 unseen 28x28 maps,
unreachable pairs kept): A* 94.43%, VIN 22.83% = 24.2% of A*'s within 2x the optimal
moves (target >= 81%; the paper 79.06 / 97.07); evaluation 2,247 maps/s (value
iteration and rollout of 3,000 maps in 1.34 s, best of 3, load average 5.5; target
>= 1,000), A* 60,482 maps/s in the same run.
"""

import ml_collections
from _vin import vin_config


def get_config() -> ml_collections.ConfigDict:
    c = vin_config("vin28", 28, {"uniform": 3000, "house": 3000}, iterations=36,
                      fused_loop=True)
    c.train.vin_epochs = 6
    return c
