"""Parts shared by every experiment config: the evaluation suites of the paper and the
demonstration datasets (``config.data``, made by ``python -m wpn_jax.data``)."""

import ml_collections

# Planners that need no trained weights, and the single-shot learned ones (configs with
# shipped weights, weights/<name>, evaluate them by default).
CLASSIC_PLANNERS = ("A*", "Dijkstra", "WA*-1.25", "WA*-1.5", "WA*-2", "WA*-3", "WA*-5",
                    "WA*-10", "GBFS")
KERNEL_PLANNERS = ("view", "map")
# The Moving AI street maps' cities (data/movingai/street: <city>_<0, 1, 2>_512).
CITIES = ("Berlin", "Boston", "Denver", "London", "Milan", "Moscow", "NewYork", "Paris",
          "Shanghai", "Sydney")


def eval_config() -> ml_collections.ConfigDict:
    """The benchmark suites (DESIGN.md, "Benchmarks") and their quick versions."""
    c = ml_collections.ConfigDict()
    # Two splits of every suite: "dev" for everything that chooses (the scripts in
    # benchmarks/, the notebooks, tuning, selection, every eval.py run but the report) and
    # "test" for the report that writes RESULTS.md (eval.py --report), once per result.
    # Generated maps come from the split's seed; the fixed maps' suites give each split
    # other queries (HouseExpo: other plans). seed: None (the split's), or an int for
    # other maps of the split (the test replicates below).
    c.split = "dev"
    c.split_seeds = ml_collections.ConfigDict({"dev": 1, "test": 0})
    c.seed = None
    # The report also runs the generalized 64x64 set on these test seeds (mean +- sd).
    c.test_replicate_seeds = (10, 11, 12)
    # The sets to run of each suite by name (None: all), e.g. ("64x64",).
    c.sets = None
    c.planners = CLASSIC_PLANNERS
    # generalized: unseen uniform + house maps per size (the paper: 3000, 3000, 3000, 1500).
    c.sizes = (8, 16, 28, 64)
    c.maps_per_size = (3000, 3000, 3000, 1500)
    c.test_kinds = ("uniform", "house")
    # large: the bundled Moving AI 512x512 maps (benchmark.large_sets). The paper's 30
    # city maps, 2 queries each from the .scen's longest bucket; and a mixed set, the
    # longest queries of each .scen.
    c.large_city_maps = tuple(f"street/{city}_{i}_512" for city in CITIES for i in range(3))
    c.large_city_queries_per_map = 2
    c.large_maps = ("random/random512-10-0", "room/8room_000", "maze/maze512-1-0",
                    "dao/arena2")
    c.large_queries_per_map = 6
    # houseexpo: the first houseexpo_maps plans of data/houseexpo/images (by name), padded
    # to square and shrunk to houseexpo_size (obstacles kept), one random pair each, under
    # each of houseexpo_rules (a set each): "blocked", ours (the padding and the free
    # margin around the outer wall block: the plan alone), and "zero-pad", the paper's
    # (padding and margin free: queries may start and end outside the house).
    c.houseexpo_maps = 30
    c.houseexpo_size = 100
    c.houseexpo_rules = ("blocked", "zero-pad")
    # realworld: these maps of data/ (unknown cells block), realworld_queries_per_map
    # random pairs each that A* can join; map10 uses its own start and goal markers.
    c.realworld_maps = ("slam/intel.pgm", "slam/aces.pgm", "slam/csail.pgm",
                        "ros/turtlebot3_world.yaml", "pathbench_real/map10.png",
                        "pathbench_real/map12.png", "pathbench_real/map14.png")
    c.realworld_queries_per_map = 10
    # partial: robots on unseen partial maps (wpn_jax.partial; the paper's partial-map
    # experiment), the connected queries of partial_maps maps of partial_kind, laser range
    # partial_sensor_range cells, partial_sensor_beams beams, a scan after every move. These
    # planners (the WPN ones on the belief) beside A* on the full map (the optimum).
    c.partial_kind = "house"
    c.partial_size = 64
    c.partial_maps = 100
    c.partial_sensor_range = 10.0
    c.partial_sensor_beams = 360
    c.partial_planners = ("A*-optimistic", "A*+frontier", "WPN", "WPN-view", "WPN-map")
    # The paper's Gazebo run: robots in these worlds of data/ (cut to their free cells,
    # padded to square and scaled to partial_world_size), partial_world_queries seeded
    # pairs of free cells that A* joins, a set per world.
    c.partial_worlds = ("ros/turtlebot3_world.yaml",)
    c.partial_world_size = 128
    c.partial_world_queries = 20
    # Robots per shard: partial.run plans for sub-batches of 8, 16, 32, ... robots, and the
    # waypoint loop compiles once per batch size; 8 robots a shard ask for one size only.
    c.partial_shard_size = 8
    # ablation: WPN against its modules on the first ablation_maps maps of the generalized
    # suite's ablation_size set (None: its largest size). 250 = shard_size: the same batch
    # shape as the generalized set's shards, so the planners compiled there serve here.
    c.ablation_size = None
    c.ablation_maps = 250
    c.ablation_planners = ("view", "map", "bagging", "WPN-view", "WPN-map", "WPN")
    # Distributed runs (eval.py --workers / --scheduler, --resume): queries per shard.
    c.shard_size = 250
    # Learned planners. Single-shot rollouts (view, map, bagging) stop after
    # steps_per_side * (H + W) steps at most; WPN's global kernel rolls out wpn_max_it
    # steps per iteration (the paper: 10 for the bag; below), WPN-view / WPN-map
    # wpn_kernel_max_it (the paper: 20). The bag: the bag_models kernels of these configs'
    # shipped weights (weights/<name>), config by config in this order (ties go to the
    # earliest). View kernels only: with the paper's loop, on the 1,500 64x64 benchmark
    # maps (benchmarks/wpn.py; loops kept) the
    # 4 view kernels gave WPN 12.3% path excess and 5.73% search at 9.4x A*'s time, the 4 view
    # + 2 map kernels 11.9% and 5.62% at 37.3x (each map kernel encodes every map with
    # its CAE), mixed64's view + map kernels alone 18.3% and 5.57% at 19.2x (house64's
    # kernels then of hidden size 8; at 32, the 4 view kernels: 12.3%, 5.71%, 9.5x).
    c.steps_per_side = 2.0
    c.wpn_max_it = 80
    c.wpn_kernel_max_it = 20
    # Not in the paper: WPN's bag rolls out wpn_max_it steps, and its winner's cells every
    # wpn_waypoint_every steps are waypoints (A* joins nearby cells only), with each kernel
    # taking its greedy move among those that are not refused (wpn_legal_moves_only).
    # Chosen for the least search; re-checked on the dev split (benchmarks/wpn_loop.py,
    # benchmarks/README.md "WPN's loop on the dev split"): 4.50% against the paper loop's
    # 5.67% (A* 8.49%), every 4 steps or 120 steps no better within their intervals and
    # slower. Every setting tried is dominated by the classic front (GBFS: 4.14%).
    c.wpn_waypoint_every = 6
    c.wpn_legal_moves_only = True
    # Not in the paper: the loops of WPN's joined segments are cut out of its path (no
    # extra search; benchmarks/wpn.py: path excess 23.4% -> 10.4% for WPN-map, 12.3% ->
    # 7.5% for WPN). False: the paper's joined path.
    c.wpn_erase_loops = True
    # Not in the paper (issue 23): WPN-confident is WPN's bag with rollouts of wpn_max_it
    # steps that stop where the greedy move's probability falls below wpn_min_confidence,
    # the end cell the waypoint. Chosen on dev (benchmarks/wpn_loop.py --loops 80/80c0.3
    # 80/80c0.5 80/80c0.7): dominated by the front at each; 0.7 the least by point
    # estimate (its interval overlaps 0.5's).
    c.wpn_min_confidence = 0.7
    # Not in the paper (issue 23): A*-trace-h adds trace_pull times a cell's octile
    # distance to the view kernel's single-shot trace to its estimate. Chosen on dev
    # (benchmarks/trace_heuristic.py): every pull tried is dominated by the front, 0.25
    # the least.
    c.trace_pull = 0.25
    # The report's research planners (issue 23, not in the paper): each direction that
    # tried to get beyond the classic front, on the test split of every full-map suite,
    # placed against the front of each set beside WPN with a view + map bag (the faithful
    # run's). Their settings were chosen on dev (above; benchmarks/README.md).
    c.research_planners = ("A*-VIN-h", "A*-trace-h", "WPN-confident")
    # The report's front: WPN over these loop settings, (wpn_max_it, wpn_waypoint_every,
    # wpn_legal_moves_only) each; the paper's loop first.
    c.front_wpn_loops = ((10, 10, False), (20, 10, True), (40, 10, True), (80, 10, True),
                         (80, 6, True), (80, 4, True), (120, 6, True))
    # The suites whose front the report draws with WPN over those loops.
    c.front_suites = ("generalized",)
    c.bag = ("mixed64", "house64", "uniform64", "block64")
    c.bag_models = ("view",)
    # --quick: every suite at this many maps per size / queries per large map, on the
    # generalized suite's quick_sizes (None: the smallest and the largest of sizes). Each
    # size is a shape every planner compiles for: most of a quick run's time on a fresh
    # machine.
    c.quick_sizes = None
    c.quick_maps_per_size = 60
    c.quick_large_queries_per_map = 1
    c.quick_large_city_maps = 2
    c.quick_houseexpo_maps = 5
    # The marked PathBench map alone: the JAX planners compile once per map shape, most of
    # a quick run's time on a cold compile cache (each map is a shape of its own).
    c.quick_realworld_maps = ("pathbench_real/map10.png",)
    c.quick_realworld_queries_per_map = 1
    # Quick partial and ablation suites without the waypoint planners: compiling the
    # waypoint loop takes 1-3 minutes per shape on 2 loaded cores (measured), the whole
    # budget of --quick. The ablation runs on the generalized quick set of the smallest
    # size (None), whose maps and shapes the view and map planners have compiled for.
    # The full-map suites the waypoint planners run in under --quick: each map shape
    # compiles the waypoint loop again (2-5 s on 2 cores), and HouseExpo, the real map and
    # the large maps are a shape each (with them, WPN made a cold quick run 1.5x longer).
    c.quick_waypoint_suites = ("generalized",)
    c.quick_partial_maps = 8
    c.quick_partial_world_queries = 1
    c.quick_partial_planners = ("A*-optimistic", "A*+frontier")
    c.quick_ablation_size = None
    c.quick_ablation_maps = None  # None: quick_maps_per_size
    c.quick_ablation_planners = ("view", "map")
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


def train_config(**overrides) -> ml_collections.ConfigDict:
    """Training of the CAE, the view kernel and the map kernel (``python train.py``).

    The paper's values where it gives them: Adam, lr 0.01, batch 50, 100 epochs for the
    view kernel, 50 for the map kernel, hidden size 8, latent 100. The map kernel reads
    a *frozen* CAE: latents are computed once for every map after the CAE is trained
    (cheaper, and the latent keeps one meaning while the LSTM learns to read it).
    """
    c = ml_collections.ConfigDict()
    c.batch_size = 50
    c.learning_rate = 0.01
    # Not in the paper: at a constant 0.01 the mixed64 view kernel's validation accuracy
    # fell from 0.86 to 0.52 in one epoch (epoch 58 of 100) and was back only to 0.72 by
    # epoch 74. Hence gradient clipping and a cosine decay of the rate over the epochs;
    # house64 then ran smoothly, but the shipped mixed64 view kernel still lost 0.08 in its
    # last 4 epochs (configs/mixed64.py). ("constant", grad_clip_norm=0: the paper's Adam.)
    c.grad_clip_norm = 1.0
    c.lr_schedule = "cosine"
    c.view_epochs = 100
    c.map_epochs = 50
    c.hidden_size = 8
    # CAE: the reconstruction MSE plateaus within ~10 epochs over 10k-30k maps and an
    # epoch over 30k 64x64 maps is minutes on 2 cores, so 20 epochs, not the LSTM's 100.
    c.cae_epochs = 20
    c.cae_batch_size = 50
    c.cae_learning_rate = 0.001
    c.cae_size = 64  # maps reach the CAE resized to cae_size x cae_size (multiple of 16)
    c.latent_size = 100
    # Not in the paper: DAgger (wpn_jax.dagger). After its own epochs a kernel is rolled
    # out on the training queries, every step labelled with the optimal move from where it
    # was, and trained dagger_epochs more epochs on the demonstrations plus all recovery
    # sequences so far, from a fresh Adam at dagger_learning_rate (cosine-decayed); per
    # round. 0 rounds: the paper's training.
    c.dagger_rounds = 0
    c.dagger_epochs = 8
    c.dagger_learning_rate = 0.003
    # Each kernel epoch also logs val_rollout_success: single-shot success of greedy
    # rollouts (the planners' rule) on this many validation queries (0: off).
    c.val_rollout_queries = 500
    c.checkpoint_every_steps = 500  # also at every epoch end and on Ctrl-C
    c.stop_after_steps = 0  # > 0: stop (as on Ctrl-C) after this many steps of one model
    c.progress = True  # tqdm bars
    c.update(overrides)
    return c


def experiment_config(name: str, mixture: dict, size: int = 64,
                      **data_overrides) -> ml_collections.ConfigDict:
    """An experiment: its dataset (``mixture`` of kinds at size x size, ``data_overrides``
    as in :func:`data_config`), training and evaluation; the config files differ only in
    these arguments and their overrides."""
    c = ml_collections.ConfigDict()
    c.name = name
    c.seed = 0
    c.data = data_config(mixture, size, **data_overrides)
    c.train = train_config()
    c.eval = eval_config()
    return c
