"""vin64: the VIN baseline at 64x64 (K = 48), the paper's VIN64 (evaluated on every size).

    python -m wpn_jax.data --config vin64
    python train.py --config vin64 --export weights/vin64
    python benchmarks/vin.py --sizes 8 16 28 64     # adds a VIN64 row per size

Not trained yet (no weights/vin64): 10,000 maps (5,000 uniform, 5,000 house; the paper
used 30,000) and 10 epochs are a first guess. At 28x28 (K = 36) a training step of 32
demonstrations took 0.8-2 s on this shared 2-core machine; 64x64 with K = 48 is about
6.5x the work per map, so an epoch over 10,000 maps would take 0.5-1 hour here.
"""

import ml_collections
from _vin import vin_config


def get_config() -> ml_collections.ConfigDict:
    return vin_config("vin64", 64, {"uniform": 5000, "house": 5000}, iterations=48,
                      fused_loop=True)
