"""Parts shared by every experiment config: the evaluation suites of the paper."""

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
