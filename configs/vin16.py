"""vin16: the VIN baseline at 16x16 (K = 20), trained on A* demonstrations.

Make its dataset (20,000 maps, 10,000 each uniform and house, the test suite's kinds:
18,893 demonstrations, 174,075 labelled states; 24 s), train (workdir runs/vin16; rerun
to resume) and export the weights the VIN planner loads:
    python -m wpn_jax.data --config vin16
    python train.py --config vin16 --export weights/vin16
Evaluate (unseen test maps of the generalized suite, success against A*, throughput):
    python benchmarks/vin.py --sizes 16

Shipped weights (weights/vin16, trained 2026-12-13 on this 2-core machine beside other
helpers' jobs, load average 11-16, so times are upper bounds): started from weights/vin8
(train.init_from: a VIN's parameters are the same at every size and K), 4 epochs over
the 20,000 maps, RMSprop lr 0.001 cosine-decayed (fine-tuning), batch 32, fused loop
and folded reward conv: 17 min of logged epochs (97-348 s each) plus ~2 min of
compilation; validation accuracy 0.934 after epoch 1, 0.939 (loss 0.187) after 4.
Expected (benchmarks/vin.py, 3,000 unseen 16x16 maps, unreachable pairs kept): A*
94.60%, VIN 91.03% = 96.2% of A*'s within 2x the optimal moves (target >= 95%; the
paper 92.20 / 97.07 = 95.0%), path excess 0.47%.

Why the warm start: the earlier weights, trained from a fresh start (RMSprop lr 0.005, 6
epochs, 37 min), reached validation accuracy 0.78 and 62.4% of A*'s, while weights/vin8
run unchanged with K = 20 already solved 91.2% of A*'s on 1,000 of these maps (94.2%
with K = 40): value propagation learnt on small maps carries over, learning it from
scratch at 16x16 is slow.
"""

import ml_collections
from wpn_jax.configs._vin import vin_config


def get_config() -> ml_collections.ConfigDict:
    c = vin_config("vin16", 16, {"uniform": 10_000, "house": 10_000}, iterations=20,
                   fused_loop=True)
    c.train.init_from = "vin8"  # weights/vin8
    c.train.learning_rate = 0.001  # fine-tuning: 0.005 is for a fresh start
    c.train.vin_epochs = 4
    return c
