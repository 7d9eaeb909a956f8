"""mixed64: the paper's 30k training set, 10,000 each of uniform, block and house maps
at 64x64.

Make its dataset (about 13 s on 2 cores: benchmarks/README.md):
    python -m wpn_jax.data --config mixed64
Train the CAE, the view and the map kernel (workdir runs/mixed64; rerun to resume) and
export the weights eval.py uses by default:
    python train.py --config mixed64 --export weights/mixed64
Evaluate:
    python eval.py --config mixed64 --suite generalized

Shipped weights (weights/mixed64, 2026-12-13, this 2-core machine, other jobs running, so
times are upper bounds). CAE: 5 epochs, 53 min, validation MSE 0.234 (the uniform maps are
noise a 100-d latent cannot hold; house maps alone reach 0.03); frozen for the map kernel.
The kernels (hidden size 32) were trained on that CAE, taken from the earlier shipped
weights with --start-from (a CAE serves kernels of another size), the view kernel in a
run of its own (--models view; the kernels do not depend on each other):
    python train.py --config mixed64 --start-from weights/mixed64 --models view
view kernel 40 epochs, 20 min, kept epoch 19 (validation rollout success 0.558 on 500
queries, per-step accuracy 0.923); map kernel 15 epochs, 12 min, kept epoch 11 (0.452,
0.883). Then the view kernel's BatchNorm statistics were measured over 300 training
batches instead of the running means of training (kept because its validation rollout
success rose, 0.737 -> 0.764 on 2,000 queries; the map kernel's fell, 0.7035 -> 0.494,
so it keeps its own; weights/mixed64/batch_stats.json):
    python train.py --config mixed64 --recompute-batch-stats weights/mixed64 \
        --config.train.val_rollout_queries=2000
Expected (python benchmarks/rollout.py, the generalized suite's 1,500 unseen 64x64 maps,
unreachable pairs kept): A* 95.93%; single-shot view 60.00% (62.5% of A*'s; the paper:
57.33% of 98.13%, 58.4%; 54.00% with the running statistics), map 49.33% (51.4%; the
paper: 47.0%).

Why not the paper's hidden size 8: with it the view kernel reached 26.07% (27.2% of A*'s)
after 50 epochs, and its validation rollout success was 0.174; at 32, 0.49-0.56. DAgger
(train.dagger_rounds) was tried and is off: on hidden size 8, 3 rounds of 4 epochs took
the validation rollout success from 0.174 to 0.35 at best; on 32, 2 rounds of 3 epochs
never beat the kept epoch (0.45 at best against 0.49).
"""

import ml_collections
from wpn_jax.configs._common import CLASSIC_PLANNERS, KERNEL_PLANNERS, experiment_config

KINDS = ("uniform", "block", "house")


def get_config() -> ml_collections.ConfigDict:
    c = experiment_config("mixed64", {kind: 10_000 for kind in KINDS})
    # Every planner of the paper's main table (weights/mixed64, the bag's weights/<config>,
    # weights/vin<S>, weights/vin64, weights/mpnet64): RESULTS.md's run.
    c.eval.planners = CLASSIC_PLANNERS + KERNEL_PLANNERS + (
        "bagging", "WPN", "WPN-view", "WPN-map", "VIN", "VIN64", "MPNet")
    # An epoch here is 3x house64's (27,000 training maps, 540 steps): 5 epochs are 2,700
    # CAE steps, 75% of house64's 20 x 180, in a quarter of the time 20 epochs would take.
    c.train.cae_epochs = 5
    # Likewise the kernels: 40 view epochs are 21,600 steps (house64: 100 x 180 = 18,000),
    # 15 map epochs 8,100 (house64: 9,000); the kept epochs came well before the last.
    c.train.view_epochs = 40
    c.train.map_epochs = 15
    # Not the paper's 8 (docstring): 4x the units, 11x the parameters (14k), still small.
    c.train.hidden_size = 32
    return c
