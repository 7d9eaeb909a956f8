"""uniform64: kernels trained on 10,000 64x64 uniform random-fill maps (one of the
paper's single-kind training sets).

Make its dataset:
    python -m wpn_jax.data --config uniform64
Train the CAE, the view and the map kernel (workdir runs/uniform64; rerun to resume):
    python train.py --config uniform64
Evaluate (classic planners until the learned kernels land):
    python eval.py --config uniform64 --suite generalized
"""

import ml_collections
from _common import data_config, eval_config, train_config


def get_config() -> ml_collections.ConfigDict:
    c = ml_collections.ConfigDict()
    c.name = "uniform64"
    c.seed = 0
    c.maps = ml_collections.ConfigDict({"kinds": ("uniform",), "height": 64, "width": 64})
    c.data = data_config({"uniform": 10_000})
    c.train = train_config()
    c.eval = eval_config()
    return c
