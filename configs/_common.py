"""Parts shared by every experiment config: the evaluation suites of the paper and the
demonstration datasets (``config.data``, made by ``python -m wpn_jax.data``)."""

import ml_collections

# Planners that need no trained weights; learned planners join as their issues land.
CLASSIC_PLANNERS = ("A*", "Dijkstra", "WA*-1.5", "WA*-2", "WA*-5", "GBFS")


def eval_config() -> ml_collections.ConfigDict:
    """The benchmark suites (DESIGN.md, "Benchmarks") and their quick versions."""
    c = ml_collections.ConfigDict()
    c.seed = 0
    c.planners = CLASSIC_PLANNERS
    # generalized: unseen uniform + house maps per size (the paper: 3000, 3000, 3000, 1500).
    c.sizes = (8, 16, 28, 64)
    c.maps_per_size = (3000, 3000, 3000, 1500)
    c.test_kinds = ("uniform", "house")
    # large: the bundled Moving AI 512x512 maps, the longest queries of each .scen.
    c.large_maps = ("street/Berlin_0_512", "random/random512-10-0", "room/8room_000",
                    "maze/maze512-1-0", "dao/arena2")
    c.large_queries_per_map = 6
    # --quick: every suite at this many maps per size / queries per large map.
    c.quick_maps_per_size = 60
    c.quick_large_queries_per_map = 1
    return c


def data_config(mixture: dict, size: int = 64, **overrides) -> ml_collections.ConfigDict:
    """A demonstration dataset: ``mixture`` maps kind -> number of maps, at size x size.

    Every kind has a count (0 = none), so ``--config.data.mixture.block=500`` works for
    any config. The fields are commented below; ``wpn_jax.data.validate_config`` checks
    them when the dataset is made.
    """
    c = ml_collections.ConfigDict()
    c.mixture = ml_collections.ConfigDict(
        {kind: int(mixture.get(kind, 0)) for kind in ("uniform", "block", "house")})
    c.height = size
    c.width = size
    c.pairs_per_map = 1  # start/goal pairs per map: the generator's, then fresh draws
    # Fixed sequence length; longer optimal paths are dropped and counted. 5/2 x the side:
    # the 30k 64x64 set's longest optimal path has 143 moves (benchmarks/README.md).
    c.max_steps = 5 * size // 2
    c.shard_size = 1000  # maps per shard file (of one kind)
    c.seed = 0
    c.val_fraction = 0.1  # the last 10% of each kind's maps (whole maps) validate
    c.ray_cap = 50.0  # features: the paper's caps
    c.dist_cap = 100.0
    # Generator overrides (None = PathBench's per-size parameters, wpn_jax.maps).
    c.fill_rate = None  # uniform maps: (low, high), 0 <= low <= high < 1
    c.num_blocks = None  # block maps: (min, max) blocks per map
    c.update(overrides)
    return c
